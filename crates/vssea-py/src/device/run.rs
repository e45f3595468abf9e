//! Runs and calibrations on a backend from Python: both go through the core's one run manager
//! (`vssea_core::realtime::manager`), in a worker thread with the GIL released, through one
//! [`drive`] loop here that hands the rows to the telemetry callback and notices Ctrl-C. No
//! logic: convert the arguments (the settings' changes are overlaid on the core's defaults by
//! the core), run, convert the log, the summary and the fault log back.

use super::backend::{select, Which};
use super::convert;
use crate::errors::{CalibrationError, Error, R};
use crate::{ActuatorConfig, TorqueMap};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use vssea_core::control::calibrate::{
    CalibrationError as CoreCalibrationError, CalibrationReport, EndStop, HomingOptions,
};
use vssea_core::control::loop_controller::LoopController;
use vssea_core::fault::SetupError;
use vssea_core::link::protocol::{Calibration, SensorDecoder};
use vssea_core::link::LinkClock;
use vssea_core::overlay::overlay;
use vssea_core::plant::sensors::SensorOptions;
use vssea_core::realtime::log::{RowQueue, TickRow, RUN_CHANNELS, RUN_CHANNEL_COUNT};
use vssea_core::realtime::manager::{
    self, run_calibration, simulated_backend, ClockChoice, RunLog, RunOptions, StopReason,
    TimingReport,
};
use vssea_core::realtime::safety::{SafetyLimits, FAULTS};
use vssea_core::sim::spec::ScenarioSpec;
use vssea_core::sim::ScenarioController;
use vssea_core::ActuatorConfig as CoreConfig;

/// A stop request another thread can raise (`set()`); the manager checks it once per tick.
#[pyclass(module = "vssea._core", name = "StopFlag", frozen)]
pub(crate) struct StopFlag(pub(crate) Arc<AtomicBool>);

#[pymethods]
impl StopFlag {
    #[new]
    fn new() -> Self {
        StopFlag(Arc::new(AtomicBool::new(false)))
    }

