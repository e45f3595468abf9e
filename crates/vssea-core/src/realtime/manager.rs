//! The run manager (feature `std`): one loop that hosts every [`LoopController`] (a scenario's
//! controller, the guided calibration with its homing) on any [`Backend`] (the simulated
//! actuator in process, a device over UDP, a user driver), on a [`Clock`] it is given.
//!
//! Three separate parts:
//!
//! - **The schedule** ([`Schedule`]): tick `k` is due at `start + k * dt` on the clock
//!   (absolute deadlines: lateness never accumulates into drift). For a backend with its own
//!   clock (a device on the wall clock, [`Backend::epoch`]) `start` is [`RunOptions::lead`]
//!   before its first frame, re-read every tick so the schedule follows the device's clock.
//!   Deadlines whose whole period has passed are skipped, never caught up in a burst, and
//!   logged as `missed` rows; an executed tick that ends after the next deadline is an
//!   overrun; [`SafetyLimits::max_consecutive_overruns`] overrun-or-missed ticks in a row raise
//!   [`SafetyFault::Overruns`]. On the stepped clock no tick is late, missed or overrun.
//! - **The cycle**: `read -> safety -> update -> safety -> write`: the backend's sample, the
//!   [`SafetyMonitor`]'s check of the reading, the controller's update (also for a stale
//!   reading: the controller decides; the scenario controller then sends nothing), the check
//!   of the command, and the backend's apply. A fault, the controller finishing or failing,
//!   the stop flag, a backend error or the observer end the run; on every exit, also by a
//!   panic (a drop guard), the backend gets [`Backend::safe_stop`].
//! - **The log** ([`super::log`]): one row of [`RUN_CHANNELS`] per scheduled tick into the
//!   caller's buffer (channel-major), the observer called with it, and the [`FaultLog`] built
//!   as the rows are written. `rows == executed + missed` always; nothing is dropped silently
//!   (a full fault log counts what it could not keep).
//!
//! Nothing in the loop allocates: the buffer is the caller's, the fault log's storage is
//! reserved before the first tick.

use super::clock::{Clock, SteppedClock, WallClock};
use super::log::{store, FaultCause, FaultLog, Percentiles, TickRow};
pub use super::log::{RUN_CHANNELS, RUN_CHANNEL_COUNT};
use super::safety::{SafetyFault, SafetyLimits, SafetyMonitor};
use super::sched::{self, RealtimeGuard, RealtimeStatus};
use crate::config::ActuatorConfig;
use crate::control::calibrate::{CalibrationError, CalibrationReport, Calibrator, HomingOptions};
use crate::control::{Commands, ControlLog, ControlStep, LoopController};
use crate::fault::{check, SetupError};
use crate::link::protocol::Calibration;
use crate::map::MapView;
use crate::plant::hardware::{Backend, BackendError, BackendTiming, SimulatedHardware};
use crate::sim::{Scenario, ScenarioController};
use core::fmt;
use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};
use std::vec::Vec;

/// Manager options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOptions {
    /// Safety limits (see [`SafetyLimits::from_config`] for the defaults of an actuator), the
    /// overrun limit ([`SafetyLimits::max_consecutive_overruns`]) among them.
    pub limits: SafetyLimits,
    /// For a backend with its own clock ([`Backend::epoch`]): how long before the device's
    /// frame is due each tick starts, so the read waits for it and the command answers within
    /// the device's command window. Default 200 µs (the window is 500 µs; the UDP read polls
    /// in 20 µs sleeps, which overshoot on a loaded machine; spinning instead starves an
    /// emulator on the same cores).
    pub lead: Duration,
    /// Run the loop's thread (the caller's) under `SCHED_FIFO` at this priority
    /// ([`sched::PRIORITY_RANGE`]), its previous policy restored at the end; `None` (default):
    /// the OS's normal policy. Without the privilege the run goes on at normal priority;
    /// [`RunSummary::realtime`] says which it was. Ignored on a virtual clock.
    pub realtime_priority: Option<u8>,
}

