//! The wire protocol over UDP (feature `std`): a device [`Emulator`] that runs any
//! [`Hardware`] (the simulated actuator) behind the protocol in real time, and
//! [`UdpHardware`], the host's [`Hardware`] that talks to a device (real or emulated).
//!
//! One frame per datagram. The device is the clock: every period it samples, sends a sensor
//! frame to the host (the sender of the last valid frame), waits up to `command_window` for
//! the command that answers it, and applies the latest applicable command over the period.
//! A host that answers within the window gives exactly the simulation's timing (the command
//! computed from sample `k` acts over `[t_k, t_k+1]`); a late command acts one period later.
//!
//! Frames from the host carry one sequence counter; the device drops frames whose sequence
//! is not newer than the last it took from that host (duplicates, reordering) and counts
//! them. A valid frame from a new sender address starts a new host session (the sequence
//! check starts afresh: every host counts from 1), so one emulator serves a calibration, a
//! run, a killed runner's successor and a `protocol.Link` tool in turn; the watchdog latch
//! survives the change of host. Rejected
//! frames (bad CRC, ...) are counted, never acted on. The device-side [`Watchdog`] zeroes
//! both currents when no valid command arrived within its timeout while enabled, latched
//! until a watchdog reset.
//!
//! # Fault injection
//!
//! [`EmulatorOptions::sensor_faults`] acts on the sensor frames the device sends,
//! [`EmulatorOptions::command_faults`] on the datagrams it receives (before decoding), each a
//! [`LinkFaults`] with its own seeded generator, so a run's fault pattern is reproducible per
//! frame. Per frame, in order: lost (`loss`), CRC corrupted (`corrupt_crc`: the last CRC byte
//! flipped, so the receiver rejects it as a bad CRC), duplicated (`duplicate`: delivered
//! twice), held back and delivered after the next frame (`reorder`), and delivered `delay`
//! late. Every injected fault is counted in [`FaultCounts`]. The emulator "dies" after `n`
//! periods with `run(Some(n), ..)`: it stops sending and receiving, as a crashed device.
//!
//! # The host side
//!
//! [`UdpHardware`] reads the newest sensor frame waiting (older ones still queued are
//! superseded and counted, so a host that fell behind catches up at once instead of acting on
//! old samples) and implements both [`Hardware`] and [`Backend`]: its readings are stale when
//! no new frame arrived within the read timeout, and [`Backend::prepare`] waits for the
//! device's first frame before the runner starts its clock, so that the host's deadlines fall
//! just after the device's sends.

use crate::control::Commands;
use crate::link::protocol::{
    decode, encode, CommandFlags, CommandFrame, DeviceStatus, FrameError, Message, Payload,
    SensorDecoder, SensorFrame, Watchdog, CURRENT_BOUND, DEFAULT_WATCHDOG_US, MAX_FRAME_LEN,
};
use crate::plant::hardware::{Backend, BackendError, Hardware, Reading};
use crate::plant::sensors::Sensors;
use crate::realtime::sched::{RealtimeGuard, RealtimeStatus};
use std::collections::VecDeque;
use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::string::ToString;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Counters of one end of the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames sent.
    pub sent: u64,
    /// Valid frames taken.
    pub received: u64,
    /// Datagrams rejected with a bad CRC.
    pub bad_crc: u64,
    /// Datagrams rejected for another reason (magic, version, length, type, values).
    pub rejected: u64,
    /// Valid frames dropped: not newer than the last taken (duplicate, reordered), or of a
    /// type this end does not take.
    pub dropped: u64,
    /// Host: reads that timed out (the last sample was repeated). Device: periods without
    /// a fresh command within the window.
    pub missed: u64,
    /// Frames that could not be sent (socket error, or a value the format refuses).
    pub send_errors: u64,
    /// Host: valid fresh sensor frames skipped because a newer one was already waiting.
    pub superseded: u64,
    /// Host: schedule corrections toward the device's clock, earlier (a frame came before
    /// its estimated due time) and later (a window of late frames); see `Backend::epoch`.
    pub phase_earlier: u64,
    /// Host: see `phase_earlier`.
    pub phase_later: u64,
}

impl LinkStats {
    fn reject(&mut self, e: FrameError) {
        match e {
            FrameError::BadCrc { .. } => self.bad_crc += 1,
            _ => self.rejected += 1,
        }
    }
}

/// Whether `seq` is newer than `last` (serial-number arithmetic, so wrapping is fine).
fn newer(seq: u32, last: Option<u32>) -> bool {
    last.is_none_or(|l| (seq.wrapping_sub(l) as i32) > 0)
}

/// Sleep step of the receive waits.
const POLL: Duration = Duration::from_micros(20);

/// Wait until `deadline` for one datagram on a non-blocking socket. Polls in [`POLL`] sleeps
/// because a socket read timeout (`SO_RCVTIMEO`) is rounded up to the kernel tick (4 ms at
/// `HZ = 250`), longer than a control period. `Ok(None)`: nothing arrived in time.
fn recv_until(
    socket: &UdpSocket,
    buf: &mut [u8],
    deadline: Instant,
) -> io::Result<Option<(usize, SocketAddr)>> {
    loop {
        match socket.recv_from(buf) {
            Ok(r) => return Ok(Some(r)),
            // ICMP "port unreachable" from an earlier send (the peer is gone): keep waiting.
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::ConnectionRefused
                ) => {}
            Err(e) => return Err(e),
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(None);
        }
        std::thread::sleep((deadline - now).min(POLL));
    }
}