    /// Ask the run to stop (safe stop at the next tick).
    fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether a stop was asked for.
    fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Run `work` (given the observer the manager calls per row) in its own thread with the GIL
/// released; this thread wakes every `interval` to hand the rows logged since to `observer`
/// (a `(len(RUN_CHANNELS), rows)` float64 array) and to check for Ctrl-C, which sets `stop`.
/// The rows cross in a [`RowQueue`] of `capacity` rows allocated before the run (the run's
/// `max_ticks`: nothing is dropped) swapped for an empty one under a lock held only for the
/// swap or one row's copy, so the loop never allocates and never waits on the observer.
/// Returns `work`'s output, the exception that stopped it (Ctrl-C, the observer's), so the
/// log is never lost, and the rows the queue dropped.
fn drive<T: Send>(
    py: Python<'_>,
    name: &str,
    observer: Option<&Py<PyAny>>,
    interval: f64,
    stop: &AtomicBool,
    capacity: usize,
    work: impl FnOnce(&mut dyn FnMut(&TickRow) -> bool) -> T + Send,
) -> R<(T, Option<PyErr>, u64)> {
    let interval = Duration::from_secs_f64(if interval.is_finite() {
        interval.clamp(1e-3, 10.0)
    } else {
        0.05
    });
    let observer_failed = AtomicBool::new(false);
    let want_rows = observer.is_some();
    let size = if want_rows { capacity } else { 0 };
    let queue = Mutex::new(RowQueue::with_capacity(size));
    let mut spare = RowQueue::with_capacity(size);
    let mut dropped = 0u64;
    let mut pending: Option<PyErr> = None;
    let deliver = |py: Python<'_>, rows: &[[f64; RUN_CHANNEL_COUNT]]| -> PyResult<()> {
        let Some(cb) = observer else { return Ok(()) };
        if rows.is_empty() {
            return Ok(());
        }
        let n = rows.len();
        let mut flat = vec![0.0; RUN_CHANNEL_COUNT * n];
        for (k, r) in rows.iter().enumerate() {
            for (c, v) in r.iter().enumerate() {
                flat[c * n + k] = *v;
            }
        }
        let block = PyArray1::from_vec(py, flat).reshape([RUN_CHANNEL_COUNT, n])?;
        cb.bind(py).call1((block,))?;
        Ok(())
    };
    let out = py.detach(|| {
        std::thread::scope(|s| {
            let worker = std::thread::Builder::new()
                .name(name.into())
                .spawn_scoped(s, || {
                    let mut obs = |row: &TickRow| {
                        if want_rows {
                            if let Ok(mut q) = queue.lock() {
                                q.push(row);
                            }
                        }
                        !observer_failed.load(Ordering::Relaxed)
                    };
                    work(&mut obs)
                })
                .map_err(|e| PyOSError::new_err(e.to_string()))?;
            loop {
                let done = worker.is_finished();
                Python::attach(|py| {
                    if pending.is_none() {
                        if let Err(e) = py.check_signals() {
                            pending = Some(e);
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                    if let Ok(mut q) = queue.lock() {
                        std::mem::swap(&mut *q, &mut spare);
                    }
                    dropped += spare.dropped();
                    if !observer_failed.load(Ordering::Relaxed) {
                        if let Err(e) = deliver(py, spare.rows()) {
                            observer_failed.store(true, Ordering::Relaxed);
                            pending.get_or_insert(e);
                        }
                    }
                    spare.clear();
                });
                if done {
                    break;
                }
                std::thread::sleep(interval);
            }
            worker.join().map_err(|_| {
                PyRuntimeError::new_err(format!(
                    "the {name} thread panicked (the backend was stopped safely)"
                ))
            })
        })
    });
    Ok((out.map_err(Error)?, pending, dropped))
}

fn percentiles<'py>(
    py: Python<'py>,
    p: &vssea_core::realtime::log::Percentiles,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("count", p.count)?;
    d.set_item("p50", p.p50)?;
    d.set_item("p99", p.p99)?;
    d.set_item("p99.9", p.p999)?;
    d.set_item("max", p.max)?;
    Ok(d)
}

/// The summary of a run as a dict: counts, stop reason, fault, timing, the fault log (built
/// by the core), the link counters of a UDP backend, the clock.
fn summary_dict<'py>(
    py: Python<'py>,
    log: &RunLog,
    dt: f64,
    which: &Which<'_>,
    clock: LinkClock,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &log.summary;
    let d = PyDict::new(py);
    d.set_item("rows", s.rows)?;
    d.set_item("capacity", log.capacity)?;
    d.set_item("executed", s.executed)?;
    d.set_item("missed", s.missed)?;
    d.set_item("overruns", s.overruns)?;
    d.set_item("stale_reads", s.stale_reads)?;
    d.set_item("stop", s.stop.name())?;
    d.set_item("stop_reason", s.stop.to_string())?;
    d.set_item("fault", s.fault.map(|f| f.name()))?;
    d.set_item("fault_reason", s.fault.map(|f| f.to_string()))?;
    d.set_item("stop_tick", s.stop_tick)?;
    d.set_item("elapsed", s.elapsed.as_secs_f64())?;
    d.set_item("realtime", s.realtime.name())?;
    d.set_item("realtime_reason", s.realtime.to_string())?;
    d.set_item("clock", clock.name())?;
    d.set_item("virtual_time", s.virtual_time)?;
    d.set_item("stop_confirmed", s.stop_confirmed)?;
    let backend_error = match s.stop {
        StopReason::Backend(e) => Some(e.to_string()),
        _ => None,
    };
    d.set_item("backend_error", backend_error)?;
    let events = PyList::empty(py);
    for e in s.faults.events() {
        let ev = PyDict::new(py);
        ev.set_item("tick", e.tick)?;
        ev.set_item("t", e.tick as f64 * dt)?;
        ev.set_item("kind", e.kind())?;
        ev.set_item("name", e.name())?;
        ev.set_item("reason", e.to_string())?;
        ev.set_item("ticks", e.ticks)?;
        events.append(ev)?;
    }
    d.set_item("fault_log", events)?;
    d.set_item("fault_log_dropped", s.faults.dropped)?;
    let t = TimingReport::of(log);
    let timing = PyDict::new(py);
    for (name, p) in [
        ("period", &t.period),
        ("lateness", &t.lateness),
        ("compute", &t.compute),
        ("read_io", &t.read_io),
        ("write_io", &t.write_io),
    ] {
        timing.set_item(name, percentiles(py, p)?)?;
    }
    timing.set_item("text", t.to_string())?;
    d.set_item("timing", timing)?;
    if let Which::Udp(hw) = which {
        let link = convert::stats_dict(py, &hw.stats())?;
        link.set_item("device_status", hw.device_status().0)?;
        link.set_item("device_watchdog_us", hw.device_watchdog_us())?;
        d.set_item("link", link)?;
    }
    Ok(d)
}

