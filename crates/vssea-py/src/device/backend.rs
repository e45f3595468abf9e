//! The backends a device run or calibration drives, chosen once here: `"sim"` (the simulated
//! actuator of the scenario, in process), a user's Python driver ([`PyDriver`]), or a UDP
//! device (`vssea_core::link::host::UdpHardware`, on the wall or the stepped link clock). Also
//! [`SimulatedActuator`]: the core's simulated actuator shaped like a Python driver.

use crate::errors::{Error, R};
use crate::{ActuatorConfig, TorqueMap};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyOSError, PyTypeError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::time::Duration;
use vssea_core::control::Commands;
use vssea_core::fault::SetupError;
use vssea_core::link::host::UdpHardware;
use vssea_core::link::protocol::{DeviceStatus, LinkKey, SensorDecoder, SensorFrame};
use vssea_core::link::LinkClock;
use vssea_core::map::TorqueMap as CoreMap;
use vssea_core::plant::hardware::{Backend, BackendError, Reading, SimulatedHardware};
use vssea_core::realtime::manager::simulated_backend;
use vssea_core::sim::spec::ScenarioSpec;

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
pub(crate) struct PyDriver {
    obj: Py<PyAny>,
    decoder: SensorDecoder,
    counts: Py<PyArray1<i64>>,
    currents: Py<PyArray1<f64>>,
    out: Py<PyArray1<f64>>,
    enabled: bool,
    /// The first exception the driver raised, with the call it came from.
    pub(crate) error: Option<(&'static str, PyErr)>,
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
pub(crate) enum Which<'a> {
    Sim(SimulatedHardware<'a>),
    Driver(PyDriver),
    Udp(UdpHardware),
}

impl Which<'_> {
    pub(crate) fn backend(&mut self) -> &mut dyn Backend {
        match self {
            Which::Sim(b) => b,
            Which::Driver(b) => b,
            Which::Udp(b) => b,
        }
    }
}

/// Choose the backend `backend` names: `"sim"` (then `sim()` builds the simulated actuator),
/// a dict `{"address": "HOST:PORT", "read_timeout": s, "key": hex or None,
/// "watchdog_timeout_us": µs or None}` (a UDP device on `clock`, with the link's shared key,
/// asking the device for that watchdog timeout), or a Python
/// driver object (`read(counts, currents)`, `write(currents, enable)`). `decoder` turns the
/// driver's and the device's raw counts into the loop's units; `dt` is the device's period.
pub(crate) fn select<'a>(
    py: Python<'_>,
    backend: &Bound<'_, PyAny>,
    decoder: SensorDecoder,
    dt: f64,
    clock: LinkClock,
    sim: impl FnOnce() -> R<SimulatedHardware<'a>>,
) -> R<Which<'a>> {
    if let Ok(d) = backend.cast::<PyDict>() {
        let address: String = d
            .get_item("address")
            .map_err(Error)?
            .ok_or_else(|| Error(PyTypeError::new_err("a UDP backend needs \"address\"")))?
            .extract()
            .map_err(Error)?;
        let timeout: f64 = match d.get_item("read_timeout").map_err(Error)? {
            Some(v) => v.extract().map_err(Error)?,
            None => 0.8e-3,
        };
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= 10.0) {
            return Err(SetupError::OutOfRange {
                name: "link.read_timeout",
                value: timeout,
                min: 0.0,
                max: 10.0,
            }
            .into());
        }
        let key = match d.get_item("key").map_err(Error)? {
            Some(v) if !v.is_none() => {
                let hex: String = v.extract().map_err(Error)?;
                Some(LinkKey::from_hex(&hex)?)
            }
            _ => None,
        };
        let watchdog: Option<u32> = match d.get_item("watchdog_timeout_us").map_err(Error)? {
            Some(v) if !v.is_none() => {
                let us: f64 = v.extract().map_err(Error)?;
                if !(us.is_finite() && (1.0..=1e7).contains(&us)) {
                    return Err(SetupError::OutOfRange {
                        name: "link.watchdog_timeout_us",
                        value: us,
                        min: 1.0,
                        max: 1e7,
                    }
                    .into());
                }
                Some(us.round() as u32)
            }
            _ => None,
        };
        let mut hw = py
            .detach(|| {
                UdpHardware::connect_with(
                    address.as_str(),
                    decoder,
                    clock,
                    Duration::from_secs_f64(timeout),
                    key,
                )
            })
            .map_err(|e| Error(PyOSError::new_err(format!("{address}: {e}"))))?;
        if let Some(us) = watchdog {
            hw.request_watchdog_timeout(us);
        }
        // The device runs at the run's period: the wall-clock prepare() takes the device's
        // phase from frame arrivals spaced by it.
        hw.set_period(Duration::from_secs_f64(dt));
        return Ok(Which::Udp(hw));
    }
    if backend.extract::<&str>().is_ok_and(|b| b == "sim") {
        return Ok(Which::Sim(sim()?));
    }
    for method in ["read", "write"] {
        if !backend.hasattr(method).map_err(Error)? {
            return Err(Error(PyTypeError::new_err(format!(
                "backend must be \"sim\", a UDP device or a driver with read(counts, currents) and write(currents, enable); {} has no {method}()",
                backend.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string())
            ))));
        }
    }
    Ok(Which::Driver(PyDriver {
        obj: backend.clone().unbind(),
        decoder,
        counts: PyArray1::<i64>::zeros(py, 3, false).unbind(),
        currents: PyArray1::<f64>::zeros(py, 2, false).unbind(),
        out: PyArray1::<f64>::zeros(py, 2, false).unbind(),
        enabled: false,
        error: None,
    }))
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
pub(crate) struct SimulatedActuator {
    hw: vssea_core::plant::hardware::SimulatedHardware<'static>,
    ticks: u64,
}

#[pymethods]
impl SimulatedActuator {
    #[new]
    #[pyo3(signature = (config, map, spec))]
    fn new(config: &ActuatorConfig, map: Option<PyRef<'_, TorqueMap>>, spec: &str) -> R<Self> {
        let parsed: ScenarioSpec =
            serde_json::from_str(spec).map_err(|e| super::json_err("scenario", e))?;
        let cfg = config.0;
        if map
            .as_ref()
            .is_some_and(|m| !m.0.config().same_spring(&cfg))
        {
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
        let hw = simulated_backend(&cfg, map.map(|m| m.view()), &sc)?;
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
