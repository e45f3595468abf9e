//! `ActuatorConfig`: the one schema of the actuator's parameters, by field name.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use vssea_core::config::FIELDS;
use vssea_core::map::check_nodes;
use vssea_core::mechanism::profile::{LeafProfile, ProfileError, ProfileKind};
use vssea_core::ActuatorConfig as CoreConfig;

use crate::errors::{ConfigError, Error, MapError, R};

// ---------------------------------------------------------------------------------------------
// Configuration

/// Every physical parameter of the actuator, SI units (see `vssea.ActuatorConfig.fields()`).
#[pyclass(module = "vssea._core", name = "ActuatorConfig", frozen, eq)]
#[derive(Clone, PartialEq)]
pub(crate) struct ActuatorConfig(pub(crate) CoreConfig);

#[pymethods]
impl ActuatorConfig {
    /// The documented default reproducing the paper's headline numbers (docs/prototype.md).
    #[staticmethod]
    fn paper_prototype() -> Self {
        ActuatorConfig(CoreConfig::paper_prototype())
    }

    /// Parse and validate a TOML document (every field required, unknown fields rejected; a
    /// document without `version` is of layout version 1, a newer version is refused naming it).
    #[staticmethod]
    fn from_toml_string(text: &str) -> R<Self> {
        Ok(ActuatorConfig(CoreConfig::from_toml_str(text)?))
    }

    /// Read and validate a TOML file.
    #[staticmethod]
    fn from_toml(path: std::path::PathBuf) -> R<Self> {
        Ok(ActuatorConfig(CoreConfig::from_toml_file(&path)?))
    }

    /// The configuration as TOML text of the current layout (`version = ...` first). With
    /// `comments=True`, each value is followed by its unit and allowed range as a comment (the
    /// text still parses to the same configuration).
    #[pyo3(signature = (comments=false))]
    fn to_toml_string(&self, comments: bool) -> String {
        if comments {
            self.0.to_toml_commented()
        } else {
            self.0.to_toml_string()
        }
    }

    /// Write the configuration to a TOML file.
    fn to_toml(&self, path: std::path::PathBuf) -> R<()> {
        Ok(self.0.to_toml_file(&path)?)
    }

    /// The schema: a list of `(name, unit, min, max, integer)`.
    #[staticmethod]
    fn fields() -> Vec<(&'static str, &'static str, f64, f64, bool)> {
        FIELDS
            .iter()
            .map(|f| (f.name, f.unit, f.min, f.max, f.integer))
            .collect()
    }

    /// The value of a dotted field name (`cfg["leaf.thickness"]`); `ConfigError` naming the
    /// key for a name that is not a field.
    fn __getitem__(&self, name: &Bound<'_, PyAny>) -> R<f64> {
        let key = field_name(name)?;
        self.0.get(&key).ok_or_else(|| no_field(&key))
    }

    /// A copy with the given `{dotted name: value}` changes, validated. Every error is a
    /// `ConfigError` naming the field: an unknown name, a value that is not a number, out of
    /// range or not whole for a count, or a cross-field constraint.
    fn replace(&self, changes: &Bound<'_, PyDict>) -> R<Self> {
        let mut c = self.0;
        for (k, v) in changes.iter() {
            let name = field_name(&k)?;
            let Some(f) = FIELDS.iter().find(|f| f.name == name) else {
                return Err(no_field(&name));
            };
            let value: f64 = v.extract().map_err(|_| {
                let kind = if f.integer {
                    "a whole number"
                } else {
                    "a number"
                };
                Error(ConfigError::new_err(format!(
                    "{name} = {}: expected {kind} ({}) in [{}, {}], got {}",
                    repr(&v),
                    f.unit,
                    f.min,
                    f.max,
                    v.get_type()
                        .name()
                        .map_or_else(|_| "?".into(), |n| n.to_string())
                )))
            })?;
            c.set(&name, value)?;
        }
        c.validate()?;
        Ok(ActuatorConfig(c))
    }

    /// Check every value (raises `ConfigError` naming the field, the value and the range).
    fn validate(&self) -> R<()> {
        Ok(self.0.validate()?)
    }

    /// Ball-screw transmission `eta = lead / 2 pi`, m/rad.
    #[getter]
    fn eta(&self) -> f64 {
        self.0.eta()
    }

    /// Peak output torque of motor 1 through the gear, Nm.
    #[getter]
    fn peak_output_torque(&self) -> f64 {
        self.0.peak_output_torque()
    }

    /// Maximum output speed of motor 1 through the gear, rad/s.
    #[getter]
    fn max_output_speed(&self) -> f64 {
        self.0.max_output_speed()
    }