/// The calibration: the nominal one of `cfg` with `changes` (a dict) overlaid, checked.
fn calibration(cfg: &CoreConfig, changes: Option<&Bound<'_, PyAny>>) -> R<Calibration> {
    let c = overlay(
        &Calibration::from_config(cfg)?,
        &convert::changes(changes, "calibration")?,
        "calibration",
    )?;
    c.validate()?;
    Ok(c)
}

/// The run options: the limits of `cfg` at `dt` with `changes` overlaid, checked.
fn run_options(
    cfg: &CoreConfig,
    dt: f64,
    limits: Option<&Bound<'_, PyAny>>,
    max_consecutive_overruns: Option<u32>,
    realtime_priority: Option<u8>,
) -> R<RunOptions> {
    let l = overlay(
        &SafetyLimits::from_config(cfg, dt)?,
        &convert::changes(limits, "limits")?,
        "limits",
    )?;
    let mut l = l;
    if let Some(m) = max_consecutive_overruns {
        l.max_consecutive_overruns = m;
    }
    l.validate()?;
    Ok(RunOptions {
        realtime_priority,
        ..RunOptions::new(l)
    })
}

/// The manager's clock for `clock` (`spin_us` before each wall-clock deadline).
fn clock_choice(clock: LinkClock, spin_us: f64, dt: f64) -> R<ClockChoice> {
    match clock {
        LinkClock::Stepped { .. } => Ok(ClockChoice::Stepped),
        LinkClock::Wall => {
            if !(spin_us.is_finite() && spin_us >= 0.0 && spin_us * 1e-6 <= dt) {
                return Err(SetupError::OutOfRange {
                    name: "run.spin",
                    value: spin_us * 1e-6,
                    min: 0.0,
                    max: dt,
                }
                .into());
            }
            Ok(ClockChoice::Wall {
                spin: Duration::from_secs_f64(spin_us * 1e-6),
            })
        }
    }
}

/// What [`run_device`] returns: the log, the summary and the exception that ended the run.
type RunOutput<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>, Option<PyErr>);

