//! `vssea._core`: PyO3 bindings of `vssea-core`. No logic lives here: each
//! function converts its arguments, calls one core function with the GIL released where the
//! work is long, and converts back. Arrays cross as contiguous 1-D float64 views; broadcasting
//! of scalars and shapes happens in the Python layer (`python/vssea/_arrays.py`).

mod control;
mod device;
mod errors;
mod experiments;
mod sim;

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vssea_core::config::FIELDS;
use vssea_core::map::{check_nodes, BuildOptions, TorqueMap as CoreMap};
use vssea_core::mechanism::elastica::{self, RollerContact, TipLoad};
use vssea_core::mechanism::profile::{LeafProfile, ProfileError, ProfileKind};
use vssea_core::mechanism::vsam::{LdmPoint, Validity, Vsam as CoreVsam};
use vssea_core::ActuatorConfig as CoreConfig;

use errors::elastica_at as at;
pub(crate) use errors::{ConfigError, Error, MapError, R};

type Arr<'py> = Bound<'py, PyArray1<f64>>;

fn slice<'a>(name: &str, a: &'a PyReadonlyArray1<'_, f64>) -> R<&'a [f64]> {
    a.as_slice().map_err(|_| {
        Error(PyValueError::new_err(format!(
            "{name} must be a contiguous float64 array"
        )))
    })
}

fn same_len(names: &str, a: usize, b: usize) -> R<()> {
    if a == b {
        Ok(())
    } else {
        Err(Error(PyValueError::new_err(format!(
            "{names} must have the same length ({a} != {b})"
        ))))
    }
}

fn arr<'py>(py: Python<'py>, it: impl Iterator<Item = f64>) -> Arr<'py> {
    PyArray1::from_vec(py, it.collect())
}

// ---------------------------------------------------------------------------------------------
// Configuration

/// Every physical parameter of the actuator, SI units (see `vssea.ActuatorConfig.fields()`).
#[pyclass(module = "vssea._core", name = "ActuatorConfig", frozen, eq)]
#[derive(Clone, PartialEq)]
struct ActuatorConfig(CoreConfig);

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
fn field_name(k: &Bound<'_, PyAny>) -> R<String> {
    k.extract().map_err(|_| {
        Error(ConfigError::new_err(format!(
            "configuration field names are dotted strings such as \"leaf.thickness\", got {}",
            repr(k)
        )))
    })
}

/// The error for a name that is not a field, listing the fields.
fn no_field(name: &str) -> Error {
    let names: Vec<&str> = FIELDS.iter().map(|f| f.name).collect();
    Error(ConfigError::new_err(format!(
        "no configuration field {name:?}; the fields are {}",
        names.join(", ")
    )))
}

/// `repr(v)` for a message (`?` if even that fails).
fn repr(v: &Bound<'_, PyAny>) -> String {
    v.repr().map_or_else(|_| "?".into(), |r| r.to_string())
}

/// A grid size from Python: any int or float is passed to the core's check (which names it
/// with the allowed range); anything else is a `MapError` naming it.
fn nodes(name: &'static str, v: &Bound<'_, PyAny>) -> R<usize> {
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

// ---------------------------------------------------------------------------------------------
// Elastica

/// `tip_load` over contiguous arrays: returns `(tip_angle, x, y, clamp_moment)`.
#[pyfunction]
fn tip_load<'py>(
    py: Python<'py>,
    alpha: PyReadonlyArray1<'py, f64>,
    beta: PyReadonlyArray1<'py, f64>,
) -> R<(Arr<'py>, Arr<'py>, Arr<'py>, Arr<'py>)> {
    let (a, b) = (slice("alpha", &alpha)?, slice("beta", &beta)?);
    same_len("alpha and beta", a.len(), b.len())?;
    let zero = TipLoad {
        tip_angle: 0.0,
        x: 0.0,
        y: 0.0,
        clamp_moment: 0.0,
    };
    let mut out = vec![zero; a.len()];
    py.detach(|| elastica::tip_load_into(a, b, &mut out))
        .map_err(|(i, e)| at(i, a.len(), e))?;
    Ok((
        arr(py, out.iter().map(|t| t.tip_angle)),
        arr(py, out.iter().map(|t| t.x)),
        arr(py, out.iter().map(|t| t.y)),
        arr(py, out.iter().map(|t| t.clamp_moment)),
    ))
}