/// Device emulator timing and watchdog.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmulatorOptions {
    /// Device period (the plant's `dt`). Default 1 ms.
    pub period: Duration,
    /// How long after sending a sample the device waits for its command. Default 0.5 ms.
    pub command_window: Duration,
    /// Watchdog timeout, µs. Default [`DEFAULT_WATCHDOG_US`] (5 ms).
    pub watchdog_timeout_us: u64,
    /// Faults injected into the sensor frames the device sends. Default none.
    pub sensor_faults: LinkFaults,
    /// Faults injected into the datagrams the device receives (commands, resets). Default none.
    pub command_faults: LinkFaults,
    /// Hold the world clock until the first enabling command: the device samples and sends
    /// every period, but does not step its hardware (the plant and its load profile's clock)
    /// until a command with `enable` set has been applied, so the period that command answers
    /// is the world's tick 0, as in `sim::run_into`. Counted in [`Emulator::held_periods`].
    /// Default false (the world runs from the first period).
    pub hold_until_enabled: bool,
    /// Run [`Emulator::run`]'s thread under `SCHED_FIFO` at this priority
    /// ([`realtime::PRIORITY_RANGE`](crate::realtime::sched::PRIORITY_RANGE)), as a device's firmware
    /// loop would be; `None` (default): normal scheduling. [`Emulator::realtime`] says which.
    pub realtime_priority: Option<u8>,
}

impl Default for EmulatorOptions {
    fn default() -> Self {
        EmulatorOptions {
            period: Duration::from_millis(1),
            command_window: Duration::from_micros(500),
            watchdog_timeout_us: DEFAULT_WATCHDOG_US,
            sensor_faults: LinkFaults::default(),
            command_faults: LinkFaults::default(),
            hold_until_enabled: false,
            realtime_priority: None,
        }
    }
}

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
    /// Seed of the generator (PCG32).
    pub seed: u64,
}

impl LinkFaults {
    /// Check the probabilities (finite, in `[0, 1]`) and the delay (at most 10 s).
    pub fn validate(&self) -> Result<(), crate::fault::SetupError> {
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
#[derive(Clone, Copy)]
struct Datagram {
    len: usize,
    buf: [u8; MAX_FRAME_LEN],
    from: Option<SocketAddr>,
}

impl Datagram {
    fn new(bytes: &[u8], from: Option<SocketAddr>) -> Option<Self> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        buf.get_mut(..bytes.len())?.copy_from_slice(bytes);
        Some(Datagram {
            len: bytes.len(),
            buf,
            from,
        })
    }

    fn bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

/// One direction of a faulty link: frames go in with `push`, come out of `pop_due` when due.
struct FaultPipe {
    faults: LinkFaults,
    rng: oorandom::Rand64,
    held: Option<Datagram>,
    queue: VecDeque<(Instant, Datagram)>,
    counts: FaultCounts,
}

impl FaultPipe {
    fn new(faults: LinkFaults) -> Self {
        FaultPipe {
            faults,
            rng: oorandom::Rand64::new(u128::from(faults.seed)),
            held: None,
            queue: VecDeque::with_capacity(1024),
            counts: FaultCounts::default(),
        }
    }

    fn draw(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.rand_float() < p
    }

    fn schedule(&mut self, now: Instant, d: Datagram) {
        let delay = self.faults.delay;
        if !delay.is_zero() {
            self.counts.delayed += 1;
        }
        self.queue.push_back((now + delay, d));
    }

    /// Offer one frame at `now`.
    fn push(&mut self, now: Instant, mut d: Datagram) {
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
            self.schedule(now, d);
        }
        if let Some(h) = self.held.take() {
            self.schedule(now, h);
        }
    }

    /// The next frame due at `now`, if any.
    fn pop_due(&mut self, now: Instant) -> Option<Datagram> {
        if self.queue.front().is_some_and(|(t, _)| *t <= now) {
            self.queue.pop_front().map(|(_, d)| d)
        } else {
            None
        }
    }

    /// When the next queued frame is due.
    fn next_due(&self) -> Option<Instant> {
        self.queue.front().map(|(t, _)| *t)
    }
}

/// A device behind the protocol: any [`Hardware`] (usually
/// [`SimulatedHardware`](crate::plant::hardware::SimulatedHardware)) stepped in real time on
/// absolute deadlines.
pub struct Emulator<H> {
    hw: H,
    socket: UdpSocket,
    opts: EmulatorOptions,
    watchdog: Watchdog,
    peer: Option<SocketAddr>,
    seq: u32,
    last_host_seq: Option<u32>,
    sessions: u64,
    applied: Commands,
    enabled: bool,
    command_seq: u32,
    stats: LinkStats,
    t0: Instant,
    outgoing: FaultPipe,
    incoming: FaultPipe,
    periods: u64,
    last_command_period: Option<u64>,
    trip_period: Option<u64>,
    world_ticks: u64,
    held_periods: u64,
    realtime: RealtimeStatus,
}

/// When the device watchdog tripped, in device periods and device time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WatchdogTrip {
    /// Period index (since the emulator was bound) of the last valid enabling command.
    pub last_command_period: Option<u64>,
    /// Period index at which the trip zeroed the currents.
    pub trip_period: u64,
    /// Device time of the last valid enabling command, µs.
    pub last_command_us: u64,
    /// Device time at which the trip was detected, µs.
    pub tripped_us: u64,
}

