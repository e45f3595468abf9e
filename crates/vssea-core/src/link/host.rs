//! The host's side of the link (feature `std`): [`UdpHardware`], a [`Hardware`] and a
//! [`Backend`] that talks to a device (real or emulated) over UDP, on the wall clock or the
//! stepped one ([`LinkClock`]).
//!
//! **Reading.** A read takes the newest sensor frame waiting (older ones still queued are
//! superseded and counted, so a host that fell behind catches up at once instead of acting on
//! old samples) and decodes it with the [`SensorDecoder`]. The reading's `tick` is the device's
//! sample index (its sequence numbers since the first frame taken), so the gap between two
//! readings is the device periods between them. A read that finds no new frame repeats the
//! last sample, counts a miss and is stale ([`Reading::fresh`] false): on the wall clock when
//! none arrived within the read timeout; on the stepped clock when the device's `Step(k)` came
//! without one (the link lost it), so a stale reading there is a fact of the link, never of
//! the machine's load.
//!
//! **Starting.** `connect` announces the host with a disabling zero-current command (it arms
//! nothing and clears no latch). On the wall clock [`Backend::prepare`] resends it until the
//! device's first frame arrives (bounded by [`PREPARE_TIMEOUT`]), then takes the device's
//! phase so the host's deadlines fall just after the device's sends; on the stepped clock it
//! sends `Step(0)` and waits for the device's answer.
//!
//! **Stopping.** [`Backend::safe_stop`] is acknowledged: the disabling command is resent until
//! a sensor frame reports the drivers disabled (at most [`STOP_ATTEMPTS`] periods), then the
//! session is released; [`UdpHardware::stop_confirmed`] says whether the device confirmed.

use super::protocol::{
    decode_with, encode_with, CommandFlags, CommandFrame, DeviceStatus, LinkKey, Message, Payload,
    SensorDecoder, SensorFrame, CURRENT_BOUND, MAX_FRAME_LEN,
};
use super::{is_idle, order, recv_until, LinkClock, LinkStats, Seq, POLL};
use crate::control::Commands;
use crate::plant::hardware::{Backend, BackendError, BackendTiming, Hardware, Reading};
use crate::plant::sensors::Sensors;
use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

/// Sensor frames [`Backend::prepare`] watches to find the device's phase (wall clock).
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

/// How long [`Backend::prepare`] waits for the device's first frame (wall clock).
pub const PREPARE_TIMEOUT: Duration = Duration::from_secs(2);

/// How often the wall-clock `prepare` resends its announce while the device is silent (a
/// lost announce must not fail the connection).
pub const ANNOUNCE_INTERVAL: Duration = Duration::from_millis(50);

/// Sensor frames a stepped host takes without a `Step` before it concludes the device runs on
/// its own (wall) clock (one period's frames are one or two, with a duplicate).
pub const WALL_DEVICE_FRAMES: u32 = 20;

/// Periods the acknowledged safe stop resends its disabling command for before it gives up
/// waiting for the device to report its drivers disabled.
pub const STOP_ATTEMPTS: u32 = 50;

/// The host's [`Hardware`] (and [`Backend`]) over UDP; see the module docs.
pub struct UdpHardware {
    socket: UdpSocket,
    decoder: SensorDecoder,
    clock: LinkClock,
    timeout: Duration,
    seq: u32,
    last_device_seq: Option<u32>,
    last: Sensors,
    status: DeviceStatus,
    enable: bool,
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
    /// Stepped clock: the next period to ask the device for.
    step: u64,
    /// Stepped clock: `prepare` already ran period 0; its frame (if any) waits for `sample(0)`.
    primed: Option<Option<SensorFrame>>,
    /// Stepped clock: the device stayed silent for the peer timeout (or runs on its own clock).
    peer_gone: bool,
    /// Stepped clock: the device sent frames without a `Step`: it runs on the wall clock.
    wall_device: bool,
    released: bool,
    stop_confirmed: Option<bool>,
    key: Option<LinkKey>,
    /// The device watchdog timeout this host asks for (a Config frame at the start), µs.
    want_watchdog: Option<u32>,
    /// The device's answer: the timeout in force, µs.
    device_watchdog: Option<u32>,
}

