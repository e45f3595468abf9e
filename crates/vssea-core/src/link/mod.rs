//! The link to a device: the wire protocol ([`protocol`], no_std), fault injection for tests
//! ([`faults`]), the device emulator ([`emulator`]) and the host's side ([`host`]) over UDP,
//! and a bench's device configuration file ([`device`]).
//!
//! # Two clocks
//!
//! A link runs on one of two clocks, chosen on both ends ([`LinkClock`]):
//!
//! - **Wall**: the device is the clock. Every period it samples, sends a sensor frame, waits
//!   up to its command window for the answer and applies the latest command; the host follows
//!   the device's frames on absolute deadlines. This is how a bench runs.
//! - **Stepped** (virtual time): a period ends only when both sides have done their part. The
//!   host's `Step(k)` frame says "run period `k`" (everything it had to say about period
//!   `k - 1` was sent before it); the device then finishes period `k - 1` with what arrived,
//!   samples period `k`, sends the sensor frame and its own `Step(k)`. Real UDP frames still
//!   cross the loopback (with any injected fault, drawn per frame from a seeded generator and
//!   timed on the device's virtual clock), but no outcome depends on how fast either process
//!   runs: a run over sockets gives the same bits as the pure simulation under any load. The
//!   wall clock enters only as a liveness bound (a peer silent for
//!   [`LinkClock::Stepped::peer_timeout`] is gone: a killed process), never as a result.

#[cfg(feature = "std")]
pub mod device;
#[cfg(feature = "std")]
pub mod emulator;
#[cfg(feature = "std")]
pub mod faults;
#[cfg(feature = "std")]
pub mod host;
pub mod protocol;

#[cfg(feature = "std")]
pub use std_parts::*;

#[cfg(feature = "std")]
mod std_parts {
    use super::protocol::FrameError;
    use std::io;
    use std::net::{SocketAddr, UdpSocket};
    use std::time::{Duration, Instant};

    /// Which clock a link runs on (both ends must agree; see the module docs).
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum LinkClock {
        /// The device's own clock, in real time.
        Wall,
        /// Virtual time: periods advance in lockstep with `Step` frames.
        Stepped {
            /// How long one side waits for the other's `Step` before it counts the peer as
            /// gone (a killed process). A liveness bound only: a slow peer that answers within
            /// it changes nothing. Default [`DEFAULT_PEER_TIMEOUT`].
            peer_timeout: Duration,
        },
    }

    /// Default [`LinkClock::Stepped::peer_timeout`]: 10 s, far beyond any scheduling delay of a
    /// loaded machine (the longest seen on the 2-core test machine under a load of 8 was
    /// tens of ms), so only a dead peer reaches it.
    pub const DEFAULT_PEER_TIMEOUT: Duration = Duration::from_secs(10);

    impl LinkClock {
        /// The stepped clock with the default peer timeout.
        pub const STEPPED: LinkClock = LinkClock::Stepped {
            peer_timeout: DEFAULT_PEER_TIMEOUT,
        };

        /// Whether this is the stepped (virtual) clock.
        pub const fn is_stepped(&self) -> bool {
            matches!(self, LinkClock::Stepped { .. })
        }

