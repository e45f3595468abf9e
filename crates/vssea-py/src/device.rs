//! Device bindings: the wire protocol (`vssea_core::link::protocol`) frame by frame for tools, and
//! the device emulator (`vssea_core::link::udp::Emulator`). No logic here: each function converts
//! its arguments, calls the core and converts back; long loops run with the GIL released.
//!
//! Frames cross as plain dicts: `{"type": "sensors" | "command" | "watchdog_reset", "seq":
//! int, "timestamp_us": int, ...payload}`; a sensors payload is `counts` (3 ints: motor 1,
//! link, motor 2), `currents` (2 floats, wire A), `command_seq` (int) and `status` (int,
//! `DeviceStatus` bits); a command payload is `currents` (2 floats, wire A) and `flags` (int,
//! `CommandFlags` bits; bit 0 enables).

use crate::errors::{DeviceConfigError, Error, VsseaError, R};
use crate::{ActuatorConfig, TorqueMap};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use vssea_core::control::calibrate::{
    calibrate, CalibrationError as CoreCalibrationError, CalibrationReport, EndStop, HomingOptions,
};
use vssea_core::control::Commands;
use vssea_core::fault::SetupError;
use vssea_core::link::device::{
    DeviceConfig as CoreDeviceConfig, DeviceConfigError as CoreDeviceConfigError, LinkConfig,
};
use vssea_core::link::protocol::{
    self, Calibration, CommandFlags, CommandFrame, DeviceStatus, FrameError, Message, MsgType,
    Payload, SensorDecoder, SensorFrame, MAX_FRAME_LEN,
};
use vssea_core::link::udp::{
    Emulator, EmulatorOptions, FaultCounts, LinkFaults, LinkStats, UdpHardware, WatchdogTrip,
};
use vssea_core::map::TorqueMap as CoreMap;
use vssea_core::plant::hardware::{Backend, BackendError, Reading};
use vssea_core::plant::sensors::SensorOptions;
use vssea_core::realtime::runner::{
    self, Pacing, RunLog, RunOptions, StopReason, TickRow, TimingReport, RUN_CHANNELS,
    RUN_CHANNEL_COUNT,
};
use vssea_core::realtime::safety::{SafetyLimits, FAULTS};
use vssea_core::realtime::sched::{self, RealtimeStatus};
use vssea_core::sim::spec::ScenarioSpec;
use vssea_core::ActuatorConfig as CoreConfig;

create_exception!(
    _core,
    ProtocolError,
    VsseaError,
    "A wire frame could not be encoded or decoded (the message names the field and the reason)."
);

impl From<FrameError> for Error {
    fn from(e: FrameError) -> Self {
        Error(ProtocolError::new_err(e.to_string()))
    }
}

fn perr(msg: String) -> Error {
    Error(ProtocolError::new_err(msg))
}

/// The wire name of a message type, as in the frame dicts.
fn type_name(kind: MsgType) -> &'static str {
    match kind {
        MsgType::Sensors => "sensors",
        MsgType::Command => "command",
        MsgType::ResetWatchdog => "watchdog_reset",
    }
}

/// Required key `key` of `d`, extracted as `T`; errors name the key and the expected form.
fn field<'py, T: FromPyObjectOwned<'py>>(d: &Bound<'py, PyDict>, key: &str, what: &str) -> R<T> {
    let v = d
        .get_item(key)
        .map_err(Error)?
        .ok_or_else(|| perr(format!("frame field {key:?} is missing ({what})")))?;
    v.extract::<T>().map_err(|_| {
        perr(format!(
            "frame field {key:?} = {}: expected {what}",
            v.repr().map_or_else(|_| "?".into(), |r| r.to_string())
        ))
    })
}

/// Optional key with a default.
fn field_or<'py, T: FromPyObjectOwned<'py>>(
    d: &Bound<'py, PyDict>,
    key: &str,
    what: &str,
    default: T,
) -> R<T> {
    if d.contains(key).map_err(Error)? {
        field(d, key, what)
    } else {
        Ok(default)
    }
}

/// Currents given as Python floats -> f32, refusing values f32 cannot hold (no silent inf).
fn currents(d: &Bound<'_, PyDict>, kind: &str) -> R<[f32; 2]> {
    let c: [f64; 2] = field(d, "currents", "two floats, A")?;
    let mut out = [0f32; 2];
    for (k, v) in c.iter().enumerate() {
        let f = *v as f32;
        if v.is_finite() && !f.is_finite() {
            // Would become inf in f32; name the value given, not the rounded one.
            let b = protocol::CURRENT_BOUND;
            return Err(perr(format!(
                "{kind}.current_m{} = {v:?} is outside the allowed range [-{b}, {b}]",
                k + 1
            )));
        }
        out[k] = f;
    }
    Ok(out)
}

fn message_from_dict(d: &Bound<'_, PyDict>) -> R<Message> {
    let kind: String = field(
        d,
        "type",
        "one of \"sensors\", \"command\", \"watchdog_reset\"",
    )?;
    let seq: u32 = field(d, "seq", "an int in [0, 2^32 - 1]")?;
    let timestamp_us: u64 = field_or(d, "timestamp_us", "an int in [0, 2^64 - 1], µs", 0)?;
    let payload = match kind.as_str() {
        "sensors" => Payload::Sensors(SensorFrame {
            counts: field(d, "counts", "three ints (motor 1, link, motor 2), i64")?,
            currents: currents(d, "sensors")?,
            command_seq: field_or(d, "command_seq", "an int in [0, 2^32 - 1]", 0)?,
            status: DeviceStatus(field_or(d, "status", "an int in [0, 65535]", 0)?),
        }),
        "command" => Payload::Command(CommandFrame {
            currents: currents(d, "command")?,
            flags: CommandFlags(field_or(d, "flags", "an int in [0, 65535]", 0)?),
        }),
        "watchdog_reset" => Payload::ResetWatchdog,
        other => {
            return Err(perr(format!(
                "frame field \"type\" = {other:?}: expected one of \"sensors\", \"command\", \"watchdog_reset\""
            )))
        }
    };
    Ok(Message {
        seq,
        timestamp_us,
        payload,
    })
}

fn message_to_dict<'py>(py: Python<'py>, m: &Message) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("type", type_name(m.payload.kind()))?;
    d.set_item("seq", m.seq)?;
    d.set_item("timestamp_us", m.timestamp_us)?;
    match &m.payload {
        Payload::Sensors(s) => {
            d.set_item("counts", s.counts.to_vec())?;
            d.set_item("currents", s.currents.map(f64::from).to_vec())?;
            d.set_item("command_seq", s.command_seq)?;
            d.set_item("status", s.status.0)?;
        }
        Payload::Command(c) => {
            d.set_item("currents", c.currents.map(f64::from).to_vec())?;
            d.set_item("flags", c.flags.0)?;
        }
        Payload::ResetWatchdog => {}
    }
    Ok(d)
}