impl<H: Hardware> Emulator<H> {
    /// Bind the device socket at `addr` (`"127.0.0.1:0"` for any free loopback port).
    pub fn bind(hw: H, addr: impl ToSocketAddrs, opts: EmulatorOptions) -> io::Result<Self> {
        let watchdog = Watchdog::new(opts.watchdog_timeout_us)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))?;
        if opts.period.is_zero() || opts.command_window >= opts.period {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "emulator period must be > 0 and the command window shorter than it",
            ));
        }
        for (name, f) in [
            ("sensor_faults", &opts.sensor_faults),
            ("command_faults", &opts.command_faults),
        ] {
            f.validate().map_err(|e| {
                io::Error::new(io::ErrorKind::InvalidInput, std::format!("{name}: {e}"))
            })?;
        }
        if let Some(p) = opts.realtime_priority {
            let (lo, hi) = crate::realtime::sched::PRIORITY_RANGE;
            if !(lo..=hi).contains(&p) {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    std::format!("emulator.realtime_priority = {p} is outside the allowed range [{lo}, {hi}]"),
                ));
            }
        }
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Emulator {
            hw,
            socket,
            opts,
            watchdog,
            peer: None,
            seq: 0,
            last_host_seq: None,
            sessions: 0,
            applied: Commands::default(),
            enabled: false,
            command_seq: 0,
            stats: LinkStats::default(),
            t0: Instant::now(),
            outgoing: FaultPipe::new(opts.sensor_faults),
            incoming: FaultPipe::new(opts.command_faults),
            periods: 0,
            last_command_period: None,
            trip_period: None,
            world_ticks: 0,
            held_periods: 0,
            realtime: RealtimeStatus::NotRequested,
        })
    }

    /// How the last [`Emulator::run`] was scheduled ([`EmulatorOptions::realtime_priority`]).
    pub fn realtime(&self) -> RealtimeStatus {
        self.realtime
    }

    /// Faults injected so far: `(sensor frames sent, datagrams received)`.
    pub fn injected(&self) -> (FaultCounts, FaultCounts) {
        (self.outgoing.counts, self.incoming.counts)
    }

    /// Host sessions started: valid frames from a sender address other than the last one's
    /// (the first host is session 1). Each starts a fresh sequence check.
    pub fn sessions(&self) -> u64 {
        self.sessions
    }

    /// Periods the hardware (the world) was stepped: `periods() - held_periods()`.
    pub fn world_ticks(&self) -> u64 {
        self.world_ticks
    }

    /// Periods the world clock was held before the first enabling command
    /// ([`EmulatorOptions::hold_until_enabled`]; 0 without it).
    pub fn held_periods(&self) -> u64 {
        self.held_periods
    }

    /// Periods run since the emulator was bound (over every `run` call).
    pub fn periods(&self) -> u64 {
        self.periods
    }

    /// When the watchdog tripped, if it is tripped: recorded wherever the latch first set (the
    /// period's poll, or a command taken after the deadline, which `Watchdog::command` polls).
    pub fn watchdog_trip(&self) -> Option<WatchdogTrip> {
        let (last_command_us, tripped_us) = self.watchdog.trip()?;
        Some(WatchdogTrip {
            last_command_period: self.last_command_period,
            trip_period: self.trip_period?,
            last_command_us,
            tripped_us,
        })
    }

    /// The address the host sends to.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The hardware behind the protocol.
    pub fn hardware(&self) -> &H {
        &self.hw
    }

    /// Link counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The device watchdog.
    pub fn watchdog(&self) -> &Watchdog {
        &self.watchdog
    }

    /// The current set-points applied over the last period, A.
    pub fn applied(&self) -> Commands {
        self.applied
    }

    fn now_us(&self) -> u64 {
        self.t0.elapsed().as_micros() as u64
    }

    fn status(&self) -> DeviceStatus {
        DeviceStatus::NONE
            .with(
                DeviceStatus::ENABLED,
                self.enabled && !self.watchdog.tripped(),
            )
            .with(DeviceStatus::WATCHDOG_TRIPPED, self.watchdog.tripped())
    }

    fn zero(&mut self) {
        self.applied = Commands::default();
        self.enabled = false;
    }

    /// Take one datagram; returns whether it was a fresh command.
    fn handle(&mut self, bytes: &[u8], from: SocketAddr) -> bool {
        let m = match decode(bytes) {
            Ok(m) => m,
            Err(e) => {
                self.stats.reject(e);
                return false;
            }
        };
        if matches!(m.payload, Payload::Sensors(_)) {
            self.stats.dropped += 1;
            return false;
        }
        if self.peer != Some(from) {
            // A valid frame from a new sender address: a new host session. Its sequence
            // numbers are its own (every host starts at 1), so the check starts afresh; the
            // watchdog latch stays, so a new host cannot clear a trip by accident.
            self.last_host_seq = None;
            self.sessions += 1;
        }
        if !newer(m.seq, self.last_host_seq) {
            self.stats.dropped += 1;
            return false;
        }
        self.stats.received += 1;
        self.last_host_seq = Some(m.seq);
        self.peer = Some(from);
        match m.payload {
            Payload::Command(c) => {
                let enable = c.flags.contains(CommandFlags::ENABLE);
                let was = self.watchdog.tripped();
                let accepted = self.watchdog.command(self.now_us(), enable);
                if !was && self.watchdog.tripped() {
                    // The command came after the deadline and before the period's poll: the
                    // trip is detected here, and recorded and acted on here.
                    self.note_trip();
                }
                if accepted {
                    if enable {
                        self.last_command_period = Some(self.periods);
                    }
                    self.enabled = enable;
                    self.command_seq = m.seq;
                    self.applied = if enable {
                        Commands {
                            i_m1: f64::from(c.currents[0]),
                            i_m2: f64::from(c.currents[1]),
                        }
                    } else {
                        Commands::default()
                    };
                }
                true
            }
            Payload::ResetWatchdog => {
                self.watchdog.reset();
                self.trip_period = None;
                self.zero();
                false
            }
            Payload::Sensors(_) => false,
        }
    }

    /// Receive until `deadline`, or until a fresh command if `until_command`; returns
    /// whether a fresh command arrived. Delivers the delayed frames of both fault pipes when
    /// they are due.
    fn receive(&mut self, deadline: Instant, until_command: bool) -> io::Result<bool> {
        let mut buf = [0u8; 2048];
        let mut got = false;
        loop {
            let now = Instant::now();
            while let Some(d) = self.outgoing.pop_due(now) {
                self.transmit(&d);
            }
            while let Some(d) = self.incoming.pop_due(now) {
                if let Some(from) = d.from {
                    got |= self.handle(d.bytes(), from);
                }
            }
            if got && until_command {
                return Ok(true);
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    let bytes = &buf[..n];
                    match Datagram::new(bytes, Some(from)) {
                        // Frames of a valid length go through the faulty link.
                        Some(d) if !self.opts.command_faults.is_none() => {
                            self.incoming.push(now, d);
                        }
                        _ => got |= self.handle(bytes, from),
                    }
                    continue;
                }
                // ICMP "port unreachable" from an earlier send (the peer is gone): keep waiting.
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::ConnectionRefused
                    ) => {}
                Err(e) => return Err(e),
            }
            if now >= deadline {
                return Ok(got);
            }
            let mut wake = deadline;
            for t in [self.outgoing.next_due(), self.incoming.next_due()]
                .into_iter()
                .flatten()
            {
                wake = wake.min(t);
            }
            std::thread::sleep(wake.saturating_duration_since(now).min(POLL));
        }
    }

    /// Run until `stop` is set or `ticks` periods have passed (`None`: no limit); returns
    /// the periods run. Period `k` starts at `start + k * period` (absolute deadlines).
    pub fn run(&mut self, ticks: Option<u64>, stop: &AtomicBool) -> io::Result<u64> {
        let rt = RealtimeGuard::request(self.opts.realtime_priority);
        self.realtime = rt.status();
        let start = Instant::now();
        let mut k = 0u64;
        while !stop.load(Ordering::Relaxed) && ticks.is_none_or(|n| k < n) {
            let tick_start = start
                + Duration::from_nanos((self.opts.period.as_nanos() as u64).saturating_mul(k));
            // Wait for the period, taking late commands meanwhile.
            self.receive(tick_start, false)?;
            self.poll_watchdog();
            let s = self.hw.read();
            self.send_sample(&s);
            let fresh = self.receive(tick_start + self.opts.command_window, true)?;
            self.stats.missed += u64::from(!fresh);
            self.poll_watchdog();
            if self.opts.hold_until_enabled && self.world_ticks == 0 && !self.enabled {
                // The world waits for its first enabling command (sampled, not stepped).
                self.held_periods += 1;
            } else {
                let applied = self.applied;
                self.hw.write(&applied);
                self.world_ticks += 1;
            }
            k += 1;
            self.periods += 1;
        }
        Ok(k)
    }

    fn poll_watchdog(&mut self) {
        let was = self.watchdog.tripped();
        if self.watchdog.poll(self.now_us()) {
            if !was {
                self.note_trip();
            }
            self.zero();
        }
    }

    /// The watchdog latch has just set (in a poll or while taking a command): record the
    /// period and zero the currents.
    fn note_trip(&mut self) {
        self.trip_period = Some(self.periods);
        self.zero();
    }

    fn transmit(&mut self, d: &Datagram) {
        let Some(peer) = self.peer else { return };
        match self.socket.send_to(d.bytes(), peer) {
            Ok(_) => self.stats.sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }

    fn send_sample(&mut self, s: &Sensors) {
        let Some(peer) = self.peer else { return };
        let wire = |i: f64| (i as f32).clamp(-CURRENT_BOUND, CURRENT_BOUND);
        let msg = Message {
            seq: self.seq,
            timestamp_us: self.now_us(),
            payload: Payload::Sensors(SensorFrame {
                counts: s.counts,
                currents: [wire(s.i_m1), wire(s.i_m2)],
                command_seq: self.command_seq,
                status: self.status(),
            }),
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = [0u8; MAX_FRAME_LEN];
        let Ok(n) = encode(&msg, &mut buf) else {
            self.stats.send_errors += 1;
            return;
        };
        let d = Datagram {
            len: n,
            buf,
            from: Some(peer),
        };
        if self.opts.sensor_faults.is_none() {
            self.transmit(&d);
        } else {
            self.outgoing.push(Instant::now(), d);
            while let Some(d) = self.outgoing.pop_due(Instant::now()) {
                self.transmit(&d);
            }
        }
    }
}

/// The host's [`Hardware`] (and [`Backend`]) over UDP. `read()` waits up to `timeout` for a
/// sensor frame newer than the last one, takes the newest waiting (older ones are counted as
/// superseded) and decodes it with the [`SensorDecoder`]. The reading's `tick` is the
/// device's sample index (its sequence numbers since the first frame taken), so the gap
/// between two readings is the device periods between them. On a timeout it repeats the last
/// sample (tick included), counts a miss in [`UdpHardware::stats`] and marks the
/// reading stale ([`UdpHardware::fresh`]), so a supervisor can act on it. `write()` sends the
/// set-points with the enable flag.
pub struct UdpHardware {
    socket: UdpSocket,
    decoder: SensorDecoder,
    timeout: Duration,
    seq: u32,
    last_device_seq: Option<u32>,
    last: Sensors,
    status: DeviceStatus,
    enable: bool,
    tick: u64,
    fresh: bool,
    epoch: Option<Instant>,
    /// The device sequence number of the frame due at `epoch` (tick 0's).
    epoch_seq: u32,
    /// Smallest arrival offset (after its due time) in the current phase window, and the
    /// frames seen in it.
    window_min: Option<Duration>,
    window_frames: u32,
    period: Duration,
    stats: LinkStats,
    t0: Instant,
}

/// Sensor frames [`Backend::prepare`] watches to find the device's phase.
pub const PHASE_FRAMES: usize = 50;

/// Frames per phase-tracking window during a run (see [`UdpHardware`]'s `epoch`): 1 s at
/// 1 ms, long enough that a loaded stretch (every frame read late) rarely fills a window.
pub const PHASE_WINDOW: u32 = 1000;

/// A window whose earliest frame came more than this after its due time moves the schedule
/// later (the device's clock is slower than estimated); less is the reads' polling.
pub const PHASE_SLACK: Duration = Duration::from_micros(100);

/// At most this much later per window (100 ppm at 1000 frames of 1 ms, a crystal's
/// tolerance), so a loaded window cannot drag the schedule far.
pub const PHASE_MAX_STEP: Duration = Duration::from_micros(100);

/// How long [`Backend::prepare`] waits for the device's first frame.
pub const PREPARE_TIMEOUT: Duration = Duration::from_secs(2);

impl UdpHardware {
    /// Connect to the device at `device` and announce this host with a disabling
    /// zero-current command (it arms nothing and clears no latch).
    pub fn connect(
        device: impl ToSocketAddrs,
        decoder: SensorDecoder,
        timeout: Duration,
    ) -> io::Result<Self> {
        let device = device
            .to_socket_addrs()?
            .next()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "no device address"))?;
        let local: SocketAddr = if device.is_ipv4() {
            "0.0.0.0:0".parse().expect("literal address")
        } else {
            "[::]:0".parse().expect("literal address")
        };
        let socket = UdpSocket::bind(local)?;
        socket.connect(device)?;
        socket.set_nonblocking(true)?;
        let mut hw = UdpHardware {
            socket,
            decoder,
            timeout,
            seq: 1,
            last_device_seq: None,
            last: Sensors::default(),
            status: DeviceStatus::NONE,
            enable: false,
            tick: 0,
            fresh: false,
            epoch: None,
            epoch_seq: 0,
            window_min: None,
            window_frames: 0,
            period: Duration::from_millis(1),
            stats: LinkStats::default(),
            t0: Instant::now(),
        };
        hw.send(Payload::Command(CommandFrame::default()));
        Ok(hw)
    }

    /// Send the enable flag with every following command (default off: zero current).
    pub fn set_enabled(&mut self, on: bool) {
        self.enable = on;
    }

    /// Ask the device to clear a latched watchdog trip.
    pub fn reset_watchdog(&mut self) {
        self.send(Payload::ResetWatchdog);
    }

    /// Safe stop: disable and send zero current.
    pub fn stop(&mut self) {
        self.enable = false;
        self.send(Payload::Command(CommandFrame::default()));
    }

    /// The device status of the last sensor frame.
    pub fn device_status(&self) -> DeviceStatus {
        self.status
    }

    /// Link counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The read timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Whether the last `read()` got a new sensor frame (false: it timed out and repeated the
    /// last sample).
    pub fn fresh(&self) -> bool {
        self.fresh
    }

    /// Wait up to `timeout` until a datagram from the device is waiting (not consumed).
    pub fn wait_for_device(&mut self, timeout: Duration) -> io::Result<bool> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; MAX_FRAME_LEN];
        loop {
            match self.socket.peek(&mut buf) {
                Ok(_) => return Ok(true),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::ConnectionRefused
                    ) => {}
                Err(e) => return Err(e),
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            std::thread::sleep(POLL);
        }
    }

    /// The sequence number of `bytes` if it is a sensor frame newer than the last (taken).
    fn last_device_seq_after(&mut self, bytes: &[u8]) -> Option<u32> {
        self.take(bytes).map(|_| self.last_device_seq.unwrap_or(0))
    }

    /// The device's period, which [`Backend::prepare`] assumes (default 1 ms).
    pub fn set_period(&mut self, period: Duration) {
        self.period = period;
    }

    /// Follow the device's clock with the frame `seq` taken at `at` (see
    /// [`Backend::epoch`] for this backend): a frame that came before its due time moves the
    /// schedule earlier (a frame cannot arrive before it is sent: the estimate was late), by at
    /// most half a period per frame (a jump in the device's numbering cannot shift the schedule
    /// by periods at once); a window of [`PHASE_WINDOW`] frames the read waited for (`waited`:
    /// the frame arrived during the read, so `at` is its arrival, not the host's late wake-up)
    /// that all came more than [`PHASE_SLACK`] after their due times moves it later by at most
    /// [`PHASE_MAX_STEP`].
    fn track_phase(&mut self, seq: u32, at: Instant, waited: bool) {
        let Some(epoch) = self.epoch else { return };
        let index = i64::from(seq.wrapping_sub(self.epoch_seq) as i32);
        let step = Duration::from_nanos(
            (self.period.as_nanos() as u64).saturating_mul(index.unsigned_abs()),
        );
        let due = if index >= 0 {
            epoch.checked_add(step)
        } else {
            epoch.checked_sub(step)
        };
        let Some(due) = due else { return };
        if at < due {
            let shift = (due - at).min(self.period / 2);
            self.epoch = Some(epoch.checked_sub(shift).unwrap_or(epoch));
            self.stats.phase_earlier += 1;
            self.window_min = None;
            self.window_frames = 0;
            return;
        }
        if !waited {
            return;
        }
        let off = at - due;
        self.window_min = Some(self.window_min.map_or(off, |m| m.min(off)));
        self.window_frames += 1;
        if self.window_frames >= PHASE_WINDOW {
            let m = self.window_min.take().unwrap_or_default();
            self.window_frames = 0;
            if m > PHASE_SLACK {
                self.epoch = Some(epoch + (m - PHASE_SLACK).min(PHASE_MAX_STEP));
                self.stats.phase_later += 1;
            }
        }
    }

    /// Take one datagram as a sensor frame if it is newer than the last; returns whether it was.
    fn take(&mut self, bytes: &[u8]) -> Option<SensorFrame> {
        match decode(bytes) {
            Ok(Message {
                seq,
                payload: Payload::Sensors(f),
                ..
            }) if newer(seq, self.last_device_seq) => {
                self.stats.received += 1;
                self.last_device_seq = Some(seq);
                Some(f)
            }
            Ok(_) => {
                self.stats.dropped += 1;
                None
            }
            Err(e) => {
                self.stats.reject(e);
                None
            }
        }
    }

    fn send(&mut self, payload: Payload) {
        let msg = Message {
            seq: self.seq,
            timestamp_us: self.t0.elapsed().as_micros() as u64,
            payload,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = [0u8; MAX_FRAME_LEN];
        match encode(&msg, &mut buf).map(|n| self.socket.send(&buf[..n])) {
            Ok(Ok(_)) => self.stats.sent += 1,
            _ => self.stats.send_errors += 1,
        }
    }
}