impl RunOptions {
    /// The defaults with these limits.
    pub fn new(limits: SafetyLimits) -> Self {
        RunOptions {
            limits,
            lead: Duration::from_micros(200),
            realtime_priority: None,
        }
    }

    /// The defaults with the limits of `config` at control period `dt` (s).
    pub fn for_config(config: &ActuatorConfig, dt: f64) -> Result<Self, SetupError> {
        Ok(RunOptions::new(SafetyLimits::from_config(config, dt)?))
    }
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StopReason {
    /// Every tick of the controller's schedule ran (a scenario's duration).
    Completed,
    /// The controller finished (a calibration that found its zeros).
    Done,
    /// The controller failed (it keeps the reason: a calibration's error).
    ControllerFailed,
    /// The stop flag was set.
    StopFlag,
    /// A safety fault (also in [`RunSummary::fault`]).
    Fault(SafetyFault),
    /// The backend failed to read or write.
    Backend(BackendError),
    /// The observer returned `false`.
    Observer,
}

impl StopReason {
    /// Stable `snake_case` name.
    pub const fn name(&self) -> &'static str {
        match self {
            StopReason::Completed => "completed",
            StopReason::Done => "done",
            StopReason::ControllerFailed => "controller_failed",
            StopReason::StopFlag => "stop_flag",
            StopReason::Fault(_) => "fault",
            StopReason::Backend(_) => "backend",
            StopReason::Observer => "observer",
        }
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Completed => write!(f, "completed"),
            StopReason::Done => write!(f, "the controller finished"),
            StopReason::ControllerFailed => write!(f, "the controller failed"),
            StopReason::StopFlag => write!(f, "stopped by request"),
            StopReason::Fault(e) => write!(f, "safety fault {}: {e}", e.name()),
            StopReason::Backend(e) => write!(f, "{e}"),
            StopReason::Observer => write!(f, "stopped by the observer"),
        }
    }
}

/// What a run did. `rows == executed + missed` always.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Rows written: ticks `0 .. rows` were scheduled.
    pub rows: usize,
    /// Ticks that ran (sample, controller, apply).
    pub executed: usize,
    /// Deadlines skipped (rows with `missed = 1`).
    pub missed: usize,
    /// Executed ticks that ended after the next deadline.
    pub overruns: usize,
    /// Executed ticks whose reading was not fresh.
    pub stale_reads: usize,
    /// Why the run ended.
    pub stop: StopReason,
    /// The safety fault that stopped it, if any.
    pub fault: Option<SafetyFault>,
    /// Tick at which it stopped for a fault, a backend error, the controller or the flag.
    pub stop_tick: Option<u64>,
    /// Time on the run's clock from the first deadline to the end of the last tick.
    pub elapsed: Duration,
    /// How the loop's thread was scheduled ([`RunOptions::realtime_priority`]).
    pub realtime: RealtimeStatus,
    /// Whether the clock was virtual (the stepped clock).
    pub virtual_time: bool,
    /// Whether the device confirmed the safe stop (drivers disabled): `None` when the backend
    /// cannot say (the simulated actuator, a driver without status).
    pub stop_confirmed: Option<bool>,
    /// The fault log.
    pub faults: FaultLog,
}

/// The schedule: deadlines on the clock, the skip-never-burst policy and the overrun count.
#[derive(Clone, Copy, Debug)]
pub struct Schedule {
    period: Duration,
    start: Duration,
    lead: Duration,
    max_late: u32,
    late_in_row: u32,
    prev_start: Option<Duration>,
}

/// What the schedule says about the next tick.
enum Slot {
    /// Run tick `k` (`lateness`: its start after the deadline).
    Run { lateness: Duration },
    /// Tick `k`'s whole period has passed: skip it.
    Missed,
    /// Too many late ticks in a row.
    TooLate(u32),
}

impl Schedule {
    fn new(dt: f64, lead: Duration, max_late: u32) -> Self {
        Schedule {
            period: Duration::from_nanos((dt * 1e9).round() as u64),
            start: Duration::ZERO,
            lead,
            max_late,
            late_in_row: 0,
            prev_start: None,
        }
    }

