//! A bench's device configuration file from Python (`vssea_core::link::device::DeviceConfig`)
//! and the defaults of its sections (safety limits, calibration, homing), as the core gives
//! them. No logic: convert, call the core, convert back.

use crate::errors::{DeviceConfigError, Error, R};
use crate::ActuatorConfig;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use vssea_core::control::calibrate::HomingOptions;
use vssea_core::link::device::{
    DeviceConfig as CoreDeviceConfig, DeviceConfigError as CoreDeviceConfigError, LinkConfig,
};
use vssea_core::link::protocol::Calibration;
use vssea_core::realtime::safety::SafetyLimits;

/// The default safety limits of `config` at control period `dt` (s), as a dict (`limits.*`
/// fields: rad, rad/s, A, m, counts per tick, readings).
#[pyfunction]
fn default_limits<'py>(py: Python<'py>, config: &ActuatorConfig, dt: f64) -> R<Bound<'py, PyAny>> {
    super::convert::to_py(py, &SafetyLimits::from_config(&config.0, dt)?)
}

/// The nominal calibration of `config` (encoder scales, gear ratio, no zero offsets, unit
/// current scale), as a dict.
#[pyfunction]
fn default_calibration<'py>(py: Python<'py>, config: &ActuatorConfig) -> R<Bound<'py, PyAny>> {
    super::convert::to_py(py, &Calibration::from_config(&config.0)?)
}

/// The default homing settings (`calibrate::HomingOptions::default()`), as a dict (`homing.*`:
/// A, rad/s, s, m).
#[pyfunction]
fn default_homing(py: Python<'_>) -> R<Bound<'_, PyAny>> {
    super::convert::to_py(py, &HomingOptions::default())
}

/// The homing settings a calibration uses: `changes` (a dict of `homing.*` fields, or None)
/// over the defaults, merged and checked by the core as `calibrate_device` does; errors name
/// `homing.KEY`.
#[pyfunction]
#[pyo3(signature = (changes=None))]
fn homing_settings<'py>(
    py: Python<'py>,
    changes: Option<&Bound<'py, PyAny>>,
) -> R<Bound<'py, PyAny>> {
    let h = vssea_core::overlay::overlay(
        &HomingOptions::default(),
        &super::convert::changes(changes, "homing")?,
        "homing",
    )?;
    h.validate()?;
    super::convert::to_py(py, &h)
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
    let text = text.map_err(|e| super::json_err("device configuration", e))?;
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

/// A section of changes from Python (None or absent: no section).
fn changes_or_none(value: Option<&Bound<'_, PyAny>>, name: &str) -> R<Option<toml::Table>> {
    match value.filter(|v| !v.is_none()) {
        Some(v) => super::convert::changes(Some(v), name).map(Some),
        None => Ok(None),
    }
}

/// A bench's device configuration (`vssea_core::link::device::DeviceConfig`): the actuator
/// (`actuator_file`, relative to the file's directory, or an inline `[actuator]`), `[link]`
/// (`address`, `period_us`, `read_timeout_us`, `watchdog_timeout_us`), and optional
/// `[calibration]`, `[limits]`, `[homing]` (absent: nominal calibration, limits from the
/// actuator, default homing). Unknown fields are rejected; errors name the field, or the line,
/// column and key of a TOML error. `to_toml` / `from_toml` round-trip exactly.
#[pyclass(module = "vssea._core", name = "DeviceConfig")]
#[derive(Clone)]
pub(crate) struct PyDeviceConfig {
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
    /// exactly one. The link defaults are the paper bench's 1 ms period and a 0.8 ms read
    /// timeout; `watchdog_timeout_us` (µs) is what the host asks the device for at the start of
    /// each session (None: the device keeps its own); `key` (64 hex digits) or `key_file`: the
    /// shared key of authenticated frames. `calibration`: a complete section (dict) or None
    /// (nominal); `limits`, `homing`: the changes to their defaults (dicts), or None.
    #[new]
    #[pyo3(signature = (address, *, actuator=None, actuator_file=None, period_us=1000, read_timeout_us=800, watchdog_timeout_us=None, key=None, key_file=None, calibration=None, limits=None, homing=None, base_dir=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        address: String,
        actuator: Option<PyRef<'_, ActuatorConfig>>,
        actuator_file: Option<String>,
        period_us: u64,
        read_timeout_us: u64,
        watchdog_timeout_us: Option<u64>,
        key: Option<String>,
        key_file: Option<String>,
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
                key,
                key_file,
            },
            actuator: actuator.map(|a| a.0),
            calibration: calibration
                .filter(|c| !c.is_none())
                .map(|c| from_py!(c, "calibration"))
                .transpose()?,
            limits: changes_or_none(limits, "limits")?,
            homing: changes_or_none(homing, "homing")?,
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

    /// `[limits]`: the changes to the actuator's default safety limits (a dict), or None.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> R<Option<Bound<'py, PyAny>>> {
        section_to_py(py, &self.inner.limits)
    }

    #[setter]
    fn set_limits(&mut self, value: Option<&Bound<'_, PyAny>>) -> R<()> {
        let mut next = self.inner.clone();
        next.limits = changes_or_none(value, "limits")?;
        self.set_checked(next)
    }

    /// `[homing]`: the changes to the default homing settings (a dict), or None.
    #[getter]
    fn homing<'py>(&self, py: Python<'py>) -> R<Option<Bound<'py, PyAny>>> {
        section_to_py(py, &self.inner.homing)
    }

    #[setter]
    fn set_homing(&mut self, value: Option<&Bound<'_, PyAny>>) -> R<()> {
        let mut next = self.inner.clone();
        next.homing = changes_or_none(value, "homing")?;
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
        let key = d
            .key
            .map(|k| k.0.iter().map(|b| format!("{b:02x}")).collect::<String>());
        out.set_item("key", key).map_err(Error)?;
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

/// Register the device configuration and the section defaults.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(default_limits, m)?)?;
    m.add_function(wrap_pyfunction!(default_calibration, m)?)?;
    m.add_function(wrap_pyfunction!(default_homing, m)?)?;
    m.add_function(wrap_pyfunction!(homing_settings, m)?)?;
    m.add_class::<PyDeviceConfig>()?;
    Ok(())
}
