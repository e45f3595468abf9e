//! The device side of the bindings, one file per Python concept: wire frames ([`frames`]),
//! the emulator ([`emulator`]), the backends a run drives ([`backend`]), runs and calibrations
//! through the core's run manager ([`run`]), the device configuration file ([`config`]), and
//! the converters they share ([`convert`]). No logic here: each function converts its
//! arguments, calls the core and converts back; long loops run with the GIL released.

mod backend;
mod config;
mod convert;
mod emulator;
mod frames;
mod run;

use crate::errors::Error;
use pyo3::prelude::*;

/// A JSON error from a spec or a section, naming `what`.
fn json_err(what: &str, e: serde_json::Error) -> Error {
    Error(crate::sim::ScenarioError::new_err(format!(
        "invalid {what}: {e}"
    )))
}

/// Register every device binding on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    frames::register(m)?;
    m.add_class::<emulator::EmulatorHandle>()?;
    m.add_class::<backend::SimulatedActuator>()?;
    run::register(m)?;
    config::register(m)?;
    Ok(())
}