    /// Bending rigidity of one leaf `E I`, N m^2 (of the section `leaf.width` x
    /// `leaf.thickness`: the clamp's for a uniform or tapered leaf).
    #[getter]
    fn leaf_rigidity(&self) -> f64 {
        self.0.leaf_rigidity()
    }

    /// Volume of one leaf from its profile, m^3.
    #[getter]
    fn leaf_volume(&self) -> f64 {
        self.0.leaf.volume()
    }

    /// The leaf profile (`[leaf.profile]`): a dict with `kind` (`"uniform"`, `"tapered"`,
    /// `"stepped"`, `"table"`) and that kind's keys (m; `rigidity` N m^2).
    #[getter]
    fn leaf_profile<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let p = &self.0.leaf.profile;
        d.set_item("kind", p.kind().name())?;
        match p {
            LeafProfile::Uniform => {}
            LeafProfile::Tapered {
                width_tip,
                thickness_tip,
            } => {
                d.set_item("width_tip", width_tip)?;
                d.set_item("thickness_tip", thickness_tip)?;
            }
            LeafProfile::Stepped {
                end,
                width,
                thickness,
            } => {
                d.set_item("end", end.as_slice().to_vec())?;
                d.set_item("width", width.as_slice().to_vec())?;
                d.set_item("thickness", thickness.as_slice().to_vec())?;
            }
            LeafProfile::Table {
                s,
                rigidity,
                thickness,
            } => {
                d.set_item("s", s.as_slice().to_vec())?;
                d.set_item("rigidity", rigidity.as_slice().to_vec())?;
                d.set_item("thickness", thickness.as_slice().to_vec())?;
            }
        }
        Ok(d)
    }

    /// A copy with the leaf profile `kind` and its keys (see `leaf_profile`), validated.
    #[pyo3(signature = (kind, *, width_tip=None, thickness_tip=None, end=None, width=None, thickness=None, s=None, rigidity=None))]
    #[allow(clippy::too_many_arguments)]
    fn with_leaf_profile(
        &self,
        kind: &str,
        width_tip: Option<f64>,
        thickness_tip: Option<f64>,
        end: Option<Vec<f64>>,
        width: Option<Vec<f64>>,
        thickness: Option<Vec<f64>>,
        s: Option<Vec<f64>>,
        rigidity: Option<Vec<f64>>,
    ) -> R<Self> {
        let k = ProfileKind::from_name(kind).ok_or_else(|| {
            let names: Vec<&str> = ProfileKind::ALL.iter().map(|(_, n)| *n).collect();
            Error(ConfigError::new_err(format!(
                "leaf.profile.kind = {kind:?} is not one of {}",
                names.join(", ")
            )))
        })?;
        let profile = LeafProfile::from_parts(
            k,
            width_tip,
            thickness_tip,
            end.as_deref(),
            width.as_deref(),
            thickness.as_deref(),
            s.as_deref(),
            rigidity.as_deref(),
        )
        .map_err(|e: ProfileError| Error(ConfigError::new_err(e.to_string())))?;
        let mut c = self.0;
        c.leaf.profile = profile;
        c.validate()?;
        Ok(ActuatorConfig(c))
    }

    fn __repr__(&self) -> String {
        format!(
            "ActuatorConfig(<{} fields; see .to_toml_string()>)",
            FIELDS.len()
        )
    }
}

/// A field name given from Python (a `str`), or the `ConfigError` saying it is not one.
pub(crate) fn field_name(k: &Bound<'_, PyAny>) -> R<String> {
    k.extract().map_err(|_| {
        Error(ConfigError::new_err(format!(
            "configuration field names are dotted strings such as \"leaf.thickness\", got {}",
            repr(k)
        )))
    })
}

/// The error for a name that is not a field, listing the fields.
pub(crate) fn no_field(name: &str) -> Error {
    let names: Vec<&str> = FIELDS.iter().map(|f| f.name).collect();
    Error(ConfigError::new_err(format!(
        "no configuration field {name:?}; the fields are {}",
        names.join(", ")
    )))
}

/// `repr(v)` for a message (`?` if even that fails).
pub(crate) fn repr(v: &Bound<'_, PyAny>) -> String {
    v.repr().map_or_else(|_| "?".into(), |r| r.to_string())
}

/// A grid size from Python: any int or float is passed to the core's check (which names it
/// with the allowed range); anything else is a `MapError` naming it.
pub(crate) fn nodes(name: &'static str, v: &Bound<'_, PyAny>) -> R<usize> {
    let value = match v.extract::<i64>() {
        Ok(i) => i as f64,
        Err(_) => v.extract::<f64>().map_err(|_| {
            Error(MapError::new_err(format!(
                "{name} = {}: expected a whole number of grid nodes in [{}, {}]",
                repr(v),
                vssea_core::map::NODES.0,
                vssea_core::map::NODES.1
            )))
        })?,
    };
    Ok(check_nodes(name, value)?)
}
