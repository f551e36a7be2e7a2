//! Small dense kernels on pre-allocated column-major matrices: no allocation, no dispatch.
//!
//! (nalgebra's dynamic `gemm` hands matrices above 5x5 to `matrixmultiply`, which allocates
//! packing buffers on every call; the control step must not allocate.)

use nalgebra::{DMatrix, DVector};

/// `c = beta c + alpha op(a) b`, `op(a) = a'` when `transpose_a` is set.
///
/// Written for the tiny dense blocks of the Riccati recursion: every inner loop runs over
/// contiguous column slices, sizes up to 16 are dispatched (once per call) to kernels with the
/// inner length fixed at compile time so that they unroll and vectorise, and zero entries of `b`
/// are skipped in the non-transposed form (model matrices are often sparse).
pub(crate) fn gemm(
    beta: f64,
    c: &mut DMatrix<f64>,
    alpha: f64,
    a: &DMatrix<f64>,
    transpose_a: bool,
    b: &DMatrix<f64>,
) {
    let rows = c.nrows();
    let inner = b.nrows();
    debug_assert_eq!(if transpose_a { a.ncols() } else { a.nrows() }, rows);
    debug_assert_eq!(if transpose_a { a.nrows() } else { a.ncols() }, inner);
    debug_assert_eq!(b.ncols(), c.ncols());
    let c_values = c.as_mut_slice();
    scale(c_values, beta);
    if rows == 0 || inner == 0 {
        return;
    }
    let (a_values, b_values) = (a.as_slice(), b.as_slice());
    if transpose_a {
        dispatch!(
            inner,
            gemm_tn_fixed,
            gemm_tn_any,
            (c_values, rows, alpha, a_values, b_values, inner)
        );
    } else {
        dispatch!(
            rows,
            gemm_nn_fixed,
            gemm_nn_any,
            (c_values, rows, alpha, a_values, b_values, inner)
        );
    }
}

/// Calls `$fixed::<N>` for `N = $size` in 1..=16, else `$any`.
macro_rules! dispatch {
    ($size:expr, $fixed:ident, $any:ident, ($($argument:expr),*)) => {
        match $size {
            1 => $fixed::<1>($($argument),*),
            2 => $fixed::<2>($($argument),*),
            3 => $fixed::<3>($($argument),*),
            4 => $fixed::<4>($($argument),*),
            5 => $fixed::<5>($($argument),*),
            6 => $fixed::<6>($($argument),*),
            7 => $fixed::<7>($($argument),*),
            8 => $fixed::<8>($($argument),*),
            9 => $fixed::<9>($($argument),*),
            10 => $fixed::<10>($($argument),*),
            11 => $fixed::<11>($($argument),*),
            12 => $fixed::<12>($($argument),*),
            13 => $fixed::<13>($($argument),*),
            14 => $fixed::<14>($($argument),*),
            15 => $fixed::<15>($($argument),*),
            16 => $fixed::<16>($($argument),*),
            _ => $any($($argument),*),
        }
    };
}
use dispatch;

/// `c[:, j] += alpha sum_l a[:, l] b[l, j]` with columns of `a` and `c` of length `R`.
fn gemm_nn_fixed<const R: usize>(
    c: &mut [f64],
    _rows: usize,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    inner: usize,
) {
    let (a_columns, _) = a.as_chunks::<R>();
    let (c_columns, _) = c.as_chunks_mut::<R>();
    for (column, b_column) in c_columns.iter_mut().zip(b.chunks_exact(inner)) {
        for (a_column, b_value) in a_columns.iter().zip(b_column) {
            let factor = alpha * b_value;
            if factor != 0.0 {
                for r in 0..R {
                    column[r] += a_column[r] * factor;
                }
            }
        }
    }
}

fn gemm_nn_any(c: &mut [f64], rows: usize, alpha: f64, a: &[f64], b: &[f64], inner: usize) {
    for (column, b_column) in c.chunks_exact_mut(rows).zip(b.chunks_exact(inner)) {
        for (a_column, b_value) in a.chunks_exact(rows).zip(b_column) {
            let factor = alpha * b_value;
            if factor != 0.0 {
                for (target, value) in column.iter_mut().zip(a_column) {
                    *target += value * factor;
                }
            }
        }
    }
}

/// `c[i, j] += alpha a[:, i]' b[:, j]` with columns of `a` and `b` of length `L`.
fn gemm_tn_fixed<const L: usize>(
    c: &mut [f64],
    rows: usize,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    _inner: usize,
) {
    let (a_columns, _) = a.as_chunks::<L>();
    let (b_columns, _) = b.as_chunks::<L>();
    for (column, b_column) in c.chunks_exact_mut(rows).zip(b_columns) {
        for (target, a_column) in column.iter_mut().zip(a_columns) {
            let mut sum = 0.0;
            for l in 0..L {
                sum += a_column[l] * b_column[l];
            }
            *target += alpha * sum;
        }
    }
}