impl Hardware for UdpHardware {
    fn read(&mut self) -> Sensors {
        self.tick += 1;
        let begun = Instant::now();
        let deadline = begun + self.timeout;
        let before = self.last_device_seq;
        let mut buf = [0u8; 2048];
        let mut newest = None;
        // When the newest frame was taken, and whether the read waited for it (it arrived more
        // than a poll after the read began, so `at` is its arrival).
        let mut at = begun;
        let mut waited = false;
        while let Ok(Some((n, _))) = recv_until(&self.socket, &mut buf, deadline) {
            if let Some(f) = self.take(&buf[..n]) {
                at = Instant::now();
                waited = at - begun > POLL;
                newest = Some(f);
                break;
            }
        }
        if newest.is_some() {
            // Catch up: anything newer already waiting supersedes it.
            let now = Instant::now();
            while let Ok(Some((n, _))) = recv_until(&self.socket, &mut buf, now) {
                if let Some(f) = self.take(&buf[..n]) {
                    self.stats.superseded += 1;
                    newest = Some(f);
                    at = Instant::now();
                    waited = false;
                }
            }
        }
        match newest {
            Some(f) => {
                self.fresh = true;
                self.status = f.status;
                // The sample's tick is the device's: periods since its first frame we took.
                let step = match (before, self.last_device_seq) {
                    (Some(b), Some(n)) => u64::from(n.wrapping_sub(b)),
                    _ => 0,
                };
                let tick = self.last.tick + step;
                self.last = self.decoder.sample(tick, &f);
                if let Some(seq) = self.last_device_seq {
                    self.track_phase(seq, at, waited);
                }
                self.last
            }
            None => {
                self.fresh = false;
                self.stats.missed += 1;
                self.last
            }
        }
    }

