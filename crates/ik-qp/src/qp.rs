//! A small dense strictly convex QP solver: the dual active-set method of Goldfarb and Idnani.
//!
//! Solves
//!
//! ```text
//! minimise   1/2 z^T H z + f^T z
//! subject to A z <= b
//! ```
//!
//! for a symmetric positive definite `H` (the form of eq 2.31). The sizes are compile-time constants
//! (`N` variables, `M` rows): every matrix lives on the stack, so a solve allocates nothing.
//!
//! The method starts from the unconstrained minimiser `-H^-1 f` (dual feasible) and adds the most
//! violated constraint, dropping active constraints whose multipliers would turn negative, until the
//! primal point is feasible. With a few variables it needs a handful of iterations; each one
//! rebuilds the orthogonal basis of the active normals in the metric of `H` from scratch by modified
//! Gram-Schmidt (no incremental factor updates, so no accumulated rounding).
//!
//! Reference: D. Goldfarb and A. Idnani, "A numerically stable dual method for solving strictly
//! convex quadratic programs", Mathematical Programming 27 (1983) 1-33.

use nalgebra::{SMatrix, SVector};

/// Why a QP could not be solved.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum QpError {
    /// The Hessian is not (numerically) positive definite.
    #[error(
        "QP Hessian is not positive definite (Cholesky failed at pivot {pivot}, value {value:e})"
    )]
    NotPositiveDefinite {
        /// Index of the failing pivot.
        pivot: usize,
        /// The non-positive pivot value.
        value: f64,
    },
    /// The constraints admit no point (a violated constraint cannot be satisfied).
    #[error("QP constraints are infeasible (row {row} cannot be satisfied)")]
    Infeasible {
        /// The row that could not be added.
        row: usize,
    },
    /// The iteration limit was reached (numerical cycling).
    #[error("QP active-set iteration limit of {limit} reached")]
    IterationLimit {
        /// The limit.
        limit: usize,
    },
    /// A datum is NaN or infinite.
    #[error("QP data contains a non-finite value in {field}")]
    NonFinite {
        /// Which datum: "hessian", "linear_cost", "constraint_matrix" or "constraint_bound".
        field: &'static str,
    },
}

/// The result of a solve, kept inside the solver (read it through [`DenseQp::solution`] and friends).
#[derive(Debug, Clone, Copy)]
struct Outcome<const N: usize, const M: usize> {
    z: SVector<f64, N>,
    multipliers: SVector<f64, M>,
    active: [bool; M],
    iterations: usize,
}

/// Dense QP of fixed size with its data and workspace. Build once; per solve, overwrite the data
/// ([`DenseQp::hessian_mut`], [`DenseQp::linear_cost_mut`], [`DenseQp::constraint_matrix_mut`],
/// [`DenseQp::constraint_bound_mut`]) and call [`DenseQp::solve`].
#[derive(Debug, Clone)]
pub struct DenseQp<const N: usize, const M: usize> {
    hessian: SMatrix<f64, N, N>,
    linear_cost: SVector<f64, N>,
    constraint_matrix: SMatrix<f64, M, N>,
    constraint_bound: SVector<f64, M>,
    /// Feasibility tolerance on the normalised violation `(a_i^T z - b_i) / |a_i|`.
    tolerance: f64,
    /// Maximum number of active-set changes per solve.
    iteration_limit: usize,
    // Workspace.
    cholesky: SMatrix<f64, N, N>,
    /// Columns: L^-1 a_i for every row i.
    transformed_normals: SMatrix<f64, N, M>,
    row_norms: SVector<f64, M>,
    basis: SMatrix<f64, N, N>,
    triangular: SMatrix<f64, N, N>,
    outcome: Outcome<N, M>,
}

impl<const N: usize, const M: usize> Default for DenseQp<N, M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize, const M: usize> DenseQp<N, M> {
    /// A QP with zero data (set it before solving), tolerance 1e-10 and iteration limit
    /// `10 (N + M)`.
    pub fn new() -> Self {
        Self {
            hessian: SMatrix::identity(),
            linear_cost: SVector::zeros(),
            constraint_matrix: SMatrix::zeros(),
            constraint_bound: SVector::zeros(),
            tolerance: 1e-10,
            iteration_limit: 10 * (N + M),
            cholesky: SMatrix::zeros(),
            transformed_normals: SMatrix::zeros(),
            row_norms: SVector::zeros(),
            basis: SMatrix::zeros(),
            triangular: SMatrix::zeros(),
            outcome: Outcome {
                z: SVector::zeros(),
                multipliers: SVector::zeros(),
                active: [false; M],
                iterations: 0,
            },
        }
    }