fn gemm_tn_any(c: &mut [f64], rows: usize, alpha: f64, a: &[f64], b: &[f64], inner: usize) {
    for (column, b_column) in c.chunks_exact_mut(rows).zip(b.chunks_exact(inner)) {
        for (target, a_column) in column.iter_mut().zip(a.chunks_exact(inner)) {
            *target += alpha * dot(a_column, b_column);
        }
    }
}

/// `a . b` over the common length, four lanes at a time.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut sums = [0.0; 4];
    let mut a_chunks = a.chunks_exact(4);
    let mut b_chunks = b.chunks_exact(4);
    for (a4, b4) in (&mut a_chunks).zip(&mut b_chunks) {
        for lane in 0..4 {
            sums[lane] += a4[lane] * b4[lane];
        }
    }
    let mut total = (sums[0] + sums[1]) + (sums[2] + sums[3]);
    for (a, b) in a_chunks.remainder().iter().zip(b_chunks.remainder()) {
        total += a * b;
    }
    total
}

/// `y = beta y + alpha op(a) x`.
pub(crate) fn gemv(
    beta: f64,
    y: &mut DVector<f64>,
    alpha: f64,
    a: &DMatrix<f64>,
    transpose_a: bool,
    x: &DVector<f64>,
) {
    let rows = a.nrows();
    let y_values = y.as_mut_slice();
    scale(y_values, beta);
    if rows == 0 {
        return;
    }
    let (a_values, x_values) = (a.as_slice(), x.as_slice());
    // A matrix-vector product is a matrix product with one column.
    if transpose_a {
        dispatch!(
            rows,
            gemm_tn_fixed,
            gemm_tn_any,
            (y_values, a.ncols(), alpha, a_values, x_values, rows)
        );
    } else {
        dispatch!(
            rows,
            gemm_nn_fixed,
            gemm_nn_any,
            (y_values, rows, alpha, a_values, x_values, a.ncols())
        );
    }
}

fn scale(values: &mut [f64], beta: f64) {
    if beta == 0.0 {
        values.fill(0.0);
    } else if beta != 1.0 {
        for value in values {
            *value *= beta;
        }
    }
}

/// In-place Cholesky factorisation `a = L L'` of a symmetric matrix (lower triangle used and
/// overwritten by `L`). Returns `false` if `a` is not numerically positive definite.
///
/// Left-looking by columns: column `j` takes `- L[i, k] L[j, k]` for `k = 0..j` in that order,
/// each an update of a contiguous column (skipped where `L[j, k]` is zero), then is divided by
/// its pivot. Every entry sees the operations of the dot-product form in the same order, so
/// the factor is the same to the bit (up to the sign of a zero); the contiguous inner loop is
/// what makes it fast (`benches/factorisations.rs`, mpc-core's README).
///
/// # Errors
/// [`NotPositiveDefinite`] naming the first pivot that is not positive and finite; the
/// columns before it hold the factor, the rest is overwritten partly.
pub fn cholesky(a: &mut DMatrix<f64>) -> Result<(), NotPositiveDefinite> {
    let size = a.nrows();
    let values = a.as_mut_slice();
    for j in 0..size {
        let (done, rest) = values.split_at_mut(j * size);
        let column = &mut rest[j..size];
        for k in 0..j {
            let l_jk = done[j + k * size];
            if l_jk == 0.0 {
                continue;
            }
            for (v, l_ik) in column.iter_mut().zip(&done[j + k * size..(k + 1) * size]) {
                *v -= l_ik * l_jk;
            }
        }
        let diagonal = column[0];
        if !(diagonal > 0.0 && diagonal.is_finite()) {
            return Err(NotPositiveDefinite {
                pivot: j,
                value: diagonal,
            });
        }
        let diagonal = diagonal.sqrt();
        column[0] = diagonal;
        for v in &mut column[1..] {
            *v /= diagonal;
        }
    }
    Ok(())
}

/// A Cholesky factorisation met a pivot that is not positive and finite: the matrix is not
/// (numerically) positive definite. Building it never allocates.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("not positive definite: pivot {pivot} is {value}")]
pub struct NotPositiveDefinite {
    /// The row (and column) of the failing pivot.
    pub pivot: usize,
    /// Its value after the updates of the columns before it.
    pub value: f64,
}

