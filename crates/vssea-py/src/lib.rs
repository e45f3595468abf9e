//! `vssea._core`: PyO3 bindings of `vssea-core`. No logic lives here: each
//! function converts its arguments, calls one core function with the GIL released where the
//! work is long, and converts back. Arrays cross as contiguous 1-D float64 views; broadcasting
//! of scalars and shapes happens in the Python layer (`python/vssea/_arrays.py`).

mod arrays;
mod config;
mod control;
mod device;
mod errors;
mod experiments;
mod map;
mod mechanism;
mod sim;

use pyo3::prelude::*;

pub(crate) use config::ActuatorConfig;
pub(crate) use map::TorqueMap;
use mechanism::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    m.add("LDM_FIELDS", LDM_FIELDS.to_vec())?;
    m.add_class::<ActuatorConfig>()?;
    m.add_class::<Vsam>()?;
    m.add_class::<TorqueMap>()?;
    m.add_function(wrap_pyfunction!(tip_load, m)?)?;
    m.add_function(wrap_pyfunction!(load_for_deflection, m)?)?;
    m.add_function(wrap_pyfunction!(roller_contact, m)?)?;
    m.add_function(wrap_pyfunction!(roller_u_max, m)?)?;
    m.add_function(wrap_pyfunction!(validity_reasons, m)?)?;
    sim::register(m)?;
    experiments::register(m)?;
    control::register(m)?;
    device::register(m)?;
    Ok(())
}