    fn write(&mut self, commands: &Commands) {
        let amps = [commands.i_m1, commands.i_m2];
        let currents = self.decoder.calibration().currents_to_wire(amps);
        let frame = if currents.iter().all(|i| i.is_finite()) {
            CommandFrame {
                currents: currents.map(|i| i.clamp(-CURRENT_BOUND, CURRENT_BOUND)),
                flags: CommandFlags::NONE.with(CommandFlags::ENABLE, self.enable),
            }
        } else {
            // A non-finite set-point never reaches the wire: zero current, disabled.
            self.stats.send_errors += 1;
            CommandFrame::default()
        };
        self.send(Payload::Command(frame));
    }
}

impl Backend for UdpHardware {
    /// Waits up to [`PREPARE_TIMEOUT`] for the device's first frame, then watches
    /// [`PHASE_FRAMES`] frames arrive (spinning, consuming them: counted as superseded) and
    /// takes the device's send schedule as the earliest `arrival - (seq - seq0) * period` (a
    /// frame can arrive late, never early, so the minimum is the least disturbed). The
    /// [`epoch`](Backend::epoch) is when the next frame is due.
    fn prepare(&mut self) -> Result<(), BackendError> {
        let link = |e: io::Error| BackendError::Link {
            os_error: e.raw_os_error().unwrap_or(-1),
        };
        if !self.wait_for_device(PREPARE_TIMEOUT).map_err(link)? {
            return Err(BackendError::NotReady {
                what: "no sensor frame from the device within 2 s: is it running, at this address?",
            });
        }
        let mut buf = [0u8; 2048];
        let now = Instant::now();
        // Frames already waiting say nothing about the phase.
        while let Some((n, _)) = recv_until(&self.socket, &mut buf, now).map_err(link)? {
            if self.take(&buf[..n]).is_some() {
                self.stats.superseded += 1;
            }
        }
        let period_ns = self.period.as_nanos() as u64;
        let deadline = Instant::now() + PREPARE_TIMEOUT;
        let mut first: Option<u32> = None;
        let mut base: Option<Instant> = None;
        let mut last_seq = 0u32;
        let mut seen = 0;
        while seen < PHASE_FRAMES {
            match self.socket.recv(&mut buf) {
                Ok(n) => {
                    let at = Instant::now();
                    if let Some(seq) = self.last_device_seq_after(&buf[..n]) {
                        self.stats.superseded += 1;
                        let s0 = *first.get_or_insert(seq);
                        let i = u64::from(seq.wrapping_sub(s0));
                        let b = at - Duration::from_nanos(period_ns.saturating_mul(i));
                        base = Some(base.map_or(b, |x| x.min(b)));
                        last_seq = seq;
                        seen += 1;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::ConnectionRefused
                    ) => {}
                Err(e) => return Err(link(e)),
            }
            if Instant::now() >= deadline {
                return Err(BackendError::NotReady {
                    what: "the device stopped sending after its first frame",
                });
            }
            std::hint::spin_loop();
        }
        let (Some(s0), Some(b)) = (first, base) else {
            return Err(BackendError::NotReady {
                what: "no sensor frame from the device",
            });
        };
        let next = u64::from(last_seq.wrapping_sub(s0)) + 1;
        self.epoch = Some(b + Duration::from_nanos(period_ns.saturating_mul(next)));
        self.epoch_seq = last_seq.wrapping_add(1);
        self.window_min = None;
        self.window_frames = 0;
        Ok(())
    }

    /// When tick 0's frame was due, as estimated in `prepare` and refined by every fresh
    /// frame since (`track_phase`): the device's clock, followed (counted in
    /// [`LinkStats::phase_earlier`] / [`LinkStats::phase_later`]).
    fn epoch(&self) -> Option<Instant> {
        self.epoch
    }

    fn sample(&mut self, _tick: u64) -> Result<Reading, BackendError> {
        let sensors = Hardware::read(self);
        Ok(Reading {
            sensors,
            status: self.status,
            fresh: self.fresh,
        })
    }

    fn apply(&mut self, commands: &Commands, enable: bool) -> Result<(), BackendError> {
        self.enable = enable;
        let before = self.stats.send_errors;
        Hardware::write(self, commands);
        if self.stats.send_errors > before {
            // A set-point that cannot be sent was replaced by zero current; the socket may
            // be gone: the runner stops.
            return Err(BackendError::Link { os_error: -1 });
        }
        Ok(())
    }

    fn safe_stop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Mode;
    use crate::plant::dynamics::SpringModel;
    use crate::sim::Scenario;
    use crate::ActuatorConfig;

    fn emulator(watchdog_us: u64) -> Emulator<crate::plant::hardware::SimulatedHardware<'static>> {
        let cfg = ActuatorConfig::paper_prototype();
        let mut sc = Scenario::new(&cfg, Mode::GearPosition, 1.0);
        sc.plant.spring = SpringModel::SmallDeflection;
        let hw = crate::realtime::runner::simulated_backend(&cfg, None, &sc).unwrap();
        let opts = EmulatorOptions {
            watchdog_timeout_us: watchdog_us,
            ..EmulatorOptions::default()
        };
        Emulator::bind(hw, "127.0.0.1:0", opts).unwrap()
    }

