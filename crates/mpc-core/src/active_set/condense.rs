//! The condensed problem of the active-set backend: the states eliminated through the model,
//! `x~_k = Gamma_k U + c_k` (eq 2.67 substituted), the objective in `U = [u~_0..u~_{N-1}]`
//!
//! ```text
//! 1/2 U' H U + f' U,   H = sum_k 2 Gamma_k' Q~_k Gamma_k + (input and move terms),  H = L L'
//! ```
//!
//! and the change of variables `v = L' U`, in which a row `g' U <= b` reads `w . v <= b` with
//! `w = L^-1 g`, and the unconstrained minimiser is `v_0 = -L^-1 f`. `Gamma`, `H` and `L`
//! depend on the model only and are rebuilt when it changes; `c_k`, `f` and `v_0` every step.
//! Allocation-free after construction.

use nalgebra::{DMatrix, DVector};

use std::ops::Range;

use super::factor::Factor;
use super::rows::{Row, RowCatalogue};
use crate::dense;
use crate::problem::{ProblemData, StepData};

pub(crate) struct Condensed {
    pub n: usize,
    pub m: usize,
    pub horizon: usize,
    /// `N m`, the number of variables.
    pub variables: usize,
    /// `Gamma_k`, `k = 1..N` at index `k - 1` (`n x N m`; columns `k m..` are zero).
    gamma: Vec<DMatrix<f64>>,
    /// `c_k`, `k = 1..N` at index `k - 1`.
    offset: Vec<DVector<f64>>,
    /// `L`, the Cholesky factor of `H` (lower triangle).
    factor: DMatrix<f64>,
    /// `L` row by row (the rows of `L` contiguous, for the forward substitutions).
    rows: Vec<f64>,
    /// `v_0 = -L^-1 f`.
    pub unconstrained: Vec<f64>,
    work_gamma: DMatrix<f64>,
    work_state: DVector<f64>,
    work_weighted: DVector<f64>,
    work_gradient: DVector<f64>,
    /// Per column of the current `Gamma_k`: the states it reaches, one bit each.
    supports: Vec<u64>,
}

impl Condensed {
    pub(crate) fn new(problem: &ProblemData) -> Self {
        let (n, m, horizon) = (problem.n, problem.m, problem.horizon);
        let variables = horizon * m;
        Self {
            n,
            m,
            horizon,
            variables,
            gamma: vec![DMatrix::zeros(n, variables); horizon],
            offset: vec![DVector::zeros(n); horizon],
            factor: DMatrix::zeros(variables, variables),
            rows: vec![0.0; variables * variables],
            unconstrained: vec![0.0; variables],
            work_gamma: DMatrix::zeros(n, variables),
            work_state: DVector::zeros(n),
            work_weighted: DVector::zeros(n),
            work_gradient: DVector::zeros(variables),
            supports: vec![0; variables],
        }
    }

    /// Rebuilds `Gamma`, `H` and its factor from the model. Returns `false` if `H` is not
    /// numerically positive definite.
    ///
    /// `Gamma_k` has nonzero columns only for the inputs before stage `k` and the model's zeros
    /// are skipped; only the lower triangle of `H` is formed (the factorisation reads no more).
    pub(crate) fn update_model(&mut self, problem: &ProblemData, data: &StepData) -> bool {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        for k in 0..horizon {
            let (before, after) = self.gamma.split_at_mut(k);
            let current = after[0].as_mut_slice();
            current.fill(0.0);
            if k > 0 {
                let previous = before[k - 1].as_slice();
                let a = data.a[k].as_slice();
                for j in 0..k * m {
                    let column = &previous[j * n..(j + 1) * n];
                    let target = &mut current[j * n..(j + 1) * n];
                    for (c, &x) in column.iter().enumerate() {
                        if x != 0.0 {
                            for (r, value) in target.iter_mut().enumerate() {
                                *value += a[c * n + r] * x;
                            }
                        }
                    }
                }
            }
            let b = data.b[k].as_slice();
            current[k * m * n..(k + 1) * m * n].copy_from_slice(b);
        }
        let size = self.variables;
        self.factor.fill(0.0);
        for k in 0..horizon {
            let columns = (k + 1) * m;
            let weight = problem.stage_state_weight(k + 1).as_slice();
            let gamma = self.gamma[k].as_slice();
            let weighted = self.work_gamma.as_mut_slice();
            for j in 0..columns {
                let column = &gamma[j * n..(j + 1) * n];
                let target = &mut weighted[j * n..(j + 1) * n];
                target.fill(0.0);
                for (c, &x) in column.iter().enumerate() {
                    if x != 0.0 {
                        for (r, value) in target.iter_mut().enumerate() {
                            *value += weight[c * n + r] * x;
                        }
                    }
                }
            }
            // Which states each column reaches (decoupled subsystems, such as one cylinder's
            // states and its input, give columns with disjoint supports): a dot product of
            // disjoint supports is zero and is skipped, which leaves H bit for bit the same.
            let support = |column: &[f64]| {
                if n > 64 {
                    return u64::MAX;
                }
                column.iter().enumerate().fold(
                    0_u64,
                    |bits, (r, &v)| if v != 0.0 { bits | 1 << r } else { bits },
                )
            };
            for (j, bits) in self.supports[..columns].iter_mut().enumerate() {
                *bits = support(&gamma[j * n..(j + 1) * n]);
            }
            let factor = self.factor.as_mut_slice();
            for j in 0..columns {
                let weighted_column = &weighted[j * n..(j + 1) * n];
                let weighted_support = support(weighted_column);
                for i in j..columns {
                    if self.supports[i] & weighted_support == 0 {
                        continue;
                    }
                    let column = &gamma[i * n..(i + 1) * n];
                    factor[i + j * size] += 2.0 * dense::dot(column, weighted_column);
                }
            }
        }
        for k in 0..horizon {
            for j in 0..m {
                for i in 0..m {
                    let mut value = problem.r[(i, j)] + problem.s[(i, j)];
                    if k + 1 < horizon {
                        value += problem.s[(i, j)];
                    }
                    self.factor[(k * m + i, k * m + j)] += 2.0 * value;
                    if k + 1 < horizon {
                        // Lower triangle: row (k + 1) m + i, column k m + j.
                        self.factor[((k + 1) * m + i, k * m + j)] -= 2.0 * problem.s[(j, i)];
                    }
                }
            }
        }
        let factored = if size <= 64 {
            cholesky_by_supports(&mut self.factor, &mut self.supports)
        } else {
            dense::cholesky(&mut self.factor)
        };
        if factored.is_err() {
            return false;
        }
        let factor = self.factor.as_slice();
        for j in 0..size {
            for i in j..size {
                self.rows[i * size + j] = factor[i + j * size];
            }
        }
        true
    }

