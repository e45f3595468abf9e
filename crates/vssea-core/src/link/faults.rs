//! Fault injection on one direction of a link (feature `std`): lost, CRC-corrupted,
//! duplicated, reordered and delayed frames, drawn per frame from a seeded generator, so a
//! run's fault pattern is reproducible frame by frame.
//!
//! Per frame, in order: lost (`loss`), CRC corrupted (`corrupt_crc`: the last CRC byte
//! flipped, so the receiver rejects it as a bad CRC), duplicated (`duplicate`: delivered
//! twice), held back and delivered after the next frame (`reorder`), and delivered `delay`
//! late. Times are the device's clock in ns (real on the wall clock, virtual on the stepped
//! one), so on a stepped link a delay is exact: a frame delayed past the command window
//! arrives in a later period, whatever the machine's load.

use super::protocol::MAX_FRAME_LEN;
use crate::fault::SetupError;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::time::Duration;

/// Faults injected into one direction of the link: probabilities per frame in `[0, 1]`, a
/// fixed added latency, and the seed of the generator that draws them (see the module docs
/// for the order they apply in).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LinkFaults {
    /// Probability that a frame is lost.
    pub loss: f64,
    /// Probability that a frame's CRC is corrupted (the receiver rejects it).
    pub corrupt_crc: f64,
    /// Probability that a frame is delivered twice.
    pub duplicate: f64,
    /// Probability that a frame is held back and delivered after the next one.
    pub reorder: f64,
    /// Latency added to every frame.
    pub delay: Duration,
    /// Seed of the generator (PCG, `oorandom`).
    pub seed: u64,
}

impl LinkFaults {
    /// Check the probabilities (finite, in `[0, 1]`) and the delay (at most 10 s).
    pub fn validate(&self) -> Result<(), SetupError> {
        use crate::fault::check;
        check("link_faults.loss", self.loss, 0.0, 1.0)?;
        check("link_faults.corrupt_crc", self.corrupt_crc, 0.0, 1.0)?;
        check("link_faults.duplicate", self.duplicate, 0.0, 1.0)?;
        check("link_faults.reorder", self.reorder, 0.0, 1.0)?;
        check("link_faults.delay", self.delay.as_secs_f64(), 0.0, 10.0)?;
        Ok(())
    }

    /// Whether any fault is injected.
    pub fn is_none(&self) -> bool {
        self.loss == 0.0
            && self.corrupt_crc == 0.0
            && self.duplicate == 0.0
            && self.reorder == 0.0
            && self.delay.is_zero()
    }
}

/// Faults injected so far in one direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Frames offered to the faulty link.
    pub frames: u64,
    /// Frames lost.
    pub lost: u64,
    /// Frames whose CRC was corrupted.
    pub corrupted: u64,
    /// Frames delivered twice.
    pub duplicated: u64,
    /// Frames held back behind the next one.
    pub reordered: u64,
    /// Frames delivered late by `delay`.
    pub delayed: u64,
}

/// A datagram in flight through a [`FaultPipe`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Datagram {
    pub(crate) len: usize,
    pub(crate) buf: [u8; MAX_FRAME_LEN],
    pub(crate) from: Option<SocketAddr>,
}

impl Datagram {
    /// A copy of `bytes`; `None` if longer than any frame (such a datagram is no frame: it
    /// is handed on as is and rejected by the decoder).
    pub(crate) fn new(bytes: &[u8], from: Option<SocketAddr>) -> Option<Self> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        buf.get_mut(..bytes.len())?.copy_from_slice(bytes);
        Some(Datagram {
            len: bytes.len(),
            buf,
            from,
        })
    }

    pub(crate) fn bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

/// One direction of a faulty link: frames go in with `push`, come out of `pop_due` when due.
pub(crate) struct FaultPipe {
    faults: LinkFaults,
    rng: oorandom::Rand64,
    held: Option<Datagram>,
    queue: VecDeque<(u64, Datagram)>,
    pub(crate) counts: FaultCounts,
}

