//! Scenario runner bindings: a scenario spec (JSON text of `vssea_core::sim::spec::ScenarioSpec`)
//! in, the channel-major recording (a `(len(CHANNELS), ticks)` float64 array) and a summary
//! out. The loop runs in `vssea_core::sim::run_into` with the GIL released; nothing here
//! computes anything.

use crate::errors::{Error, R};
use crate::{ActuatorConfig, TorqueMap};
use numpy::{PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vssea_core::fault::SetupError;
use vssea_core::sim::spec::{fault_names, ScenarioSpec, FAULT_NAMES, MAX_TICKS};
use vssea_core::sim::{run_into, CHANNELS};

pub(crate) use crate::errors::ScenarioError;

/// Run the scenario `spec` (JSON) on `config`; `map` (a `TorqueMap` built from `config`, or
/// from a configuration with the same spring: `ActuatorConfig::same_spring`) is needed for the
/// map spring model. Returns `(recording, summary)`: the recording is a
/// `(len(CHANNELS), ticks)` float64 array (row `c` is channel `CHANNELS[c]`), the summary a
/// dict with `ticks`, `faults` (bit set), `fault_names` and `final_state` (rad, rad/s).
#[pyfunction]
#[pyo3(signature = (config, map, spec))]
fn run_scenario<'py>(
    py: Python<'py>,
    config: PyRef<'py, ActuatorConfig>,
    map: Option<PyRef<'py, TorqueMap>>,
    spec: &str,
) -> R<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
    let parsed = ScenarioSpec::from_json(spec)?;
    let cfg = config.0;
    let core_map = map.as_deref().map(|m| &m.0);
    // A map serves every configuration with its spring (a fit of friction or inertias shares one).
    if core_map.is_some_and(|m| !m.config().same_spring(&cfg)) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    let sc = parsed.scenario(&cfg)?;
    // numpy.empty raises MemoryError instead of aborting; run_into writes every value.
    let out = py
        .import("numpy")
        .and_then(|np| np.call_method1("empty", ((CHANNELS.len(), sc.ticks()),)))
        .and_then(|a| Ok(a.cast_into::<PyArray2<f64>>()?))
        .map_err(Error)?;
    let summary = {
        let mut rw = out.try_readwrite().map_err(|e| Error(e.into()))?;
        let buf = rw.as_slice_mut().map_err(|e| Error(e.into()))?;
        let view = core_map.map(|m| m.view());
        py.detach(|| run_into(&cfg, view, &sc, buf))?
    };
    let d = PyDict::new(py);
    let s = summary.final_state;
    let state = PyDict::new(py);
    for (k, v) in [
        ("q_m1", s.q_m1),
        ("w_m1", s.w_m1),
        ("q_l", s.q_l),
        ("w_l", s.w_l),
        ("q_m2", s.q_m2),
        ("w_m2", s.w_m2),
    ] {
        state.set_item(k, v).map_err(Error)?;
    }
    let names: Vec<&str> = fault_names(summary.faults).collect();
    d.set_item("ticks", summary.ticks).map_err(Error)?;
    d.set_item("faults", summary.faults.0).map_err(Error)?;
    d.set_item("fault_names", names).map_err(Error)?;
    d.set_item("final_state", state).map_err(Error)?;
    Ok((out, d))
}

/// Register the scenario runner, `ScenarioError`, `CHANNELS` (`(name, unit, description)`
/// in row order), `FAULT_NAMES` (`(name, bit)`) and `MAX_TICKS` on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CHANNELS", CHANNELS.to_vec())?;
    m.add(
        "FAULT_NAMES",
        FAULT_NAMES
            .iter()
            .map(|(n, f)| (*n, f.0))
            .collect::<Vec<_>>(),
    )?;
    m.add("MAX_TICKS", MAX_TICKS)?;
    m.add_function(wrap_pyfunction!(run_scenario, m)?)?;
    Ok(())
}