    fn deadline(&self, k: u64) -> Duration {
        let ns = (self.period.as_nanos() as u64).saturating_mul(k);
        self.start + Duration::from_nanos(ns)
    }

    /// Follow a backend clock: tick 0 is `lead` before its epoch.
    fn follow(&mut self, epoch: Option<Duration>) {
        if let Some(e) = epoch {
            self.start = e.saturating_sub(self.lead);
        }
    }

    /// Wait for tick `k`'s deadline; say whether to run it. The limit on late ticks in a row
    /// is checked first, so the fault comes at exactly the limit.
    fn wait(&mut self, clock: &mut dyn Clock, k: u64) -> Slot {
        if self.max_late > 0 && self.late_in_row >= self.max_late {
            return Slot::TooLate(self.late_in_row);
        }
        let due = self.deadline(k);
        clock.wait_until(due);
        let now = clock.now();
        if now >= self.deadline(k + 1) {
            self.late_in_row += 1;
            return Slot::Missed;
        }
        Slot::Run {
            lateness: now.saturating_sub(due),
        }
    }

    /// Tick `k` ended at `end`: whether it overran.
    fn ended(&mut self, k: u64, end: Duration) -> bool {
        let overrun = end > self.deadline(k + 1);
        if overrun {
            self.late_in_row += 1;
        } else {
            self.late_in_row = 0;
        }
        overrun
    }
}

/// The backend during a run: [`SafeStop::stop`] stops it safely once; dropping it stops it if
/// nothing did (also while unwinding from a panic). So a backend gets exactly one safe stop
/// per run, however the run ends.
struct SafeStop<'b, B: Backend + ?Sized>(&'b mut B, bool);

impl<B: Backend + ?Sized> SafeStop<'_, B> {
    fn stop(&mut self) {
        if !self.1 {
            self.1 = true;
            self.0.safe_stop();
        }
    }
}