    /// Computes `c_k`, `f` and `v_0` for this step's initial state, references and previous
    /// input.
    pub(crate) fn update_vectors(&mut self, problem: &ProblemData, data: &StepData) {
        let (m, horizon) = (self.m, self.horizon);
        let gradient = &mut self.work_gradient;
        gradient.fill(0.0);
        for k in 0..horizon {
            let previous = if k == 0 {
                &data.initial_state
            } else {
                &self.offset[k - 1]
            };
            dense::gemv(0.0, &mut self.work_state, 1.0, &data.a[k], false, previous);
            self.offset[k].copy_from(&self.work_state);
            // f += 2 Gamma_k' Q~_k (c_k - r_k).
            self.work_state -= &data.state_reference[k];
            let weight = problem.stage_state_weight(k + 1);
            dense::gemv(
                0.0,
                &mut self.work_weighted,
                1.0,
                weight,
                false,
                &self.work_state,
            );
            dense::gemv(
                1.0,
                gradient,
                2.0,
                &self.gamma[k],
                true,
                &self.work_weighted,
            );
            for i in 0..m {
                gradient[k * m + i] += problem.input_linear_term(data, k, i);
            }
        }
        for (target, value) in self.unconstrained.iter_mut().zip(gradient.iter()) {
            *target = -value;
        }
        let mut unconstrained = std::mem::take(&mut self.unconstrained);
        self.transform(&mut unconstrained);
        self.unconstrained = unconstrained;
    }

    /// Writes `sign` times row `state` of `Gamma_k` (stage `k` in `1..=N`) into `out`.
    pub(crate) fn state_row(&self, stage: usize, state: usize, sign: f64, out: &mut [f64]) {
        let gamma = &self.gamma[stage - 1];
        for (j, value) in out.iter_mut().enumerate() {
            *value = sign * gamma[(state, j)];
        }
    }

    /// `c_k`, entry `i` (stage `k` in `1..=N`).
    pub(crate) fn offset(&self, stage: usize, state: usize) -> f64 {
        self.offset[stage - 1][state]
    }

    /// `w = L^-1 g` in place (`g` in, `w` out).
    pub(crate) fn transform(&self, values: &mut [f64]) {
        // Leading zeros of g stay zero; start at the first nonzero entry.
        let size = self.variables;
        let first = values
            .iter()
            .position(|value| *value != 0.0)
            .unwrap_or(size);
        for i in first..size {
            let row = &self.rows[i * size..i * size + i + 1];
            let sum = values[i] - dense::dot(&row[first..i], &values[first..i]);
            values[i] = sum / row[i];
        }
    }

    /// `U = L'^-1 v` in place.
    pub(crate) fn primal(&self, values: &mut [f64]) {
        dense::backward_substitute(&self.factor, values);
    }

