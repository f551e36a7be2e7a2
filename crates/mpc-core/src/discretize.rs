//! Zero-order-hold discretisation of a continuous linear model (thesis eqs 2.63-2.65).
//!
//! With the input held constant over each interval of length `h`,
//! `x(t+h) = e^(A_c h) x(t) + (int_0^h e^(A_c s) ds) B_c u(t)`, so `A = e^(A_c h)` and
//! `B = int_0^h e^(A_c s) ds B_c` (eq 2.65). Both come exactly (to rounding) from one matrix
//! exponential of the augmented matrix:
//!
//! ```text
//! exp( [A_c  B_c] h )  =  [A  B]
//!      [ 0    0 ]         [0  I]
//! ```
//!
//! The exponential is computed by scaling and squaring with a Taylor series (eq 2.64) on the
//! scaled matrix, whose norm is at most 1/2, so 20 terms reach double precision. [`Discretizer`]
//! keeps its work matrices and allocates nothing per call.

use nalgebra::DMatrix;

use crate::Error;
use crate::dense::gemm;

/// Largest number of squarings accepted (a norm of `A_c h` up to about `2^40`).
const MAX_SQUARINGS: i32 = 40;
/// Taylor terms on the scaled matrix (norm <= 1/2): `0.5^21 / 21! ~ 1e-26`.
const TAYLOR_TERMS: usize = 20;

/// Discretises `(A_c, B_c)` by zero-order hold without allocating (after construction).
#[derive(Debug, Clone)]
pub struct Discretizer {
    n: usize,
    m: usize,
    augmented: DMatrix<f64>,
    term: DMatrix<f64>,
    product: DMatrix<f64>,
    sum: DMatrix<f64>,
}

impl Discretizer {
    /// Work space for `n` states and `m` inputs.
    pub fn new(state_dimension: usize, input_dimension: usize) -> Self {
        let size = state_dimension + input_dimension;
        Self {
            n: state_dimension,
            m: input_dimension,
            augmented: DMatrix::zeros(size, size),
            term: DMatrix::zeros(size, size),
            product: DMatrix::zeros(size, size),
            sum: DMatrix::zeros(size, size),
        }
    }

    /// Writes the ZOH discretisation of `(A_c, B_c)` over `interval` seconds (eqs 2.63-2.65) into
    /// `a` (`n x n`) and `b` (`n x m`).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for wrong sizes, [`Error::NonFinite`] for NaN or infinite
    /// entries, [`Error::InvalidValue`] for a non-positive or non-finite `interval` or a model so
    /// stiff that `|A_c h|` exceeds about `1e12`.
    pub fn discretize(
        &mut self,
        continuous_a: &DMatrix<f64>,
        continuous_b: &DMatrix<f64>,
        interval: f64,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) -> Result<(), Error> {
        let (n, m) = (self.n, self.m);
        check_shape("continuous_a", continuous_a, n, n)?;
        check_shape("continuous_b", continuous_b, n, m)?;
        check_shape("a", a, n, n)?;
        check_shape("b", b, n, m)?;
        check_matrix_finite("continuous_a", continuous_a)?;
        check_matrix_finite("continuous_b", continuous_b)?;
        if !(interval.is_finite() && interval > 0.0) {
            return Err(Error::InvalidValue {
                field: "interval",
                index: 0,
                value: interval,
                reason: "the sample interval must be finite and > 0 seconds",
            });
        }

        // M = [A_c B_c; 0 0] h, scaled by 2^-s so that its 1-norm is at most 1/2.
        self.augmented.fill(0.0);
        let mut norm: f64 = 0.0;
        for j in 0..n + m {
            let mut column = 0.0;
            for i in 0..n {
                let value = if j < n {
                    continuous_a[(i, j)]
                } else {
                    continuous_b[(i, j - n)]
                } * interval;
                self.augmented[(i, j)] = value;
                column += value.abs();
            }
            norm = norm.max(column);
        }
        let squarings = if norm > 0.5 {
            (norm / 0.5).log2().ceil() as i32
        } else {
            0
        };
        if squarings > MAX_SQUARINGS {
            return Err(Error::InvalidValue {
                field: "continuous_a",
                index: 0,
                value: norm,
                reason: "|A_c h| is too large to discretise (the model is too stiff for this interval)",
            });
        }
        self.augmented *= 0.5f64.powi(squarings);

        // Taylor series: sum_k M^k / k! (eq 2.64), until the terms no longer change the sum.
        // (The products use this crate's small-matrix kernel: nalgebra's would allocate.)
        self.sum.fill_with_identity();
        self.term.fill_with_identity();
        for k in 1..=TAYLOR_TERMS {
            gemm(
                0.0,
                &mut self.product,
                1.0 / k as f64,
                &self.term,
                false,
                &self.augmented,
            );
            std::mem::swap(&mut self.term, &mut self.product);
            self.sum += &self.term;
            if self.term.amax() <= f64::EPSILON * 1e-3 {
                break;
            }
        }
        for _ in 0..squarings {
            gemm(0.0, &mut self.product, 1.0, &self.sum, false, &self.sum);
            std::mem::swap(&mut self.sum, &mut self.product);
        }

        for j in 0..n {
            for i in 0..n {
                a[(i, j)] = self.sum[(i, j)];
            }
        }
        for j in 0..m {
            for i in 0..n {
                b[(i, j)] = self.sum[(i, n + j)];
            }
        }
        Ok(())
    }
}