impl<B: Backend + ?Sized> Drop for SafeStop<'_, B> {
    fn drop(&mut self) {
        self.stop();
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

/// Rows `out` must hold for `controller`: `RUN_CHANNEL_COUNT * max_ticks`.
pub fn buffer_len(controller: &dyn LoopController) -> usize {
    RUN_CHANNEL_COUNT * controller.max_ticks() as usize
}

/// Check that `clock` can drive `backend`.
fn check_timing(clock: &dyn Clock, timing: BackendTiming) -> Result<(), SetupError> {
    match (timing, clock.is_virtual()) {
        (BackendTiming::OwnClock, true) => Err(SetupError::ClockMismatch {
            needs: "wall",
            given: "stepped",
        }),
        (BackendTiming::Stepped, false) => Err(SetupError::ClockMismatch {
            needs: "stepped",
            given: "wall",
        }),
        _ => Ok(()),
    }
}

/// Run `controller` against `backend` on `clock` and log every tick into `out`
/// (channel-major, at least [`buffer_len`] values; row `k` of channel `c` is
/// `out[c * max_ticks + k]`). `observer` sees each row as it is written (also missed ones)
/// and stops the run by returning `false`. See the module docs. `Err` only for a setup
/// problem, before anything is sent.
pub fn run_into<B: Backend + ?Sized>(
    controller: &mut dyn LoopController,
    backend: &mut B,
    clock: &mut dyn Clock,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&TickRow) -> bool,
    out: &mut [f64],
) -> Result<RunSummary, SetupError> {
    let dt = check("run.dt", controller.dt(), 1e-6, 1.0)?;
    let n = controller.max_ticks() as usize;
    let needed = RUN_CHANNEL_COUNT * n;
    if out.len() < needed {
        return Err(SetupError::BufferTooShort {
            len: out.len(),
            needed,
        });
    }
    let mut monitor = SafetyMonitor::new(&opts.limits)?;
    monitor.set_scope(controller.safety_scope());
    if let Some(p) = opts.realtime_priority {
        let (lo, hi) = sched::PRIORITY_RANGE;
        check(
            "run.realtime_priority",
            f64::from(p),
            f64::from(lo),
            f64::from(hi),
        )?;
    }
    check_timing(clock, backend.timing())?;
    let virtual_time = clock.is_virtual();
    let mut summary = RunSummary {
        rows: 0,
        executed: 0,
        missed: 0,
        overruns: 0,
        stale_reads: 0,
        stop: StopReason::Completed,
        fault: None,
        stop_tick: None,
        elapsed: Duration::ZERO,
        realtime: RealtimeStatus::NotRequested,
        virtual_time,
        stop_confirmed: None,
        faults: FaultLog::default(),
    };
    // Before the backend's prepare (the UDP link times the device's frames there).
    let rt = RealtimeGuard::request(opts.realtime_priority.filter(|_| !virtual_time));
    summary.realtime = rt.status();
    let mut guard = SafeStop(backend, false);
    if let Err(e) = guard.0.prepare() {
        summary.stop = StopReason::Backend(e);
        summary.faults.push(0, FaultCause::Backend(e));
        drop(guard);
        return Ok(summary);
    }
    let mut schedule = Schedule::new(dt, opts.lead, opts.limits.max_consecutive_overruns);
    let epoch = |g: &SafeStop<'_, B>, c: &dyn Clock| g.0.epoch().and_then(|e| c.since_origin(e));
    schedule.start = clock.now();
    schedule.follow(epoch(&guard, clock));
    let origin = schedule.start;
    let mut stale_in_row = 0u32;
    let mut enabled = false;
    let mut k = 0u64;
    let end = |summary: &mut RunSummary, k: u64, stop: StopReason| {
        summary.stop = stop;
        summary.stop_tick = Some(k);
    };
    while (k as usize) < n {
        if stop.load(Ordering::Relaxed) {
            end(&mut summary, k, StopReason::StopFlag);
            summary.faults.push(k, FaultCause::StopFlag);
            break;
        }
        schedule.follow(epoch(&guard, clock));
        match schedule.wait(clock, k) {
            Slot::Missed => {
                summary.missed += 1;
                let row = TickRow::missed(k, dt, summary.missed, schedule.late_in_row);
                store(out, n, k as usize, &row);
                summary.rows += 1;
                k += 1;
                if !observer(&row) {
                    end(&mut summary, k, StopReason::Observer);
                    break;
                }
                continue;
            }
            Slot::TooLate(consecutive) => {
                // The loop cannot keep time: stop before running another late tick.
                let f = monitor.raise(SafetyFault::Overruns {
                    consecutive,
                    limit: opts.limits.max_consecutive_overruns,
                });
                summary.fault = Some(f);
                summary.faults.push(k, FaultCause::Safety(f));
                end(&mut summary, k, StopReason::Fault(f));
                break;
            }
            Slot::Run { lateness } => {
                let t0 = clock.now();
                let mut row = TickRow {
                    tick: k as f64,
                    t: k as f64 * dt,
                    t_start: secs(t0.saturating_sub(origin)),
                    period: schedule.prev_start.map_or(f64::NAN, |p| secs(t0 - p)),
                    lateness: secs(lateness),
                    missed_total: summary.missed as f64,
                    ..TickRow::default()
                };
                schedule.prev_start = Some(t0);
                summary.executed += 1;

                // read
                let reading = guard.0.sample(k);
                let t1 = clock.now();
                row.read_io = secs(t1.saturating_sub(t0));
                let reading = match reading {
                    Ok(r) => r,
                    Err(e) => {
                        row.fill_reading(None);
                        row.fill_control(&ControlLog::default(), None, false);
                        guard.stop();
                        let t2 = clock.now();
                        row.write_io = secs(t2.saturating_sub(t1));
                        row.fresh = 0.0;
                        row.device_status = f64::NAN;
                        row.overruns_in_row = f64::from(schedule.late_in_row);
                        row.stale_in_row = f64::from(stale_in_row);
                        store(out, n, k as usize, &row);
                        summary.rows += 1;
                        summary.faults.push(k, FaultCause::Backend(e));
                        end(&mut summary, k, StopReason::Backend(e));
                        observer(&row);
                        break;
                    }
                };
                row.fill_reading(Some(&reading));
                if reading.fresh {
                    stale_in_row = 0;
                } else {
                    stale_in_row += 1;
                    summary.stale_reads += 1;
                }
                // safety -> update -> safety
                let mut fault = monitor.check_reading(k, &reading).err();
                let mut log = ControlLog::default();
                let step = match fault {
                    None => controller.update(k, &reading, &mut log),
                    Some(_) => ControlStep::Hold,
                };
                if let ControlStep::Send { commands, .. } = step {
                    fault = monitor.check_command(&commands).err();
                }
                let t2 = clock.now();
                row.compute = secs(t2.saturating_sub(t1));
                // write
                let zero = Commands::default();
                let mut backend_error = None;
                let mut finished = None;
                match (fault, step) {
                    (Some(_), _) => {
                        guard.stop();
                        enabled = false;
                        row.fill_control(&log, Some(&zero), false);
                    }
                    (None, ControlStep::Send { commands, enable }) => {
                        let r = guard.0.apply(&commands, enable);
                        if enable != enabled {
                            enabled = enable;
                            monitor.expect_enabled(enable);
                        }
                        row.fill_control(&log, Some(&commands), enable);
                        if let Err(e) = r {
                            backend_error = Some(e);
                            guard.stop();
                        }
                    }
                    (None, ControlStep::Hold) => row.fill_control(&log, None, false),
                    (None, s @ (ControlStep::Done | ControlStep::Failed)) => {
                        guard.stop();
                        enabled = false;
                        row.fill_control(&log, Some(&zero), false);
                        finished = Some(s);
                    }
                }
                let t3 = clock.now();
                row.write_io = secs(t3.saturating_sub(t2));
                let overrun = schedule.ended(k, t3);
                row.overrun = f64::from(u8::from(overrun));
                summary.overruns += usize::from(overrun);
                row.overruns_in_row = f64::from(schedule.late_in_row);
                row.stale_in_row = f64::from(stale_in_row);
                row.safety_fault = f64::from(fault.map_or(0, |f| f.code()));
                store(out, n, k as usize, &row);
                summary.rows += 1;
                summary.elapsed = t3.saturating_sub(origin);
                summary.faults.control_bits(k, log.faults as u16);
                let keep_going = observer(&row);
                if let Some(f) = fault {
                    summary.fault = Some(f);
                    summary.faults.push(k, FaultCause::Safety(f));
                    end(&mut summary, k, StopReason::Fault(f));
                    break;
                }
                if let Some(e) = backend_error {
                    summary.faults.push(k, FaultCause::Backend(e));
                    end(&mut summary, k, StopReason::Backend(e));
                    break;
                }
                match finished {
                    Some(ControlStep::Done) => {
                        end(&mut summary, k, StopReason::Done);
                        break;
                    }
                    Some(_) => {
                        summary.faults.push(k, FaultCause::Controller);
                        end(&mut summary, k, StopReason::ControllerFailed);
                        break;
                    }
                    None => {}
                }
                if !keep_going {
                    end(&mut summary, k, StopReason::Observer);
                    break;
                }
                k += 1;
            }
        }
    }
    if summary.elapsed.is_zero() {
        summary.elapsed = clock.now().saturating_sub(origin);
    }
    drop(guard);
    summary.stop_confirmed = backend.stop_confirmed();
    drop(rt);
    Ok(summary)
}

