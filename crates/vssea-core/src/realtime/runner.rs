//! The real-time runner (feature `std`): the controller and references of a [`Scenario`] run
//! at the control rate against a [`Backend`] (the simulated actuator in process, the UDP
//! device, or a user driver), with every tick logged, the [`SafetyMonitor`] checking every
//! reading and command, and a safe stop on every exit.
//!
//! # The loop
//!
//! Tick `k` is due at `start + k * dt` (absolute deadlines: lateness never accumulates into
//! drift). `start` is when `prepare` returns, or, for a backend with its own clock (the UDP
//! device: [`Backend::epoch`]), [`RunOptions::lead`] before its first frame arrived, so each
//! tick starts just before the device's frame and answers inside its command window; the
//! epoch is read again every tick, so the schedule follows the device's clock as the backend
//! re-estimates it (a device's crystal drifts against the host's by tens of ppm: 3 ms in a
//! minute at 50 ppm, three periods). With [`Pacing::RealTime`] the thread sleeps until `spin` before the deadline, then
//! spins until it (a sleep overshoots by tens of µs; the spin takes the rest). Each tick then
//! runs `sample -> safety check -> controller -> safety check -> apply`, timestamps each part,
//! writes one row of [`RUN_CHANNELS`] into the caller's buffer (channel-major, like
//! [`sim::run_into`](crate::sim::run_into)) and calls the observer with it. Nothing in the loop
//! allocates: the buffer is the caller's, everything else lives on the stack.
//!
//! [`Pacing::FreeRun`] does not wait at all (virtual time): against the simulated actuator
//! the log then reproduces `sim::run_into` bit for bit (`tests/runner.rs`).
//!
//! # Overrun policy
//!
//! - A tick that starts late (after its deadline, within its period) runs at once.
//! - If whole periods were lost (the tick starts at or after the *next* deadline), the
//!   deadlines passed are skipped, never caught up in a burst: the loop runs the tick whose
//!   period it is in, and each skipped tick is logged as a row with `missed = 1` (its data
//!   NaN) and counted in [`RunSummary::missed`]. The backend sees nothing for a skipped tick
//!   (a device keeps applying its last command, under its watchdog; the simulated actuator,
//!   in virtual time, is simply not stepped).
//! - An executed tick whose work ends after the next deadline is an *overrun* (`overrun = 1`).
//! - [`RunOptions::max_consecutive_overruns`] consecutive ticks that overran or were missed
//!   raise [`SafetyFault::Overruns`] and stop the run safely (0: never).
//!
//! A reading that is not fresh (the device's frame did not arrive in time) is logged with
//! `fresh = 0` and acted on by nobody: the controller is not updated and no command is sent
//! (the device holds its last command, under its watchdog); the monitor counts it towards
//! link loss.
//!
//! # Stopping
//!
//! The run ends when the scenario's duration is reached, the stop flag is set (checked once
//! per tick: what a Ctrl-C handler sets), the monitor raises a fault, the backend fails, or the
//! observer returns `false`. On every exit, also by a panic (a drop guard), the backend gets
//! [`Backend::safe_stop`]: zero current, drivers disabled. The summary counts every row: `rows
//! == executed + missed`, and nothing is dropped silently.

use crate::config::ActuatorConfig;
use crate::control::{ActuatorController, Commands, ControlReport, References};
use crate::fault::{check, SetupError};
use crate::map::MapView;
use crate::plant::hardware::{Backend, BackendError, Reading, SimulatedHardware};
use crate::realtime::safety::{SafetyFault, SafetyLimits, SafetyMonitor};
use crate::realtime::sched::{self, RealtimeGuard, RealtimeStatus};
use crate::sim::Scenario;
use core::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use std::vec::Vec;

/// How the loop keeps time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Pacing {
    /// Absolute deadlines `start + k * dt` (sleep, then spin for [`RunOptions::spin`]).
    #[default]
    RealTime,
    /// No waiting: each tick starts when the last ends (virtual time; for the simulated
    /// actuator and tests). No tick is late, missed or overrun.
    FreeRun,
}

