//! The device emulator (feature `std`): any [`Hardware`] (usually the simulated actuator)
//! behind the wire protocol, on the wall clock or the stepped one ([`LinkClock`]).
//!
//! Every period the device polls its [`Watchdog`], samples, sends a sensor frame to its host,
//! takes the commands that answer it within `command_window`, and applies the latest
//! applicable command over the period. A host that answers within the window gives exactly
//! the simulation's timing (the command computed from sample `k` acts over `[t_k, t_k+1]`);
//! a late command acts one period later.
//!
//! **Wall clock.** Period `k` starts at `start + k * period` (absolute deadlines); the device
//! time of the watchdog is the time since the emulator was bound.
//!
//! **Stepped clock.** The device waits for its host's `Step(s)` before it finishes period
//! `s - 1` and samples period `s` (see [`crate::link`]); device time is `periods * period`
//! (plus the window within a period), so the watchdog trips at exactly its timeout in device
//! periods. Before a host arrives, and after a host releases its session, the device is idle:
//! its virtual time stands still (a period sampled when the host released stays open until
//! the next session's first `Step` finishes it). A host silent for the peer timeout is gone (a killed
//! process): the device then runs on at wall pace, as a real device would, so its watchdog
//! trips, until a new host starts a session.
//!
//! **Sessions.** Frames from the host carry one sequence counter; the device drops frames
//! whose sequence is not newer than the last it took from that host (duplicates, reordering)
//! and counts them. A valid frame from a new sender address starts a new host session (the
//! sequence check starts afresh: every host counts from 1); a stepped session is locked to
//! its host until it releases it or is timed out, and frames from other addresses are
//! dropped and counted ([`LinkStats::foreign`](super::LinkStats)). The watchdog latch
//! survives every change of host. Rejected frames (bad CRC, ...) are counted, never acted on.
//!
//! **Fault injection** ([`LinkFaults`], [`super::faults`]): `sensor_faults` on the sensor
//! frames sent, `command_faults` on the datagrams received (before decoding); `Step` and
//! `Release` frames are the clock and pass untouched. `run(Some(n), ..)` "dies" after `n`
//! periods: it stops sending and receiving, as a crashed device.

use super::faults::{Datagram, FaultCounts, FaultPipe, LinkFaults};
use super::protocol::{
    decode_with, encode_with, CommandFlags, DeviceStatus, LinkKey, Message, Payload, SensorFrame,
    Watchdog, CURRENT_BOUND, DEFAULT_WATCHDOG_US, MAX_FRAME_LEN,
};
use super::{is_idle, order, LinkClock, LinkStats, Seq, POLL};
use crate::control::Commands;
use crate::plant::hardware::Hardware;
use crate::plant::sensors::Sensors;
use crate::realtime::sched::{RealtimeGuard, RealtimeStatus};
use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::string::ToString;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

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
    /// Wall clock only: hold the world clock until the first enabling command: the device
    /// samples and sends every period, but does not step its hardware (the plant and its load
    /// profile's clock) until a command with `enable` set has been applied, so the period that
    /// command answers is the world's tick 0, as in `sim::run_into`. Counted in
    /// [`Emulator::held_periods`]. Default false. (A stepped device starts its world with its
    /// first host's period 0 anyway.)
    pub hold_until_enabled: bool,
    /// Run [`Emulator::run`]'s thread under `SCHED_FIFO` at this priority
    /// ([`PRIORITY_RANGE`](crate::realtime::sched::PRIORITY_RANGE)), as a device's firmware
    /// loop would be; `None` (default): normal scheduling. [`Emulator::realtime`] says which.
    pub realtime_priority: Option<u8>,
    /// The clock. Default [`LinkClock::Wall`].
    pub clock: LinkClock,
    /// Wall clock: how long a host's session stays locked to it after its last frame (a host
    /// that died without releasing it); until then frames from other addresses are dropped
    /// and counted. Default [`DEFAULT_SESSION_TIMEOUT`]. (On the stepped clock the lock lasts
    /// while the host is in lockstep: until it releases or its peer timeout.)
    pub session_timeout: Duration,
    /// The shared key of authenticated frames (`None`, default: unauthenticated).
    pub key: Option<LinkKey>,
}