/// Run the controller and references of scenario `spec` (JSON) for its duration against
/// `backend`: `"sim"` (the simulated actuator of the spec, in process), a Python driver object
/// (see `vssea.device`) or `{"address": "HOST:PORT", "read_timeout": s, "key": hex or None,
/// "watchdog_timeout_us": µs or None}` (the UDP device; a fresh host socket per run; the
/// summary gets the host's `link` counters). `clock`: `"wall"`
/// (real time on absolute deadlines; a UDP device on its own clock) or `"stepped"` (virtual
/// time; a UDP device on the stepped link clock, `peer_timeout` s the silence that means it is
/// gone). `calibration` and `limits`: dicts of changes to the nominal calibration and to the
/// actuator's default safety limits (the core overlays them). `wire_precision`: the `"sim"`
/// backend rounds currents to the wire's f32 each way, exactly as the emulator behind the
/// protocol does (so the two give the same bits). Ctrl-C or an exception in
/// `observer` stops the run safely and is returned, not raised, so the log is never lost.
///
/// Returns `(log, summary, error)`: `log` the `(len(RUN_CHANNELS), ticks)` float64 array (rows
/// past `summary["rows"]` are NaN), `summary` a dict (counts, stop reason, fault, timing, fault
/// log), `error` the exception that stopped the run (KeyboardInterrupt, observer, driver).
#[pyfunction]
#[pyo3(signature = (config, map, spec, backend, calibration=None, clock="wall", spin_us=100.0, limits=None, max_consecutive_overruns=None, observer=None, interval=0.05, stop=None, realtime_priority=None, peer_timeout=10.0, wire_precision=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_device<'py>(
    py: Python<'py>,
    config: PyRef<'py, ActuatorConfig>,
    map: Option<PyRef<'py, TorqueMap>>,
    spec: &str,
    backend: &Bound<'py, PyAny>,
    calibration: Option<&Bound<'py, PyAny>>,
    clock: &str,
    spin_us: f64,
    limits: Option<&Bound<'py, PyAny>>,
    max_consecutive_overruns: Option<u32>,
    observer: Option<Py<PyAny>>,
    interval: f64,
    stop: Option<PyRef<'py, StopFlag>>,
    realtime_priority: Option<&Bound<'py, PyAny>>,
    peer_timeout: f64,
    wire_precision: bool,
) -> R<RunOutput<'py>> {
    let realtime_priority = convert::realtime_priority("run.realtime_priority", realtime_priority)?;
    let parsed: ScenarioSpec =
        serde_json::from_str(spec).map_err(|e| super::json_err("scenario", e))?;
    let cfg = config.0;
    let core_map = map.as_deref().map(|m| &m.0);
    if core_map.is_some_and(|m| !m.config().same_spring(&cfg)) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    let sc = parsed.scenario(&cfg)?;
    let link_clock = convert::link_clock(clock, peer_timeout)?;
    let choice = clock_choice(link_clock, spin_us, sc.dt)?;
    let opts = run_options(
        &cfg,
        sc.dt,
        limits,
        max_consecutive_overruns,
        realtime_priority,
    )?;
    let cal = calibration_arg(&cfg, calibration)?;
    let mut ctl = ScenarioController::new(&cfg, core_map.map(|m| m.view()), &sc)?;
    let decoder = SensorDecoder::new(&cfg, &cal, sc.sensors.velocity_cutoff, sc.dt)?;
    let mut which = select(py, backend, decoder, sc.dt, link_clock, || {
        if parsed.needs_map() && core_map.is_none() {
            return Err(SetupError::MissingMap.into());
        }
        Ok(simulated_backend(&cfg, core_map.map(|m| m.view()), &sc)?
            .with_wire_precision(wire_precision))
    })?;
    let stop: Arc<AtomicBool> =
        stop.map_or_else(|| Arc::new(AtomicBool::new(false)), |f| f.0.clone());
    let capacity = ctl.max_ticks() as usize;
    let (log, mut pending, dropped) = drive(
        py,
        "vssea-runner",
        observer.as_ref(),
        interval,
        &stop,
        capacity,
        |obs| {
            let mut clock = choice.clock();
            manager::run(&mut ctl, which.backend(), clock.as_mut(), &opts, &stop, obs)
        },
    )?;
    let log = log?;
    let summary = summary_dict(py, &log, sc.dt, &which, link_clock).map_err(Error)?;
    summary
        .set_item("telemetry_dropped", dropped)
        .map_err(Error)?;
    if let Which::Driver(d) = &mut which {
        if let Some((call, e)) = d.error.take() {
            summary.set_item("driver_call", call).map_err(Error)?;
            pending.get_or_insert(e);
        }
    }
    let out = PyArray1::from_vec(py, log.data)
        .reshape([RUN_CHANNEL_COUNT, log.capacity])
        .map_err(Error)?;
    Ok((out, summary, pending))
}

