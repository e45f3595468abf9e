//! The paper's experiments (`vssea_core::sim::experiments`): the table as Python data, a
//! panel's parameters and its scenario spec (JSON text, what `run_scenario` takes). The table,
//! the defaults, the checks and the scenarios are the core's; this converts.

use crate::errors::{Error, ScenarioError, R};
use crate::{ActuatorConfig, TorqueMap};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyList};
use vssea_core::fault::SetupError;
use vssea_core::sim::experiments::{
    self as ex, Experiment, ExperimentError, Params, Value, EXPERIMENTS, PANELS, PARAMS,
};

impl From<ExperimentError> for Error {
    fn from(e: ExperimentError) -> Self {
        Error(ScenarioError::new_err(e.to_string()))
    }
}

fn py_value<'py>(py: Python<'py>, v: Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Number(x) => x.into_pyobject(py)?.into_any(),
        Value::Flag(b) => PyBool::new(py, b).to_owned().into_any(),
    })
}

fn params_dict<'py>(py: Python<'py>, p: &Params) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in &p.values {
        d.set_item(*k, py_value(py, *v)?)?;
    }
    Ok(d)
}

/// `{name: value}` -> the core's overrides; a value that is neither a bool nor a number is
/// refused naming the parameter and what it takes.
fn overrides(e: &Experiment, d: &Bound<'_, PyDict>) -> R<Vec<(String, Value)>> {
    let mut out = Vec::with_capacity(d.len());
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(Error)?;
        let value = if v.is_instance_of::<PyBool>() {
            Value::Flag(v.extract().map_err(Error)?)
        } else if let Ok(x) = v.extract::<f64>() {
            Value::Number(x)
        } else {
            let unit = e.unit(&key);
            return Err(Error(ScenarioError::new_err(format!(
                "{}: parameter {key:?} expects a number ({unit}), got {}",
                e.name,
                v.repr().map_err(Error)?
            ))));
        };
        out.push((key, value));
    }
    Ok(out)
}

/// The experiment table: a list of dicts with `name`, `figure`, `title`, `modes`, `variants`
/// (tuples, in the paper's panel order), `needs_map` (bool), `defaults` (`{scope: {parameter: value}}`, scope
/// `"*"`, a mode, a variant or `"mode/variant"`) and `units` (`{parameter: unit}`).
#[pyfunction]
fn experiment_table(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let list = PyList::empty(py);
    for e in EXPERIMENTS {
        let d = PyDict::new(py);
        d.set_item("name", e.name)?;
        d.set_item("figure", e.figure)?;
        d.set_item("title", e.title)?;
        d.set_item("modes", pyo3::types::PyTuple::new(py, e.modes)?)?;
        d.set_item("variants", pyo3::types::PyTuple::new(py, e.variants)?)?;
        let defaults = PyDict::new(py);
        for s in e.defaults {
            let scope = PyDict::new(py);
            for (k, v) in s.values {
                scope.set_item(*k, py_value(py, *v)?)?;
            }
            defaults.set_item(s.key, scope)?;
        }
        d.set_item("defaults", defaults)?;
        d.set_item("needs_map", e.needs_map)?;
        let units = PyDict::new(py);
        for name in e.param_names() {
            units.set_item(name, e.unit(name))?;
        }
        d.set_item("units", units)?;
        list.append(d)?;
    }
    Ok(list)
}

/// Every panel of Figs. 9-14 under its flat name: `(name, experiment, mode, variant,
/// description)` with `None` where the experiment has no modes / variants.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn experiment_panels() -> Vec<(
    &'static str,
    &'static str,
    Option<&'static str>,
    Option<&'static str>,
    &'static str,
)> {
    PANELS
        .iter()
        .map(|p| (p.name, p.experiment, p.mode, p.variant, p.description))
        .collect()
}