/// Default [`EmulatorOptions::session_timeout`]: 0.5 s, a hundred periods beyond the default
/// watchdog timeout, so a host's own stalls do not end its session, while a host that takes
/// over after a crash waits half a second at most.
pub const DEFAULT_SESSION_TIMEOUT: Duration = Duration::from_millis(500);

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
            clock: LinkClock::Wall,
            session_timeout: DEFAULT_SESSION_TIMEOUT,
            key: None,
        }
    }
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

/// Where a stepped device is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stepping {
    /// No host: virtual time stands still until one starts a session.
    Idle,
    /// In lockstep with the session's host; `next`: the session period its next `Step` runs.
    Lockstep { next: u64 },
    /// The host went silent: periods at wall pace until a new host starts a session.
    FreeRun,
}

/// What a stepped device's wait for its host ended with.
enum Await {
    /// The host's `Step(next)`: run the period.
    Go,
    /// The host released its session.
    Released,
    /// The host stayed silent for the peer timeout, which passed at this instant.
    PeerGone(Instant),
    /// The stop flag.
    Stopped,
}

/// A device behind the protocol: any [`Hardware`] (usually
/// [`SimulatedHardware`](crate::plant::hardware::SimulatedHardware)) stepped on the wall clock
/// or the stepped one.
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
    stepping: Stepping,
    /// Stepped clock: whether the current period's sample was taken and it waits to finish.
    pending: bool,
    /// Stepped clock: device time within the period, ns (0 at its start, the window after).
    within_ns: u64,
    /// Whether a fresh command arrived in the current period's window.
    fresh: bool,
    /// Stepped clock: a host's `Step` taken while the device was not yet waiting for it.
    early_step: Option<u64>,
    /// Stepped clock: the device time a delivered frame is taken at (its due time), ns.
    at_ns: Option<u64>,
    /// Wall clock: when the session's host was last heard (the session lock's timeout).
    last_heard: Option<Instant>,
}

impl<H: Hardware> Emulator<H> {
    /// Bind the device socket at `addr` (`"127.0.0.1:0"` for any free loopback port).
    pub fn bind(hw: H, addr: impl ToSocketAddrs, opts: EmulatorOptions) -> io::Result<Self> {
        let invalid = |m: std::string::String| io::Error::new(io::ErrorKind::InvalidInput, m);
        let watchdog =
            Watchdog::new(opts.watchdog_timeout_us).map_err(|e| invalid(e.to_string()))?;
        if opts.period.is_zero() || opts.command_window >= opts.period {
            return Err(invalid(
                "emulator period must be > 0 and the command window shorter than it".into(),
            ));
        }
        for (name, f) in [
            ("sensor_faults", &opts.sensor_faults),
            ("command_faults", &opts.command_faults),
        ] {
            f.validate()
                .map_err(|e| invalid(std::format!("{name}: {e}")))?;
        }
        if let Some(p) = opts.realtime_priority {
            let (lo, hi) = crate::realtime::sched::PRIORITY_RANGE;
            if !(lo..=hi).contains(&p) {
                return Err(invalid(std::format!(
                    "emulator.realtime_priority = {p} is outside the allowed range [{lo}, {hi}]"
                )));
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
            stepping: Stepping::Idle,
            pending: false,
            within_ns: 0,
            fresh: false,
            early_step: None,
            at_ns: None,
            last_heard: None,
        })
    }

    /// How the last [`Emulator::run`] was scheduled ([`EmulatorOptions::realtime_priority`]).
    pub fn realtime(&self) -> RealtimeStatus {
        self.realtime
    }