/// An owned run log: `RUN_CHANNELS.len()` channels of `capacity` values; the first
/// `summary.rows` of each are written.
#[derive(Clone, Debug, PartialEq)]
pub struct RunLog {
    /// Rows per channel in `data` (the controller's `max_ticks`).
    pub capacity: usize,
    /// Channel-major data, `RUN_CHANNELS.len() * capacity` (unwritten rows are NaN).
    pub data: Vec<f64>,
    /// Run summary.
    pub summary: RunSummary,
}

impl RunLog {
    /// The written rows of channel `name` (see [`RUN_CHANNELS`]).
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        let c = super::log::channel_index(name)?;
        Some(&self.data[c * self.capacity..c * self.capacity + self.summary.rows])
    }

    /// Row `k` as a [`TickRow`], if written.
    pub fn row(&self, k: usize) -> Option<TickRow> {
        if k >= self.summary.rows {
            return None;
        }
        let mut v = [0.0; RUN_CHANNEL_COUNT];
        for (c, x) in v.iter_mut().enumerate() {
            *x = self.data[c * self.capacity + k];
        }
        Some(TickRow::from_values(v))
    }
}

/// [`run_into`] into an owned log (allocated once, before the loop).
pub fn run<B: Backend + ?Sized>(
    controller: &mut dyn LoopController,
    backend: &mut B,
    clock: &mut dyn Clock,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&TickRow) -> bool,
) -> Result<RunLog, SetupError> {
    let capacity = controller.max_ticks() as usize;
    let mut data = std::vec![f64::NAN; RUN_CHANNEL_COUNT * capacity];
    let summary = run_into(controller, backend, clock, opts, stop, observer, &mut data)?;
    Ok(RunLog {
        capacity,
        data,
        summary,
    })
}