impl UdpHardware {
    /// Connect to the device at `device` on `clock` and announce this host with a disabling
    /// zero-current command (it arms nothing and clears no latch). `timeout`: how long a read
    /// waits for the sensor frame on the wall clock (unused on the stepped clock, whose reads
    /// end with the device's `Step`).
    pub fn connect(
        device: impl ToSocketAddrs,
        decoder: SensorDecoder,
        clock: LinkClock,
        timeout: Duration,
    ) -> io::Result<Self> {
        Self::connect_with(device, decoder, clock, timeout, None)
    }

    /// [`UdpHardware::connect`] with the link's shared key: every frame is authenticated, and
    /// only authenticated frames from the device are taken.
    pub fn connect_with(
        device: impl ToSocketAddrs,
        decoder: SensorDecoder,
        clock: LinkClock,
        timeout: Duration,
        key: Option<LinkKey>,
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
            clock,
            timeout,
            seq: 1,
            last_device_seq: None,
            last: Sensors::default(),
            status: DeviceStatus::NONE,
            enable: false,
            fresh: false,
            epoch: None,
            epoch_seq: 0,
            window_min: None,
            window_frames: 0,
            period: Duration::from_millis(1),
            stats: LinkStats::default(),
            t0: Instant::now(),
            step: 0,
            primed: None,
            peer_gone: false,
            wall_device: false,
            released: false,
            stop_confirmed: None,
            key,
            want_watchdog: None,
            device_watchdog: None,
        };
        hw.announce();
        Ok(hw)
    }

    /// Ask the device for this watchdog timeout, µs, at the start of the session (a Config
    /// frame; a device takes it only while its drivers are disabled). `prepare` fails, saying
    /// so, if the device keeps another.
    pub fn request_watchdog_timeout(&mut self, timeout_us: u32) {
        self.want_watchdog = Some(timeout_us);
        self.send_config();
    }

    /// The device's watchdog timeout as it last reported it (after a request), µs.
    pub fn device_watchdog_us(&self) -> Option<u32> {
        self.device_watchdog
    }

    fn send_config(&mut self) {
        if let Some(us) = self.want_watchdog {
            self.send(Payload::Config {
                watchdog_timeout_us: us,
            });
        }
    }

    /// `prepare`'s last step: the device keeps the watchdog timeout asked for, or the run does
    /// not start.
    fn check_watchdog(&self) -> Result<(), BackendError> {
        match (self.want_watchdog, self.device_watchdog) {
            (Some(w), Some(d)) if w != d => Err(BackendError::NotReady {
                what: "the device kept another watchdog timeout than the one asked for (it takes a change only while its drivers are disabled, within [1, 10^7] us)",
            }),
            (Some(_), None) => Err(BackendError::NotReady {
                what: "the device did not answer the watchdog timeout request (Config frame): an older device, or one without the option",
            }),
            _ => Ok(()),
        }
    }

    /// Whether the device's answer to a watchdog request is still missing or refused.
    fn watchdog_pending(&self) -> bool {
        self.want_watchdog.is_some() && self.device_watchdog != self.want_watchdog
    }

    fn announce(&mut self) {
        self.send(Payload::Command(CommandFrame::default()));
    }

    /// The link's clock.
    pub fn clock(&self) -> LinkClock {
        self.clock
    }

    /// Send the enable flag with every following command (default off: zero current).
    pub fn set_enabled(&mut self, on: bool) {
        self.enable = on;
    }

    /// Ask the device to clear a latched watchdog trip.
    pub fn reset_watchdog(&mut self) {
        self.send(Payload::ResetWatchdog);
    }

    /// Disable and send zero current once (not acknowledged; see [`Backend::safe_stop`]).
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

    /// The wall-clock read timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Whether the last `read()` got a new sensor frame (false: it repeated the last sample).
    pub fn fresh(&self) -> bool {
        self.fresh
    }

    /// After a safe stop: whether the device reported its drivers disabled (`None`: no safe
    /// stop yet).
    pub fn stop_confirmed(&self) -> Option<bool> {
        self.stop_confirmed
    }

    /// The device's period (default 1 ms): the wall-clock `prepare` takes the phase from frame
    /// arrivals spaced by it.
    pub fn set_period(&mut self, period: Duration) {
        self.period = period;
    }

    /// Wait up to `timeout` until a datagram from the device is waiting (not consumed).
    pub fn wait_for_device(&mut self, timeout: Duration) -> io::Result<bool> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; MAX_FRAME_LEN];
        loop {
            match self.socket.peek(&mut buf) {
                Ok(_) => return Ok(true),
                Err(e) if is_idle(&e) => {}
                Err(e) => return Err(e),
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            std::thread::sleep(POLL);
        }
    }

    /// Follow the device's clock with the frame `seq` taken at `at` (wall clock; see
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

    /// Take one datagram as a sensor frame if it is newer than the last; returns it if it was.
    /// A Config answer is recorded ([`UdpHardware::device_watchdog_us`]).
    fn take(&mut self, bytes: &[u8]) -> Option<SensorFrame> {
        match decode_with(bytes, self.key.as_ref()) {
            Ok(Message {
                seq,
                payload: Payload::Sensors(f),
                ..
            }) => match order(seq, self.last_device_seq) {
                Seq::Newer => {
                    self.stats.received += 1;
                    self.last_device_seq = Some(seq);
                    Some(f)
                }
                Seq::Old => {
                    self.stats.dropped += 1;
                    None
                }
                Seq::Jump => {
                    self.stats.jumped += 1;
                    None
                }
            },
            Ok(Message {
                payload:
                    Payload::Config {
                        watchdog_timeout_us,
                    },
                ..
            }) => {
                self.stats.steps_received += 1;
                self.device_watchdog = Some(watchdog_timeout_us);
                None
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
        // A session-control frame (Step, Config) is not data: it does not take a sequence
        // number.
        let control = matches!(payload, Payload::Step(_) | Payload::Config { .. });
        if !control {
            self.seq = self.seq.wrapping_add(1);
        }
        let mut buf = [0u8; MAX_FRAME_LEN];
        match encode_with(&msg, self.key.as_ref(), &mut buf).map(|n| self.socket.send(&buf[..n])) {
            Ok(Ok(_)) if control => self.stats.steps_sent += 1,
            Ok(Ok(_)) => self.stats.sent += 1,
            // An ICMP "port unreachable" for an earlier datagram: the device's port is closed
            // (it died or restarts). UDP has no connection to fail: counted, and the readings
            // that stop coming are what the safety monitor acts on (link loss).
            Ok(Err(e)) if e.kind() == io::ErrorKind::ConnectionRefused => self.stats.refused += 1,
            _ => self.stats.send_errors += 1,
        }
    }

    /// Stepped clock: ask for period `self.step` and collect what the device sends until its
    /// `Step` for it: the newest fresh sensor frame (older ones superseded), or `None` (the
    /// link lost it). `Err` only for a socket error; a silent device sets `peer_gone`.
    fn step_once(&mut self) -> io::Result<Option<SensorFrame>> {
        let k = self.step;
        self.send(Payload::Step(k));
        self.step += 1;
        let LinkClock::Stepped { peer_timeout } = self.clock else {
            return Ok(None);
        };
        let mut buf = [0u8; 2048];
        let mut newest: Option<SensorFrame> = None;
        let mut last_heard = Instant::now();
        let mut frames = 0u32;
        loop {
            match self.socket.recv(&mut buf) {
                Ok(n) => {
                    last_heard = Instant::now();
                    let bytes = &buf[..n];
                    if let Ok(Message {
                        payload: Payload::Step(s),
                        ..
                    }) = decode_with(bytes, self.key.as_ref())
                    {
                        self.stats.steps_received += 1;
                        if s == k {
                            return Ok(newest);
                        }
                        // An old Step (a duplicate the network made): not this period's end.
                        self.stats.dropped += 1;
                        continue;
                    }
                    if let Some(f) = self.take(bytes) {
                        if newest.is_some() {
                            self.stats.superseded += 1;
                        }
                        newest = Some(f);
                        frames += 1;
                        if frames > WALL_DEVICE_FRAMES {
                            // Frames keep coming without a Step: a device on its own clock.
                            self.wall_device = true;
                            self.peer_gone = true;
                            return Ok(None);
                        }
                    }
                }
                Err(e) if is_idle(&e) => {
                    if last_heard.elapsed() >= peer_timeout {
                        self.stats.peer_timeouts += 1;
                        self.peer_gone = true;
                        return Ok(None);
                    }
                    std::thread::sleep(POLL);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// A reading from `frame` (fresh), or the last sample repeated (stale).
    fn reading_from(&mut self, frame: Option<SensorFrame>, before: Option<u32>) -> Sensors {
        match frame {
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
                self.last
            }
            None => {
                self.fresh = false;
                self.stats.missed += 1;
                self.last
            }
        }
    }

    /// Wall clock: the newest frame within the read timeout, with when it was taken and
    /// whether the read waited for it.
    fn read_wall(&mut self) -> (Option<SensorFrame>, Instant, bool) {
        let begun = Instant::now();
        let deadline = begun + self.timeout;
        let mut buf = [0u8; 2048];
        let mut newest = None;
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
        (newest, at, waited)
    }

    fn read_sensors(&mut self) -> io::Result<Sensors> {
        let before = self.last_device_seq;
        match self.clock {
            LinkClock::Wall => {
                let (frame, at, waited) = self.read_wall();
                let s = self.reading_from(frame, before);
                if frame.is_some() {
                    if let Some(seq) = self.last_device_seq {
                        self.track_phase(seq, at, waited);
                    }
                }
                Ok(s)
            }
            LinkClock::Stepped { .. } => {
                let frame = match self.primed.take() {
                    Some(f) => f,
                    None if self.peer_gone || self.released => None,
                    None => self.step_once()?,
                };
                Ok(self.reading_from(frame, before))
            }
        }
    }

    fn command_frame(&mut self, commands: &Commands) -> CommandFrame {
        let amps = [commands.i_m1, commands.i_m2];
        let currents = self.decoder.calibration().currents_to_wire(amps);
        if currents.iter().all(|i| i.is_finite()) {
            CommandFrame {
                currents: currents.map(|i| i.clamp(-CURRENT_BOUND, CURRENT_BOUND)),
                flags: CommandFlags::NONE.with(CommandFlags::ENABLE, self.enable),
            }
        } else {
            // A non-finite set-point never reaches the wire: zero current, disabled.
            self.stats.send_errors += 1;
            CommandFrame::default()
        }
    }

    /// The acknowledged safe stop (see the module docs).
    fn stop_acknowledged(&mut self) {
        self.stop();
        if self.released {
            return;
        }
        let mut confirmed = false;
        match self.clock {
            LinkClock::Stepped { .. } => {
                if self.primed.take().is_some() {
                    // prepare ran period 0 and nobody read it: it answers nothing.
                }
                for _ in 0..STOP_ATTEMPTS {
                    if self.peer_gone {
                        break;
                    }
                    match self.step_once() {
                        Ok(Some(f)) if !f.status.contains(DeviceStatus::ENABLED) => {
                            self.status = f.status;
                            confirmed = true;
                            break;
                        }
                        Ok(_) => self.stop(),
                        Err(_) => break,
                    }
                }
            }
            LinkClock::Wall => {
                let deadline = Instant::now() + self.period * STOP_ATTEMPTS;
                let mut buf = [0u8; 2048];
                let mut resend = Instant::now() + self.period;
                while Instant::now() < deadline {
                    match recv_until(&self.socket, &mut buf, resend.min(deadline)) {
                        Ok(Some((n, _))) => {
                            if let Some(f) = self.take(&buf[..n]) {
                                self.status = f.status;
                                if !f.status.contains(DeviceStatus::ENABLED) {
                                    confirmed = true;
                                    break;
                                }
                            }
                        }
                        Ok(None) => {
                            self.stop();
                            resend = Instant::now() + self.period;
                        }
                        Err(_) => break,
                    }
                }
            }
        }
        self.stop_confirmed = Some(confirmed);
        self.send(Payload::Release);
        self.released = true;
    }
}

impl Hardware for UdpHardware {
    /// A socket error reads as a stale sample (the [`Backend`] path reports it instead).
    fn read(&mut self) -> Sensors {
        match self.read_sensors() {
            Ok(s) => s,
            Err(_) => {
                self.fresh = false;
                self.last
            }
        }
    }

    fn write(&mut self, commands: &Commands) {
        let frame = self.command_frame(commands);
        self.send(Payload::Command(frame));
    }
}

impl Backend for UdpHardware {
    fn timing(&self) -> BackendTiming {
        match self.clock {
            LinkClock::Wall => BackendTiming::OwnClock,
            LinkClock::Stepped { .. } => BackendTiming::Stepped,
        }
    }

    /// Wall clock: resends the announce every [`ANNOUNCE_INTERVAL`] until the device's first
    /// frame arrives (at most [`PREPARE_TIMEOUT`]), then watches [`PHASE_FRAMES`] frames arrive
    /// (spinning, consuming them: counted as superseded) and takes the device's send schedule
    /// as the earliest `arrival - (seq - seq0) * period` (a frame can arrive late, never early,
    /// so the minimum is the least disturbed). The [`epoch`](Backend::epoch) is when the next
    /// frame is due. Stepped clock: runs period 0 (`Step(0)`) and keeps its frame for the
    /// first `sample`.
    fn prepare(&mut self) -> Result<(), BackendError> {
        let link = |e: io::Error| BackendError::Link {
            os_error: e.raw_os_error().unwrap_or(-1),
        };
        if let LinkClock::Stepped { peer_timeout } = self.clock {
            let frame = self.step_once().map_err(link)?;
            if self.peer_gone {
                let what = if self.wall_device {
                    "the device sent sensor frames but no Step: it runs on its own (wall) clock; connect with the wall clock"
                } else {
                    "no answer from the device within the peer timeout: is it running, at this address, on the stepped clock?"
                };
                let _ = peer_timeout;
                return Err(BackendError::NotReady { what });
            }
            self.primed = Some(frame);
            return self.check_watchdog();
        }
        let deadline = Instant::now() + PREPARE_TIMEOUT;
        loop {
            let next = (Instant::now() + ANNOUNCE_INTERVAL).min(deadline);
            if self
                .wait_for_device(next.saturating_duration_since(Instant::now()))
                .map_err(link)?
            {
                break;
            }
            if Instant::now() >= deadline {
                return Err(BackendError::NotReady {
                    what: "no sensor frame from the device within 2 s (the announce was resent every 50 ms): is it running, at this address, on the wall clock, with the same link key?",
                });
            }
            self.announce();
            self.send_config();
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
                    if self.take(&buf[..n]).is_some() {
                        let seq = self.last_device_seq.unwrap_or(0);
                        self.stats.superseded += 1;
                        let s0 = *first.get_or_insert(seq);
                        let i = u64::from(seq.wrapping_sub(s0));
                        let b = at - Duration::from_nanos(period_ns.saturating_mul(i));
                        base = Some(base.map_or(b, |x| x.min(b)));
                        last_seq = seq;
                        seen += 1;
                    }
                }
                Err(e) if is_idle(&e) => {}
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
        if self.watchdog_pending() {
            // The answer did not come with the first frames: ask again while frames come.
            let deadline = Instant::now() + PREPARE_TIMEOUT;
            let mut resend = Instant::now();
            while self.watchdog_pending() && Instant::now() < deadline {
                if Instant::now() >= resend {
                    self.send_config();
                    resend = Instant::now() + ANNOUNCE_INTERVAL;
                }
                if let Ok(Some((n, _))) = recv_until(&self.socket, &mut buf, resend.min(deadline)) {
                    if self.take(&buf[..n]).is_some() {
                        self.stats.superseded += 1;
                    }
                }
            }
        }
        self.check_watchdog()
    }

    /// Wall clock: when tick 0's frame was due, as estimated in `prepare` and refined by every
    /// fresh frame since (`track_phase`): the device's clock, followed (counted in
    /// [`LinkStats::phase_earlier`] / [`LinkStats::phase_later`]). Stepped: none.
    fn epoch(&self) -> Option<Instant> {
        self.epoch
    }

    fn sample(&mut self, _tick: u64) -> Result<Reading, BackendError> {
        let sensors = self.read_sensors().map_err(|e| BackendError::Link {
            os_error: e.raw_os_error().unwrap_or(-1),
        })?;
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
            // be gone: the manager stops.
            return Err(BackendError::Link { os_error: -1 });
        }
        Ok(())
    }

    fn safe_stop(&mut self) {
        self.stop_acknowledged();
    }

    fn stop_confirmed(&self) -> Option<bool> {
        self.stop_confirmed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ActuatorConfig;

    /// A host link with its schedule estimated at `epoch` for frame `seq0` (no device: the
    /// phase tracker is fed synthetic arrivals).
    fn host_at(epoch: Instant, seq0: u32) -> UdpHardware {
        let cfg = ActuatorConfig::paper_prototype();
        let cal = crate::link::protocol::Calibration::from_config(&cfg).unwrap();
        let dec = SensorDecoder::new(&cfg, &cal, 50.0, 1e-3).unwrap();
        let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut hw = UdpHardware::connect(
            sink.local_addr().unwrap(),
            dec,
            LinkClock::Wall,
            Duration::from_micros(800),
        )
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
