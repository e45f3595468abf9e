//! The device emulator from Python (`vssea_core::link::emulator::Emulator`): the simulated
//! actuator of a scenario spec behind the wire protocol, in its own thread (the GIL is not
//! held while it runs), on the wall clock or the stepped one. No logic: convert, start the
//! core's emulator, report its counters.

use super::convert;
use crate::errors::{Error, R};
use crate::{ActuatorConfig, TorqueMap};
use pyo3::exceptions::{PyOSError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use vssea_core::link::emulator::{Emulator, EmulatorOptions, WatchdogTrip};
use vssea_core::link::faults::FaultCounts;
use vssea_core::link::LinkStats;
use vssea_core::map::TorqueMap as CoreMap;
use vssea_core::realtime::manager::simulated_backend;
use vssea_core::realtime::sched::RealtimeStatus;
use vssea_core::sim::spec::ScenarioSpec;
use vssea_core::ActuatorConfig as CoreConfig;

/// What an emulator thread hands back when it ends.
#[derive(Clone, Debug)]
struct EmulatorEnd {
    periods: u64,
    stats: LinkStats,
    watchdog_tripped: bool,
    applied: [f64; 2],
    /// The socket error that ended the run early, if any.
    error: Option<String>,
    /// Faults injected: (sensor frames sent, datagrams received).
    injected: (FaultCounts, FaultCounts),
    /// When the watchdog tripped (if it is tripped at the end).
    trip: Option<WatchdogTrip>,
    /// The device period, s.
    period: f64,
    /// Periods the world was stepped, and held before the first enabling command.
    world_ticks: u64,
    held_periods: u64,
    /// Host sessions (sender addresses in turn).
    sessions: u64,
    /// How the emulator's loop thread was scheduled.
    realtime: RealtimeStatus,
    /// The clock it ran on.
    clock: &'static str,
}

/// Set up the simulated world of `spec` behind the protocol at `addr` and run it until `stop`
/// or `ticks` periods. Reports the bound address (or the set-up error) through `ready`.
#[allow(clippy::too_many_arguments)]
fn emulator_thread(
    cfg: CoreConfig,
    map: Option<CoreMap>,
    spec: ScenarioSpec,
    addr: String,
    opts: EmulatorOptions,
    ticks: Option<u64>,
    encoder_offset: [i64; 3],
    stop: Arc<AtomicBool>,
    ready: mpsc::Sender<Result<String, (bool, String)>>,
) -> Option<EmulatorEnd> {
    let opts_period = spec.dt.unwrap_or(1e-3);
    let setup = || -> Result<_, (bool, String)> {
        let sc = spec.scenario(&cfg).map_err(|e| (false, e.to_string()))?;
        let view = map.as_ref().map(|m| m.view());
        let hw = simulated_backend(&cfg, view, &sc)
            .map_err(|e| (false, e.to_string()))?
            .with_encoder_offset(encoder_offset);
        let opts = EmulatorOptions {
            period: Duration::from_secs_f64(sc.dt),
            ..opts
        };
        let emu = Emulator::bind(hw, addr.as_str(), opts).map_err(|e| {
            (
                e.kind() != std::io::ErrorKind::InvalidInput,
                format!("{addr}: {e}"),
            )
        })?;
        let bound = emu.local_addr().map_err(|e| (true, e.to_string()))?;
        Ok((emu, bound.to_string()))
    };
    let mut emu = match setup() {
        Ok((emu, bound)) => {
            let _ = ready.send(Ok(bound));
            emu
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return None;
        }
    };
    let (periods, error) = match emu.run(ticks, &stop) {
        Ok(n) => (n, None),
        Err(e) => (0, Some(e.to_string())),
    };
    Some(EmulatorEnd {
        periods,
        stats: emu.stats(),
        watchdog_tripped: emu.watchdog().tripped(),
        applied: [emu.applied().i_m1, emu.applied().i_m2],
        error,
        injected: emu.injected(),
        trip: emu.watchdog_trip(),
        period: opts_period,
        world_ticks: emu.world_ticks(),
        held_periods: emu.held_periods(),
        sessions: emu.sessions(),
        realtime: emu.realtime(),
        clock: emu.options().clock.name(),
    })
}

/// A device emulator running in its own thread (the GIL is not held while it runs): the
/// simulated actuator of a scenario spec (its plant options, spring, sensors, load, wall,
/// initial state) behind the wire protocol on UDP, in real time on absolute deadlines of
/// the spec's `dt`, with the device watchdog.
#[pyclass(module = "vssea._core", name = "EmulatorHandle")]
pub(crate) struct EmulatorHandle {
    address: String,
    stop: Arc<AtomicBool>,
    thread: Mutex<Option<JoinHandle<Option<EmulatorEnd>>>>,
    end: Mutex<Option<EmulatorEnd>>,
}

#[pymethods]
impl EmulatorHandle {
    /// Bind at `address` (`"127.0.0.1:0"`: any free port) and start. `spec` is the JSON of a
    /// scenario spec whose world is simulated (its `mode`, references and gains are unused:
    /// the host controls); `map` is needed for the map spring. `watchdog_us` in `[1, 10^7]`,
    /// `command_window_us` shorter than the period; `seconds` > 0 ends after that long (the
    /// device "dies": it stops sending and receiving), `None` runs until `stop()`.
    /// `sensor_faults` / `command_faults`: faults injected into the frames the device sends /
    /// receives, `{loss, corrupt_crc, duplicate, reorder}` (probabilities per frame), `delay`
    /// (s) and `seed`. `encoder_offset` (counts: motor 1, link, motor 2) is added to the raw
    /// counts the device sends, as an incremental encoder counts from where it was powered up,
    /// so the host must calibrate (`SimulatedHardware::with_encoder_offset`).
    /// `hold_until_enabled`: the world (plant, load clock) is not stepped until the first
    /// enabling command (`EmulatorOptions::hold_until_enabled`). `realtime_priority`: run the
    /// emulator's thread under SCHED_FIFO at this priority (1 ..= 99; refused without the
    /// privilege, reported in `result()["realtime"]`). `clock`: `"wall"` (real time, the
    /// default) or `"stepped"` (virtual time in lockstep with the host, `peer_timeout` s the
    /// silence after which a host counts as gone). `session_timeout` s: on the wall clock, how
    /// long a silent host keeps its session locked. `key`: 64 hex digits, the shared key of
    /// authenticated frames (None: unauthenticated).
    #[new]
    #[pyo3(signature = (config, map, spec, address, watchdog_us, command_window_us, seconds=None, sensor_faults=None, command_faults=None, encoder_offset=None, hold_until_enabled=false, realtime_priority=None, clock="wall", peer_timeout=10.0, session_timeout=0.5, key=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        config: &ActuatorConfig,
        map: Option<PyRef<'_, TorqueMap>>,
        spec: &str,
        address: String,
        watchdog_us: u64,
        command_window_us: u64,
        seconds: Option<f64>,
        sensor_faults: Option<&Bound<'_, PyDict>>,
        command_faults: Option<&Bound<'_, PyDict>>,
        encoder_offset: Option<[i64; 3]>,
        hold_until_enabled: bool,
        realtime_priority: Option<&Bound<'_, PyAny>>,
        clock: &str,
        peer_timeout: f64,
        session_timeout: f64,
        key: Option<String>,
    ) -> R<Self> {
        let realtime_priority =
            convert::realtime_priority("emulator.realtime_priority", realtime_priority)?;
        let clock = convert::link_clock(clock, peer_timeout)?;
        if !(session_timeout.is_finite() && (1e-3..=3600.0).contains(&session_timeout)) {
            return Err(vssea_core::fault::SetupError::OutOfRange {
                name: "emulator.session_timeout",
                value: session_timeout,
                min: 1e-3,
                max: 3600.0,
            }
            .into());
        }
        let key = key
            .map(|k| vssea_core::link::protocol::LinkKey::from_hex(&k))
            .transpose()?;
        let encoder_offset = encoder_offset.unwrap_or([0; 3]);
        let parsed: ScenarioSpec = serde_json::from_str(spec).map_err(|e| {
            Error(crate::sim::ScenarioError::new_err(format!(
                "invalid emulator world spec: {e}"
            )))
        })?;
        let cfg = config.0;
        let map = map.map(|m| m.0.clone());
        if map.as_ref().is_some_and(|m| !m.config().same_spring(&cfg)) {
            return Err(vssea_core::fault::SetupError::MapConfigMismatch.into());
        }
        if parsed.needs_map() && map.is_none() {
            return Err(vssea_core::fault::SetupError::MissingMap.into());
        }
        let dt = parsed.dt.unwrap_or(1e-3);
        let ticks = match seconds {
            None => None,
            Some(s) if s.is_finite() && s > 0.0 && s <= 1e7 => Some((s / dt).round() as u64),
            Some(s) => {
                return Err(Error(crate::sim::ScenarioError::new_err(format!(
                    "emulator.seconds = {s} is outside the allowed range (0, 1e7]"
                ))))
            }
        };
        let opts = EmulatorOptions {
            command_window: Duration::from_micros(command_window_us),
            watchdog_timeout_us: watchdog_us,
            sensor_faults: convert::link_faults("sensor_faults", sensor_faults)?,
            command_faults: convert::link_faults("command_faults", command_faults)?,
            hold_until_enabled,
            realtime_priority,
            clock,
            session_timeout: Duration::from_secs_f64(session_timeout),
            key,
            ..EmulatorOptions::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("vssea-emulator".into())
            .spawn(move || {
                emulator_thread(
                    cfg,
                    map,
                    parsed,
                    address,
                    opts,
                    ticks,
                    encoder_offset,
                    flag,
                    tx,
                )
            })
            .map_err(|e| Error(PyOSError::new_err(e.to_string())))?;
        let answer = py.detach(move || rx.recv());
        match answer {
            Ok(Ok(address)) => Ok(EmulatorHandle {
                address,
                stop,
                thread: Mutex::new(Some(thread)),
                end: Mutex::new(None),
            }),
            Ok(Err((os, msg))) => {
                let _ = thread.join();
                Err(Error(if os {
                    PyOSError::new_err(msg)
                } else {
                    crate::sim::ScenarioError::new_err(msg)
                }))
            }
            Err(_) => Err(Error(PyRuntimeError::new_err(
                "the emulator thread ended before binding its socket",
            ))),
        }
    }

    /// The bound address, `"host:port"`.
    #[getter]
    fn address(&self) -> &str {
        &self.address
    }

    /// Ask the emulator to stop at the end of its current period.
    fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Wait up to `timeout` s (GIL released) for the emulator to end; returns whether it has.
    #[pyo3(signature = (timeout=0.0))]
    fn wait(&self, py: Python<'_>, timeout: f64) -> PyResult<bool> {
        let deadline = Instant::now() + Duration::from_secs_f64(timeout.clamp(0.0, 1e6));
        let mut slot = self
            .thread
            .lock()
            .map_err(|_| PyRuntimeError::new_err("poisoned"))?;
        let Some(handle) = slot.as_ref() else {
            return Ok(true);
        };
        let done = py.detach(|| loop {
            if handle.is_finished() {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            std::thread::sleep((deadline - now).min(Duration::from_millis(5)));
        });
        if done {
            let h = slot.take().expect("checked above");
            let end = h
                .join()
                .map_err(|_| PyRuntimeError::new_err("the emulator thread panicked"))?;
            *self
                .end
                .lock()
                .map_err(|_| PyRuntimeError::new_err("poisoned"))? = end;
        }
        Ok(done)
    }

    /// After the end: `{"periods", "period" (s), "world_ticks", "held_periods", "sessions",
    /// "realtime" (`fifo`, `refused`, `not_requested`, `unsupported`), "realtime_reason",
    /// "clock" (`wall`, `stepped`), "stats": {sent, received, bad_crc, rejected, dropped,
    /// missed, send_errors, superseded, steps_sent, steps_received, peer_timeouts, foreign},
    /// "watchdog_tripped", "watchdog_trip": None or
    /// {last_command_period, trip_period, last_command_us, tripped_us}, "applied": [A, A],
    /// "injected_sensors" / "injected_commands": {frames, lost, corrupted, duplicated,
    /// reordered, delayed}, "error": socket error or None}`; None while running.
    fn result<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let end = self
            .end
            .lock()
            .map_err(|_| PyRuntimeError::new_err("poisoned"))?
            .clone();
        let Some(e) = end else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("periods", e.periods)?;
        d.set_item("stats", convert::stats_dict(py, &e.stats)?)?;
        d.set_item("clock", e.clock)?;
        d.set_item("watchdog_tripped", e.watchdog_tripped)?;
        d.set_item("applied", e.applied.to_vec())?;
        d.set_item("error", e.error)?;
        d.set_item("period", e.period)?;
        d.set_item("world_ticks", e.world_ticks)?;
        d.set_item("held_periods", e.held_periods)?;
        d.set_item("sessions", e.sessions)?;
        d.set_item("realtime", e.realtime.name())?;
        d.set_item("realtime_reason", e.realtime.to_string())?;
        d.set_item(
            "injected_sensors",
            convert::fault_counts(py, &e.injected.0)?,
        )?;
        d.set_item(
            "injected_commands",
            convert::fault_counts(py, &e.injected.1)?,
        )?;
        let trip = match e.trip {
            Some(t) => {
                let td = PyDict::new(py);
                td.set_item("last_command_period", t.last_command_period)?;
                td.set_item("trip_period", t.trip_period)?;
                td.set_item("last_command_us", t.last_command_us)?;
                td.set_item("tripped_us", t.tripped_us)?;
                Some(td)
            }
            None => None,
        };
        d.set_item("watchdog_trip", trip)?;
        Ok(Some(d))
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Ok(mut slot) = self.thread.lock() {
            if let Some(h) = slot.take() {
                let _ = h.join();
            }
        }
    }
}