/// Encode one frame (a dict, see the module docs) to its wire bytes. Raises `ProtocolError`
/// for a missing or ill-typed field, a non-finite or out-of-range current or reserved bits.
#[pyfunction]
fn encode_frame<'py>(py: Python<'py>, frame: &Bound<'py, PyAny>) -> R<Bound<'py, PyBytes>> {
    let d = frame.cast::<PyDict>().map_err(|_| {
        Error(PyTypeError::new_err(format!(
            "a frame is a dict, got {}",
            frame
                .get_type()
                .name()
                .map_or_else(|_| "?".into(), |n| n.to_string())
        )))
    })?;
    let m = message_from_dict(d)?;
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = protocol::encode(&m, &mut buf)?;
    Ok(PyBytes::new(py, &buf[..n]))
}

/// Decode one datagram (exactly one frame) to a dict. Raises `ProtocolError` with the core's
/// reason (bad magic, version, truncated, trailing bytes, bad CRC, unknown type, values).
#[pyfunction]
fn decode_frame<'py>(py: Python<'py>, data: &[u8]) -> R<Bound<'py, PyDict>> {
    let m = protocol::decode(data)?;
    message_to_dict(py, &m).map_err(Error)
}

// ---------------------------------------------------------------------------------------------
// Device emulator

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
}

fn fault_counts<'py>(py: Python<'py>, c: &FaultCounts) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("frames", c.frames)?;
    d.set_item("lost", c.lost)?;
    d.set_item("corrupted", c.corrupted)?;
    d.set_item("duplicated", c.duplicated)?;
    d.set_item("reordered", c.reordered)?;
    d.set_item("delayed", c.delayed)?;
    Ok(d)
}

/// Link faults from a dict `{loss, corrupt_crc, duplicate, reorder (probabilities per frame),
/// delay (s), seed}`; missing keys are zero.
fn link_faults(name: &str, d: Option<&Bound<'_, PyDict>>) -> R<LinkFaults> {
    let mut f = LinkFaults::default();
    let Some(d) = d else { return Ok(f) };
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(Error)?;
        let bad = |what: &str| {
            Error(crate::sim::ScenarioError::new_err(format!(
                "{name}.{key}: expected {what}"
            )))
        };
        match key.as_str() {
            "loss" => f.loss = v.extract().map_err(|_| bad("a probability"))?,
            "corrupt_crc" => f.corrupt_crc = v.extract().map_err(|_| bad("a probability"))?,
            "duplicate" => f.duplicate = v.extract().map_err(|_| bad("a probability"))?,
            "reorder" => f.reorder = v.extract().map_err(|_| bad("a probability"))?,
            "delay" => {
                let s: f64 = v.extract().map_err(|_| bad("a delay in s"))?;
                if !(s.is_finite() && (0.0..=10.0).contains(&s)) {
                    return Err(SetupError::OutOfRange {
                        name: "link_faults.delay",
                        value: s,
                        min: 0.0,
                        max: 10.0,
                    }
                    .into());
                }
                f.delay = Duration::from_secs_f64(s);
            }
            "seed" => f.seed = v.extract().map_err(|_| bad("an int >= 0"))?,
            _ => {
                return Err(Error(crate::sim::ScenarioError::new_err(format!(
                "{name}.{key}: unknown; one of loss, corrupt_crc, duplicate, reorder, delay, seed"
            ))))
            }
        }
    }
    f.validate()
        .map_err(|e| Error(crate::sim::ScenarioError::new_err(format!("{name}: {e}"))))?;
    Ok(f)
}

fn stats_dict<'py>(py: Python<'py>, s: &LinkStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("sent", s.sent)?;
    d.set_item("received", s.received)?;
    d.set_item("bad_crc", s.bad_crc)?;
    d.set_item("rejected", s.rejected)?;
    d.set_item("dropped", s.dropped)?;
    d.set_item("missed", s.missed)?;
    d.set_item("send_errors", s.send_errors)?;
    d.set_item("superseded", s.superseded)?;
    d.set_item("phase_earlier", s.phase_earlier)?;
    d.set_item("phase_later", s.phase_later)?;
    Ok(d)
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
        let hw = runner::simulated_backend(&cfg, view, &sc)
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
    })
}