    /// The Hessian `H` (symmetric positive definite; only the lower triangle is read).
    pub fn hessian_mut(&mut self) -> &mut SMatrix<f64, N, N> {
        &mut self.hessian
    }
    /// The linear cost `f`.
    pub fn linear_cost_mut(&mut self) -> &mut SVector<f64, N> {
        &mut self.linear_cost
    }
    /// The constraint matrix `A` (rows `a_i^T`).
    pub fn constraint_matrix_mut(&mut self) -> &mut SMatrix<f64, M, N> {
        &mut self.constraint_matrix
    }
    /// The constraint bound `b`.
    pub fn constraint_bound_mut(&mut self) -> &mut SVector<f64, M> {
        &mut self.constraint_bound
    }
    /// The Hessian as currently set.
    pub fn hessian(&self) -> &SMatrix<f64, N, N> {
        &self.hessian
    }
    /// The linear cost as currently set.
    pub fn linear_cost(&self) -> &SVector<f64, N> {
        &self.linear_cost
    }
    /// The constraint matrix as currently set.
    pub fn constraint_matrix(&self) -> &SMatrix<f64, M, N> {
        &self.constraint_matrix
    }
    /// The constraint bound as currently set.
    pub fn constraint_bound(&self) -> &SVector<f64, M> {
        &self.constraint_bound
    }

    /// The minimiser of the last successful solve.
    pub fn solution(&self) -> &SVector<f64, N> {
        &self.outcome.z
    }
    /// Lagrange multipliers of the last successful solve (`>= 0`; zero for inactive rows), so that
    /// `H z + f + A^T multipliers = 0`.
    pub fn multipliers(&self) -> &SVector<f64, M> {
        &self.outcome.multipliers
    }
    /// Which rows are in the final active set.
    pub fn active(&self) -> &[bool; M] {
        &self.outcome.active
    }
    /// Number of active-set changes of the last solve.
    pub fn iterations(&self) -> usize {
        self.outcome.iterations
    }

    /// Factor `H = L L^T` into `self.cholesky` (lower triangle).
    fn factor(&mut self) -> Result<(), QpError> {
        let h = &self.hessian;
        let l = &mut self.cholesky;
        l.fill(0.0);
        for j in 0..N {
            let mut diagonal = h[(j, j)];
            for k in 0..j {
                diagonal -= l[(j, k)] * l[(j, k)];
            }
            // Relative pivot test: a pivot this small against the diagonal is singular.
            if diagonal <= 1e-14 * h[(j, j)].abs().max(f64::MIN_POSITIVE) || diagonal <= 0.0 {
                return Err(QpError::NotPositiveDefinite {
                    pivot: j,
                    value: diagonal,
                });
            }
            let pivot = diagonal.sqrt();
            l[(j, j)] = pivot;
            for i in (j + 1)..N {
                let mut value = h[(i, j)];
                for k in 0..j {
                    value -= l[(i, k)] * l[(j, k)];
                }
                l[(i, j)] = value / pivot;
            }
        }
        Ok(())
    }

    /// Solve `L y = v` in place.
    fn forward(l: &SMatrix<f64, N, N>, v: &mut SVector<f64, N>) {
        for i in 0..N {
            let mut value = v[i];
            for k in 0..i {
                value -= l[(i, k)] * v[k];
            }
            v[i] = value / l[(i, i)];
        }
    }

    /// Solve `L^T y = v` in place.
    fn backward(l: &SMatrix<f64, N, N>, v: &mut SVector<f64, N>) {
        for i in (0..N).rev() {
            let mut value = v[i];
            for k in (i + 1)..N {
                value -= l[(k, i)] * v[k];
            }
            v[i] = value / l[(i, i)];
        }
    }

