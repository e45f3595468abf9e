//! The mechanism: the elastica functions and `Vsam` (the small and large deflection models).

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vssea_core::mechanism::elastica::{self, RollerContact, TipLoad};
use vssea_core::mechanism::vsam::{LdmPoint, Validity, Vsam as CoreVsam};

use crate::arrays::{arr, same_len, slice, Arr};
use crate::config::ActuatorConfig;
use crate::errors::{elastica_at as at, Error, R};

// ---------------------------------------------------------------------------------------------
// Elastica

/// `tip_load` over contiguous arrays: returns `(tip_angle, x, y, clamp_moment)`.
#[pyfunction]
pub(crate) fn tip_load<'py>(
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
pub(crate) fn load_for_deflection<'py>(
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
pub(crate) fn roller_contact<'py>(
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
pub(crate) fn roller_u_max() -> f64 {
    elastica::roller_u_max()
}

// ---------------------------------------------------------------------------------------------
// Mechanism

/// The LDM field names, in the order `Vsam.ldm` returns them.
pub(crate) const LDM_FIELDS: [&str; 12] = [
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

pub(crate) fn ldm_field(p: &LdmPoint, k: usize) -> f64 {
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

pub(crate) fn validity_code(v: Validity) -> u8 {
    match v {
        Validity::Valid => 0,
        Validity::RollerOffLeaf => 1,
        Validity::Overstress => 2,
        Validity::PastTorquePeak => 3,
    }
}

/// The reasons indexed by validity code.
#[pyfunction]
pub(crate) fn validity_reasons() -> Vec<&'static str> {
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
pub(crate) struct Vsam(pub(crate) CoreVsam);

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