/// A device emulator running in its own thread (the GIL is not held while it runs): the
/// simulated actuator of a scenario spec (its plant options, spring, sensors, load, wall,
/// initial state) behind the wire protocol on UDP, in real time on absolute deadlines of
/// the spec's `dt`, with the device watchdog.
#[pyclass(module = "vssea._core", name = "EmulatorHandle")]
struct EmulatorHandle {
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
    /// privilege, reported in `result()["realtime"]`).
    #[new]
    #[pyo3(signature = (config, map, spec, address, watchdog_us, command_window_us, seconds=None, sensor_faults=None, command_faults=None, encoder_offset=None, hold_until_enabled=false, realtime_priority=None))]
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
    ) -> R<Self> {
        let realtime_priority =
            realtime_priority_arg("emulator.realtime_priority", realtime_priority)?;
        let encoder_offset = encoder_offset.unwrap_or([0; 3]);
        let parsed: ScenarioSpec = serde_json::from_str(spec).map_err(|e| {
            Error(crate::sim::ScenarioError::new_err(format!(
                "invalid emulator world spec: {e}"
            )))
        })?;
        let cfg = config.0;
        let map = map.map(|m| m.0.clone());
        if map.as_ref().is_some_and(|m| *m.config() != cfg) {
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
            sensor_faults: link_faults("sensor_faults", sensor_faults)?,
            command_faults: link_faults("command_faults", command_faults)?,
            hold_until_enabled,
            realtime_priority,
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
    /// "stats": {sent, received, bad_crc, rejected,
    /// dropped, missed, send_errors, superseded}, "watchdog_tripped", "watchdog_trip": None or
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
        d.set_item("stats", stats_dict(py, &e.stats)?)?;
        d.set_item("watchdog_tripped", e.watchdog_tripped)?;
        d.set_item("applied", e.applied.to_vec())?;
        d.set_item("error", e.error)?;
        d.set_item("period", e.period)?;
        d.set_item("world_ticks", e.world_ticks)?;
        d.set_item("held_periods", e.held_periods)?;
        d.set_item("sessions", e.sessions)?;
        d.set_item("realtime", e.realtime.name())?;
        d.set_item("realtime_reason", e.realtime.to_string())?;
        d.set_item("injected_sensors", fault_counts(py, &e.injected.0)?)?;
        d.set_item("injected_commands", fault_counts(py, &e.injected.1)?)?;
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

// ---------------------------------------------------------------------------------------------
// Real-time runner

/// Codes of [`BackendError::Driver`] for a Python driver: which call failed.
const DRIVER_PREPARE: i32 = 1;
const DRIVER_READ: i32 = 2;
const DRIVER_WRITE: i32 = 3;
const DRIVER_BAD_STATUS: i32 = 4;

/// A user's Python driver as a [`Backend`]: `read(counts, currents)` fills preallocated numpy
/// buffers (int64[3] raw counts motor 1 / link / motor 2, float64[2] measured wire A) and
/// returns the device status bits (or None: the drivers follow the enable flag);
/// `write(currents, enable)` takes a preallocated float64[2] of set-points (wire A). Optional
/// `prepare()` and `safe_stop()`. The GIL is taken for each call only. An exception ends the
/// run through a backend error (the runner's safe stop follows) and is kept for Python.
struct PyDriver {
    obj: Py<PyAny>,
    decoder: SensorDecoder,
    counts: Py<PyArray1<i64>>,
    currents: Py<PyArray1<f64>>,
    out: Py<PyArray1<f64>>,
    enabled: bool,
    /// The first exception the driver raised, with the call it came from.
    error: Option<(&'static str, PyErr)>,
}

impl PyDriver {
    fn fail(&mut self, call: &'static str, e: PyErr, code: i32) -> BackendError {
        if self.error.is_none() {
            self.error = Some((call, e));
        }
        BackendError::Driver { code }
    }

    fn send(&mut self, py: Python<'_>, c: [f64; 2], enable: bool) -> PyResult<()> {
        let out = self.out.bind(py);
        {
            let mut rw = out.try_readwrite()?;
            rw.as_slice_mut()?.copy_from_slice(&c);
        }
        self.obj
            .bind(py)
            .call_method1(intern!(py, "write"), (out, enable))?;
        Ok(())
    }
}

/// Counts, wire currents and status bits of one driver read.
type RawSample = ([i64; 3], [f64; 2], Option<u16>);

impl Backend for PyDriver {
    fn prepare(&mut self) -> Result<(), BackendError> {
        Python::attach(|py| {
            let obj = self.obj.bind(py);
            match obj.hasattr(intern!(py, "prepare")) {
                Ok(true) => obj.call_method0(intern!(py, "prepare")).map(|_| ()),
                Ok(false) => Ok(()),
                Err(e) => Err(e),
            }
        })
        .map_err(|e| self.fail("prepare", e, DRIVER_PREPARE))
    }

    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
        let got = Python::attach(|py| -> Result<RawSample, (i32, PyErr)> {
            let (counts, currents) = (self.counts.bind(py), self.currents.bind(py));
            let status = self
                .obj
                .bind(py)
                .call_method1(intern!(py, "read"), (counts, currents))
                .map_err(|e| (DRIVER_READ, e))?;
            let status = if status.is_none() {
                None
            } else {
                Some(status.extract::<u16>().map_err(|_| {
                    (
                        DRIVER_BAD_STATUS,
                        PyTypeError::new_err(format!(
                            "driver.read returned {}: expected the device status bits (an int in [0, 65535]) or None",
                            status.repr().map_or_else(|_| "?".into(), |r| r.to_string())
                        )),
                    )
                })?)
            };
            let c = counts.try_readonly().map_err(|e| (DRIVER_READ, e.into()))?;
            let i = currents
                .try_readonly()
                .map_err(|e| (DRIVER_READ, e.into()))?;
            let c: [i64; 3] = c
                .as_slice()
                .map_err(|e| (DRIVER_READ, e.into()))?
                .try_into()
                .map_err(|_| {
                    (
                        DRIVER_READ,
                        PyTypeError::new_err("driver.read: the counts buffer must stay 3 long"),
                    )
                })?;
            let i: [f64; 2] = i
                .as_slice()
                .map_err(|e| (DRIVER_READ, e.into()))?
                .try_into()
                .map_err(|_| {
                    (
                        DRIVER_READ,
                        PyTypeError::new_err("driver.read: the currents buffer must stay 2 long"),
                    )
                })?;
            Ok((c, i, status))
        });
        let (counts, currents, status) = match got {
            Ok(v) => v,
            Err((code, e)) => return Err(self.fail("read", e, code)),
        };
        let frame = SensorFrame {
            counts,
            // As on the wire: the measured currents at f32 precision.
            currents: [currents[0] as f32, currents[1] as f32],
            ..SensorFrame::default()
        };
        let status = status.map_or_else(
            || DeviceStatus::NONE.with(DeviceStatus::ENABLED, self.enabled),
            DeviceStatus,
        );
        Ok(Reading {
            sensors: self.decoder.sample(tick, &frame),
            status,
            fresh: true,
        })
    }

    fn apply(&mut self, commands: &Commands, enable: bool) -> Result<(), BackendError> {
        let c = if enable {
            // Wire A at full precision: a Python driver is not limited to the frame's f32.
            let scale = self.decoder.calibration().current_scale;
            [commands.i_m1 / scale[0], commands.i_m2 / scale[1]]
        } else {
            [0.0; 2]
        };
        self.enabled = enable;
        Python::attach(|py| self.send(py, c, enable))
            .map_err(|e| self.fail("write", e, DRIVER_WRITE))
    }

    fn safe_stop(&mut self) {
        self.enabled = false;
        let r = Python::attach(|py| {
            let obj = self.obj.bind(py);
            if obj.hasattr(intern!(py, "safe_stop"))? {
                obj.call_method0(intern!(py, "safe_stop")).map(|_| ())
            } else {
                self.send(py, [0.0; 2], false)
            }
        });
        if let Err(e) = r {
            let _ = self.fail("safe_stop", e, DRIVER_WRITE);
        }
    }
}

/// The backends a run can drive.
#[allow(clippy::large_enum_variant)] // one per run, on the stack
enum Which<'a> {
    Sim(vssea_core::plant::hardware::SimulatedHardware<'a>),
    Driver(PyDriver),
    Udp(UdpHardware),
}

impl Which<'_> {
    fn backend(&mut self) -> &mut dyn Backend {
        match self {
            Which::Sim(b) => b,
            Which::Driver(b) => b,
            Which::Udp(b) => b,
        }
    }
}

/// A stop request another thread can raise (`set()`); the runner checks it once per tick.
#[pyclass(module = "vssea._core", name = "StopFlag", frozen)]
struct StopFlag(Arc<AtomicBool>);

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

fn json_err(what: &str, e: serde_json::Error) -> Error {
    Error(crate::sim::ScenarioError::new_err(format!(
        "invalid {what}: {e}"
    )))
}

/// The default safety limits of `config` at control period `dt` (s), as JSON (`limits.*`
/// fields: rad, rad/s, A, m, counts per tick, readings).
#[pyfunction]
fn default_limits(config: &ActuatorConfig, dt: f64) -> R<String> {
    let l = SafetyLimits::from_config(&config.0, dt)?;
    serde_json::to_string(&l).map_err(|e| json_err("limits", e))
}

/// The nominal calibration of `config` (encoder scales, gear ratio, no zero offsets, unit
/// current scale), as JSON.
#[pyfunction]
fn default_calibration(config: &ActuatorConfig) -> R<String> {
    let c = Calibration::from_config(&config.0)?;
    serde_json::to_string(&c).map_err(|e| json_err("calibration", e))
}

fn percentiles<'py>(py: Python<'py>, p: &runner::Percentiles) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("count", p.count)?;
    d.set_item("p50", p.p50)?;
    d.set_item("p99", p.p99)?;
    d.set_item("p99.9", p.p999)?;
    d.set_item("max", p.max)?;
    Ok(d)
}