/// Which clock a run takes its time from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockChoice {
    /// Real time: absolute deadlines (`spin`: how long before each the sleep ends and the
    /// spin begins).
    Wall {
        /// Spin before each deadline (default 100 µs).
        spin: Duration,
    },
    /// Virtual time ([`SteppedClock`]).
    Stepped,
}

impl ClockChoice {
    /// The wall clock with the default spin.
    pub const WALL: ClockChoice = ClockChoice::Wall {
        spin: Duration::from_micros(100),
    };

    /// A fresh clock of this kind.
    pub fn clock(&self) -> std::boxed::Box<dyn Clock + Send> {
        match *self {
            ClockChoice::Wall { spin } => std::boxed::Box::new(WallClock::new(spin)),
            ClockChoice::Stepped => std::boxed::Box::new(SteppedClock::new()),
        }
    }
}

/// The simulated actuator of `sc` exactly as [`sim::run_into`](crate::sim::run_into) sets it
/// up (plant options, wall, sensors, load, initial state; the same validation: the same
/// function), so the manager against it reproduces the simulation.
pub fn simulated_backend<'a>(
    config: &ActuatorConfig,
    map: Option<MapView<'a>>,
    sc: &Scenario<'a>,
) -> Result<SimulatedHardware<'a>, SetupError> {
    crate::sim::setup(config, map, sc).map(|(hw, _)| hw)
}

/// Run scenario `sc`'s controller and references against `backend` (the convenience of the
/// common case: [`ScenarioController`] under [`run`]). Its stiffness-at-deflection loop
/// inverts Eq. 9; for the torque map's inverse build the controller with
/// [`ScenarioController::new`]`(config, Some(map), sc)` and call [`run`].
pub fn run_scenario<B: Backend + ?Sized>(
    config: &ActuatorConfig,
    sc: &Scenario<'_>,
    backend: &mut B,
    clock: &mut dyn Clock,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&TickRow) -> bool,
) -> Result<RunLog, SetupError> {
    let mut ctl = ScenarioController::new(config, None, sc)?;
    run(&mut ctl, backend, clock, opts, stop, observer)
}

/// How well a run kept time: order statistics of the timing channels and the counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimingReport {
    /// Actual period between executed ticks, s.
    pub period: Percentiles,
    /// Start after the deadline, s.
    pub lateness: Percentiles,
    /// Controller and checks, s.
    pub compute: Percentiles,
    /// Backend sample() time, s.
    pub read_io: Percentiles,
    /// Backend apply() time, s.
    pub write_io: Percentiles,
    /// Executed ticks.
    pub executed: usize,
    /// Missed deadlines.
    pub missed: usize,
    /// Overruns.
    pub overruns: usize,
    /// Stale readings.
    pub stale_reads: usize,
}