/// Runner options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOptions {
    /// How the loop keeps time. Default [`Pacing::RealTime`].
    pub pacing: Pacing,
    /// How long before each deadline the sleep ends and the spin begins. Default 100 µs
    /// (Linux sleeps overshoot by ~50-80 µs with the default timer slack).
    pub spin: Duration,
    /// Safety limits; `None`: [`SafetyLimits::from_config`] for the scenario's `dt`.
    pub limits: Option<SafetyLimits>,
    /// Consecutive overrun or missed ticks that raise [`SafetyFault::Overruns`]; 0 disables
    /// the check. Default 10 (10 ms at 1 kHz, twice the device watchdog's timeout).
    pub max_consecutive_overruns: u32,
    /// For a backend with its own clock ([`Backend::epoch`]): how long before the device's
    /// frame is due each tick starts, so the read waits for it and the command answers within
    /// the device's command window. Default 200 µs (the window is 500 µs; the UDP read polls
    /// in 20 µs sleeps, which overshoot on a loaded machine; spinning instead starves an
    /// emulator on the same cores).
    pub lead: Duration,
    /// Run the loop's thread (the caller's) under `SCHED_FIFO` at this priority
    /// ([`sched::PRIORITY_RANGE`]), its previous policy restored at the end; `None`
    /// (default): the OS's normal policy. Without the privilege the run goes on at normal
    /// priority; [`RunSummary::realtime`] says which it was.
    pub realtime_priority: Option<u8>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            pacing: Pacing::RealTime,
            spin: Duration::from_micros(100),
            limits: None,
            max_consecutive_overruns: 10,
            lead: Duration::from_micros(200),
            realtime_priority: None,
        }
    }
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StopReason {
    /// Every tick of the scenario was scheduled.
    Completed,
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
            StopReason::StopFlag => write!(f, "stopped by request"),
            StopReason::Fault(e) => write!(f, "safety fault {}: {e}", e.name()),
            StopReason::Backend(e) => write!(f, "{e}"),
            StopReason::Observer => write!(f, "stopped by the observer"),
        }
    }
}

/// What a run did. `rows == executed + missed` always.
#[derive(Clone, Copy, Debug, PartialEq)]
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
    /// Tick at which it stopped for a fault or a backend error.
    pub stop_tick: Option<u64>,
    /// Wall time from the first deadline to the end of the last tick.
    pub elapsed: Duration,
    /// How the loop's thread was scheduled ([`RunOptions::realtime_priority`]).
    pub realtime: RealtimeStatus,
}

