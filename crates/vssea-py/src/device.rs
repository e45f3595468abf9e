//! Device bindings: the wire protocol (`vssea_core::protocol`) frame by frame for tools, and
//! the device emulator (`vssea_core::udp::Emulator`). No logic here: each function converts
//! its arguments, calls the core and converts back; long loops run with the GIL released.
//!
//! Frames cross as plain dicts: `{"type": "sensors" | "command" | "watchdog_reset", "seq":
//! int, "timestamp_us": int, ...payload}`; a sensors payload is `counts` (3 ints: motor 1,
//! link, motor 2), `currents` (2 floats, wire A), `command_seq` (int) and `status` (int,
//! `DeviceStatus` bits); a command payload is `currents` (2 floats, wire A) and `flags` (int,
//! `CommandFlags` bits; bit 0 enables).

use crate::{ActuatorConfig, Error, TorqueMap, VsseaError, R};
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use vssea_core::dynamics::{Plant, State};
use vssea_core::hardware::SimulatedHardware;
use vssea_core::map::TorqueMap as CoreMap;
use vssea_core::protocol::{
    self, CommandFlags, CommandFrame, DeviceStatus, FrameError, Message, MsgType, Payload,
    SensorFrame, MAX_FRAME_LEN,
};
use vssea_core::sensors::SensorModel;
use vssea_core::spec::ScenarioSpec;
use vssea_core::udp::{Emulator, EmulatorOptions, LinkStats};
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
#[derive(Clone, Copy, Debug)]
struct EmulatorEnd {
    periods: u64,
    stats: LinkStats,
    watchdog_tripped: bool,
    applied: [f64; 2],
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
    Ok(d)
}

/// Set up the simulated world of `spec` behind the protocol at `addr` and run it until `stop`
/// or `ticks` periods. Reports the bound address (or the set-up error) through `ready`.
fn emulator_thread(
    cfg: CoreConfig,
    map: Option<CoreMap>,
    spec: ScenarioSpec,
    addr: String,
    opts: EmulatorOptions,
    ticks: Option<u64>,
    stop: Arc<AtomicBool>,
    ready: mpsc::Sender<Result<String, (bool, String)>>,
) -> Option<EmulatorEnd> {
    let setup = || -> Result<_, (bool, String)> {
        let sc = spec.scenario(&cfg).map_err(|e| (false, e.to_string()))?;
        let view = map.as_ref().map(|m| m.view());
        let mut plant = Plant::new(&cfg, view, &sc.plant, sc.wall, sc.dt, sc.substeps)
            .map_err(|e| (false, e.to_string()))?;
        let x0 = sc.initial.roller.unwrap_or(cfg.rollers.max);
        plant.set_state(State::at_rest(&cfg, sc.initial.gear, sc.initial.link, x0));
        let sensors =
            SensorModel::new(&cfg, &sc.sensors, sc.dt).map_err(|e| (false, e.to_string()))?;
        let hw = SimulatedHardware::new(plant, sensors, sc.load);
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
    let periods = match emu.run(ticks, &stop) {
        Ok(n) => n,
        Err(_) => 0,
    };
    Some(EmulatorEnd {
        periods,
        stats: emu.stats(),
        watchdog_tripped: emu.watchdog().tripped(),
        applied: [emu.applied().i_m1, emu.applied().i_m2],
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
    #[new]
    #[pyo3(signature = (config, map, spec, address, watchdog_us, command_window_us, seconds=None))]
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
    ) -> R<Self> {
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
            ..EmulatorOptions::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("vssea-emulator".into())
            .spawn(move || emulator_thread(cfg, map, parsed, address, opts, ticks, flag, tx))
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

    /// After the end: `{"periods", "stats": {sent, received, bad_crc, rejected, dropped,
    /// missed, send_errors}, "watchdog_tripped", "applied": [A, A]}`; None while running.
    fn result<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let end = *self
            .end
            .lock()
            .map_err(|_| PyRuntimeError::new_err("poisoned"))?;
        let Some(e) = end else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("periods", e.periods)?;
        d.set_item("stats", stats_dict(py, &e.stats)?)?;
        d.set_item("watchdog_tripped", e.watchdog_tripped)?;
        d.set_item("applied", e.applied.to_vec())?;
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
    Ok(())
}
