//! `TorqueMap`: the precomputed torque, stiffness and axial-force maps.

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use vssea_core::map::{BuildOptions, TorqueMap as CoreMap};

use crate::arrays::{arr, same_len, slice, Arr};
use crate::config::{nodes, repr, ActuatorConfig};
use crate::errors::{Error, MapError, R};

// ---------------------------------------------------------------------------------------------
// Torque maps

/// A precomputed torque map (raw: contiguous 1-D arrays in, arrays out).
#[pyclass(module = "vssea._core", name = "TorqueMap", frozen)]
pub(crate) struct TorqueMap(pub(crate) CoreMap);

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