macro_rules! run_channels {
    ($( $field:ident = $name:literal, $unit:literal, $doc:literal; )*) => {
        /// One row of the run log: a field per [`RUN_CHANNELS`] entry, in order.
        #[derive(Clone, Copy, Debug, PartialEq, Default)]
        pub struct TickRow {
            $( #[doc = concat!($doc, " (", $unit, ")")] pub $field: f64, )*
        }

        /// Every run-log channel, in buffer order: `(name, unit, description)`.
        pub const RUN_CHANNELS: &[(&str, &str, &str)] = &[ $( ($name, $unit, $doc), )* ];

        impl TickRow {
            /// The values in [`RUN_CHANNELS`] order.
            #[inline]
            pub fn values(&self) -> [f64; RUN_CHANNEL_COUNT] {
                [ $( self.$field, )* ]
            }
        }
    };
}

/// Number of run-log channels.
pub const RUN_CHANNEL_COUNT: usize = 42;

run_channels! {
    tick = "tick", "1", "Scheduled tick k";
    t = "t", "s", "Scheduled time k dt";
    t_start = "t_start", "s", "Actual start of the tick since the first deadline (NaN if missed)";
    period = "period", "s", "Time since the previous executed tick's start (NaN for the first)";
    lateness = "lateness", "s", "Start minus deadline (NaN in free run)";
    compute = "compute", "s", "Safety checks and controller update";
    read_io = "read_io", "s", "Time in the backend's sample()";
    write_io = "write_io", "s", "Time in the backend's apply() or safe_stop()";
    overrun = "overrun", "0/1", "The tick ended after the next deadline";
    missed = "missed", "0/1", "The deadline was skipped (the row's data is NaN)";
    missed_total = "missed_total", "1", "Missed deadlines so far";
    fresh = "fresh", "0/1", "The reading was a new sample";
    sample_tick = "sample_tick", "1", "The reading's sample index on the backend's clock: the device's periods since its first frame taken (a step over 1 from the last reading: the device ran periods the host did not see), the tick for the simulated actuator; NaN if missed";
    meas_q_g = "meas_q_g", "rad", "Gear angle from the motor-1 encoder";
    meas_q_l = "meas_q_l", "rad", "Link angle from the link encoder";
    meas_q_m2 = "meas_q_m2", "rad", "Motor-2 angle from its encoder";
    meas_x_r = "meas_x_r", "m", "Roller position eta q_m2";
    meas_deflection = "meas_deflection", "rad", "Measured deflection q_l - q_g";
    est_w_g = "est_w_g", "rad/s", "Estimated gear speed";
    est_w_l = "est_w_l", "rad/s", "Estimated link speed";
    est_w_m2 = "est_w_m2", "rad/s", "Estimated motor-2 speed";
    est_deflection_rate = "est_deflection_rate", "rad/s", "Estimated deflection rate";
    meas_i_m1 = "meas_i_m1", "A", "Measured motor-1 current";
    meas_i_m2 = "meas_i_m2", "A", "Measured motor-2 current";
    counts_m1 = "counts_m1", "counts", "Raw motor-1 encoder counts";
    counts_l = "counts_l", "counts", "Raw link encoder counts";
    counts_m2 = "counts_m2", "counts", "Raw motor-2 encoder counts";
    reference = "ref", "rad|Nm", "Motor-1 reference";
    reference_rate = "ref_rate", "rad/s|Nm/s", "Its rate";
    ref_stiffness = "ref_stiffness", "Nm/rad|m", "Motor-2 reference (stiffness, or roller position)";
    ref_x_r = "ref_x_r", "m", "Roller position reference (NaN when motor 2 is off)";
    error = "error", "rad", "Motor-1 loop error (paper's sign)";
    tau_m = "tau_m", "Nm", "Motor-1 command at the gear output";
    tau_m2 = "tau_m2", "Nm", "Motor-2 torque command";
    i_m1_cmd = "i_m1_cmd", "A", "Motor-1 current sent (0 after a fault, NaN if nothing was sent)";
    i_m2_cmd = "i_m2_cmd", "A", "Motor-2 current sent (0 after a fault, NaN if nothing was sent)";
    enabled = "enabled", "0/1", "The drivers were enabled by what was sent (NaN if nothing was sent)";
    device_status = "device_status", "bits", "Device status bits of the reading (protocol::DeviceStatus)";
    faults = "faults", "bits", "Controller fault bits (fault::Faults)";
    safety_fault = "safety_fault", "code", "Safety fault code (safety::FAULTS; 0: none)";
    overruns_in_row = "overruns_in_row", "1", "Consecutive overrun or missed ticks up to this one";
    stale_in_row = "stale_in_row", "1", "Consecutive stale readings up to this one";
}

const _: () = assert!(RUN_CHANNELS.len() == RUN_CHANNEL_COUNT);

/// Index of channel `name` in [`RUN_CHANNELS`].
pub fn channel_index(name: &str) -> Option<usize> {
    RUN_CHANNELS.iter().position(|c| c.0 == name)
}

/// The simulated actuator of `sc` exactly as [`sim::run_into`](crate::sim::run_into) sets it up
/// (plant options, wall, sensors, load, initial state; the same validation: the same function),
/// so the runner against it reproduces the simulation.
pub fn simulated_backend<'a>(
    config: &ActuatorConfig,
    map: Option<MapView<'a>>,
    sc: &Scenario<'a>,
) -> Result<SimulatedHardware<'a>, SetupError> {
    crate::sim::setup(config, map, sc).map(|(hw, _)| hw)
}

/// Calls [`Backend::safe_stop`] when dropped, also while unwinding from a panic.
struct SafeStop<'b, B: Backend + ?Sized>(&'b mut B);