    /// The predicted states `x~_1..x~_N` for inputs `u` (simulated through the model).
    pub(crate) fn simulate(&self, data: &StepData, u: &[f64], states: &mut [DVector<f64>]) {
        let m = self.m;
        for k in 0..self.horizon {
            let (before, after) = states.split_at_mut(k);
            let previous = if k == 0 {
                &data.initial_state
            } else {
                &before[k - 1]
            };
            let state = &mut after[0];
            dense::gemv(0.0, state, 1.0, &data.a[k], false, previous);
            let b = &data.b[k];
            for j in 0..m {
                let input = u[k * m + j];
                if input != 0.0 {
                    for i in 0..self.n {
                        state[i] += b[(i, j)] * input;
                    }
                }
            }
        }
    }
}

impl Factor for Condensed {
    fn variables(&self) -> usize {
        self.variables
    }

    fn factorise(&mut self, problem: &ProblemData, data: &StepData) -> bool {
        self.update_model(problem, data)
    }

    fn load_step(&mut self, problem: &ProblemData, data: &StepData) {
        self.update_vectors(problem, data);
    }

    fn transform_row(
        &mut self,
        row: Row,
        catalogue: &RowCatalogue,
        out: &mut [f64],
    ) -> Range<usize> {
        catalogue.coefficients(row, self, out);
        self.transform(out);
        // The products over the whole length, as before this trait (the same sums).
        0..self.variables
    }

    fn gap(&self, row: Row, catalogue: &RowCatalogue, w: &[f64], _: Range<usize>) -> f64 {
        catalogue.bound(row, self) - dense::dot(w, &self.unconstrained)
    }

    fn unconstrained(&self) -> &[f64] {
        &self.unconstrained
    }

    fn primal(&mut self, data: &StepData, v: &[f64], u: &mut [f64], states: &mut [DVector<f64>]) {
        u.copy_from_slice(v);
        Condensed::primal(self, u);
        self.simulate(data, u, states);
    }
}

/// [`dense::cholesky`] for at most 64 variables, skipping the products that are zero because
/// the two rows of `L` share no nonzero column (one bit per column in `bits`, one word per
/// row). Decoupled subsystems make most of them zero: four cylinders leave a quarter. The
/// terms that remain are subtracted in the same order, so the factor is bit for bit that of
/// [`dense::cholesky`] (up to the sign of a zero).
///
/// # Errors
/// [`dense::NotPositiveDefinite`] naming the first pivot that is not positive and finite.
pub fn cholesky_by_supports(
    a: &mut DMatrix<f64>,
    bits: &mut [u64],
) -> Result<(), dense::NotPositiveDefinite> {
    let size = a.nrows();
    debug_assert!(size <= 64 && bits.len() >= size);
    let values = a.as_mut_slice();
    bits[..size].fill(0);
    for j in 0..size {
        let mut diagonal = values[j + j * size];
        let mut row = bits[j];
        while row != 0 {
            let k = row.trailing_zeros() as usize;
            let l = values[j + k * size];
            diagonal -= l * l;
            row &= row - 1;
        }
        if !(diagonal > 0.0 && diagonal.is_finite()) {
            return Err(dense::NotPositiveDefinite {
                pivot: j,
                value: diagonal,
            });
        }
        let diagonal = diagonal.sqrt();
        values[j + j * size] = diagonal;
        for i in j + 1..size {
            let mut sum = values[i + j * size];
            let mut shared = bits[i] & bits[j];
            while shared != 0 {
                let k = shared.trailing_zeros() as usize;
                sum -= values[i + k * size] * values[j + k * size];
                shared &= shared - 1;
            }
            let l = sum / diagonal;
            values[i + j * size] = l;
            if l != 0.0 {
                bits[i] |= 1 << j;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_by_supports_is_the_dense_factor_bit_for_bit() {
        // block-sparse SPD matrices: variables interleaved over `groups` decoupled subsystems
        // (as stage-major inputs of independent cylinders are), coupled within each group
        let mut state = 12345_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for (size, groups) in [(40, 4), (12, 3), (7, 1), (64, 8), (30, 30)] {
            let mut b = DMatrix::<f64>::zeros(size, size);
            for i in 0..size {
                for j in 0..size {
                    if i % groups == j % groups {
                        b[(i, j)] = next();
                    }
                }
            }
            let mut h = &b * b.transpose();
            for i in 0..size {
                h[(i, i)] += 1.0;
            }
            let mut dense_factor = h.clone();
            assert!(dense::cholesky(&mut dense_factor).is_ok());
            let mut by_supports = h.clone();
            let mut bits = vec![0; size];
            assert!(cholesky_by_supports(&mut by_supports, &mut bits).is_ok());
            for j in 0..size {
                for i in j..size {
                    assert_eq!(
                        by_supports[(i, j)].to_bits() & !(1 << 63),
                        dense_factor[(i, j)].to_bits() & !(1 << 63),
                        "{size}/{groups} ({i}, {j})"
                    );
                }
            }
        }
        let mut indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        // not positive definite: refused as by the dense factor, at the same pivot
        let error = cholesky_by_supports(&mut indefinite.clone(), &mut [0; 2]);
        assert_eq!(error, dense::cholesky(&mut indefinite));
        assert_eq!(error.map_err(|e| e.pivot), Err(1));
    }
}
