//! Arguments in and results out: numpy arrays (anything `numpy.asarray` takes, as float64)
//! checked for shape and finiteness with the argument named, Rust errors as the module's
//! `Error`, results as float64 arrays.

use std::fmt::Display;
use std::path::{Path, PathBuf};

use mpc_core::nalgebra::DMatrix;
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLikeDyn};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;

/// A Rust error as the module's `Error`, carrying the error's one-line message.
pub fn rust_error(error: impl Display) -> PyErr {
    crate::Error::new_err(error.to_string())
}

/// A `ValueError` naming the argument.
pub fn bad(name: &str, message: impl Display) -> PyErr {
    PyValueError::new_err(format!("{name}: {message}"))
}

/// An array argument in row-major order with its shape.
#[derive(Debug, Clone)]
pub struct Array {
    /// The numpy shape.
    pub shape: Vec<usize>,
    /// The values, row-major (C order).
    pub data: Vec<f64>,
}

/// A shape as Python prints it: `(3,)`, `(2, 4)`.
pub fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Reads `value` as a float64 array (lists, tuples, integer arrays are converted), without
/// checking its values.
///
/// # Errors
/// `ValueError` naming `name` when `value` is `None` or not numeric.
pub fn array(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Array> {
    if value.is_none() {
        return Err(bad(name, "expected an array of numbers, got None"));
    }
    let array: PyArrayLikeDyn<'_, f64, AllowTypeChange> = value.extract().map_err(|_| {
        let type_name = value
            .get_type()
            .name()
            .map_or_else(|_| "?".to_owned(), |n| n.to_string());
        bad(
            name,
            format!("expected an array of numbers, got a {type_name}"),
        )
    })?;
    let view = array.as_array();
    Ok(Array {
        shape: view.shape().to_vec(),
        data: view.iter().copied().collect(),
    })
}

/// Checks that every value is finite.
///
/// # Errors
/// `ValueError` naming `name`, the element's index and value.
pub fn finite(name: &str, shape: &[usize], data: &[f64]) -> PyResult<()> {
    if let Some(flat) = data.iter().position(|v| !v.is_finite()) {
        let mut index = Vec::with_capacity(shape.len());
        let mut rest = flat;
        for (axis, _) in shape.iter().enumerate() {
            let stride: usize = shape[axis + 1..].iter().product();
            index.push(rest / stride.max(1));
            rest %= stride.max(1);
        }
        let at = index
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(", ");
        return Err(bad(
            name,
            format!("element [{at}] is {}, must be finite", data[flat]),
        ));
    }
    Ok(())
}

/// A finite array of exactly `shape`.
///
/// # Errors
/// `ValueError` naming `name` for another shape or a non-finite value.
pub fn shaped(name: &str, value: &Bound<'_, PyAny>, shape: &[usize]) -> PyResult<Vec<f64>> {
    let a = array(name, value)?;
    if a.shape != shape {
        return Err(bad(
            name,
            format!(
                "expected shape {}, got {}",
                shape_text(shape),
                shape_text(&a.shape)
            ),
        ));
    }
    finite(name, &a.shape, &a.data)?;
    Ok(a.data)
}

/// A finite vector of length `len`.
///
/// # Errors
/// As [`shaped`].
pub fn vector(name: &str, value: &Bound<'_, PyAny>, len: usize) -> PyResult<Vec<f64>> {
    shaped(name, value, &[len])
}

/// A finite vector of length `N` as an array.
///
/// # Errors
/// As [`shaped`].
pub fn fixed<const N: usize>(name: &str, value: &Bound<'_, PyAny>) -> PyResult<[f64; N]> {
    let v = vector(name, value, N)?;
    let mut out = [0.0; N];
    out.copy_from_slice(&v);
    Ok(out)
}

/// A finite `rows x cols` matrix.
///
/// # Errors
/// As [`shaped`].
pub fn matrix(
    name: &str,
    value: &Bound<'_, PyAny>,
    rows: usize,
    cols: usize,
) -> PyResult<DMatrix<f64>> {
    let data = shaped(name, value, &[rows, cols])?;
    Ok(DMatrix::from_row_slice(rows, cols, &data))
}

/// A finite number.
///
/// # Errors
/// `ValueError` naming `name` for a value that is not a finite number.
pub fn number(name: &str, value: f64) -> PyResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(bad(name, format!("{value} is not a finite number")))
    }
}

/// A path to an existing file.
///
/// # Errors
/// `FileNotFoundError` naming `name` and the path.
pub fn existing_file(name: &str, path: &Path) -> PyResult<PathBuf> {
    if path.is_file() {
        Ok(path.to_path_buf())
    } else {
        Err(PyFileNotFoundError::new_err(format!(
            "{name}: no such file: {}",
            path.display()
        )))
    }
}

/// A float64 vector.
pub fn vec1<'py>(py: Python<'py>, values: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, values)
}

/// A float64 `rows x cols` matrix from row-major values.
///
/// # Errors
/// `Error` if `values` does not hold `rows * cols` numbers (a bug, not a user error).
pub fn mat<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    values: Vec<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(Array2::from_shape_vec((rows, cols), values)
        .map_err(rust_error)?
        .into_pyarray(py))
}

/// A float64 matrix from a column-major nalgebra matrix.
///
/// # Errors
/// As [`mat`].
pub fn dmatrix<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (rows, cols) = m.shape();
    let mut values = Vec::with_capacity(rows * cols);
    for i in 0..rows {
        for j in 0..cols {
            values.push(m[(i, j)]);
        }
    }
    mat(py, rows, cols, values)
}