    /// The options it was bound with.
    pub fn options(&self) -> &EmulatorOptions {
        &self.opts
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

    /// Whether the drivers are enabled (by the last command taken, and not tripped).
    pub fn is_enabled(&self) -> bool {
        self.enabled && !self.watchdog.tripped()
    }

    fn period_ns(&self) -> u64 {
        self.opts.period.as_nanos() as u64
    }

    /// Device time, ns: since the bind on the wall clock; `periods * period` plus the time
    /// within the period on the stepped one.
    fn now_ns(&self) -> u64 {
        if let Some(t) = self.at_ns {
            return t;
        }
        match self.opts.clock {
            LinkClock::Wall => self.t0.elapsed().as_nanos() as u64,
            LinkClock::Stepped { .. } => self
                .periods
                .saturating_mul(self.period_ns())
                .saturating_add(self.within_ns),
        }
    }

    fn now_us(&self) -> u64 {
        self.now_ns() / 1_000
    }

    fn status(&self) -> DeviceStatus {
        DeviceStatus::NONE
            .with(DeviceStatus::ENABLED, self.is_enabled())
            .with(DeviceStatus::WATCHDOG_TRIPPED, self.watchdog.tripped())
    }

    fn zero(&mut self) {
        self.applied = Commands::default();
        self.enabled = false;
    }

    /// Whether frames from `from` are locked out: a session with another host is live (on the
    /// wall clock: heard within the session timeout; on the stepped clock: in lockstep).
    fn locked_out(&self, from: SocketAddr) -> bool {
        let Some(peer) = self.peer else { return false };
        if peer == from {
            return false;
        }
        match self.opts.clock {
            LinkClock::Stepped { .. } => matches!(self.stepping, Stepping::Lockstep { .. }),
            LinkClock::Wall => self
                .last_heard
                .is_some_and(|t| t.elapsed() < self.opts.session_timeout),
        }
    }

    /// End the session (a release; the host's address no longer holds the lock).
    fn end_session(&mut self) {
        self.peer = None;
        self.last_heard = None;
    }

    /// A valid frame from `from`: whether it may act, starting a new session if the sender
    /// is new and no other host holds the session.
    fn admit(&mut self, from: SocketAddr) -> bool {
        if self.peer == Some(from) {
            self.last_heard = Some(Instant::now());
            return true;
        }
        if self.locked_out(from) {
            self.stats.foreign += 1;
            return false;
        }
        self.last_heard = Some(Instant::now());
        // A new host session: its sequence numbers are its own (every host starts at 1), so
        // the check starts afresh; the watchdog latch stays, so a new host cannot clear a
        // trip by accident.
        self.last_host_seq = None;
        self.sessions += 1;
        self.peer = Some(from);
        if self.opts.clock.is_stepped() {
            self.stepping = Stepping::Lockstep { next: 0 };
        }
        true
    }

    /// Take one data datagram (a command or a watchdog reset; through the fault pipe when
    /// one is set); returns whether it was a fresh command.
    fn handle(&mut self, bytes: &[u8], from: SocketAddr) -> bool {
        let m = match decode_with(bytes, self.opts.key.as_ref()) {
            Ok(m) => m,
            Err(e) => {
                self.stats.reject(e);
                return false;
            }
        };
        match m.payload {
            Payload::Sensors(_) => {
                self.stats.dropped += 1;
                return false;
            }
            // Session-control frames are taken on receipt (`control`), never here.
            Payload::Step(_) | Payload::Release | Payload::Config { .. } => {
                self.stats.dropped += 1;
                return false;
            }
            _ => {}
        }
        if !self.admit(from) {
            return false;
        }
        match order(m.seq, self.last_host_seq) {
            Seq::Newer => {}
            Seq::Old => {
                self.stats.dropped += 1;
                return false;
            }
            Seq::Jump => {
                self.stats.jumped += 1;
                return false;
            }
        }
        self.stats.received += 1;
        self.last_host_seq = Some(m.seq);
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
            Payload::Sensors(_) | Payload::Step(_) | Payload::Release | Payload::Config { .. } => {
                false
            }
        }
    }