/// `calibration`: a dict of changes to the nominal calibration (None: nominal).
fn calibration_arg(cfg: &CoreConfig, c: Option<&Bound<'_, PyAny>>) -> R<Calibration> {
    calibration(cfg, c)
}

fn end_stop_name(s: EndStop) -> &'static str {
    match s {
        EndStop::Max => "max",
        EndStop::Min => "min",
    }
}

fn report_dict<'py>(
    py: Python<'py>,
    r: &CalibrationReport,
    dt: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("zero_counts", r.zero_counts.to_vec())?;
    d.set_item("stop_counts", r.stop_counts)?;
    d.set_item("stop", end_stop_name(r.stop))?;
    d.set_item("stop_position", r.stop_position)?;
    d.set_item("travel", r.travel)?;
    d.set_item("backed_off", r.backed_off)?;
    d.set_item("rest_speed", r.rest_speed.to_vec())?;
    d.set_item("ticks", r.ticks)?;
    d.set_item("duration", r.ticks as f64 * dt)?;
    Ok(d)
}

/// A core calibration failure as a Python exception: set-up errors (a field out of range) as
/// the usual `ScenarioError` / `ConfigError` naming the field; every other failure as
/// `CalibrationError` with the core's reason and `.name`; `cause` (the driver's exception)
/// becomes its `__cause__`.
fn calibration_error(py: Python<'_>, e: CoreCalibrationError, cause: Option<PyErr>) -> Error {
    if let CoreCalibrationError::Setup(s) = e {
        return s.into();
    }
    let err = CalibrationError::new_err(e.to_string());
    let _ = err.value(py).setattr("name", e.name());
    if let Some(c) = cause {
        err.set_cause(py, Some(c));
    }
    Error(err)
}

/// What [`calibrate_device`] returns: the calibration, the report, the run's summary.
type CalOutput<'py> = (Bound<'py, PyAny>, Bound<'py, PyDict>, Bound<'py, PyDict>);

