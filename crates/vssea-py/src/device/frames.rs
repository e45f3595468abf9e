//! Wire frames frame by frame, for tools and tests: `encode_frame` / `decode_frame` on plain
//! dicts (`vssea_core::link::protocol`). No logic: convert, call the core, convert back.
//!
//! Frames cross as plain dicts: `{"type": "sensors" | "command" | "watchdog_reset" | "step" |
//! "release", "seq": int, "timestamp_us": int, ...payload}`; a sensors payload is `counts` (3
//! ints: motor 1, link, motor 2), `currents` (2 floats, wire A), `command_seq` (int) and
//! `status` (int, `DeviceStatus` bits); a command payload is `currents` (2 floats, wire A) and
//! `flags` (int, `CommandFlags` bits; bit 0 enables); a step payload is `period` (int).

use crate::errors::{Error, ProtocolError, R};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use vssea_core::link::protocol::{
    self, CommandFlags, CommandFrame, DeviceStatus, LinkKey, Message, MsgType, Payload,
    SensorFrame, MAX_FRAME_LEN,
};

fn perr(msg: String) -> Error {
    Error(ProtocolError::new_err(msg))
}

/// The wire name of a message type, as in the frame dicts.
pub(crate) fn type_name(kind: MsgType) -> &'static str {
    match kind {
        MsgType::Sensors => "sensors",
        MsgType::Command => "command",
        MsgType::ResetWatchdog => "watchdog_reset",
        MsgType::Step => "step",
        MsgType::Release => "release",
        MsgType::Config => "config",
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
        "one of \"sensors\", \"command\", \"watchdog_reset\", \"step\", \"release\", \"config\"",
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
        "step" => Payload::Step(field(d, "period", "an int in [0, 2^64 - 1]")?),
        "config" => Payload::Config {
            watchdog_timeout_us: field(d, "watchdog_timeout_us", "an int in [1, 10^7], µs")?,
        },
        "release" => Payload::Release,
        other => {
            return Err(perr(format!(
                "frame field \"type\" = {other:?}: expected one of \"sensors\", \"command\", \"watchdog_reset\", \"step\", \"release\", \"config\""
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
        Payload::Step(k) => d.set_item("period", k)?,
        Payload::Config {
            watchdog_timeout_us,
        } => d.set_item("watchdog_timeout_us", watchdog_timeout_us)?,
        Payload::ResetWatchdog | Payload::Release => {}
    }
    Ok(d)
}

/// A link key from 64 hex digits (None: unauthenticated).
fn key_arg(key: Option<&str>) -> R<Option<LinkKey>> {
    Ok(key.map(LinkKey::from_hex).transpose()?)
}

/// Encode one frame (a dict, see the module docs) to its wire bytes, authenticated with `key`
/// (64 hex digits) if one is given. Raises `ProtocolError` for a missing or ill-typed field, a
/// non-finite or out-of-range current or reserved bits.
#[pyfunction]
#[pyo3(signature = (frame, key=None))]
fn encode_frame<'py>(
    py: Python<'py>,
    frame: &Bound<'py, PyAny>,
    key: Option<&str>,
) -> R<Bound<'py, PyBytes>> {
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
    let n = protocol::encode_with(&m, key_arg(key)?.as_ref(), &mut buf)?;
    Ok(PyBytes::new(py, &buf[..n]))
}

/// Decode one datagram (exactly one frame) to a dict, checking its MAC with `key` (64 hex
/// digits) if one is given. Raises `ProtocolError` with the core's reason (bad magic, version,
/// truncated, trailing bytes, bad CRC, unknown type, authentication, values).
#[pyfunction]
#[pyo3(signature = (data, key=None))]
fn decode_frame<'py>(py: Python<'py>, data: &[u8], key: Option<&str>) -> R<Bound<'py, PyDict>> {
    let m = protocol::decode_with(data, key_arg(key)?.as_ref())?;
    message_to_dict(py, &m).map_err(Error)
}

/// Register the frame functions and the protocol's constants.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PROTOCOL_VERSION", protocol::VERSION)?;
    m.add("FRAME_MAGIC", PyBytes::new(py, &protocol::MAGIC))?;
    m.add("FRAME_HEADER_LEN", protocol::HEADER_LEN)?;
    m.add("FRAME_CRC_LEN", protocol::CRC_LEN)?;
    m.add("MAX_FRAME_LEN", MAX_FRAME_LEN)?;
    m.add("CURRENT_BOUND", f64::from(protocol::CURRENT_BOUND))?;
    m.add("DEFAULT_WATCHDOG_US", protocol::DEFAULT_WATCHDOG_US)?;
    m.add(
        "FRAME_TYPES",
        [
            MsgType::Sensors,
            MsgType::Command,
            MsgType::ResetWatchdog,
            MsgType::Step,
            MsgType::Release,
            MsgType::Config,
        ]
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
    Ok(())
}