/// Solves `L y = b` in place (forward substitution), `L` from [`cholesky`].
pub(crate) fn forward_substitute(l: &DMatrix<f64>, b: &mut [f64]) {
    let size = l.nrows();
    let values = l.as_slice();
    for i in 0..size {
        let mut sum = b[i];
        for k in 0..i {
            sum -= values[i + k * size] * b[k];
        }
        b[i] = sum / values[i + i * size];
    }
}

/// Solves `L' x = y` in place (backward substitution), `L` from [`cholesky`].
pub(crate) fn backward_substitute(l: &DMatrix<f64>, b: &mut [f64]) {
    let size = l.nrows();
    let values = l.as_slice();
    for i in (0..size).rev() {
        let column = &values[i * size..(i + 1) * size];
        let mut sum = b[i];
        for k in i + 1..size {
            sum -= column[k] * b[k];
        }
        b[i] = sum / column[i];
    }
}

/// Solves `L L' x = b` in place, `L` from [`cholesky`].
#[cfg(test)]
pub(crate) fn cholesky_solve(l: &DMatrix<f64>, b: &mut [f64]) {
    forward_substitute(l, b);
    backward_substitute(l, b);
}

/// Solves `L Y = B` in place for every column of `B`.
pub(crate) fn forward_substitute_columns(l: &DMatrix<f64>, b: &mut DMatrix<f64>) {
    let rows = b.nrows();
    if rows == 0 {
        return;
    }
    for column in b.as_mut_slice().chunks_exact_mut(rows) {
        forward_substitute(l, column);
    }
}

/// `target = source'`.
pub(crate) fn transpose_into(source: &DMatrix<f64>, target: &mut DMatrix<f64>) {
    let (rows, cols) = source.shape();
    debug_assert_eq!(target.shape(), (cols, rows));
    let values = source.as_slice();
    let out = target.as_mut_slice();
    for j in 0..cols {
        for i in 0..rows {
            out[j + i * cols] = values[i + j * rows];
        }
    }
}

/// `a = (a + a') / 2`.
pub(crate) fn symmetrize(a: &mut DMatrix<f64>) {
    let size = a.nrows();
    for j in 0..size {
        for i in j + 1..size {
            let mean = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = mean;
            a[(j, i)] = mean;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn matrix(rows: usize, cols: usize, values: &[f64]) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |i, j| {
            values[(i * cols + j) % values.len()] * (1.0 + i as f64 - 0.5 * j as f64)
        })
    }

    proptest! {
        #[test]
        fn gemm_matches_nalgebra(
            values in proptest::collection::vec(-2.0f64..2.0, 12),
            rows in 1usize..9, inner in 1usize..9, cols in 1usize..9,
            transpose_a: bool, beta in -1.0f64..1.0,
        ) {
            let a = if transpose_a { matrix(inner, rows, &values) } else { matrix(rows, inner, &values) };
            let b = matrix(inner, cols, &values);
            let mut c = matrix(rows, cols, &values);
            let op_a = if transpose_a { a.transpose() } else { a.clone() };
            let expected = &c * beta + 0.7 * &op_a * &b;
            gemm(beta, &mut c, 0.7, &a, transpose_a, &b);
            prop_assert!((c - expected).amax() < 1e-12);
        }

        #[test]
        fn gemv_matches_nalgebra(values in proptest::collection::vec(-2.0f64..2.0, 12), rows in 1usize..9, cols in 1usize..9, transpose: bool) {
            let a = matrix(rows, cols, &values);
            let x = DVector::from_fn(if transpose { rows } else { cols }, |i, _| values[i % 12]);
            let mut y = DVector::from_fn(if transpose { cols } else { rows }, |i, _| values[(i + 3) % 12]);
            let expected = if transpose { &y * 0.5 - a.transpose() * &x } else { &y * 0.5 - &a * &x };
            gemv(0.5, &mut y, -1.0, &a, transpose, &x);
            prop_assert!((y - expected).amax() < 1e-12);
        }

        #[test]
        fn cholesky_solves_spd_systems(values in proptest::collection::vec(-2.0f64..2.0, 12), size in 1usize..9) {
            let root = matrix(size, size, &values);
            let spd = &root * root.transpose() + DMatrix::identity(size, size);
            let rhs = DVector::from_fn(size, |i, _| values[i % 12]);
            let mut factor = spd.clone();
            prop_assert!(cholesky(&mut factor).is_ok());
            let mut solution = rhs.clone();
            cholesky_solve(&factor, solution.as_mut_slice());
            prop_assert!((&spd * solution - rhs).amax() < 1e-9);
        }
    }

    #[test]
    fn cholesky_rejects_indefinite_naming_the_pivot() {
        // The second pivot is 1 - 2^2 = -3.
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert_eq!(
            cholesky(&mut a),
            Err(NotPositiveDefinite {
                pivot: 1,
                value: -3.0
            })
        );
    }
}