    /// A session-control frame (Step, Release, Config), taken on receipt: returns the clock
    /// frame a stepped device waits for (Step, Release), if it is one.
    fn control(&mut self, m: &Message, from: SocketAddr) -> Option<Payload> {
        if !self.admit(from) {
            return None;
        }
        self.stats.steps_received += 1;
        match m.payload {
            Payload::Config {
                watchdog_timeout_us,
            } => {
                // Only while the drivers are disabled (a trip's latch stays either way).
                if !self.is_enabled() {
                    self.watchdog.set_timeout_us(u64::from(watchdog_timeout_us));
                }
                let now = self.watchdog.timeout_us() as u32;
                self.send_control(
                    Payload::Config {
                        watchdog_timeout_us: now,
                    },
                    from,
                );
                None
            }
            Payload::Release if !self.opts.clock.is_stepped() => {
                self.end_session();
                None
            }
            Payload::Step(_) if !self.opts.clock.is_stepped() => {
                // A device on its own clock has no use for the stepped clock's frames.
                self.stats.dropped += 1;
                None
            }
            p => Some(p),
        }
    }

    /// Deliver the fault pipes' frames due by device time `until_ns`; on the stepped clock
    /// each received frame is taken at its due time (so the watchdog sees when it arrived).
    fn deliver_due(&mut self, until_ns: u64) {
        while let Some((_, d)) = self.outgoing.pop_due(until_ns) {
            self.transmit(&d);
        }
        while let Some((due, d)) = self.incoming.pop_due(until_ns) {
            if let Some(from) = d.from {
                if self.opts.clock.is_stepped() {
                    self.at_ns = Some(due);
                }
                self.fresh |= self.handle(d.bytes(), from);
                self.at_ns = None;
            }
        }
    }

    /// One datagram received at device time `now_ns`: a data frame goes through the command
    /// pipe (or is taken at once); returns the clock frame (`Step`, `Release`) of a stepped
    /// link, which bypasses the pipe.
    fn receive_one(&mut self, bytes: &[u8], from: SocketAddr, now_ns: u64) -> Option<Payload> {
        if self.locked_out(from) {
            // Another host while the session is this one's: dropped for good (valid or not:
            // it never reaches the pipe, so it cannot act later either).
            self.stats.foreign += 1;
            return None;
        }
        if let Ok(m) = decode_with(bytes, self.opts.key.as_ref()) {
            if matches!(
                m.payload,
                Payload::Step(_) | Payload::Release | Payload::Config { .. }
            ) {
                return self.control(&m, from);
            }
        }
        match Datagram::new(bytes, Some(from)) {
            // Frames of a valid length go through the faulty link; on the stepped clock
            // always, so every frame is taken at its device time.
            Some(d) if self.opts.clock.is_stepped() || !self.incoming.is_clean() => {
                self.incoming.push(now_ns, d)
            }
            _ => self.fresh |= self.handle(bytes, from),
        }
        None
    }