impl<B: Backend + ?Sized> Drop for SafeStop<'_, B> {
    fn drop(&mut self) {
        self.0.safe_stop();
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

fn missed_row(k: u64, dt: f64, missed_total: usize, late_in_row: u32) -> TickRow {
    let nan = f64::NAN;
    let mut row = TickRow {
        tick: k as f64,
        t: k as f64 * dt,
        overrun: 0.0,
        missed: 1.0,
        missed_total: missed_total as f64,
        fresh: 0.0,
        safety_fault: 0.0,
        overruns_in_row: f64::from(late_in_row),
        ..TickRow::default()
    };
    for v in [
        &mut row.t_start,
        &mut row.period,
        &mut row.lateness,
        &mut row.compute,
        &mut row.read_io,
        &mut row.write_io,
    ] {
        *v = nan;
    }
    row.fill_reading(None);
    row.fill_control(None, None, None, false);
    row.device_status = nan;
    row.faults = nan;
    row.stale_in_row = nan;
    row
}

impl TickRow {
    fn fill_reading(&mut self, r: Option<&Reading>) {
        let nan = f64::NAN;
        match r {
            Some(r) => {
                let s = &r.sensors;
                self.fresh = f64::from(u8::from(r.fresh));
                self.sample_tick = s.tick as f64;
                self.meas_q_g = s.q_g;
                self.meas_q_l = s.q_l;
                self.meas_q_m2 = s.q_m2;
                self.meas_x_r = s.x_r;
                self.meas_deflection = s.deflection;
                self.est_w_g = s.w_g;
                self.est_w_l = s.w_l;
                self.est_w_m2 = s.w_m2;
                self.est_deflection_rate = s.deflection_rate;
                self.meas_i_m1 = s.i_m1;
                self.meas_i_m2 = s.i_m2;
                self.counts_m1 = s.counts[0] as f64;
                self.counts_l = s.counts[1] as f64;
                self.counts_m2 = s.counts[2] as f64;
                self.device_status = f64::from(r.status.0);
            }
            None => {
                for v in [
                    &mut self.sample_tick,
                    &mut self.meas_q_g,
                    &mut self.meas_q_l,
                    &mut self.meas_q_m2,
                    &mut self.meas_x_r,
                    &mut self.meas_deflection,
                    &mut self.est_w_g,
                    &mut self.est_w_l,
                    &mut self.est_w_m2,
                    &mut self.est_deflection_rate,
                    &mut self.meas_i_m1,
                    &mut self.meas_i_m2,
                    &mut self.counts_m1,
                    &mut self.counts_l,
                    &mut self.counts_m2,
                ] {
                    *v = nan;
                }
            }
        }
    }

    fn fill_control(
        &mut self,
        refs: Option<&References>,
        rep: Option<&ControlReport>,
        sent: Option<&Commands>,
        enabled: bool,
    ) {
        let nan = f64::NAN;
        match refs {
            Some(r) => {
                self.reference = r.motor1.value;
                self.reference_rate = r.motor1.rate;
                self.ref_stiffness = r.motor2.value;
            }
            None => {
                self.reference = nan;
                self.reference_rate = nan;
                self.ref_stiffness = nan;
            }
        }
        match rep {
            Some(rep) => {
                self.ref_x_r = rep.roller_ref;
                self.error = rep.error;
                self.tau_m = rep.tau_m;
                self.tau_m2 = rep.tau_m2;
                self.faults = f64::from(rep.faults.0);
            }
            None => {
                self.ref_x_r = nan;
                self.error = nan;
                self.tau_m = nan;
                self.tau_m2 = nan;
                self.faults = 0.0;
            }
        }
        match sent {
            Some(c) => {
                self.i_m1_cmd = c.i_m1;
                self.i_m2_cmd = c.i_m2;
                self.enabled = f64::from(u8::from(enabled));
            }
            None => {
                self.i_m1_cmd = nan;
                self.i_m2_cmd = nan;
                self.enabled = nan;
            }
        }
    }
}

/// Write `row` into the channel-major buffer `out` (`capacity` rows per channel) at row `k`.
#[inline]
fn store(out: &mut [f64], capacity: usize, k: usize, row: &TickRow) {
    for (c, v) in row.values().into_iter().enumerate() {
        out[c * capacity + k] = v;
    }
}

/// Run `sc`'s controller and references against `backend` and log every tick into `out`
/// (channel-major, `RUN_CHANNELS.len() * sc.ticks()` values at least; row `k` of channel
/// `c` is `out[c * sc.ticks() + k]`). `observer` sees each row as it is written (also missed
/// ones) and stops the run by returning `false`. See the module docs for the loop, the
/// overrun policy and the exits. `Err` only for a setup problem, before anything is sent.
pub fn run_into<B: Backend + ?Sized>(
    config: &ActuatorConfig,
    sc: &Scenario<'_>,
    backend: &mut B,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&TickRow) -> bool,
    out: &mut [f64],
) -> Result<RunSummary, SetupError> {
    check("scenario.duration", sc.duration, 0.0, 1e7)?;
    check("scenario.dt", sc.dt, 1e-6, 1.0)?;
    sc.reference.validate("scenario.reference")?;
    sc.stiffness.validate("scenario.stiffness")?;
    let n = sc.ticks();
    let needed = RUN_CHANNEL_COUNT * n;
    if out.len() < needed {
        return Err(SetupError::BufferTooShort {
            len: out.len(),
            needed,
        });
    }
    let mut ctl = ActuatorController::new(config, &sc.controller, sc.dt)?;
    let limits = match opts.limits {
        Some(l) => l,
        None => SafetyLimits::from_config(config, sc.dt)?,
    };
    let mut monitor = SafetyMonitor::new(&limits)?;
    check("run.spin", secs(opts.spin), 0.0, sc.dt)?;
    if let Some(p) = opts.realtime_priority {
        let (lo, hi) = sched::PRIORITY_RANGE;
        check(
            "run.realtime_priority",
            f64::from(p),
            f64::from(lo),
            f64::from(hi),
        )?;
    }
    let dt = sc.dt;
    let period_ns = (dt * 1e9).round() as u64;
    let real_time = opts.pacing == Pacing::RealTime;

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
    };
    // Before the backend's prepare (the UDP link times the device's frames there).
    let rt = RealtimeGuard::request(opts.realtime_priority);
    summary.realtime = rt.status();
    let guard = SafeStop(backend);
    if let Err(e) = guard.0.prepare() {
        summary.stop = StopReason::Backend(e);
        return Ok(summary);
    }
    // Tick k is due `lead` before the device's k-th frame arrives; the device's clock is
    // followed as the backend re-estimates it (`Backend::epoch`, read every tick).
    let lead_from = |epoch: Instant| epoch.checked_sub(opts.lead).unwrap_or(epoch);
    let mut start = match guard.0.epoch() {
        Some(epoch) if real_time => lead_from(epoch),
        _ => Instant::now(),
    };
    // `t_start` and `elapsed` count from the first schedule.
    let origin = start;
    let deadline =
        |start: Instant, k: u64| start + Duration::from_nanos(period_ns.saturating_mul(k));
    let mut prev_start: Option<Instant> = None;
    let mut late_in_row = 0u32;
    let mut stale_in_row = 0u32;
    let mut enabled = false;
    let mut k = 0u64;
    while (k as usize) < n {
        if stop.load(Ordering::Relaxed) {
            summary.stop = StopReason::StopFlag;
            break;
        }
        if real_time {
            if let Some(epoch) = guard.0.epoch() {
                start = lead_from(epoch);
            }
            let due = deadline(start, k);
            let now = Instant::now();
            if due > now + opts.spin {
                std::thread::sleep(due - now - opts.spin);
            }
            while Instant::now() < due {
                std::hint::spin_loop();
            }
            // Skip (never burst) the deadlines whose whole period has passed.
            let slot = (Instant::now().saturating_duration_since(start).as_nanos()
                / u128::from(period_ns)) as u64;
            let mut quit = false;
            while k < slot && (k as usize) < n {
                summary.missed += 1;
                late_in_row += 1;
                let row = missed_row(k, dt, summary.missed, late_in_row);
                store(out, n, k as usize, &row);
                summary.rows += 1;
                k += 1;
                if !observer(&row) {
                    summary.stop = StopReason::Observer;
                    quit = true;
                    break;
                }
            }
            if quit || (k as usize) >= n {
                break;
            }
            if opts.max_consecutive_overruns > 0 && late_in_row >= opts.max_consecutive_overruns {
                // The loop cannot keep time: stop before running another late tick.
                let f = monitor.raise(SafetyFault::Overruns {
                    consecutive: late_in_row,
                    limit: opts.max_consecutive_overruns,
                });
                summary.stop = StopReason::Fault(f);
                summary.fault = Some(f);
                summary.stop_tick = Some(k);
                break;
            }
        }

        let t0 = Instant::now();
        let mut row = TickRow {
            tick: k as f64,
            t: k as f64 * dt,
            t_start: secs(t0.saturating_duration_since(origin)),
            period: prev_start.map_or(f64::NAN, |p| secs(t0 - p)),
            lateness: if real_time {
                secs(t0.saturating_duration_since(deadline(start, k)))
            } else {
                f64::NAN
            },
            missed_total: summary.missed as f64,
            ..TickRow::default()
        };
        prev_start = Some(t0);
        summary.executed += 1;

        let reading = guard.0.sample(k);
        let t1 = Instant::now();
        row.read_io = secs(t1 - t0);
        let reading = match reading {
            Ok(r) => r,
            Err(e) => {
                row.fill_reading(None);
                row.fill_control(None, None, None, false);
                let t2 = Instant::now();
                guard.0.safe_stop();
                row.write_io = secs(t2.elapsed());
                row.compute = secs(t2 - t1);
                row.fresh = 0.0;
                row.device_status = f64::NAN;
                row.overruns_in_row = f64::from(late_in_row);
                row.stale_in_row = f64::from(stale_in_row);
                store(out, n, k as usize, &row);
                summary.rows += 1;
                summary.stop = StopReason::Backend(e);
                summary.stop_tick = Some(k);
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
        let mut fault = monitor.check_reading(k, &reading).err();
        let mut control = None;
        if fault.is_none() && reading.fresh {
            let refs = References {
                motor1: sc.reference.at(k, dt),
                motor2: sc.stiffness.at(k, dt),
            };
            let (cmd, rep) = ctl.update(&reading.sensors, &refs);
            fault = monitor.check_command(&cmd).err();
            control = Some((refs, rep, cmd));
        }
        let t2 = Instant::now();
        row.compute = secs(t2 - t1);
        let zero = Commands::default();
        let mut backend_error = None;
        match (fault, control) {
            (Some(_), c) => {
                guard.0.safe_stop();
                enabled = false;
                row.fill_control(
                    c.as_ref().map(|c| &c.0),
                    c.as_ref().map(|c| &c.1),
                    Some(&zero),
                    false,
                );
            }
            (None, Some((refs, rep, cmd))) => {
                let r = guard.0.apply(&cmd, true);
                if !enabled {
                    enabled = true;
                    monitor.expect_enabled(true);
                }
                row.fill_control(Some(&refs), Some(&rep), Some(&cmd), true);
                if let Err(e) = r {
                    backend_error = Some(e);
                    guard.0.safe_stop();
                }
            }
            (None, None) => row.fill_control(None, None, None, false),
        }
        let t3 = Instant::now();
        row.write_io = secs(t3 - t2);
        let overrun = real_time && t3 > deadline(start, k + 1);
        row.overrun = f64::from(u8::from(overrun));
        if overrun {
            summary.overruns += 1;
            late_in_row += 1;
        } else {
            late_in_row = 0;
        }
        row.overruns_in_row = f64::from(late_in_row);
        row.stale_in_row = f64::from(stale_in_row);
        row.safety_fault = f64::from(fault.map_or(0, |f| f.code()));
        store(out, n, k as usize, &row);
        summary.rows += 1;
        summary.elapsed = t3.saturating_duration_since(origin);
        let keep_going = observer(&row);
        if let Some(f) = fault {
            summary.stop = StopReason::Fault(f);
            summary.fault = Some(f);
            summary.stop_tick = Some(k);
            break;
        }
        if let Some(e) = backend_error {
            summary.stop = StopReason::Backend(e);
            summary.stop_tick = Some(k);
            break;
        }
        if !keep_going {
            summary.stop = StopReason::Observer;
            break;
        }
        k += 1;
    }
    if summary.elapsed.is_zero() {
        summary.elapsed = origin.elapsed();
    }
    drop(guard);
    drop(rt);
    Ok(summary)
}

/// An owned run log: `RUN_CHANNELS.len()` channels of `capacity` values; the first
/// `summary.rows` of each are written.
#[derive(Clone, Debug, PartialEq)]
pub struct RunLog {
    /// Rows per channel in `data` (the scenario's ticks).
    pub capacity: usize,
    /// Channel-major data, `RUN_CHANNELS.len() * capacity` (unwritten rows are NaN).
    pub data: Vec<f64>,
    /// Run summary.
    pub summary: RunSummary,
}

impl RunLog {
    /// The written rows of channel `name` (see [`RUN_CHANNELS`]).
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        let c = channel_index(name)?;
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

impl TickRow {
    /// A row from values in [`RUN_CHANNELS`] order.
    pub fn from_values(v: [f64; RUN_CHANNEL_COUNT]) -> TickRow {
        let mut row = TickRow::default();
        let fields: [&mut f64; RUN_CHANNEL_COUNT] = row.fields_mut();
        for (f, x) in fields.into_iter().zip(v) {
            *f = x;
        }
        row
    }

    fn fields_mut(&mut self) -> [&mut f64; RUN_CHANNEL_COUNT] {
        let TickRow {
            tick,
            t,
            t_start,
            period,
            lateness,
            compute,
            read_io,
            write_io,
            overrun,
            missed,
            missed_total,
            fresh,
            sample_tick,
            meas_q_g,
            meas_q_l,
            meas_q_m2,
            meas_x_r,
            meas_deflection,
            est_w_g,
            est_w_l,
            est_w_m2,
            est_deflection_rate,
            meas_i_m1,
            meas_i_m2,
            counts_m1,
            counts_l,
            counts_m2,
            reference,
            reference_rate,
            ref_stiffness,
            ref_x_r,
            error,
            tau_m,
            tau_m2,
            i_m1_cmd,
            i_m2_cmd,
            enabled,
            device_status,
            faults,
            safety_fault,
            overruns_in_row,
            stale_in_row,
        } = self;
        [
            tick,
            t,
            t_start,
            period,
            lateness,
            compute,
            read_io,
            write_io,
            overrun,
            missed,
            missed_total,
            fresh,
            sample_tick,
            meas_q_g,
            meas_q_l,
            meas_q_m2,
            meas_x_r,
            meas_deflection,
            est_w_g,
            est_w_l,
            est_w_m2,
            est_deflection_rate,
            meas_i_m1,
            meas_i_m2,
            counts_m1,
            counts_l,
            counts_m2,
            reference,
            reference_rate,
            ref_stiffness,
            ref_x_r,
            error,
            tau_m,
            tau_m2,
            i_m1_cmd,
            i_m2_cmd,
            enabled,
            device_status,
            faults,
            safety_fault,
            overruns_in_row,
            stale_in_row,
        ]
    }
}

/// [`run_into`] into an owned log (allocated once, before the loop).
pub fn run<B: Backend + ?Sized>(
    config: &ActuatorConfig,
    sc: &Scenario<'_>,
    backend: &mut B,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&TickRow) -> bool,
) -> Result<RunLog, SetupError> {
    let capacity = sc.ticks();
    let mut data = std::vec![f64::NAN; RUN_CHANNEL_COUNT * capacity];
    let summary = run_into(config, sc, backend, opts, stop, observer, &mut data)?;
    Ok(RunLog {
        capacity,
        data,
        summary,
    })
}

/// Order statistics of one timing channel, s (nearest rank; NaN when empty).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Percentiles {
    /// Values counted.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest value.
    pub max: f64,
}