/// `load_for_deflection` over contiguous arrays.
#[pyfunction]
fn load_for_deflection<'py>(
    py: Python<'py>,
    y: PyReadonlyArray1<'py, f64>,
    beta: PyReadonlyArray1<'py, f64>,
) -> R<Arr<'py>> {
    let (y, b) = (slice("y", &y)?, slice("beta", &beta)?);
    same_len("y and beta", y.len(), b.len())?;
    let mut out = vec![0.0; y.len()];
    py.detach(|| elastica::load_for_deflection_into(y, b, &mut out))
        .map_err(|(i, e)| at(i, y.len(), e))?;
    Ok(PyArray1::from_vec(py, out))
}

/// `roller_contact` over a contiguous array: returns `(force, angle, arc_length)`.
#[pyfunction]
fn roller_contact<'py>(
    py: Python<'py>,
    y_over_x: PyReadonlyArray1<'py, f64>,
) -> R<(Arr<'py>, Arr<'py>, Arr<'py>)> {
    let u = slice("y_over_x", &y_over_x)?;
    let mut out = vec![
        RollerContact {
            force: 0.0,
            angle: 0.0,
            arc_length: 0.0
        };
        u.len()
    ];
    py.detach(|| elastica::roller_contact_into(u, &mut out))
        .map_err(|(i, e)| at(i, u.len(), e))?;
    Ok((
        arr(py, out.iter().map(|c| c.force)),
        arr(py, out.iter().map(|c| c.angle)),
        arr(py, out.iter().map(|c| c.arc_length)),
    ))
}

/// The largest `y/x` a roller can hold on the primary branch.
#[pyfunction]
fn roller_u_max() -> f64 {
    elastica::roller_u_max()
}

// ---------------------------------------------------------------------------------------------
// Mechanism

/// The LDM field names, in the order `Vsam.ldm` returns them.
const LDM_FIELDS: [&str; 12] = [
    "torque",
    "stiffness",
    "dtorque_dx",
    "axial_force",
    "daxial_dq",
    "daxial_dx",
    "motor2_torque",
    "lateral_force",
    "arc_length",
    "contact_angle",
    "stress",
    "energy",
];

fn ldm_field(p: &LdmPoint, k: usize) -> f64 {
    [
        p.torque,
        p.stiffness,
        p.dtorque_dx,
        p.axial_force,
        p.daxial_dq,
        p.daxial_dx,
        p.motor2_torque,
        p.lateral_force,
        p.arc_length,
        p.contact_angle,
        p.stress,
        p.energy,
    ][k]
}

fn validity_code(v: Validity) -> u8 {
    match v {
        Validity::Valid => 0,
        Validity::RollerOffLeaf => 1,
        Validity::Overstress => 2,
        Validity::PastTorquePeak => 3,
    }
}

/// The reasons indexed by validity code.
#[pyfunction]
fn validity_reasons() -> Vec<&'static str> {
    [
        Validity::Valid,
        Validity::RollerOffLeaf,
        Validity::Overstress,
        Validity::PastTorquePeak,
    ]
    .iter()
    .map(|v| v.reason())
    .collect()
}

/// The variable stiffness mechanism (raw: contiguous 1-D arrays in, arrays out).
#[pyclass(module = "vssea._core", name = "Vsam", frozen)]
struct Vsam(CoreVsam);

#[pymethods]
impl Vsam {
    #[new]
    fn new(config: &ActuatorConfig) -> R<Self> {
        Ok(Vsam(CoreVsam::new(&config.0)?))
    }

    /// Roller travel `(min, max)`, m.
    #[getter]
    fn roller_limits(&self) -> (f64, f64) {
        self.0.roller_limits()
    }

    /// `(softest, stiffest)` zero-deflection stiffness, Nm/rad.
    fn stiffness_range(&self) -> (f64, f64) {
        self.0.stiffness_range()
    }

    /// Whether the leaves are solved by shooting (a non-uniform profile).
    #[getter]
    fn is_shooting(&self) -> bool {
        self.0.is_shooting()
    }