    /// Wall clock: receive until `deadline`, or until a fresh command if `until_command`;
    /// returns whether a fresh command arrived. Delivers the delayed frames of both fault
    /// pipes when they are due.
    fn receive_wall(&mut self, deadline: Instant, until_command: bool) -> io::Result<bool> {
        let mut buf = [0u8; 2048];
        self.fresh = false;
        loop {
            let now = Instant::now();
            self.deliver_due(self.now_ns());
            if self.fresh && until_command {
                return Ok(true);
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    let now_ns = self.now_ns();
                    self.receive_one(&buf[..n], from, now_ns);
                    continue;
                }
                Err(e) if is_idle(&e) => {}
                Err(e) => return Err(e),
            }
            if now >= deadline {
                return Ok(self.fresh);
            }
            let mut wake = deadline;
            for t in [self.outgoing.next_due(), self.incoming.next_due()]
                .into_iter()
                .flatten()
            {
                wake = wake.min(self.t0 + Duration::from_nanos(t));
            }
            std::thread::sleep(wake.saturating_duration_since(now).min(POLL));
        }
    }

    /// Run until `stop` is set or `ticks` periods have passed (`None`: no limit); returns
    /// the periods run.
    pub fn run(&mut self, ticks: Option<u64>, stop: &AtomicBool) -> io::Result<u64> {
        let rt = RealtimeGuard::request(self.opts.realtime_priority);
        self.realtime = rt.status();
        let r = match self.opts.clock {
            LinkClock::Wall => self.run_wall(ticks, stop),
            LinkClock::Stepped { peer_timeout } => self.run_stepped(ticks, stop, peer_timeout),
        };
        drop(rt);
        r
    }

    fn run_wall(&mut self, ticks: Option<u64>, stop: &AtomicBool) -> io::Result<u64> {
        let start = Instant::now();
        let mut k = 0u64;
        while !stop.load(Ordering::Relaxed) && ticks.is_none_or(|n| k < n) {
            let tick_start = start + Duration::from_nanos(self.period_ns().saturating_mul(k));
            // Wait for the period, taking late commands meanwhile.
            self.receive_wall(tick_start, false)?;
            self.poll_watchdog();
            let s = self.hw.read();
            self.send_sample(&s);
            let fresh = self.receive_wall(tick_start + self.opts.command_window, true)?;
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

    fn run_stepped(
        &mut self,
        ticks: Option<u64>,
        stop: &AtomicBool,
        peer_timeout: Duration,
    ) -> io::Result<u64> {
        let mut k = 0u64;
        let mut wall_next = Instant::now();
        while !stop.load(Ordering::Relaxed) && ticks.is_none_or(|n| k < n) {
            match self.stepping {
                Stepping::Idle => {
                    if !self.await_host(stop)? {
                        break;
                    }
                }
                Stepping::Lockstep { next } => match self.await_step(next, peer_timeout, stop)? {
                    Await::Go => {
                        if self.pending {
                            self.finish_period();
                            k += 1;
                            if ticks.is_some_and(|n| k >= n) {
                                break;
                            }
                        }
                        self.stepping = Stepping::Lockstep { next: next + 1 };
                        self.sample_period();
                        self.send_step(next);
                    }
                    Await::Released => {
                        // The sampled period stays open: the next session's first Step
                        // finishes it (virtual time stands still in between).
                        self.end_session();
                        self.stepping = Stepping::Idle;
                    }
                    Await::PeerGone(since) => {
                        self.stats.peer_timeouts += 1;
                        self.last_heard = None;
                        self.stepping = Stepping::FreeRun;
                        // On its own from the moment the timeout passed, not from when this
                        // thread got to notice it.
                        wall_next = since;
                    }
                    Await::Stopped => break,
                },
                Stepping::FreeRun => {
                    // The host is gone: periods at wall pace, as a device on its own would
                    // run them, until a new host starts a session.
                    let now = Instant::now();
                    if wall_next > now {
                        std::thread::sleep(wall_next - now);
                    }
                    wall_next += self.opts.period;
                    if self.pending {
                        self.finish_period();
                        k += 1;
                        if ticks.is_some_and(|n| k >= n) {
                            break;
                        }
                    }
                    // Behind its own schedule (this thread was not run on time), the device
                    // runs the periods that were due before it reads the link again, as it
                    // would have run them on time: a starved thread must not let a frame
                    // that came later overtake periods (a watchdog trip) that came first.
                    if wall_next > Instant::now() {
                        let mut buf = [0u8; 2048];
                        while let Ok((n, from)) = self.socket.recv_from(&mut buf) {
                            let now_ns = self.now_ns();
                            let clock = self.receive_one(&buf[..n], from, now_ns);
                            self.deliver_due(now_ns);
                            if matches!(self.stepping, Stepping::Lockstep { .. }) {
                                if let Some(Payload::Step(s)) = clock {
                                    self.early_step = Some(s);
                                }
                                break;
                            }
                        }
                        if matches!(self.stepping, Stepping::Lockstep { .. }) {
                            // A new host: its Step(0) (already taken, or coming) runs period 0.
                            continue;
                        }
                    }
                    self.sample_period();
                }
            }
        }
        Ok(k)
    }

    /// Stepped clock, idle: wait for a valid frame from a host (it starts a session). `false`:
    /// stopped.
    fn await_host(&mut self, stop: &AtomicBool) -> io::Result<bool> {
        let mut buf = [0u8; 2048];
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    let now_ns = self.now_ns();
                    if let Some(Payload::Step(s)) = self.receive_one(&buf[..n], from, now_ns) {
                        // A host that opens with its Step: keep it for await_step.
                        self.early_step = Some(s);
                    }
                    self.deliver_due(now_ns);
                    if matches!(self.stepping, Stepping::Lockstep { .. }) {
                        return Ok(true);
                    }
                }
                Err(e) if is_idle(&e) => std::thread::sleep(POLL * 10),
                Err(e) => return Err(e),
            }
        }
    }

    /// Stepped clock, in lockstep: wait for the host's `Step(next)`, taking its data frames
    /// meanwhile (the answers to the last sample, timed within that period's window).
    fn await_step(
        &mut self,
        next: u64,
        peer_timeout: Duration,
        stop: &AtomicBool,
    ) -> io::Result<Await> {
        if let Some(s) = self.early_step.take() {
            if s == next {
                return Ok(Await::Go);
            }
            self.stats.dropped += 1;
        }
        let mut buf = [0u8; 2048];
        let mut last_heard = Instant::now();
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Await::Stopped);
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    if self.peer == Some(from) {
                        last_heard = Instant::now();
                    }
                    let now_ns = self.now_ns();
                    match self.receive_one(&buf[..n], from, now_ns) {
                        Some(Payload::Step(s)) if s == next => return Ok(Await::Go),
                        Some(Payload::Release) => return Ok(Await::Released),
                        // A Step out of order (a host confused about the period): dropped.
                        Some(_) => self.stats.dropped += 1,
                        None => {}
                    }
                }
                Err(e) if is_idle(&e) => {
                    if last_heard.elapsed() >= peer_timeout {
                        return Ok(Await::PeerGone(last_heard + peer_timeout));
                    }
                    std::thread::sleep(POLL);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Stepped clock: the sample phase of the current period: poll the watchdog at its start,
    /// sample, send the sensor frame (and what the fault pipes hold for the window).
    fn sample_period(&mut self) {
        self.within_ns = 0;
        self.deliver_due(self.now_ns());
        self.poll_watchdog();
        let s = self.hw.read();
        self.send_sample(&s);
        // The sensor frames due within the window go out before this period's Step; the
        // host's answers are stamped at the period's start (it answers at once in virtual
        // time) and taken when finishing it, at their due times.
        let window = self.opts.command_window.as_nanos() as u64;
        let until = self.now_ns() + window;
        while let Some((_, d)) = self.outgoing.pop_due(until) {
            self.transmit(&d);
        }
        self.fresh = false;
        self.pending = true;
    }

    /// Stepped clock: the end of the current period: the commands due within its window,
    /// the watchdog polled after the window, the latest command applied over the period.
    fn finish_period(&mut self) {
        let start = self.now_ns();
        let window = self.opts.command_window.as_nanos() as u64;
        while let Some((due, d)) = self.incoming.pop_due(start + window) {
            if let Some(from) = d.from {
                self.at_ns = Some(due.max(start));
                self.fresh |= self.handle(d.bytes(), from);
                self.at_ns = None;
            }
        }
        self.within_ns = window;
        self.stats.missed += u64::from(!self.fresh);
        self.poll_watchdog();
        let applied = self.applied;
        self.hw.write(&applied);
        self.world_ticks += 1;
        self.periods += 1;
        self.within_ns = 0;
        self.pending = false;
        self.fresh = false;
    }

    fn send_step(&mut self, k: u64) {
        let Some(peer) = self.peer else { return };
        self.send_control(Payload::Step(k), peer);
    }

    /// A session-control frame to `to`. It carries the next data sequence number without
    /// taking it: the sensor frames' numbers stay one per period (the host counts periods by
    /// them).
    fn send_control(&mut self, payload: Payload, to: SocketAddr) {
        let msg = Message {
            seq: self.seq,
            timestamp_us: self.now_us(),
            payload,
        };
        let mut buf = [0u8; MAX_FRAME_LEN];
        match encode_with(&msg, self.opts.key.as_ref(), &mut buf)
            .map(|n| self.socket.send_to(&buf[..n], to))
        {
            Ok(Ok(_)) => self.stats.steps_sent += 1,
            _ => self.stats.send_errors += 1,
        }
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
        let Ok(n) = encode_with(&msg, self.opts.key.as_ref(), &mut buf) else {
            self.stats.send_errors += 1;
            return;
        };
        let d = Datagram {
            len: n,
            buf,
            from: Some(peer),
        };
        if self.outgoing.is_clean() {
            self.transmit(&d);
        } else {
            let now_ns = self.now_ns();
            self.outgoing.push(now_ns, d);
            while let Some((_, d)) = self.outgoing.pop_due(now_ns) {
                self.transmit(&d);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Mode;
    use crate::link::protocol::{encode, CommandFrame};
    use crate::plant::dynamics::SpringModel;
    use crate::sim::Scenario;
    use crate::ActuatorConfig;

    fn emulator(watchdog_us: u64) -> Emulator<crate::plant::hardware::SimulatedHardware<'static>> {
        let cfg = ActuatorConfig::paper_prototype();
        let mut sc = Scenario::new(&cfg, Mode::GearPosition, 1.0);
        sc.plant.spring = SpringModel::SmallDeflection;
        let hw = crate::realtime::manager::simulated_backend(&cfg, None, &sc).unwrap();
        let opts = EmulatorOptions {
            watchdog_timeout_us: watchdog_us,
            session_timeout: Duration::from_millis(2),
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
        // Session timeout 2 ms: host b is refused while a's session is live, and starts its
        // own once a has been silent for it.
        let mut emu = emulator(1_000);
        let a: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:10".parse().unwrap();
        for seq in 1..=300 {
            let (f, n) = command(seq, 0.0, false);
            assert!(emu.handle(&f[..n], a));
        }
        let (f, n) = command(301, 0.5, true);
        assert!(emu.handle(&f[..n], a));
        let (f, n) = command(1, 0.0, false);
        assert!(!emu.handle(&f[..n], b), "a holds the session");
        assert_eq!((emu.stats().foreign, emu.peer), (1, Some(a)));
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
        // Within b's session the sequence check holds: a duplicate is dropped, and a jump of
        // more than SEQ_WINDOW is refused without moving the numbering (b's next frame is
        // still taken: one frame cannot lock a host out of its own device).
        let dropped = emu.stats().dropped;
        assert!(!emu.handle(&f[..n], b));
        assert_eq!(emu.stats().dropped, dropped + 1);
        let (f, n) = command(1u32.wrapping_add(1 << 30), 0.0, false);
        assert!(!emu.handle(&f[..n], b));
        assert_eq!(emu.stats().jumped, 1);
        // Half the number space away reads as older: dropped, the numbering kept too.
        let (f, n) = command(1u32.wrapping_add(1 << 31), 0.0, false);
        assert!(!emu.handle(&f[..n], b));
        let (f, n) = command(2, 0.0, false);
        assert!(emu.handle(&f[..n], b), "the host's own next frame is taken");
    }
}