/// The core's guided calibration (`vssea_core::control::calibrate::Calibrator`: preconditions,
/// gear and link zero, roller homing against the end stop, motor-2 zero), hosted by the run
/// manager against `backend`: `"sim"` (the simulated actuator of the scenario spec `world`,
/// JSON; `map` for the map spring; `encoder_offset` adds power-up offsets to its raw counts),
/// a Python driver, or `{"address", "read_timeout", "key", "watchdog_timeout_us"}` (a UDP
/// device). `calibration`, `homing`,
/// `limits`: dicts of changes to the nominal calibration (its scales; the zero offsets are
/// found), the default homing settings and the default safety limits. `dt` is the control
/// period, s; `clock` as for `run_device`.
///
/// Returns `(calibration dict, report dict, summary dict)`; raises `CalibrationError` with the
/// core's reason (Ctrl-C: the interrupt, after the safe stop), or `ScenarioError` for a field
/// out of range.
#[pyfunction]
#[pyo3(signature = (config, backend, calibration=None, homing=None, dt=1e-3, clock="wall", world=None, map=None, encoder_offset=None, stop=None, interval=0.05, limits=None, peer_timeout=10.0, observer=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn calibrate_device<'py>(
    py: Python<'py>,
    config: PyRef<'py, ActuatorConfig>,
    backend: &Bound<'py, PyAny>,
    calibration: Option<&Bound<'py, PyAny>>,
    homing: Option<&Bound<'py, PyAny>>,
    dt: f64,
    clock: &str,
    world: Option<&str>,
    map: Option<PyRef<'py, TorqueMap>>,
    encoder_offset: Option<[i64; 3]>,
    stop: Option<PyRef<'py, StopFlag>>,
    interval: f64,
    limits: Option<&Bound<'py, PyAny>>,
    peer_timeout: f64,
    observer: Option<Py<PyAny>>,
) -> R<CalOutput<'py>> {
    let cfg = config.0;
    let cal = calibration_arg(&cfg, calibration)?;
    let h = overlay(
        &HomingOptions::default(),
        &convert::changes(homing, "homing")?,
        "homing",
    )?;
    h.validate()?;
    if !(dt.is_finite() && (1e-6..=1.0).contains(&dt)) {
        return Err(SetupError::OutOfRange {
            name: "calibration.dt",
            value: dt,
            min: 1e-6,
            max: 1.0,
        }
        .into());
    }
    let link_clock = convert::link_clock(clock, peer_timeout)?;
    let choice = clock_choice(link_clock, 100.0, dt)?;
    let opts = run_options(&cfg, dt, limits, None, None)?;
    let parsed: Option<ScenarioSpec> = match world {
        Some(text) => {
            Some(serde_json::from_str(text).map_err(|e| super::json_err("world spec", e))?)
        }
        None => None,
    };
    let core_map = map.as_deref().map(|m| &m.0);
    if core_map.is_some_and(|m| !m.config().same_spring(&cfg)) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    let sc = parsed.as_ref().map(|p| p.scenario(&cfg)).transpose()?;
    let cutoff = sc
        .as_ref()
        .map_or(SensorOptions::default().velocity_cutoff, |s| {
            s.sensors.velocity_cutoff
        });
    let decoder = SensorDecoder::new(&cfg, &cal, cutoff, dt)?;
    let mut which = select(py, backend, decoder, dt, link_clock, || {
        let (Some(p), Some(sc)) = (&parsed, &sc) else {
            return Err(Error(crate::sim::ScenarioError::new_err(
                "calibrating the \"sim\" backend needs the world spec of the simulated actuator",
            )));
        };
        if p.needs_map() && core_map.is_none() {
            return Err(SetupError::MissingMap.into());
        }
        Ok(simulated_backend(&cfg, core_map.map(|m| m.view()), sc)?
            .with_encoder_offset(encoder_offset.unwrap_or([0; 3])))
    })?;
    let stop: Arc<AtomicBool> =
        stop.map_or_else(|| Arc::new(AtomicBool::new(false)), |f| f.0.clone());
    // The calibration's longest run (a set-up error is run_calibration's to report).
    let capacity = vssea_core::control::calibrate::Calibrator::new(&cfg, &cal, &h, dt)
        .map_or(0, |c| c.max_ticks() as usize);
    let (run, pending, _) = drive(
        py,
        "vssea-calibrate",
        observer.as_ref(),
        interval,
        &stop,
        capacity,
        |obs| {
            let mut clock = choice.clock();
            run_calibration(
                which.backend(),
                &cfg,
                &cal,
                &h,
                dt,
                clock.as_mut(),
                &opts,
                &stop,
                obs,
            )
        },
    )?;
    let driver_error = match &mut which {
        Which::Driver(d) => d.error.take().map(|(_, e)| e),
        _ => None,
    };
    if let Some(e) = pending {
        // Ctrl-C: the backend is stopped; the interrupt itself is raised.
        return Err(Error(e));
    }
    let summary = match &run.log {
        Some(log) => summary_dict(py, log, dt, &which, link_clock).map_err(Error)?,
        None => PyDict::new(py),
    };
    match run.outcome {
        Ok((c, rep)) => Ok((
            convert::to_py(py, &c)?,
            report_dict(py, &rep, dt).map_err(Error)?,
            summary,
        )),
        Err(e) => Err(calibration_error(py, e, driver_error)),
    }
}

/// Register runs, calibration and the run-log tables.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("RUN_CHANNELS", RUN_CHANNELS.to_vec())?;
    m.add("SAFETY_FAULTS", FAULTS.to_vec())?;
    m.add_function(wrap_pyfunction!(run_device, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_device, m)?)?;
    m.add_class::<StopFlag>()?;
    Ok(())
}