/// A SCHED_FIFO priority from Python: `None`, or an integer in
/// [`sched::PRIORITY_RANGE`]; anything else (also an integer too large for i64) is a named
/// range error, never an overflow.
fn realtime_priority_arg(name: &'static str, p: Option<&Bound<'_, PyAny>>) -> R<Option<u8>> {
    let (lo, hi) = sched::PRIORITY_RANGE;
    let Some(p) = p else { return Ok(None) };
    match p.extract::<i64>() {
        Ok(v) if (i64::from(lo)..=i64::from(hi)).contains(&v) => Ok(Some(v as u8)),
        other => Err(SetupError::OutOfRange {
            name,
            value: other
                .ok()
                .map(|v| v as f64)
                .or_else(|| p.extract::<f64>().ok())
                .unwrap_or(f64::NAN),
            min: f64::from(lo),
            max: f64::from(hi),
        }
        .into()),
    }
}

fn summary_dict<'py>(py: Python<'py>, log: &RunLog) -> PyResult<Bound<'py, PyDict>> {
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
    let backend_error = match s.stop {
        StopReason::Backend(e) => Some(e.to_string()),
        _ => None,
    };
    d.set_item("backend_error", backend_error)?;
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
    Ok(d)
}

/// What [`run_device`] returns: the log, the summary and the exception that ended the run.
type RunOutput<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>, Option<PyErr>);