    /// Orthonormalise the transformed normals of `active_rows` (in order) into `self.basis`
    /// (first `count` columns) with `self.triangular` upper triangular, `B = Q R`.
    fn orthonormalise(&mut self, active_rows: &[usize]) -> bool {
        for (column, &row) in active_rows.iter().enumerate() {
            let mut v: SVector<f64, N> = self.transformed_normals.column(row).into_owned();
            let original = v.norm();
            for previous in 0..column {
                let q = self.basis.column(previous);
                let projection = q.dot(&v);
                self.triangular[(previous, column)] = projection;
                v -= q * projection;
            }
            // Re-orthogonalise once (twice is enough, Giraud et al.).
            for previous in 0..column {
                let q = self.basis.column(previous);
                let projection = q.dot(&v);
                self.triangular[(previous, column)] += projection;
                v -= q * projection;
            }
            let norm = v.norm();
            if norm <= 1e-13 * original.max(f64::MIN_POSITIVE) {
                return false;
            }
            self.triangular[(column, column)] = norm;
            self.basis.set_column(column, &(v / norm));
        }
        true
    }

    /// The minimiser with `active_rows` held as equalities, and its multipliers, from the current
    /// factorisation: in `y = L^T z`, `y = -(I - Q Q^T) g + Q R^-T b_A`, `R u = -(Q^T g + R^-T b_A)`
    /// with `g = L^-1 f` and `L^-1 A_A^T = Q R`. Leaves `z` untouched if the basis degenerates.
    fn refine(&mut self, active_rows: &[usize], z: &mut SVector<f64, N>, multipliers: &mut [f64]) {
        let count = active_rows.len();
        if !self.orthonormalise(active_rows) {
            return;
        }
        let mut g = self.linear_cost;
        Self::forward(&self.cholesky, &mut g);
        // beta = R^-T b_A (forward substitution, R^T lower triangular).
        let mut beta = SVector::<f64, N>::zeros();
        for i in 0..count {
            let mut value = self.constraint_bound[active_rows[i]];
            for k in 0..i {
                value -= self.triangular[(k, i)] * beta[k];
            }
            beta[i] = value / self.triangular[(i, i)];
        }
        let mut y = -g;
        let mut right = SVector::<f64, N>::zeros();
        for column in 0..count {
            let q = self.basis.column(column);
            let coefficient = q.dot(&g) + beta[column];
            right[column] = -coefficient;
            y += q * coefficient;
        }
        // u = R^-1 right (back substitution).
        for i in (0..count).rev() {
            let mut value = right[i];
            for (k, multiplier) in multipliers.iter().enumerate().take(count).skip(i + 1) {
                value -= self.triangular[(i, k)] * multiplier;
            }
            multipliers[i] = value / self.triangular[(i, i)];
        }
        for multiplier in multipliers.iter_mut() {
            *multiplier = multiplier.max(0.0);
        }
        Self::backward(&self.cholesky, &mut y);
        *z = y;
    }