        /// Stable `snake_case` name: `wall` or `stepped`.
        pub const fn name(&self) -> &'static str {
            match self {
                LinkClock::Wall => "wall",
                LinkClock::Stepped { .. } => "stepped",
            }
        }
    }

    /// Counters of one end of the link.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
    pub struct LinkStats {
        /// Frames sent (data frames; the stepped clock's `Step` frames are in `steps_sent`).
        pub sent: u64,
        /// Valid data frames taken.
        pub received: u64,
        /// Datagrams rejected with a bad CRC.
        pub bad_crc: u64,
        /// Datagrams rejected for another reason (magic, version, length, type, values).
        pub rejected: u64,
        /// Valid frames dropped: not newer than the last taken (duplicate, reordered), or of a
        /// type this end does not take.
        pub dropped: u64,
        /// Host: reads that found no new sample (the last one was repeated). Device: periods
        /// without a fresh command within the window.
        pub missed: u64,
        /// Frames that could not be sent (socket error, or a value the format refuses).
        pub send_errors: u64,
        /// Host: sends the OS refused because the device's port reported itself closed (an
        /// ICMP "port unreachable" for an earlier datagram).
        pub refused: u64,
        /// Host: valid fresh sensor frames skipped because a newer one was already waiting.
        pub superseded: u64,
        /// Host, wall clock: schedule corrections toward the device's clock, earlier (a frame
        /// came before its estimated due time) and later (a window of late frames).
        pub phase_earlier: u64,
        /// Host: see `phase_earlier`.
        pub phase_later: u64,
        /// Stepped clock: `Step` frames sent.
        pub steps_sent: u64,
        /// Stepped clock: `Step` frames taken from the peer.
        pub steps_received: u64,
        /// Stepped clock: times the peer stayed silent for the peer timeout (it is gone).
        pub peer_timeouts: u64,
        /// Device: valid frames from a host other than the session's (dropped).
        pub foreign: u64,
        /// Frames refused by the authentication: a bad MAC, a missing one (this end has a
        /// key), or an unexpected one (this end has none).
        pub bad_mac: u64,
        /// Valid frames whose sequence jumped more than `protocol::SEQ_WINDOW` ahead of the
        /// last taken (refused: no single frame can move the numbering out of reach).
        pub jumped: u64,
    }

    impl LinkStats {
        pub(crate) fn reject(&mut self, e: FrameError) {
            match e {
                FrameError::BadCrc { .. } => self.bad_crc += 1,
                FrameError::BadMac | FrameError::Unauthenticated | FrameError::UnexpectedMac => {
                    self.bad_mac += 1
                }
                _ => self.rejected += 1,
            }
        }
    }

    /// How a sequence number compares with the last one taken.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub(crate) enum Seq {
        /// Newer, within `SEQ_WINDOW`: take it.
        Newer,
        /// Not newer (a duplicate or reordered frame): drop it.
        Old,
        /// More than `SEQ_WINDOW` ahead: refuse it (a forged or damaged number).
        Jump,
    }

    /// How `seq` compares with `last` (serial-number arithmetic, so wrapping is fine; the
    /// first frame of a session is always newer).
    pub(crate) fn order(seq: u32, last: Option<u32>) -> Seq {
        let Some(l) = last else { return Seq::Newer };
        match seq.wrapping_sub(l) {
            0 => Seq::Old,
            d if d <= super::protocol::SEQ_WINDOW => Seq::Newer,
            d if (d as i32) < 0 => Seq::Old,
            _ => Seq::Jump,
        }
    }

    /// Sleep step of the receive waits.
    pub(crate) const POLL: Duration = Duration::from_micros(20);

    /// Whether a receive error only means "nothing (usable) yet": no datagram, or an ICMP
    /// "port unreachable" from an earlier send (the peer is gone or not started).
    pub(crate) fn is_idle(e: &io::Error) -> bool {
        matches!(
            e.kind(),
            io::ErrorKind::WouldBlock | io::ErrorKind::ConnectionRefused
        )
    }

    /// Wait until `deadline` for one datagram on a non-blocking socket. Polls in [`POLL`]
    /// sleeps because a socket read timeout (`SO_RCVTIMEO`) is rounded up to the kernel tick
    /// (4 ms at `HZ = 250`), longer than a control period. `Ok(None)`: nothing arrived in time.
    pub(crate) fn recv_until(
        socket: &UdpSocket,
        buf: &mut [u8],
        deadline: Instant,
    ) -> io::Result<Option<(usize, SocketAddr)>> {
        loop {
            match socket.recv_from(buf) {
                Ok(r) => return Ok(Some(r)),
                Err(e) if is_idle(&e) => {}
                Err(e) => return Err(e),
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            std::thread::sleep((deadline - now).min(POLL));
        }
    }
}