/// Every parameter an experiment may take: `(name, unit, description)`.
#[pyfunction]
fn experiment_parameters() -> Vec<(&'static str, &'static str, &'static str)> {
    PARAMS
        .iter()
        .map(|p| (p.name, p.unit, p.description))
        .collect()
}

/// An experiment (`"fig11"`) or panel (`"fig11_stiff_fast"`) name, a mode and a variant
/// (`None`: the first, or the panel's) and overrides -> `(experiment, mode, variant,
/// parameters)`: the paper's defaults with the overrides applied. Raises `ScenarioError`
/// naming an unknown experiment, mode, variant or parameter, or a value of the wrong kind.
#[pyfunction]
#[pyo3(signature = (name, mode=None, variant=None, overrides=None))]
#[allow(clippy::type_complexity)]
fn experiment_params<'py>(
    py: Python<'py>,
    name: &str,
    mode: Option<&str>,
    variant: Option<&str>,
    overrides: Option<&Bound<'py, PyDict>>,
) -> R<(
    &'static str,
    Option<&'static str>,
    Option<&'static str>,
    Bound<'py, PyDict>,
)> {
    let (e, m, v) = ex::resolve(name, mode, variant)?;
    let given = match overrides {
        Some(d) => self::overrides(e, d)?,
        None => Vec::new(),
    };
    let refs: Vec<(&str, Value)> = given.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let p = e.params(m, v, &refs)?;
    Ok((e.name, m, v, params_dict(py, &p).map_err(Error)?))
}

/// The scenario spec (JSON text) of experiment `name` in `mode` / `variant` with `params`
/// (overrides of the paper's defaults, as `experiment_params` takes them) on `config`;
/// `map` is needed by Fig. 14 (it chooses the deflection from the map's torque).
#[pyfunction]
#[pyo3(signature = (config, map, name, mode=None, variant=None, params=None))]
fn experiment_spec<'py>(
    config: PyRef<'py, ActuatorConfig>,
    map: Option<PyRef<'py, TorqueMap>>,
    name: &str,
    mode: Option<&str>,
    variant: Option<&str>,
    params: Option<&Bound<'py, PyDict>>,
) -> R<String> {
    let (e, m, v) = ex::resolve(name, mode, variant)?;
    let given = match params {
        Some(d) => overrides(e, d)?,
        None => Vec::new(),
    };
    let refs: Vec<(&str, Value)> = given.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let p = e.params(m, v, &refs)?;
    let core_map = map.as_deref().map(|m| &m.0);
    if core_map.is_some_and(|m| !m.config().same_spring(&config.0)) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    Ok(e.spec_json(&p, &config.0, core_map)?.to_string())
}

/// The deflection (rad) at which `map`'s spring torque is `torque` (Nm) with the rollers
/// where the stiffness loop puts them for `stiffness` (Nm/rad, zero-deflection).
#[pyfunction]
fn deflection_for_torque(
    config: PyRef<'_, ActuatorConfig>,
    map: PyRef<'_, TorqueMap>,
    stiffness: f64,
    torque: f64,
) -> R<f64> {
    if !map.0.config().same_spring(&config.0) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    Ok(ex::deflection_for_torque(
        &config.0, &map.0, stiffness, torque,
    )?)
}

/// Register the experiment functions and the prototype's `SOFT` / `STIFF` zero-deflection
/// stiffness (Nm/rad) on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SOFT", ex::SOFT)?;
    m.add("STIFF", ex::STIFF)?;
    m.add_function(wrap_pyfunction!(experiment_table, m)?)?;
    m.add_function(wrap_pyfunction!(experiment_panels, m)?)?;
    m.add_function(wrap_pyfunction!(experiment_parameters, m)?)?;
    m.add_function(wrap_pyfunction!(experiment_params, m)?)?;
    m.add_function(wrap_pyfunction!(experiment_spec, m)?)?;
    m.add_function(wrap_pyfunction!(deflection_for_torque, m)?)?;
    Ok(())
}