    fn command(seq: u32, i_m1: f32, enable: bool) -> ([u8; MAX_FRAME_LEN], usize) {
        let msg = Message {
            seq,
            timestamp_us: 0,
            payload: Payload::Command(CommandFrame {
                currents: [i_m1, 0.0],
                flags: CommandFlags::NONE.with(CommandFlags::ENABLE, enable),
            }),
        };
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(&msg, &mut buf).unwrap();
        (buf, n)
    }

    #[test]
    fn a_trip_detected_while_taking_a_late_command_is_recorded() {
        // 1 ms timeout; the second command comes 5 ms after the first with no period (no
        // poll) between: the latch sets inside Watchdog::command.
        let mut emu = emulator(1_000);
        let host: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let (b, n) = command(1, 0.5, true);
        assert!(emu.handle(&b[..n], host));
        assert_eq!(emu.applied().i_m1, 0.5);
        std::thread::sleep(Duration::from_millis(5));
        let (b, n) = command(2, 0.5, true);
        emu.handle(&b[..n], host);
        assert!(emu.watchdog().tripped());
        let trip = emu.watchdog_trip().expect("the trip is recorded");
        assert_eq!(trip.trip_period, 0);
        assert_eq!(trip.last_command_period, Some(0));
        assert!(trip.tripped_us - trip.last_command_us > 1_000, "{trip:?}");
        // Zeroed at once, not only at the next poll.
        assert_eq!(emu.applied(), Commands::default());
        assert!(!emu.status().contains(DeviceStatus::ENABLED));
    }