impl TimingReport {
    /// The report of a run log.
    pub fn of(log: &RunLog) -> TimingReport {
        let ch = |name: &str| Percentiles::of(log.channel(name).unwrap_or(&[]));
        TimingReport {
            period: ch("period"),
            lateness: ch("lateness"),
            compute: ch("compute"),
            read_io: ch("read_io"),
            write_io: ch("write_io"),
            executed: log.summary.executed,
            missed: log.summary.missed,
            overruns: log.summary.overruns,
            stale_reads: log.summary.stale_reads,
        }
    }
}

impl fmt::Display for TimingReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ticks executed, {} missed, {} overruns, {} stale readings",
            self.executed, self.missed, self.overruns, self.stale_reads
        )?;
        for (name, p) in [
            ("period", &self.period),
            ("lateness", &self.lateness),
            ("compute", &self.compute),
            ("read I/O", &self.read_io),
            ("write I/O", &self.write_io),
        ] {
            writeln!(
                f,
                "{name:>10}: p50 {:9.3} us  p99 {:9.3} us  p99.9 {:9.3} us  max {:9.3} us",
                p.p50 * 1e6,
                p.p99 * 1e6,
                p.p999 * 1e6,
                p.max * 1e6
            )?;
        }
        Ok(())
    }
}

/// What [`run_calibration`] found, with the run's log.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationRun {
    /// The calibration and its report, or why it failed.
    pub outcome: Result<(Calibration, CalibrationReport), CalibrationError>,
    /// The log of the run (`None` if it failed in its set-up, before anything was sent).
    pub log: Option<RunLog>,
}

/// The guided calibration ([`Calibrator`]) hosted by the manager: on `backend` at period `dt`
/// (s) on `clock`, with the same cycle, safety checks (those on calibrated positions off), log
/// and safe stop as any run. A safety fault, a backend error or the stop flag end it with the
/// matching [`CalibrationError`].
#[allow(clippy::too_many_arguments)]
pub fn run_calibration<B: Backend + ?Sized>(
    backend: &mut B,
    config: &ActuatorConfig,
    nominal: &Calibration,
    homing: &HomingOptions,
    dt: f64,
    clock: &mut dyn Clock,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&TickRow) -> bool,
) -> CalibrationRun {
    let mut cal = match Calibrator::new(config, nominal, homing, dt) {
        Ok(c) => c,
        Err(e) => {
            return CalibrationRun {
                outcome: Err(CalibrationError::Setup(e)),
                log: None,
            }
        }
    };
    let log = match run(&mut cal, backend, clock, opts, stop, observer) {
        Ok(log) => log,
        Err(e) => {
            return CalibrationRun {
                outcome: Err(CalibrationError::Setup(e)),
                log: None,
            }
        }
    };
    let tick = log.summary.stop_tick.unwrap_or(log.summary.rows as u64);
    match log.summary.stop {
        // The device never reported itself enabled: the calibration's own words say what to
        // check (the enable input, the e-stop).
        StopReason::Fault(SafetyFault::DeviceDisabled) => cal.abort(CalibrationError::NotEnabled),
        StopReason::Fault(SafetyFault::DeviceFault { status }) => {
            cal.abort(CalibrationError::DeviceFault { status })
        }
        StopReason::Fault(fault) => cal.abort(CalibrationError::Safety { fault, tick }),
        StopReason::Backend(e) => cal.abort(CalibrationError::Backend(e)),
        StopReason::StopFlag | StopReason::Observer => cal.abort(CalibrationError::Stopped),
        StopReason::Completed => cal.abort(CalibrationError::Timeout {
            seconds: homing.timeout,
            phase: "running out of ticks",
        }),
        StopReason::Done | StopReason::ControllerFailed => {}
    }
    let outcome = cal.outcome().unwrap_or(Err(CalibrationError::Stopped));
    CalibrationRun {
        outcome,
        log: Some(log),
    }
}
