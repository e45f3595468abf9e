//! Small converters the device bindings share: partial settings (Python dicts -> TOML tables
//! the core overlays on its defaults), link counters and faults (-> / <- dicts), the clock's
//! and the real-time priority's arguments.

use crate::errors::{Error, R};
use pyo3::exceptions::PyTypeError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::time::Duration;
use vssea_core::fault::SetupError;
use vssea_core::link::faults::{FaultCounts, LinkFaults};
use vssea_core::link::{LinkClock, LinkStats};
use vssea_core::realtime::sched;

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map_or_else(|_| "?".into(), |n| n.to_string())
}

/// A plain Python value as a TOML value; `key` names it in errors.
fn toml_value(v: &Bound<'_, PyAny>, key: &str) -> R<toml::Value> {
    if let Ok(b) = v.extract::<bool>() {
        return Ok(toml::Value::Boolean(b));
    }
    if v.is_instance_of::<pyo3::types::PyInt>() {
        return v.extract::<i64>().map(toml::Value::Integer).map_err(|_| {
            Error(crate::sim::ScenarioError::new_err(format!(
                "{key} = {v}: an integer outside [-2^63, 2^63)"
            )))
        });
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(toml::Value::String(s));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v
            .try_iter()
            .map_err(Error)?
            .collect::<PyResult<_>>()
            .map_err(Error)?;
        return items
            .iter()
            .enumerate()
            .map(|(i, x)| toml_value(x, &format!("{key}[{i}]")))
            .collect::<R<Vec<_>>>()
            .map(toml::Value::Array);
    }
    Err(Error(PyTypeError::new_err(format!(
        "{key}: expected a number, a string, a bool or a list of them, got {}",
        type_name(v)
    ))))
}

/// A dict of changes (`{"max_missed_reads": 50}`) as the TOML table the core overlays on its
/// defaults (`vssea_core::overlay`); `section` names the keys in errors. `None`: no change.
pub(crate) fn changes(v: Option<&Bound<'_, PyAny>>, section: &str) -> R<toml::Table> {
    let mut t = toml::Table::new();
    let Some(v) = v.filter(|v| !v.is_none()) else {
        return Ok(t);
    };
    let d = v.cast::<PyDict>().map_err(|_| {
        Error(PyTypeError::new_err(format!(
            "{section}: expected a dict of changes, got {}",
            type_name(v)
        )))
    })?;
    for (k, x) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            Error(PyTypeError::new_err(format!(
                "{section}: keys are field names (str)"
            )))
        })?;
        let value = toml_value(&x, &format!("{section}.{key}"))?;
        t.insert(key, value);
    }
    Ok(t)
}

/// A serde value as plain Python data (dicts, lists, floats, ints, strings), via JSON.
pub(crate) fn to_py<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> R<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| Error(crate::sim::ScenarioError::new_err(e.to_string())))?;
    py.import(intern!(py, "json"))
        .and_then(|m| m.call_method1(intern!(py, "loads"), (text,)))
        .map_err(Error)
}

/// `"wall"` or `"stepped"` (with the stepped link's peer timeout, s).
pub(crate) fn link_clock(clock: &str, peer_timeout: f64) -> R<LinkClock> {
    match clock {
        "wall" => Ok(LinkClock::Wall),
        "stepped" => {
            if !(peer_timeout.is_finite() && (1e-3..=3600.0).contains(&peer_timeout)) {
                return Err(SetupError::OutOfRange {
                    name: "link.peer_timeout",
                    value: peer_timeout,
                    min: 1e-3,
                    max: 3600.0,
                }
                .into());
            }
            Ok(LinkClock::Stepped {
                peer_timeout: Duration::from_secs_f64(peer_timeout),
            })
        }
        other => Err(Error(crate::sim::ScenarioError::new_err(format!(
            "clock = {other:?}: expected \"wall\" (real time) or \"stepped\" (virtual time)"
        )))),
    }
}

/// A SCHED_FIFO priority from Python: `None`, or an integer in [`sched::PRIORITY_RANGE`];
/// anything else (also an integer too large for i64) is a named range error, never an overflow.
pub(crate) fn realtime_priority(name: &'static str, p: Option<&Bound<'_, PyAny>>) -> R<Option<u8>> {
    let (lo, hi) = sched::PRIORITY_RANGE;
    let Some(p) = p.filter(|p| !p.is_none()) else {
        return Ok(None);
    };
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

pub(crate) fn fault_counts<'py>(py: Python<'py>, c: &FaultCounts) -> PyResult<Bound<'py, PyDict>> {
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
pub(crate) fn link_faults(name: &str, d: Option<&Bound<'_, PyDict>>) -> R<LinkFaults> {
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

pub(crate) fn stats_dict<'py>(py: Python<'py>, s: &LinkStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in [
        ("sent", s.sent),
        ("received", s.received),
        ("bad_crc", s.bad_crc),
        ("rejected", s.rejected),
        ("dropped", s.dropped),
        ("missed", s.missed),
        ("send_errors", s.send_errors),
        ("refused", s.refused),
        ("superseded", s.superseded),
        ("phase_earlier", s.phase_earlier),
        ("phase_later", s.phase_later),
        ("steps_sent", s.steps_sent),
        ("steps_received", s.steps_received),
        ("peer_timeouts", s.peer_timeouts),
        ("foreign", s.foreign),
        ("bad_mac", s.bad_mac),
        ("jumped", s.jumped),
    ] {
        d.set_item(k, v)?;
    }
    Ok(d)
}
