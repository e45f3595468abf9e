//! The one mapping of core errors to Python exceptions. Every core error kind has one `From`
//! here and one Python class under `vssea.VsseaError` (a `ValueError`): `ConfigError`
//! (`DeviceConfigError` below it), `MapError`, `ElasticaError`, `ScenarioError`,
//! `ProtocolError` (a wire frame), `CalibrationError` (the guided calibration). A file that
//! cannot be read is the `OSError` subclass of its cause (`FileNotFoundError`,
//! `PermissionError`, ...) with `filename` set to the path. Nothing here decides anything the
//! core did not say: each arm converts.

use pyo3::create_exception;
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyNotADirectoryError, PyOSError,
    PyPermissionError, PyValueError,
};
use pyo3::prelude::*;
use std::path::Path;
use vssea_core::config::ConfigFileError;
use vssea_core::fault::SetupError;
use vssea_core::link::device::DeviceConfigError as CoreDeviceConfigError;
use vssea_core::map::io::MapFileError;
use vssea_core::sim::batch::BatchError;
use vssea_core::sim::spec::SpecError;
use vssea_core::{
    ConfigError as CoreConfigError, ElasticaError as CoreElasticaError, MapError as CoreMapError,
};

create_exception!(
    _core,
    VsseaError,
    PyValueError,
    "Base class of every vssea error."
);
create_exception!(
    _core,
    ConfigError,
    VsseaError,
    "A configuration value is out of range, of the wrong type or inconsistent, or a \
configuration file is malformed (the message names each key with its line and column)."
);
create_exception!(
    _core,
    MapError,
    VsseaError,
    "A torque map could not be built, read or queried (a map file that is truncated, corrupt, \
damaged inside a valid checksum, or from another configuration)."
);
create_exception!(
    _core,
    ElasticaError,
    VsseaError,
    "A bad argument to an elastica or mechanism solve (the message names it, its value and \
the allowed range)."
);
create_exception!(
    _core,
    ScenarioError,
    VsseaError,
    "A scenario is malformed or one of its values is out of range."
);
create_exception!(
    _core,
    DeviceConfigError,
    ConfigError,
    "A device configuration file or value was rejected: the message names the field with its \
value and allowed range, or the line, column and key of a TOML error."
);

create_exception!(
    _core,
    ProtocolError,
    VsseaError,
    "A wire frame could not be encoded or decoded (the message names the field and the reason)."
);
create_exception!(
    _core,
    CalibrationError,
    VsseaError,
    "The guided calibration failed. The message is the core's plain-words reason; `.name` is its \
stable name (`no_motion`, `wrong_direction`, `travel_too_long`, `not_at_rest`, `not_enabled`, \
`watchdog_tripped`, `device_fault`, `no_readings`, `timeout`, `backend`, `stopped`)."
);

/// A core error converted to a Python exception (`?` in the bindings goes through here).
pub(crate) struct Error(pub(crate) PyErr);

/// What a binding returns.
pub(crate) type R<T> = Result<T, Error>;

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        e.0
    }
}

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Self {
        Error(e)
    }
}

/// The `OSError` subclass of an I/O error, with `errno`, `strerror` and `filename` set
/// (`FileNotFoundError(2, 'No such file or directory', path)`).
pub(crate) fn os_error(path: &Path, error: &std::io::Error) -> Error {
    use std::io::ErrorKind as K;
    let errno = error.raw_os_error().unwrap_or(0);
    let text = error.to_string();
    let strerror = text.split(" (os error").next().unwrap_or(&text).to_string();
    let args = (errno, strerror, path.to_string_lossy().into_owned());
    Error(match error.kind() {
        K::NotFound => PyFileNotFoundError::new_err(args),
        K::PermissionDenied => PyPermissionError::new_err(args),
        K::AlreadyExists => PyFileExistsError::new_err(args),
        K::IsADirectory => PyIsADirectoryError::new_err(args),
        K::NotADirectory => PyNotADirectoryError::new_err(args),
        _ => PyOSError::new_err(args),
    })
}

impl From<CoreConfigError> for Error {
    fn from(e: CoreConfigError) -> Self {
        Error(ConfigError::new_err(e.to_string()))
    }
}

impl From<ConfigFileError> for Error {
    fn from(e: ConfigFileError) -> Self {
        match &e {
            ConfigFileError::Io { path, error } => os_error(path, error),
            _ => Error(ConfigError::new_err(e.to_string())),
        }
    }
}

impl From<CoreMapError> for Error {
    fn from(e: CoreMapError) -> Self {
        match e {
            // Building from an invalid configuration: the configuration is what is wrong. An
            // invalid configuration stored in a map file is the file's fault (MapError).
            CoreMapError::Config(c) => c.into(),
            other => Error(MapError::new_err(other.to_string())),
        }
    }
}

impl From<MapFileError> for Error {
    fn from(e: MapFileError) -> Self {
        match &e {
            MapFileError::Io { path, error } => os_error(path, error),
            MapFileError::Invalid { .. } => Error(MapError::new_err(e.to_string())),
        }
    }
}

impl From<SetupError> for Error {
    fn from(e: SetupError) -> Self {
        match e {
            SetupError::Config(c) => c.into(),
            SetupError::MapConfigMismatch => Error(MapError::new_err(e.to_string())),
            other => Error(ScenarioError::new_err(other.to_string())),
        }
    }
}

impl From<BatchError> for Error {
    /// The class of the scenario's own error, with the batch's words (which scenario).
    fn from(e: BatchError) -> Self {
        let msg = e.to_string();
        Error(match e.error {
            SetupError::Config(_) => ConfigError::new_err(msg),
            SetupError::MapConfigMismatch => MapError::new_err(msg),
            _ => ScenarioError::new_err(msg),
        })
    }
}

impl From<SpecError> for Error {
    fn from(e: SpecError) -> Self {
        Error(ScenarioError::new_err(e.to_string()))
    }
}

impl From<CoreDeviceConfigError> for Error {
    fn from(e: CoreDeviceConfigError) -> Self {
        match e {
            CoreDeviceConfigError::Io { path, error } => os_error(&path, &error),
            CoreDeviceConfigError::Actuator(ConfigFileError::Io { path, error }) => {
                os_error(&path, &error)
            }
            other => Error(DeviceConfigError::new_err(other.to_string())),
        }
    }
}

impl From<vssea_core::link::protocol::FrameError> for Error {
    fn from(e: vssea_core::link::protocol::FrameError) -> Self {
        Error(ProtocolError::new_err(e.to_string()))
    }
}

impl From<vssea_core::overlay::OverlayError> for Error {
    fn from(e: vssea_core::overlay::OverlayError) -> Self {
        Error(ScenarioError::new_err(e.to_string()))
    }
}

/// An elastica error at element `i` of a batch of `len`: the message names the element.
pub(crate) fn elastica_at(i: usize, len: usize, e: CoreElasticaError) -> Error {
    let msg = if len == 1 {
        e.to_string()
    } else {
        format!("at element {i}: {e}")
    };
    Error(ElasticaError::new_err(msg))
}

/// Register the exception classes on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("VsseaError", py.get_type::<VsseaError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("MapError", py.get_type::<MapError>())?;
    m.add("ElasticaError", py.get_type::<ElasticaError>())?;
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("DeviceConfigError", py.get_type::<DeviceConfigError>())?;
    m.add("ProtocolError", py.get_type::<ProtocolError>())?;
    m.add("CalibrationError", py.get_type::<CalibrationError>())?;
    Ok(())
}