    /// Solve the QP with the current data.
    ///
    /// # Errors
    /// [`QpError::NotPositiveDefinite`] if `H` is not positive definite, [`QpError::Infeasible`] if
    /// the constraints admit no point, [`QpError::IterationLimit`] on numerical cycling,
    /// [`QpError::NonFinite`] for NaN or infinite data.
    pub fn solve(&mut self) -> Result<&SVector<f64, N>, QpError> {
        if !self.hessian.iter().all(|v| v.is_finite()) {
            return Err(QpError::NonFinite { field: "hessian" });
        }
        if !self.linear_cost.iter().all(|v| v.is_finite()) {
            return Err(QpError::NonFinite {
                field: "linear_cost",
            });
        }
        if !self.constraint_matrix.iter().all(|v| v.is_finite()) {
            return Err(QpError::NonFinite {
                field: "constraint_matrix",
            });
        }
        if self
            .constraint_bound
            .iter()
            .any(|v| v.is_nan() || *v == f64::NEG_INFINITY)
        {
            return Err(QpError::NonFinite {
                field: "constraint_bound",
            });
        }
        self.factor()?;

        // Transformed normals c_i = L^-1 a_i and row norms.
        for row in 0..M {
            let mut v: SVector<f64, N> = self.constraint_matrix.row(row).transpose();
            self.row_norms[row] = v.norm();
            Self::forward(&self.cholesky, &mut v);
            self.transformed_normals.set_column(row, &v);
        }

        // A zero row with a negative bound can never be satisfied.
        for row in 0..M {
            if self.row_norms[row] == 0.0 && self.constraint_bound[row] < -self.tolerance {
                return Err(QpError::Infeasible { row });
            }
        }

        // Unconstrained minimiser z = -H^-1 f.
        let mut z = -self.linear_cost;
        Self::forward(&self.cholesky, &mut z);
        Self::backward(&self.cholesky, &mut z);

        let mut active_rows = [0usize; N];
        let mut active_multipliers = [0.0f64; N];
        let mut count = 0usize;
        let mut in_active = [false; M];
        // Rows found violated only by rounding while dependent on the active set.
        let mut tolerated = [false; M];
        let mut iterations = 0usize;

        loop {
            // Most violated constraint (normalised).
            let mut worst_row = None;
            let mut worst_violation = self.tolerance;
            for row in 0..M {
                if in_active[row] || tolerated[row] || self.row_norms[row] == 0.0 {
                    continue;
                }
                let bound = self.constraint_bound[row];
                if bound == f64::INFINITY {
                    continue;
                }
                let scale = self.row_norms[row] * (1.0 + z.norm());
                let violation =
                    (self.constraint_matrix.row(row).transpose().dot(&z) - bound) / scale;
                if violation > worst_violation {
                    worst_violation = violation;
                    worst_row = Some(row);
                }
            }
            let Some(added) = worst_row else {
                break;
            };

            let mut added_multiplier = 0.0f64;
            loop {
                iterations += 1;
                if iterations > self.iteration_limit {
                    return Err(QpError::IterationLimit {
                        limit: self.iteration_limit,
                    });
                }
                if !self.orthonormalise(&active_rows[..count]) {
                    // Active normals became dependent through rounding: cannot continue safely.
                    return Err(QpError::IterationLimit { limit: iterations });
                }
                let w: SVector<f64, N> = self.transformed_normals.column(added).into_owned();
                // Projection of w on the active span and the remainder d = w - Q Q^T w.
                let mut coefficients = SVector::<f64, N>::zeros();
                let mut d = w;
                for column in 0..count {
                    let q = self.basis.column(column);
                    coefficients[column] = q.dot(&w);
                }
                for column in 0..count {
                    d -= self.basis.column(column) * coefficients[column];
                }
                // Dual direction r = R^-1 Q^T w (back substitution).
                let mut r = SVector::<f64, N>::zeros();
                for i in (0..count).rev() {
                    let mut value = coefficients[i];
                    for k in (i + 1)..count {
                        value -= self.triangular[(i, k)] * r[k];
                    }
                    r[i] = value / self.triangular[(i, i)];
                }
                let d_squared = d.norm_squared();
                let primal_step_exists = d_squared > 1e-24 * w.norm_squared().max(1e-300);

                // Partial (dual) step: largest t keeping active multipliers non-negative.
                let mut dual_step = f64::INFINITY;
                let mut dropped = None;
                for position in 0..count {
                    if r[position] > 0.0 {
                        let t = active_multipliers[position] / r[position];
                        if t < dual_step {
                            dual_step = t;
                            dropped = Some(position);
                        }
                    }
                }
                // Full (primal) step: makes the added constraint hold with equality.
                let violation = self.constraint_matrix.row(added).transpose().dot(&z)
                    - self.constraint_bound[added];
                let primal_step = if primal_step_exists {
                    violation / d_squared
                } else {
                    f64::INFINITY
                };

                let step = primal_step.min(dual_step);
                if !step.is_finite() {
                    // Dependent on the active set with no multiplier to trade: infeasible, unless
                    // the violation is at rounding level (drift along a parallel active row).
                    let scale = self.row_norms[added] * (1.0 + z.norm());
                    if added_multiplier == 0.0 && violation / scale <= 1e3 * self.tolerance {
                        tolerated[added] = true;
                        break;
                    }
                    return Err(QpError::Infeasible { row: added });
                }
                if primal_step_exists {
                    // z += t * (-L^-T d)
                    let mut direction = d;
                    Self::backward(&self.cholesky, &mut direction);
                    z -= direction * step;
                }
                for position in 0..count {
                    active_multipliers[position] -= step * r[position];
                }
                added_multiplier += step;

                if primal_step_exists && primal_step <= dual_step {
                    // Full step: the added constraint joins the active set.
                    if count == N {
                        return Err(QpError::IterationLimit { limit: iterations });
                    }
                    active_rows[count] = added;
                    active_multipliers[count] = added_multiplier;
                    in_active[added] = true;
                    count += 1;
                    // Recompute the point and multipliers of this active set exactly, so that
                    // rounding does not accumulate along the iterations.
                    self.refine(
                        &active_rows[..count],
                        &mut z,
                        &mut active_multipliers[..count],
                    );
                    break;
                }
                // Partial step: drop the blocking constraint and try again.
                let Some(position) = dropped else {
                    return Err(QpError::Infeasible { row: added });
                };
                in_active[active_rows[position]] = false;
                for shifted in position..(count - 1) {
                    active_rows[shifted] = active_rows[shifted + 1];
                    active_multipliers[shifted] = active_multipliers[shifted + 1];
                }
                count -= 1;
            }
        }

        let mut multipliers = SVector::<f64, M>::zeros();
        let mut active = [false; M];
        for position in 0..count {
            multipliers[active_rows[position]] = active_multipliers[position].max(0.0);
            active[active_rows[position]] = true;
        }
        self.outcome = Outcome {
            z,
            multipliers,
            active,
            iterations,
        };
        Ok(&self.outcome.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn unconstrained_minimum_when_no_row_binds() {
        let mut qp = DenseQp::<2, 1>::new();
        *qp.hessian_mut() = Matrix2::new(2.0, 0.0, 0.0, 4.0);
        *qp.linear_cost_mut() = Vector2::new(-2.0, -4.0);
        qp.constraint_matrix_mut().copy_from_slice(&[1.0, 1.0]);
        qp.constraint_bound_mut()[0] = 10.0;
        let z = *qp.solve().expect("solvable");
        assert!((z - Vector2::new(1.0, 1.0)).norm() < 1e-12);
        assert_eq!(qp.iterations(), 0);
    }

    #[test]
    fn projection_onto_a_half_plane_closed_form() {
        // min |z - (1, 1)|^2 / 2 s.t. z1 + z2 <= 1 -> z = (0.5, 0.5), multiplier 0.5.
        let mut qp = DenseQp::<2, 1>::new();
        *qp.hessian_mut() = Matrix2::identity();
        *qp.linear_cost_mut() = Vector2::new(-1.0, -1.0);
        qp.constraint_matrix_mut().copy_from_slice(&[1.0, 1.0]);
        qp.constraint_bound_mut()[0] = 1.0;
        let z = *qp.solve().expect("solvable");
        assert!((z - Vector2::new(0.5, 0.5)).norm() < 1e-12);
        assert!((qp.multipliers()[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn infeasible_box_is_reported() {
        let mut qp = DenseQp::<1, 2>::new();
        qp.hessian_mut()[(0, 0)] = 1.0;
        qp.constraint_matrix_mut().copy_from_slice(&[1.0, -1.0]);
        // z <= -1 and z >= 1.
        qp.constraint_bound_mut().copy_from_slice(&[-1.0, -1.0]);
        assert!(matches!(qp.solve(), Err(QpError::Infeasible { .. })));
    }

    #[test]
    fn indefinite_hessian_is_reported() {
        let mut qp = DenseQp::<2, 1>::new();
        *qp.hessian_mut() = Matrix2::new(1.0, 0.0, 0.0, -1.0);
        assert!(matches!(
            qp.solve(),
            Err(QpError::NotPositiveDefinite { pivot: 1, .. })
        ));
    }

    #[test]
    fn non_finite_data_is_reported() {
        let mut qp = DenseQp::<2, 1>::new();
        qp.linear_cost_mut()[1] = f64::NAN;
        assert!(matches!(
            qp.solve(),
            Err(QpError::NonFinite {
                field: "linear_cost"
            })
        ));
    }
}
