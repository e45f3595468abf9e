//! The core's PID (`vssea_core::control::Pid`) as a Python class: for scripting a loop by hand
//! and for timing the PID update alone against other libraries. No logic here.

use crate::errors::{Error, R};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use vssea_core::control::profile::Sample;
use vssea_core::control::{Derivative, Pid as CorePid, PidConfig, PidGains};

/// A PID with explicit `dt`, clamped integrator with conditional integration (anti-windup),
/// output saturation and bumpless reset (`vssea_core::control::Pid`). Gains are in output
/// units per error unit (the paper's Eqs. 12-14: Nm at the gear output per rad, per rad s, per
/// rad/s); `derivative` is `"on_error"` (the paper's form) or `"on_measurement"`.
#[pyclass(module = "vssea._core", name = "Pid")]
pub(crate) struct Pid(CorePid);

#[pymethods]
impl Pid {
    #[new]
    #[pyo3(signature = (kp, ki, kd, output_limit=f64::INFINITY, integral_limit=f64::INFINITY, derivative="on_error"))]
    fn new(
        kp: f64,
        ki: f64,
        kd: f64,
        output_limit: f64,
        integral_limit: f64,
        derivative: &str,
    ) -> R<Self> {
        let derivative = match derivative {
            "on_error" => Derivative::OnError,
            "on_measurement" => Derivative::OnMeasurement,
            other => {
                return Err(Error(PyValueError::new_err(format!(
                    "derivative = {other:?}: allowed values are \"on_error\", \"on_measurement\""
                ))))
            }
        };
        let cfg = PidConfig {
            gains: PidGains { kp, ki, kd },
            output_limit,
            integral_limit,
            derivative,
        };
        Ok(Pid(CorePid::new(cfg)?))
    }

    /// One update over `dt` (s): reference `r` (and its rate), measurement `y` and its rate.
    /// Returns the saturated output.
    #[pyo3(signature = (r, y, y_rate, dt, r_rate=0.0))]
    fn update(&mut self, r: f64, y: f64, y_rate: f64, dt: f64, r_rate: f64) -> f64 {
        self.0
            .update(
                Sample {
                    value: r,
                    rate: r_rate,
                },
                y,
                y_rate,
                dt,
            )
            .output
    }

    /// Like `update`, returning `(output, p, i, d, saturated)`.
    #[pyo3(signature = (r, y, y_rate, dt, r_rate=0.0))]
    fn update_terms(
        &mut self,
        r: f64,
        y: f64,
        y_rate: f64,
        dt: f64,
        r_rate: f64,
    ) -> (f64, f64, f64, f64, bool) {
        let t = self.0.update(
            Sample {
                value: r,
                rate: r_rate,
            },
            y,
            y_rate,
            dt,
        );
        (t.output, t.p, t.i, t.d, t.saturated)
    }

    /// Clear the integrator.
    fn reset(&mut self) {
        self.0.reset();
    }

    /// The integral term, output units.
    #[getter]
    fn integral(&self) -> f64 {
        self.0.integral()
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Pid>()
}