    /// Zero-deflection stiffness at each roller position, Nm/rad.
    fn zero_deflection_stiffness<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let x = slice("x_r", &x_r)?;
        let v = &self.0;
        let out: Vec<f64> =
            py.detach(|| x.iter().map(|&x| v.zero_deflection_stiffness(x)).collect());
        Ok(PyArray1::from_vec(py, out))
    }

    /// Roller position (m, unclamped) for each zero-deflection stiffness `k` (Nm/rad).
    fn roller_for_stiffness<'py>(
        &self,
        py: Python<'py>,
        k: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let k = slice("k", &k)?;
        let v = &self.0;
        let out: Vec<f64> = py.detach(|| k.iter().map(|&k| v.roller_for_stiffness(k)).collect());
        Ok(PyArray1::from_vec(py, out))
    }

    /// SDM (Eqs. 8, 9, 11): `(torque, stiffness, axial_force, motor2_torque)`.
    fn sdm<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> R<(Arr<'py>, Arr<'py>, Arr<'py>, Arr<'py>)> {
        let (x, q) = (slice("x_r", &x_r)?, slice("q", &q)?);
        same_len("x_r and q", x.len(), q.len())?;
        let mut out = vec![[0.0; 4]; x.len()];
        self.0.sdm_into(x, q, &mut out);
        Ok((
            arr(py, out.iter().map(|o| o[0])),
            arr(py, out.iter().map(|o| o[1])),
            arr(py, out.iter().map(|o| o[2])),
            arr(py, out.iter().map(|o| o[3])),
        ))
    }

    /// Eq. 11 exactly as written (lever r), Nm.
    fn sdm_motor2_torque_eq11<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let (x, q) = (slice("x_r", &x_r)?, slice("q", &q)?);
        same_len("x_r and q", x.len(), q.len())?;
        Ok(arr(
            py,
            x.iter()
                .zip(q)
                .map(|(&x, &q)| self.0.sdm_motor2_torque_eq11(x, q)),
        ))
    }

    /// LDM: `(dict of name -> array, validity codes (uint8 array))`.
    fn ldm<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> R<(Bound<'py, PyDict>, Bound<'py, PyArray1<u8>>)> {
        let (x, qs) = (slice("x_r", &x_r)?, slice("q", &q)?);
        same_len("x_r and q", x.len(), qs.len())?;
        let blank = LdmPoint {
            torque: 0.0,
            stiffness: 0.0,
            dtorque_dx: 0.0,
            axial_force: 0.0,
            daxial_dq: 0.0,
            daxial_dx: 0.0,
            motor2_torque: 0.0,
            lateral_force: 0.0,
            arc_length: 0.0,
            contact_angle: 0.0,
            stress: 0.0,
            energy: 0.0,
            validity: Validity::Valid,
        };
        let mut out = vec![blank; x.len()];
        let v = &self.0;
        py.detach(|| v.ldm_into(x, qs, &mut out))
            .map_err(|(i, e)| at(i, x.len(), e))?;
        let d = PyDict::new(py);
        for (k, name) in LDM_FIELDS.iter().enumerate() {
            d.set_item(name, arr(py, out.iter().map(|p| ldm_field(p, k))))
                .map_err(Error)?;
        }
        let codes = PyArray1::from_vec(py, out.iter().map(|p| validity_code(p.validity)).collect());
        Ok((d, codes))
    }

    /// Safe deflection at each roller position: `(q_safe array, validity codes of the limit)`.
    fn safe_deflection<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
    ) -> R<(Arr<'py>, Bound<'py, PyArray1<u8>>)> {
        let x = slice("x_r", &x_r)?;
        let v = &self.0;
        let res: Vec<(f64, Validity)> =
            py.detach(|| x.iter().map(|&x| v.safe_deflection(x)).collect());
        Ok((
            arr(py, res.iter().map(|r| r.0)),
            PyArray1::from_vec(py, res.iter().map(|r| validity_code(r.1)).collect()),
        ))
    }

    /// Ball-screw transmission, m/rad.
    #[getter]
    fn eta(&self) -> f64 {
        self.0.eta()
    }
}

// ---------------------------------------------------------------------------------------------
// Torque maps

/// A precomputed torque map (raw: contiguous 1-D arrays in, arrays out).
#[pyclass(module = "vssea._core", name = "TorqueMap", frozen)]
struct TorqueMap(CoreMap);