/// Run the controller and references of scenario `spec` (JSON) for its duration against
/// `backend`: `"sim"` (the simulated actuator of the spec, in process, virtual time), a
/// Python driver object (see the module docs of `vssea.device`) or `(address, timeout)`: the
/// UDP device at `address`, read timeout `timeout` s (a fresh host socket per run; the
/// summary gets the host's `link` counters). `calibration` (JSON of
/// `protocol::Calibration`, default the nominal one) decodes the driver's and the device's
/// counts. The loop runs in its own
/// thread with the GIL released; this thread wakes every `interval` s to deliver telemetry
/// (`observer(block)`, `block` a `(len(RUN_CHANNELS), rows)` float64 array of the rows
/// since the last call) and to check for Ctrl-C. Ctrl-C or an exception in `observer` stops
/// the run (safe stop: zero current, drivers disabled) and is returned, not raised, so the
/// log is never lost.
///
/// Returns `(log, summary, error)`: `log` the `(len(RUN_CHANNELS), ticks)` float64 array (rows
/// past `summary["rows"]` are NaN), `summary` a dict (counts, stop reason, fault, timing),
/// `error` the exception that stopped the run (KeyboardInterrupt, observer, driver) or None.
#[pyfunction]
#[pyo3(signature = (config, map, spec, backend, calibration=None, real_time=true, spin_us=100.0, limits=None, max_consecutive_overruns=10, observer=None, interval=0.05, stop=None, realtime_priority=None))]
#[allow(clippy::too_many_arguments)]
fn run_device<'py>(
    py: Python<'py>,
    config: PyRef<'py, ActuatorConfig>,
    map: Option<PyRef<'py, TorqueMap>>,
    spec: &str,
    backend: &Bound<'py, PyAny>,
    calibration: Option<&str>,
    real_time: bool,
    spin_us: f64,
    limits: Option<&str>,
    max_consecutive_overruns: u32,
    observer: Option<Py<PyAny>>,
    interval: f64,
    stop: Option<PyRef<'py, StopFlag>>,
    realtime_priority: Option<&Bound<'py, PyAny>>,
) -> R<RunOutput<'py>> {
    let realtime_priority = realtime_priority_arg("run.realtime_priority", realtime_priority)?;
    let parsed: ScenarioSpec = serde_json::from_str(spec).map_err(|e| json_err("scenario", e))?;
    let cfg = config.0;
    let core_map = map.as_deref().map(|m| &m.0);
    if core_map.is_some_and(|m| *m.config() != cfg) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    let sc = parsed.scenario(&cfg)?;
    let limits = match limits {
        Some(text) => {
            let l: SafetyLimits =
                serde_json::from_str(text).map_err(|e| json_err("safety limits", e))?;
            l.validate()?;
            Some(l)
        }
        None => None,
    };
    if !(spin_us.is_finite() && spin_us >= 0.0) {
        return Err(SetupError::OutOfRange {
            name: "run.spin",
            value: spin_us * 1e-6,
            min: 0.0,
            max: sc.dt,
        }
        .into());
    }
    let opts = RunOptions {
        pacing: if real_time {
            Pacing::RealTime
        } else {
            Pacing::FreeRun
        },
        spin: Duration::from_secs_f64(spin_us * 1e-6),
        limits,
        max_consecutive_overruns,
        realtime_priority,
        ..RunOptions::default()
    };
    let cal = match calibration {
        Some(text) => {
            let c: Calibration =
                serde_json::from_str(text).map_err(|e| json_err("calibration", e))?;
            c.validate()?;
            c
        }
        None => Calibration::from_config(&cfg)?,
    };
    let cutoff = parsed
        .sensors
        .and_then(|s| s.velocity_cutoff)
        .unwrap_or(sc.sensors.velocity_cutoff);
    let udp: Option<(String, f64)> = backend.extract().ok();
    let mut which = if let Some((address, timeout)) = udp {
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= 10.0) {
            return Err(SetupError::OutOfRange {
                name: "link.timeout",
                value: timeout,
                min: 0.0,
                max: 10.0,
            }
            .into());
        }
        let decoder = SensorDecoder::new(&cfg, &cal, cutoff, sc.dt)?;
        let mut hw = py
            .detach(|| {
                UdpHardware::connect(address.as_str(), decoder, Duration::from_secs_f64(timeout))
            })
            .map_err(|e| Error(PyOSError::new_err(format!("{address}: {e}"))))?;
        // The device runs at the spec's period: prepare() takes the device's phase from frame
        // arrivals spaced by it (default 1 ms).
        hw.set_period(Duration::from_secs_f64(sc.dt));
        Which::Udp(hw)
    } else if backend.extract::<&str>().is_ok_and(|b| b == "sim") {
        if parsed.needs_map() && core_map.is_none() {
            return Err(SetupError::MissingMap.into());
        }
        Which::Sim(runner::simulated_backend(
            &cfg,
            core_map.map(|m| m.view()),
            &sc,
        )?)
    } else {
        for method in ["read", "write"] {
            if !backend.hasattr(method).map_err(Error)? {
                return Err(Error(PyTypeError::new_err(format!(
                    "backend must be \"sim\" or a driver with read(counts, currents) and write(currents, enable); {} has no {method}()",
                    backend.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string())
                ))));
            }
        }
        Which::Driver(PyDriver {
            obj: backend.clone().unbind(),
            decoder: SensorDecoder::new(&cfg, &cal, cutoff, sc.dt)?,
            counts: PyArray1::<i64>::zeros(py, 3, false).unbind(),
            currents: PyArray1::<f64>::zeros(py, 2, false).unbind(),
            out: PyArray1::<f64>::zeros(py, 2, false).unbind(),
            enabled: false,
            error: None,
        })
    };
    let interval = Duration::from_secs_f64(interval.clamp(1e-3, 10.0));
    let stop: Arc<AtomicBool> =
        stop.map_or_else(|| Arc::new(AtomicBool::new(false)), |f| f.0.clone());
    let stop = &*stop;
    let observer_failed = AtomicBool::new(false);
    let want_rows = observer.is_some();
    let queue: Mutex<Vec<[f64; RUN_CHANNEL_COUNT]>> = Mutex::new(Vec::new());
    let mut pending: Option<PyErr> = None;

    let deliver = |py: Python<'_>, rows: Vec<[f64; RUN_CHANNEL_COUNT]>| -> PyResult<()> {
        let Some(cb) = observer.as_ref() else {
            return Ok(());
        };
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

    let outcome = py.detach(|| {
        std::thread::scope(|s| {
            let worker = std::thread::Builder::new()
                .name("vssea-runner".into())
                .spawn_scoped(s, || {
                    let mut obs = |row: &TickRow| {
                        if want_rows {
                            if let Ok(mut q) = queue.lock() {
                                q.push(row.values());
                            }
                        }
                        !observer_failed.load(Ordering::Relaxed)
                    };
                    runner::run(&cfg, &sc, which.backend(), &opts, stop, &mut obs)
                });
            let worker = match worker {
                Ok(w) => w,
                Err(e) => return Err(PyOSError::new_err(e.to_string())),
            };
            loop {
                let done = worker.is_finished();
                Python::attach(|py| {
                    if pending.is_none() {
                        if let Err(e) = py.check_signals() {
                            pending = Some(e);
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                    let rows = queue
                        .lock()
                        .map(|mut q| std::mem::take(&mut *q))
                        .unwrap_or_default();
                    if !observer_failed.load(Ordering::Relaxed) {
                        if let Err(e) = deliver(py, rows) {
                            observer_failed.store(true, Ordering::Relaxed);
                            pending.get_or_insert(e);
                        }
                    }
                });
                if done {
                    break;
                }
                std::thread::sleep(interval);
            }
            worker.join().map_err(|_| {
                PyRuntimeError::new_err(
                    "the runner thread panicked (the backend was stopped safely)",
                )
            })
        })
    });
    let log = outcome.map_err(Error)??;
    let summary = summary_dict(py, &log).map_err(Error)?;
    match &mut which {
        Which::Driver(d) => {
            if let Some((call, e)) = d.error.take() {
                summary.set_item("driver_call", call).map_err(Error)?;
                pending.get_or_insert(e);
            }
        }
        Which::Udp(hw) => {
            let link = stats_dict(py, &hw.stats()).map_err(Error)?;
            link.set_item("device_status", hw.device_status().0)
                .map_err(Error)?;
            summary.set_item("link", link).map_err(Error)?;
        }
        Which::Sim(_) => {}
    }
    let out = PyArray1::from_vec(py, log.data)
        .reshape([RUN_CHANNEL_COUNT, log.capacity])
        .map_err(Error)?;
    Ok((out, summary, pending))
}

/// The simulated actuator of a scenario as a *driver-shaped* Python object (`read(counts,
/// currents)`, `write(currents, enable)`): what a user's driver looks like, backed by the
/// core's simulation, for testing and timing the Python-driver path. `read` samples the
/// encoders (raw counts) and the measured currents (A); `write` applies the set-points over
/// one control period (zero when `enable` is false) and advances the plant one tick.
///
/// The world (the scenario's sample vectors and, for the map spring, a copy of the map) is
/// kept for the life of the process, so that the plant can borrow it from a Python object:
/// a helper for tests and benchmarks, not for building thousands of instances.
#[pyclass(module = "vssea._core", name = "SimulatedActuator")]
struct SimulatedActuator {
    hw: vssea_core::plant::hardware::SimulatedHardware<'static>,
    ticks: u64,
}

#[pymethods]
impl SimulatedActuator {
    #[new]
    #[pyo3(signature = (config, map, spec))]
    fn new(config: &ActuatorConfig, map: Option<PyRef<'_, TorqueMap>>, spec: &str) -> R<Self> {
        let parsed: ScenarioSpec =
            serde_json::from_str(spec).map_err(|e| json_err("scenario", e))?;
        let cfg = config.0;
        if map.as_ref().is_some_and(|m| *m.0.config() != cfg) {
            return Err(SetupError::MapConfigMismatch.into());
        }
        if parsed.needs_map() && map.is_none() {
            return Err(SetupError::MissingMap.into());
        }
        let spec: &'static ScenarioSpec = Box::leak(Box::new(parsed));
        let map: Option<&'static CoreMap> = if spec.needs_map() {
            map.map(|m| &*Box::leak(Box::new(m.0.clone())))
        } else {
            None
        };
        let sc = spec.scenario(&cfg)?;
        let hw = runner::simulated_backend(&cfg, map.map(|m| m.view()), &sc)?;
        Ok(SimulatedActuator { hw, ticks: 0 })
    }

    /// Sample: raw counts into `counts` (int64[3]), measured currents (A) into `currents`
    /// (float64[2]); returns None (no device status: the drivers follow the enable flag).
    fn read(
        &mut self,
        counts: &Bound<'_, PyArray1<i64>>,
        currents: &Bound<'_, PyArray1<f64>>,
    ) -> PyResult<()> {
        let s = vssea_core::plant::hardware::Hardware::read(&mut self.hw);
        counts
            .try_readwrite()?
            .as_slice_mut()?
            .copy_from_slice(&s.counts);
        currents
            .try_readwrite()?
            .as_slice_mut()?
            .copy_from_slice(&[s.i_m1, s.i_m2]);
        Ok(())
    }

    /// Apply `currents` (float64[2], A) over one period, or zero current if not `enable`.
    fn write(&mut self, currents: PyReadonlyArray1<'_, f64>, enable: bool) -> PyResult<()> {
        let c = currents.as_slice()?;
        let cmd = if enable && c.len() == 2 {
            Commands {
                i_m1: c[0],
                i_m2: c[1],
            }
        } else {
            Commands::default()
        };
        vssea_core::plant::hardware::Hardware::write(&mut self.hw, &cmd);
        self.ticks += 1;
        Ok(())
    }

    /// Plant ticks run (writes).
    #[getter]
    fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Plant state: `{q_m1, w_m1, q_l, w_l, q_m2, w_m2}` (rad, rad/s).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.hw.plant().state();
        let d = PyDict::new(py);
        for (k, v) in [
            ("q_m1", s.q_m1),
            ("w_m1", s.w_m1),
            ("q_l", s.q_l),
            ("w_l", s.w_l),
            ("q_m2", s.q_m2),
            ("w_m2", s.w_m2),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }
}

// ---------------------------------------------------------------------------------------------
// Guided calibration (`vssea_core::control::calibrate`)

create_exception!(
    _core,
    CalibrationError,
    VsseaError,
    "The guided calibration failed. The message is the core's plain-words reason; `.name` is its \
stable name (`no_motion`, `wrong_direction`, `travel_too_long`, `not_at_rest`, `not_enabled`, \
`watchdog_tripped`, `device_fault`, `no_readings`, `timeout`, `backend`, `stopped`)."
);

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

/// A core calibration failure as a Python exception: set-up errors (a field out of range)
/// as the usual `ScenarioError` / `ConfigError` naming the field; every other failure as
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

/// The default homing settings (`calibrate::HomingOptions::default()`), as JSON (`homing.*`:
/// A, rad/s, s, m).
#[pyfunction]
fn default_homing() -> R<String> {
    serde_json::to_string(&HomingOptions::default()).map_err(|e| json_err("homing", e))
}