impl Percentiles {
    /// Of the finite values of `v` (allocates a sorted copy: for reports, after a run).
    pub fn of(v: &[f64]) -> Percentiles {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| -> f64 {
            if s.is_empty() {
                return f64::NAN;
            }
            let rank = libm::ceil(p * s.len() as f64) as usize;
            s[rank.clamp(1, s.len()) - 1]
        };
        Percentiles {
            count: s.len(),
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: s.last().copied().unwrap_or(f64::NAN),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_names_are_unique_and_rows_round_trip() {
        for (i, a) in RUN_CHANNELS.iter().enumerate() {
            for b in &RUN_CHANNELS[i + 1..] {
                assert_ne!(a.0, b.0);
            }
        }
        let mut v = [0.0; RUN_CHANNEL_COUNT];
        for (i, x) in v.iter_mut().enumerate() {
            *x = i as f64;
        }
        let row = TickRow::from_values(v);
        assert_eq!(row.values(), v);
        assert_eq!(row.i_m1_cmd, channel_index("i_m1_cmd").unwrap() as f64);
    }

    #[test]
    fn percentiles_nearest_rank() {
        let v: Vec<f64> = (1..=1000).map(f64::from).chain([f64::NAN]).collect();
        let p = Percentiles::of(&v);
        assert_eq!(
            (p.count, p.p50, p.p99, p.p999, p.max),
            (1000, 500.0, 990.0, 999.0, 1000.0)
        );
        assert!(Percentiles::of(&[]).p50.is_nan());
    }
}