#[pymethods]
impl TorqueMap {
    /// Tabulate the LDM of `config` on `nx` roller positions x `nq` deflections in `[0, q_max]`.
    #[staticmethod]
    #[pyo3(signature = (config, nx=None, nq=None, q_max=None))]
    fn build(
        py: Python<'_>,
        config: &ActuatorConfig,
        nx: Option<&Bound<'_, PyAny>>,
        nq: Option<&Bound<'_, PyAny>>,
        q_max: Option<&Bound<'_, PyAny>>,
    ) -> R<Self> {
        let d = BuildOptions::default();
        let nx = nx.map_or(Ok(d.nx), |v| nodes("nx", v))?;
        let nq = nq.map_or(Ok(d.nq), |v| nodes("nq", v))?;
        let q_max = match q_max {
            Some(v) if !v.is_none() => Some(v.extract::<f64>().map_err(|_| {
                Error(MapError::new_err(format!(
                    "q_max = {}: expected a deflection in rad in (0, {})",
                    repr(v),
                    vssea_core::map::Q_MAX_LIMIT
                )))
            })?),
            _ => None,
        };
        let c = config.0;
        Ok(TorqueMap(py.detach(|| {
            CoreMap::build(&c, BuildOptions { nx, nq, q_max })
        })?))
    }

    /// Read a map file; with `config`, the map must have been built from exactly it.
    #[staticmethod]
    #[pyo3(signature = (path, config=None))]
    fn load(path: std::path::PathBuf, config: Option<&ActuatorConfig>) -> R<Self> {
        Ok(TorqueMap(CoreMap::load(&path, config.map(|c| &c.0))?))
    }

    /// Write the map file (docs/map-format.md).
    fn save(&self, path: std::path::PathBuf) -> R<()> {
        Ok(self.0.save(&path)?)
    }

    /// The configuration the map was built from.
    #[getter]
    fn config(&self) -> ActuatorConfig {
        ActuatorConfig(*self.0.config())
    }

    /// `(x_min, x_max, nx, q_max, nq)`.
    #[getter]
    fn grid(&self) -> (f64, f64, usize, f64, usize) {
        let g = self.0.grid();
        (g.x_min, g.x_max, g.nx, g.q_max, g.nq)
    }

    /// `(torque, stiffness, motor2_torque, n_outside)`: arrays and the count of points outside
    /// the grid (clamped in x_r, extended linearly beyond q_max).
    fn lookup<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> R<(Arr<'py>, Arr<'py>, Arr<'py>, usize)> {
        let (x, q) = (slice("x_r", &x_r)?, slice("q", &q)?);
        same_len("x_r and q", x.len(), q.len())?;
        let n = x.len();
        let (mut t, mut k, mut m) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let v = self.0.view();
        // The core splits large batches over the machine's threads (asked once per process).
        let outside = py.detach(|| v.lookup_par(x, q, &mut t, &mut k, &mut m, 0))?;
        Ok((
            PyArray1::from_vec(py, t),
            PyArray1::from_vec(py, k),
            PyArray1::from_vec(py, m),
            outside,
        ))
    }

    /// `(torque, stiffness, motor2_torque, in_range)` at one point: floats in, floats out.
    fn lookup_point(&self, x_r: f64, q: f64) -> (f64, f64, f64, bool) {
        let l = self.0.lookup(x_r, q);
        (l.torque, l.stiffness, l.motor2_torque, l.in_range)
    }

    /// Stored spring energy, J.
    fn energy<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let (x, q) = (slice("x_r", &x_r)?, slice("q", &q)?);
        same_len("x_r and q", x.len(), q.len())?;
        let mut out = vec![0.0; x.len()];
        let v = self.0.view();
        py.detach(|| v.energy_into(x, q, &mut out));
        Ok(PyArray1::from_vec(py, out))
    }

    /// Roller position for each zero-deflection stiffness `k` (clamped to the travel).
    fn roller_for_stiffness<'py>(
        &self,
        py: Python<'py>,
        k: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let k = slice("k", &k)?;
        let v = self.0.view();
        let out: Vec<f64> = k
            .iter()
            .map(|&k| v.roller_for_stiffness(k).unwrap_or(f64::NAN))
            .collect();
        Ok(PyArray1::from_vec(py, out))
    }

    /// Zero-deflection stiffness at each roller position, Nm/rad.
    fn zero_deflection_stiffness<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let x = slice("x_r", &x_r)?;
        let v = self.0.view();
        Ok(arr(py, x.iter().map(|&x| v.zero_deflection_stiffness(x))))
    }

    /// Safe deflection at each roller position, rad.
    fn safe_deflection<'py>(
        &self,
        py: Python<'py>,
        x_r: PyReadonlyArray1<'py, f64>,
    ) -> R<Arr<'py>> {
        let x = slice("x_r", &x_r)?;
        let v = self.0.view();
        Ok(arr(py, x.iter().map(|&x| v.safe_deflection(x))))
    }
}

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