/// Run the core's guided calibration (`vssea_core::control::calibrate::calibrate`: preconditions, gear
/// and link zero, roller homing against the end stop, motor-2 zero) against `backend`:
/// `"sim"` (the simulated actuator of the scenario spec `world`, JSON, in process; `map` for
/// the map spring; `encoder_offset` adds power-up offsets to its raw counts), a Python driver,
/// or `(address, timeout)`: the UDP device at `address` with read timeout `timeout` s.
/// `calibration` (JSON of `protocol::Calibration`, default nominal) gives the scales; its zero
/// offsets are replaced. `homing` is the JSON of `HomingOptions` (default the core's). `dt` is
/// the control period, s; `real_time` paces it on absolute deadlines (a UDP device always).
///
/// The procedure runs in its own thread with the GIL released; this thread wakes every
/// `interval` s for Ctrl-C (which stops it safely and is raised). The backend is stopped safely
/// on every exit. Returns `(calibration JSON, report dict)`; raises `CalibrationError` with the
/// core's reason, or `ScenarioError` for a field out of range.
#[pyfunction]
#[pyo3(signature = (config, backend, calibration=None, homing=None, dt=1e-3, real_time=true, world=None, map=None, encoder_offset=None, stop=None, interval=0.05))]
#[allow(clippy::too_many_arguments)]
fn calibrate_device<'py>(
    py: Python<'py>,
    config: PyRef<'py, ActuatorConfig>,
    backend: &Bound<'py, PyAny>,
    calibration: Option<&str>,
    homing: Option<&str>,
    dt: f64,
    real_time: bool,
    world: Option<&str>,
    map: Option<PyRef<'py, TorqueMap>>,
    encoder_offset: Option<[i64; 3]>,
    stop: Option<PyRef<'py, StopFlag>>,
    interval: f64,
) -> R<(String, Bound<'py, PyDict>)> {
    let cfg = config.0;
    let cal = match calibration {
        Some(text) => {
            let c: Calibration =
                serde_json::from_str(text).map_err(|e| json_err("calibration", e))?;
            c.validate()?;
            c
        }
        None => Calibration::from_config(&cfg)?,
    };
    let opts = match homing {
        Some(text) => {
            let h: HomingOptions = serde_json::from_str(text).map_err(|e| json_err("homing", e))?;
            h.validate()?;
            h
        }
        None => HomingOptions::default(),
    };
    if !(dt.is_finite() && (1e-6..=1.0).contains(&dt)) {
        return Err(SetupError::OutOfRange {
            name: "calibration.dt",
            value: dt,
            min: 1e-6,
            max: 1.0,
        }
        .into());
    }
    let parsed: Option<ScenarioSpec> = match world {
        Some(text) => Some(serde_json::from_str(text).map_err(|e| json_err("world spec", e))?),
        None => None,
    };
    let core_map = map.as_deref().map(|m| &m.0);
    if core_map.is_some_and(|m| *m.config() != cfg) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    let sc = match &parsed {
        Some(p) => Some(p.scenario(&cfg)?),
        None => None,
    };
    let cutoff = parsed
        .as_ref()
        .and_then(|p| p.sensors)
        .and_then(|s| s.velocity_cutoff)
        .unwrap_or(SensorOptions::default().velocity_cutoff);
    let udp: Option<(String, f64)> = backend.extract().ok();
    let mut which = if let Some((address, timeout)) = udp {
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= 10.0) {
            return Err(SetupError::OutOfRange {
                name: "link.timeout",
                value: timeout,
                min: 0.0,
                max: 10.0,
            }
            .into());
        }
        let decoder = SensorDecoder::new(&cfg, &cal, cutoff, dt)?;
        let mut hw = py
            .detach(|| {
                UdpHardware::connect(address.as_str(), decoder, Duration::from_secs_f64(timeout))
            })
            .map_err(|e| Error(PyOSError::new_err(format!("{address}: {e}"))))?;
        // The device's period is the calibration's `dt` (see run_device).
        hw.set_period(Duration::from_secs_f64(dt));
        Which::Udp(hw)
    } else if backend.extract::<&str>().is_ok_and(|b| b == "sim") {
        let (Some(p), Some(sc)) = (&parsed, &sc) else {
            return Err(Error(crate::sim::ScenarioError::new_err(
                "calibrating the \"sim\" backend needs the world spec of the simulated actuator",
            )));
        };
        if p.needs_map() && core_map.is_none() {
            return Err(SetupError::MissingMap.into());
        }
        let hw = runner::simulated_backend(&cfg, core_map.map(|m| m.view()), sc)?;
        Which::Sim(hw.with_encoder_offset(encoder_offset.unwrap_or([0; 3])))
    } else {
        for method in ["read", "write"] {
            if !backend.hasattr(method).map_err(Error)? {
                return Err(Error(PyTypeError::new_err(format!(
                    "backend must be \"sim\" or a driver with read(counts, currents) and write(currents, enable); {} has no {method}()",
                    backend.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string())
                ))));
            }
        }
        Which::Driver(PyDriver {
            obj: backend.clone().unbind(),
            decoder: SensorDecoder::new(&cfg, &cal, cutoff, dt)?,
            counts: PyArray1::<i64>::zeros(py, 3, false).unbind(),
            currents: PyArray1::<f64>::zeros(py, 2, false).unbind(),
            out: PyArray1::<f64>::zeros(py, 2, false).unbind(),
            enabled: false,
            error: None,
        })
    };
    let real_time = real_time || matches!(which, Which::Udp(_));
    let interval = Duration::from_secs_f64(interval.clamp(1e-3, 10.0));
    let stop: Arc<AtomicBool> =
        stop.map_or_else(|| Arc::new(AtomicBool::new(false)), |f| f.0.clone());
    let stop = &*stop;
    let mut pending: Option<PyErr> = None;
    let outcome = py.detach(|| {
        std::thread::scope(|s| {
            let worker = std::thread::Builder::new()
                .name("vssea-calibrate".into())
                .spawn_scoped(s, || {
                    calibrate(which.backend(), &cfg, &cal, &opts, dt, real_time, stop)
                });
            let worker = match worker {
                Ok(w) => w,
                Err(e) => return Err(PyOSError::new_err(e.to_string())),
            };
            while !worker.is_finished() {
                if pending.is_none() {
                    Python::attach(|py| {
                        if let Err(e) = py.check_signals() {
                            pending = Some(e);
                            stop.store(true, Ordering::Relaxed);
                        }
                    });
                }
                std::thread::sleep(interval.min(Duration::from_millis(20)));
            }
            worker.join().map_err(|_| {
                PyRuntimeError::new_err(
                    "the calibration thread panicked (the backend was stopped safely)",
                )
            })
        })
    });
    let result = outcome.map_err(Error)?;
    let driver_error = match &mut which {
        Which::Driver(d) => d.error.take().map(|(_, e)| e),
        _ => None,
    };
    if let Some(e) = pending {
        // Ctrl-C: the backend is stopped; the interrupt itself is raised.
        return Err(Error(e));
    }
    match result {
        Ok((c, rep)) => {
            let text = serde_json::to_string(&c).map_err(|e| json_err("calibration", e))?;
            Ok((text, report_dict(py, &rep, dt).map_err(Error)?))
        }
        Err(e) => Err(calibration_error(py, e, driver_error)),
    }
}