impl FaultPipe {
    pub(crate) fn new(faults: LinkFaults) -> Self {
        FaultPipe {
            faults,
            rng: oorandom::Rand64::new(u128::from(faults.seed)),
            held: None,
            queue: VecDeque::with_capacity(1024),
            counts: FaultCounts::default(),
        }
    }

    /// Whether this direction injects nothing (frames pass at once).
    pub(crate) fn is_clean(&self) -> bool {
        self.faults.is_none()
    }

    fn draw(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.rand_float() < p
    }

    fn schedule(&mut self, now_ns: u64, d: Datagram) {
        let delay = self.faults.delay;
        if !delay.is_zero() {
            self.counts.delayed += 1;
        }
        let due = now_ns.saturating_add(delay.as_nanos().min(u128::from(u64::MAX)) as u64);
        self.queue.push_back((due, d));
    }

    /// Offer one frame at device time `now_ns`.
    pub(crate) fn push(&mut self, now_ns: u64, mut d: Datagram) {
        self.counts.frames += 1;
        if self.draw(self.faults.loss) {
            self.counts.lost += 1;
            return;
        }
        if self.draw(self.faults.corrupt_crc) && d.len > 0 {
            self.counts.corrupted += 1;
            d.buf[d.len - 1] ^= 0x5a;
        }
        let copies = if self.draw(self.faults.duplicate) {
            self.counts.duplicated += 1;
            2
        } else {
            1
        };
        if self.held.is_none() && self.draw(self.faults.reorder) {
            self.counts.reordered += 1;
            self.held = Some(d);
            return;
        }
        for _ in 0..copies {
            self.schedule(now_ns, d);
        }
        if let Some(h) = self.held.take() {
            self.schedule(now_ns, h);
        }
    }

    /// The next frame due by device time `now_ns`, with its due time, if any.
    pub(crate) fn pop_due(&mut self, now_ns: u64) -> Option<(u64, Datagram)> {
        if self.queue.front().is_some_and(|(t, _)| *t <= now_ns) {
            self.queue.pop_front()
        } else {
            None
        }
    }

    /// When the next queued frame is due, device ns.
    pub(crate) fn next_due(&self) -> Option<u64> {
        self.queue.front().map(|(t, _)| *t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(tag: u8) -> Datagram {
        Datagram::new(&[tag; 8], None).unwrap()
    }

    #[test]
    fn a_delay_is_exact_on_the_device_clock_and_reorder_swaps_neighbours() {
        let mut p = FaultPipe::new(LinkFaults {
            delay: Duration::from_micros(700),
            ..LinkFaults::default()
        });
        p.push(1_000_000, frame(1));
        assert!(p.pop_due(1_699_999).is_none());
        assert_eq!(p.pop_due(1_700_000).unwrap(), (1_700_000, frame(1)));
        assert_eq!(p.counts.delayed, 1);

        let mut p = FaultPipe::new(LinkFaults {
            reorder: 1.0,
            ..LinkFaults::default()
        });
        p.push(0, frame(1)); // held
        assert!(p.pop_due(0).is_none());
        p.push(0, frame(2)); // the held one cannot be held twice: 2 then 1
        let order: std::vec::Vec<u8> = core::iter::from_fn(|| p.pop_due(0))
            .map(|(_, d)| d.bytes()[0])
            .collect();
        assert_eq!(order, [2, 1]);
    }

    #[test]
    fn the_same_seed_draws_the_same_pattern() {
        let f = LinkFaults {
            loss: 0.3,
            duplicate: 0.2,
            seed: 42,
            ..LinkFaults::default()
        };
        let run = || {
            let mut p = FaultPipe::new(f);
            let mut out = std::vec::Vec::new();
            for i in 0..200u8 {
                p.push(u64::from(i), frame(i));
                while let Some((_, d)) = p.pop_due(u64::from(i)) {
                    out.push(d.bytes()[0]);
                }
            }
            (out, p.counts)
        };
        let (a, ca) = run();
        assert_eq!((a.clone(), ca), run());
        assert_eq!(a.len() as u64, 200 - ca.lost + ca.duplicated);
        assert!(ca.lost > 30 && ca.duplicated > 10, "{ca:?}");
    }
}