/// The ZOH discretisation `(A, B)` of `(A_c, B_c)` over `interval` seconds (eqs 2.63-2.65).
///
/// Allocates its result; use [`Discretizer`] in a control loop.
///
/// ```
/// use mpc_core::{discretize_zoh, nalgebra::DMatrix};
/// // A first-order lag x' = (u - x) / tau: A = e^(-h/tau), B = 1 - e^(-h/tau).
/// let tau = 0.1;
/// let (a, b) = discretize_zoh(
///     &DMatrix::from_element(1, 1, -1.0 / tau),
///     &DMatrix::from_element(1, 1, 1.0 / tau),
///     0.02,
/// )?;
/// assert!((a[(0, 0)] - (-0.2f64).exp()).abs() < 1e-14);
/// assert!((b[(0, 0)] - (1.0 - (-0.2f64).exp())).abs() < 1e-14);
/// # Ok::<(), mpc_core::Error>(())
/// ```
///
/// # Errors
/// As [`Discretizer::discretize`].
pub fn discretize_zoh(
    continuous_a: &DMatrix<f64>,
    continuous_b: &DMatrix<f64>,
    interval: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), Error> {
    let n = continuous_a.nrows();
    let m = continuous_b.ncols();
    let mut a = DMatrix::zeros(n, n);
    let mut b = DMatrix::zeros(n, m);
    Discretizer::new(n, m).discretize(continuous_a, continuous_b, interval, &mut a, &mut b)?;
    Ok((a, b))
}

pub(crate) fn check_shape(
    field: &'static str,
    matrix: &DMatrix<f64>,
    rows: usize,
    cols: usize,
) -> Result<(), Error> {
    if matrix.nrows() != rows {
        return Err(Error::DimensionMismatch {
            field,
            expected: rows,
            actual: matrix.nrows(),
        });
    }
    if matrix.ncols() != cols {
        return Err(Error::DimensionMismatch {
            field,
            expected: cols,
            actual: matrix.ncols(),
        });
    }
    Ok(())
}