// ---------------------------------------------------------------------------------------------
// Device configuration (`vssea_core::link::device::DeviceConfig`)

/// `value` (plain Python data) as JSON text; errors name the section.
fn json_text(value: &Bound<'_, PyAny>, section: &str) -> R<String> {
    let py = value.py();
    py.import(intern!(py, "json"))
        .and_then(|m| m.call_method1(intern!(py, "dumps"), (value,)))
        .and_then(|s| s.extract())
        .map_err(|e| {
            Error(DeviceConfigError::new_err(format!(
                "{section}: not plain data ({e})"
            )))
        })
}

/// A plain Python value (dict, list, number) as a serde type, via JSON; errors name the
/// section (`limits: unknown field `max_speed`, expected one of ...`).
macro_rules! from_py {
    ($value:expr, $section:expr) => {
        json_text($value, $section).and_then(|t| {
            serde_json::from_str(&t)
                .map_err(|e| Error(DeviceConfigError::new_err(format!("{}: {e}", $section))))
        })
    };
}

/// Serialized JSON as plain Python data (dicts, lists, floats, ints, strings).
fn to_py(py: Python<'_>, text: serde_json::Result<String>) -> R<Bound<'_, PyAny>> {
    let text = text.map_err(|e| json_err("device configuration", e))?;
    py.import(intern!(py, "json"))
        .and_then(|m| m.call_method1(intern!(py, "loads"), (text,)))
        .map_err(Error)
}

/// An optional section as plain Python data (None when the section is absent).
fn section_to_py<'py, T: serde::Serialize>(
    py: Python<'py>,
    section: &Option<T>,
) -> R<Option<Bound<'py, PyAny>>> {
    section
        .as_ref()
        .map(|c| to_py(py, serde_json::to_string(c)))
        .transpose()
}

/// An optional section from Python data (None or absent: no section); errors name `name`.
fn section_from_py<T: serde::de::DeserializeOwned>(
    value: Option<&Bound<'_, PyAny>>,
    name: &str,
) -> R<Option<T>> {
    value
        .filter(|v| !v.is_none())
        .map(|v| from_py!(v, name))
        .transpose()
}

/// A bench's device configuration (`vssea_core::link::device::DeviceConfig`): the actuator
/// (`actuator_file`, relative to the file's directory, or an inline `[actuator]`), `[link]`
/// (`address`, `period_us`, `read_timeout_us`, `watchdog_timeout_us`), and optional
/// `[calibration]`, `[limits]`, `[homing]` (absent: nominal calibration, limits from the
/// actuator, default homing). Unknown fields are rejected; errors name the field, or the line,
/// column and key of a TOML error. `to_toml` / `from_toml` round-trip exactly.
#[pyclass(module = "vssea._core", name = "DeviceConfig")]
#[derive(Clone)]
struct PyDeviceConfig {
    inner: CoreDeviceConfig,
    /// The file it was read from or last written to.
    path: Option<PathBuf>,
    /// Where `actuator_file` is looked up (the file's directory).
    base: PathBuf,
}

impl PyDeviceConfig {
    fn set_checked(&mut self, next: CoreDeviceConfig) -> R<()> {
        next.validate()?;
        self.inner = next;
        Ok(())
    }
}