    #[test]
    fn a_new_sender_address_is_a_new_session_with_the_latch_kept() {
        let mut emu = emulator(1_000);
        let a: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:10".parse().unwrap();
        for seq in 1..=300 {
            let (f, n) = command(seq, 0.0, false);
            assert!(emu.handle(&f[..n], a));
        }
        let (f, n) = command(301, 0.5, true);
        assert!(emu.handle(&f[..n], a));
        std::thread::sleep(Duration::from_millis(5));
        emu.poll_watchdog();
        assert!(emu.watchdog().tripped());
        // Host b starts at 1: taken (a new session), but it does not clear the latch.
        let (f, n) = command(1, 0.5, true);
        assert!(
            emu.handle(&f[..n], b),
            "the new host's first frame is taken"
        );
        assert_eq!((emu.sessions(), emu.peer), (2, Some(b)));
        assert!(emu.watchdog().tripped() && emu.applied() == Commands::default());
        // Within b's session the sequence check holds: a duplicate is dropped.
        let dropped = emu.stats().dropped;
        assert!(!emu.handle(&f[..n], b));
        assert_eq!(emu.stats().dropped, dropped + 1);
    }

    /// A host link with its schedule estimated at `epoch` for frame `seq0` (no device: the
    /// phase tracker is fed synthetic arrivals).
    fn host_at(epoch: Instant, seq0: u32) -> UdpHardware {
        let cfg = ActuatorConfig::paper_prototype();
        let cal = crate::link::protocol::Calibration::from_config(&cfg).unwrap();
        let dec = SensorDecoder::new(&cfg, &cal, 50.0, 1e-3).unwrap();
        let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut hw =
            UdpHardware::connect(sink.local_addr().unwrap(), dec, Duration::from_micros(800))
                .unwrap();
        hw.epoch = Some(epoch);
        hw.epoch_seq = seq0;
        hw
    }