pub(crate) fn check_matrix_finite(field: &'static str, matrix: &DMatrix<f64>) -> Result<(), Error> {
    for i in 0..matrix.nrows() {
        for j in 0..matrix.ncols() {
            let value = matrix[(i, j)];
            if !value.is_finite() {
                return Err(Error::NonFinite {
                    field,
                    index: i * matrix.ncols() + j,
                    value,
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed form of the hydraulic cylinder model (eq 3.26) for one cylinder.
    #[test]
    fn cylinder_model_matches_closed_form() {
        let (area, tau, h) = (1.963e-3, 0.1, 0.02);
        let ac = DMatrix::from_row_slice(2, 2, &[0.0, 1.0 / area, 0.0, -1.0 / tau]);
        let bc = DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / tau]);
        let (a, b) = discretize_zoh(&ac, &bc, h).expect("valid model");
        let decay = (-h / tau).exp();
        let expected_a = [1.0, tau * (1.0 - decay) / area, 0.0, decay];
        let expected_b = [(h - tau * (1.0 - decay)) / area, 1.0 - decay];
        for (value, expected) in a.transpose().iter().zip(expected_a) {
            assert!(
                (value - expected).abs() <= 1e-12 * expected.abs().max(1.0),
                "{value} vs {expected}"
            );
        }
        for (value, expected) in b.iter().zip(expected_b) {
            assert!(
                (value - expected).abs() <= 1e-12 * expected.abs().max(1.0),
                "{value} vs {expected}"
            );
        }
    }

    #[test]
    fn double_integrator_matches_closed_form() {
        let ac = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let bc = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let h = 0.3;
        let (a, b) = discretize_zoh(&ac, &bc, h).expect("valid model");
        assert!((a - DMatrix::from_row_slice(2, 2, &[1.0, h, 0.0, 1.0])).amax() < 1e-15);
        assert!((b - DMatrix::from_row_slice(2, 1, &[h * h / 2.0, h])).amax() < 1e-15);
    }

    proptest::proptest! {
        /// Random (also unstable and stiff-ish) models: `[A B; 0 I]` must equal the exponential of
        /// the augmented matrix computed by nalgebra's independent Pade implementation.
        #[test]
        fn matches_nalgebra_exponential(
            values in proptest::collection::vec(-1.0f64..1.0, 30),
            n in 1usize..5,
            m in 1usize..3,
            log_interval in -3.0f64..1.0,
            magnitude in 0.1f64..30.0,
        ) {
            let interval = 10f64.powf(log_interval);
            let ac = DMatrix::from_fn(n, n, |i, j| magnitude * values[(i * 5 + j) % 30]);
            let bc = DMatrix::from_fn(n, m, |i, j| values[(i * 3 + j + 17) % 30]);
            let (a, b) = discretize_zoh(&ac, &bc, interval).expect("valid model");
            let mut augmented = DMatrix::zeros(n + m, n + m);
            augmented.view_mut((0, 0), (n, n)).copy_from(&(&ac * interval));
            augmented.view_mut((0, n), (n, m)).copy_from(&(&bc * interval));
            let exponential = augmented.exp();
            let scale = exponential.amax().max(1.0);
            proptest::prop_assert!((&a - exponential.view((0, 0), (n, n))).amax() <= 1e-11 * scale);
            proptest::prop_assert!((&b - exponential.view((0, n), (n, m))).amax() <= 1e-11 * scale);
        }
    }

    #[test]
    fn rejects_bad_input() {
        let ac = DMatrix::from_element(1, 1, f64::NAN);
        let bc = DMatrix::from_element(1, 1, 1.0);
        assert!(matches!(
            discretize_zoh(&ac, &bc, 0.1),
            Err(Error::NonFinite {
                field: "continuous_a",
                ..
            })
        ));
        let ac = DMatrix::from_element(1, 1, -1.0);
        assert!(matches!(
            discretize_zoh(&ac, &bc, -0.1),
            Err(Error::InvalidValue {
                field: "interval",
                ..
            })
        ));
        assert!(matches!(
            discretize_zoh(&ac, &DMatrix::zeros(2, 1), 0.1),
            Err(Error::DimensionMismatch {
                field: "continuous_b",
                ..
            })
        ));
    }
}