#[pymethods]
impl PyDeviceConfig {
    /// A device configuration in code. `actuator`: an `ActuatorConfig` (inline) or
    /// `actuator_file` (a TOML path, relative to `base_dir`, default the working directory):
    /// exactly one. The link defaults are the paper bench's 1 ms period, a 0.8 ms read timeout
    /// and the 5 ms device watchdog. `calibration`, `limits`, `homing`: complete sections (dicts)
    /// or None for the defaults.
    #[new]
    #[pyo3(signature = (address, *, actuator=None, actuator_file=None, period_us=1000, read_timeout_us=800, watchdog_timeout_us=5000, calibration=None, limits=None, homing=None, base_dir=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        address: String,
        actuator: Option<PyRef<'_, ActuatorConfig>>,
        actuator_file: Option<String>,
        period_us: u64,
        read_timeout_us: u64,
        watchdog_timeout_us: u64,
        calibration: Option<&Bound<'_, PyAny>>,
        limits: Option<&Bound<'_, PyAny>>,
        homing: Option<&Bound<'_, PyAny>>,
        base_dir: Option<PathBuf>,
    ) -> R<Self> {
        let inner = CoreDeviceConfig {
            actuator_file,
            link: LinkConfig {
                address,
                period_us,
                read_timeout_us,
                watchdog_timeout_us,
            },
            actuator: actuator.map(|a| a.0),
            calibration: calibration
                .filter(|c| !c.is_none())
                .map(|c| from_py!(c, "calibration"))
                .transpose()?,
            limits: limits
                .filter(|c| !c.is_none())
                .map(|c| from_py!(c, "limits"))
                .transpose()?,
            homing: homing
                .filter(|c| !c.is_none())
                .map(|c| from_py!(c, "homing"))
                .transpose()?,
        };
        inner.validate()?;
        Ok(PyDeviceConfig {
            inner,
            path: None,
            base: base_dir.unwrap_or_else(|| PathBuf::from(".")),
        })
    }

    /// Read and check a device configuration file (`actuator_file` is read by `resolve()`).
    #[staticmethod]
    fn from_toml(path: PathBuf) -> R<Self> {
        let text = std::fs::read_to_string(&path).map_err(|error| CoreDeviceConfigError::Io {
            path: path.clone(),
            error,
        })?;
        let inner = CoreDeviceConfig::from_toml_str(&text)?;
        let base = path
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        Ok(PyDeviceConfig {
            inner,
            path: Some(path),
            base,
        })
    }

    /// Parse and check a TOML document; `actuator_file` is looked up under `base_dir`.
    #[staticmethod]
    #[pyo3(signature = (text, base_dir=None))]
    fn from_toml_string(text: &str, base_dir: Option<PathBuf>) -> R<Self> {
        Ok(PyDeviceConfig {
            inner: CoreDeviceConfig::from_toml_str(text)?,
            path: None,
            base: base_dir.unwrap_or_else(|| PathBuf::from(".")),
        })
    }

    /// The document as TOML (reads back equal with `from_toml_string`).
    fn to_toml_string(&self) -> String {
        self.inner.to_toml_string()
    }

    /// Write the document to `path` (default: the file it was read from); it becomes this
    /// configuration's file. An `actuator_file` stays as written (relative to the new file).
    #[pyo3(name = "to_toml", signature = (path=None))]
    fn write_toml(&mut self, path: Option<PathBuf>) -> R<PathBuf> {
        let Some(p) = path.or_else(|| self.path.clone()) else {
            return Err(Error(pyo3::exceptions::PyValueError::new_err(
                "this device configuration has no file yet: give to_toml(path)",
            )));
        };
        self.inner.save(&p)?;
        self.base = p
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        self.path = Some(p.clone());
        Ok(p)
    }

    /// The file this configuration was read from or last written to (None: in memory).
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }

    /// The directory `actuator_file` is relative to.
    #[getter]
    fn base_dir(&self) -> PathBuf {
        self.base.clone()
    }

    /// `actuator_file` as written (None: the actuator is inline).
    #[getter]
    fn actuator_file(&self) -> Option<String> {
        self.inner.actuator_file.clone()
    }

    /// The inline `[actuator]` (None: `actuator_file` is used).
    #[getter]
    fn actuator(&self) -> Option<ActuatorConfig> {
        self.inner.actuator.map(ActuatorConfig)
    }

    /// `[link]`: `{address, period_us, read_timeout_us, watchdog_timeout_us}`.
    #[getter]
    fn link<'py>(&self, py: Python<'py>) -> R<Bound<'py, PyAny>> {
        to_py(py, serde_json::to_string(&self.inner.link))
    }

    #[setter]
    fn set_link(&mut self, value: &Bound<'_, PyAny>) -> R<()> {
        let mut next = self.inner.clone();
        next.link = from_py!(value, "link")?;
        self.set_checked(next)
    }

    /// `[calibration]` (`rad_per_count`, `gear_ratio`, `zero_counts`, `current_scale`) or None
    /// (nominal). Assign a complete dict (as `Device.calibrate()` returns) or None.
    #[getter]
    fn calibration<'py>(&self, py: Python<'py>) -> R<Option<Bound<'py, PyAny>>> {
        section_to_py(py, &self.inner.calibration)
    }

    #[setter]
    fn set_calibration(&mut self, value: Option<&Bound<'_, PyAny>>) -> R<()> {
        let mut next = self.inner.clone();
        next.calibration = section_from_py(value, "calibration")?;
        self.set_checked(next)
    }

    /// `[limits]` (host safety limits, complete) or None (from the actuator).
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> R<Option<Bound<'py, PyAny>>> {
        section_to_py(py, &self.inner.limits)
    }

    #[setter]
    fn set_limits(&mut self, value: Option<&Bound<'_, PyAny>>) -> R<()> {
        let mut next = self.inner.clone();
        next.limits = section_from_py(value, "limits")?;
        self.set_checked(next)
    }

    /// `[homing]` (complete) or None (the defaults).
    #[getter]
    fn homing<'py>(&self, py: Python<'py>) -> R<Option<Bound<'py, PyAny>>> {
        section_to_py(py, &self.inner.homing)
    }

    #[setter]
    fn set_homing(&mut self, value: Option<&Bound<'_, PyAny>>) -> R<()> {
        let mut next = self.inner.clone();
        next.homing = section_from_py(value, "homing")?;
        self.set_checked(next)
    }

    /// Every default filled in and checked: `{"actuator": ActuatorConfig, "calibration",
    /// "calibrated" (whether the file has one), "limits", "homing", "link"}` (plain dicts).
    /// Reads `actuator_file`.
    fn resolve<'py>(&self, py: Python<'py>) -> R<Bound<'py, PyDict>> {
        let d = self.inner.resolve(&self.base)?;
        let out = PyDict::new(py);
        let set = |k: &str, v: Bound<'py, PyAny>| out.set_item(k, v).map_err(Error);
        set(
            "actuator",
            Bound::new(py, ActuatorConfig(d.actuator))
                .map_err(Error)?
                .into_any(),
        )?;
        set(
            "calibration",
            to_py(py, serde_json::to_string(&d.calibration))?,
        )?;
        out.set_item("calibrated", d.calibrated).map_err(Error)?;
        set("limits", to_py(py, serde_json::to_string(&d.limits))?)?;
        set("homing", to_py(py, serde_json::to_string(&d.homing))?)?;
        set("link", to_py(py, serde_json::to_string(&d.link))?)?;
        Ok(out)
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<PyDeviceConfig>()
            .is_ok_and(|o| o.borrow().inner == self.inner)
    }

    fn __repr__(&self) -> String {
        let actuator = match &self.inner.actuator_file {
            Some(f) => format!("actuator_file={f:?}"),
            None => "actuator=<inline>".into(),
        };
        let on = |b: bool| if b { "yes" } else { "default" };
        format!(
            "DeviceConfig(address={:?}, {actuator}, calibration={}, limits={}, homing={}, path={:?})",
            self.inner.link.address,
            on(self.inner.calibration.is_some()),
            on(self.inner.limits.is_some()),
            on(self.inner.homing.is_some()),
            self.path
        )
    }
}

/// Register the protocol and emulator bindings on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ProtocolError", py.get_type::<ProtocolError>())?;
    m.add("PROTOCOL_VERSION", protocol::VERSION)?;
    m.add("FRAME_MAGIC", PyBytes::new(py, &protocol::MAGIC))?;
    m.add("FRAME_HEADER_LEN", protocol::HEADER_LEN)?;
    m.add("FRAME_CRC_LEN", protocol::CRC_LEN)?;
    m.add("MAX_FRAME_LEN", MAX_FRAME_LEN)?;
    m.add("CURRENT_BOUND", f64::from(protocol::CURRENT_BOUND))?;
    m.add("DEFAULT_WATCHDOG_US", protocol::DEFAULT_WATCHDOG_US)?;
    m.add(
        "FRAME_TYPES",
        [MsgType::Sensors, MsgType::Command, MsgType::ResetWatchdog]
            .iter()
            .map(|k| (type_name(*k), *k as u8, k.frame_len()))
            .collect::<Vec<_>>(),
    )?;
    m.add(
        "DEVICE_STATUS_BITS",
        vec![
            ("enabled", DeviceStatus::ENABLED.0),
            ("watchdog_tripped", DeviceStatus::WATCHDOG_TRIPPED.0),
            ("driver_fault_m1", DeviceStatus::DRIVER_FAULT_M1.0),
            ("driver_fault_m2", DeviceStatus::DRIVER_FAULT_M2.0),
            ("encoder_fault", DeviceStatus::ENCODER_FAULT.0),
            ("current_clamped", DeviceStatus::CURRENT_CLAMPED.0),
            ("estop", DeviceStatus::ESTOP.0),
        ],
    )?;
    m.add(
        "COMMAND_FLAG_BITS",
        vec![("enable", CommandFlags::ENABLE.0)],
    )?;
    m.add_function(wrap_pyfunction!(encode_frame, m)?)?;
    m.add_function(wrap_pyfunction!(decode_frame, m)?)?;
    m.add_class::<EmulatorHandle>()?;
    m.add("RUN_CHANNELS", RUN_CHANNELS.to_vec())?;
    m.add("SAFETY_FAULTS", FAULTS.to_vec())?;
    m.add_function(wrap_pyfunction!(run_device, m)?)?;
    m.add_class::<StopFlag>()?;
    m.add_class::<SimulatedActuator>()?;
    m.add_function(wrap_pyfunction!(default_limits, m)?)?;
    m.add_function(wrap_pyfunction!(default_calibration, m)?)?;
    m.add("CalibrationError", py.get_type::<CalibrationError>())?;
    m.add_function(wrap_pyfunction!(default_homing, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_device, m)?)?;
    m.add("DeviceConfigError", py.get_type::<DeviceConfigError>())?;
    m.add_class::<PyDeviceConfig>()?;
    Ok(())
}