    fn us(n: u64) -> Duration {
        Duration::from_micros(n)
    }

    #[test]
    fn a_frame_before_its_due_time_moves_the_schedule_earlier_at_once() {
        let t = Instant::now();
        let mut hw = host_at(t + us(10_000), 100);
        // Frame 105 is due at t + 15 ms; it came 300 us before.
        hw.track_phase(105, t + us(15_000) - us(300), true);
        assert_eq!(hw.epoch(), Some(t + us(10_000) - us(300)));
        assert_eq!(hw.stats().phase_earlier, 1);
        // On time from then on: nothing moves (and less than PHASE_SLACK late never does).
        for i in 0..(3 * PHASE_WINDOW) {
            let seq = 106 + i;
            hw.track_phase(
                seq,
                t + us(9_700) + us(1000 * u64::from(seq - 100)) + us(40),
                true,
            );
        }
        assert_eq!(hw.epoch(), Some(t + us(9_700)));
        assert_eq!(hw.stats().phase_later, 0);
    }

    #[test]
    fn an_earlier_correction_is_at_most_half_a_period_per_frame() {
        // A frame 5 periods before its due time (a jump in the device's numbering) moves the
        // schedule by half a period, not five periods; the next ones continue the correction.
        let t = Instant::now() + us(100_000);
        let mut hw = host_at(t, 0);
        hw.track_phase(10, t + us(10_000) - us(5_000), true);
        assert_eq!(hw.epoch(), Some(t - us(500)));
        hw.track_phase(11, t + us(11_000) - us(5_000), true);
        assert_eq!(hw.epoch(), Some(t - us(1_000)));
        assert_eq!(hw.stats().phase_earlier, 2);
    }

    #[test]
    fn frames_that_were_already_waiting_do_not_move_the_schedule_later() {
        // The host woke late and found the frames waiting: their `at` is its own wake-up, not
        // their arrival, so a whole window of them says nothing about the device's clock.
        let t = Instant::now();
        let mut hw = host_at(t, 0);
        for i in 0..(3 * PHASE_WINDOW) {
            hw.track_phase(i, t + us(1000 * u64::from(i) + 400), false);
        }
        assert_eq!(hw.epoch(), Some(t));
        assert_eq!(hw.stats().phase_later, 0);
    }

    #[test]
    fn a_slower_device_clock_is_followed_in_bounded_steps() {
        // The device's period is 1 ms + 1 us (1000 ppm slow): frame i arrives i us later than
        // the host's 1 ms schedule says; after a window whose earliest frame is more than
        // PHASE_SLACK late, the schedule moves later by at most PHASE_MAX_STEP.
        let t = Instant::now();
        let mut hw = host_at(t, 0);
        let mut moved = std::vec::Vec::new();
        for i in 0..(10 * PHASE_WINDOW) {
            let before = hw.epoch().unwrap();
            hw.track_phase(i, t + us(1001 * u64::from(i)), true);
            let after = hw.epoch().unwrap();
            assert!(after >= before && after - before <= PHASE_MAX_STEP);
            if after != before {
                moved.push(i);
            }
        }
        // The first window's earliest frame is frame 0, on time: no move. From the second on,
        // the earliest frame of each window is more than PHASE_SLACK late (the drift is
        // 1 ms per window), so each window's end moves the schedule by the bounded step.
        assert_eq!(hw.stats().phase_earlier, 0);
        assert_eq!(
            moved,
            (1..10)
                .map(|w| (w + 1) * PHASE_WINDOW - 1)
                .collect::<std::vec::Vec<_>>()
        );
        assert_eq!(hw.epoch(), Some(t + 9 * PHASE_MAX_STEP));
    }

    #[test]
    fn one_punctual_frame_in_a_window_keeps_the_schedule() {
        // A loaded window (every frame 400 us late) with one on-time frame: its minimum is the
        // on-time frame, so the schedule stays; a window all late moves it by PHASE_MAX_STEP.
        let t = Instant::now();
        let mut hw = host_at(t, 0);
        for i in 0..PHASE_WINDOW {
            let late = if i == 77 { 0 } else { 400 };
            hw.track_phase(i, t + us(1000 * u64::from(i) + late), true);
        }
        assert_eq!(hw.epoch(), Some(t));
        for i in PHASE_WINDOW..(2 * PHASE_WINDOW) {
            hw.track_phase(i, t + us(1000 * u64::from(i) + 400), true);
        }
        assert_eq!(hw.epoch(), Some(t + PHASE_MAX_STEP));
        assert_eq!(hw.stats().phase_later, 1);
    }
}
