//! Arrays across the boundary: contiguous 1-D float64 views in, new arrays out.

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::errors::{Error, R};

pub(crate) type Arr<'py> = Bound<'py, PyArray1<f64>>;

pub(crate) fn slice<'a>(name: &str, a: &'a PyReadonlyArray1<'_, f64>) -> R<&'a [f64]> {
    a.as_slice().map_err(|_| {
        Error(PyValueError::new_err(format!(
            "{name} must be a contiguous float64 array"
        )))
    })
}

pub(crate) fn same_len(names: &str, a: usize, b: usize) -> R<()> {
    if a == b {
        Ok(())
    } else {
        Err(Error(PyValueError::new_err(format!(
            "{names} must have the same length ({a} != {b})"
        ))))
    }
}

pub(crate) fn arr<'py>(py: Python<'py>, it: impl Iterator<Item = f64>) -> Arr<'py> {
    PyArray1::from_vec(py, it.collect())
}
