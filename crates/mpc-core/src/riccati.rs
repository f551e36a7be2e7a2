//! A primal-dual interior-point method for the MPC QP whose Newton systems are solved by a
//! Riccati recursion over the horizon.
//!
//! The scaled problem is the one of [`crate::problem`]. Every inequality is a row
//! `a_j' z <= b_j` with a slack `s_j > 0` and a multiplier `lambda_j > 0`; the method is
//! Mehrotra's predictor-corrector on the perturbed KKT conditions
//!
//! ```text
//! grad J(z) + A_eq' nu + A_in' lambda = 0,   A_eq z = b_eq,   A_in z + s = b_in,   s o lambda = mu
//! ```
//!
//! Structure used:
//! - the dynamics hold exactly at every iterate: the states are simulated from the inputs at
//!   the start, and each Newton direction satisfies the linearised (= exact) dynamics, so the
//!   equality multipliers never need to be stored (they are recovered by a backward costate
//!   recursion only to measure the dual residual);
//! - every inequality touches one stage; after eliminating the slack and multiplier steps its
//!   Hessian term `a_j (lambda_j / s_j) a_j'` is stage-local. The soft-constraint slacks `eps`
//!   (one per constrained variable) are eliminated per variable (a 2x2 Schur complement, which
//!   adds to the diagonal), the total-input auxiliaries `phi` per stage (diagonal plus rank one,
//!   by Sherman-Morrison, which adds a dense `m x m` term to the input block);
//! - move suppression couples `u_k` and `u_{k-1}`: the previous input is carried as an extra
//!   state `v_k = u_{k-1}` (with `v_0 = u_prev`), so the Newton system is a linear-quadratic
//!   control problem in `(x_k, v_k; u_k)` solved by the Riccati recursion with the block
//!   structure of the augmented model `[x; v]+ = [A 0; 0 0][x; v] + [B; I] u` written out.
//!
//! One iteration costs one Riccati factorisation (`O(N (n^3 + n^2 m + m^3))`) and two
//! back-substitutions; nothing is allocated after construction.

use std::time::Instant;

use nalgebra::{DMatrix, DVector};

use crate::config::SolverSettings;
use crate::dense::{
    backward_substitute, cholesky, forward_substitute, forward_substitute_columns, gemm, gemv,
    symmetrize, transpose_into,
};
use crate::problem::{ProblemData, ScaledSolution, SoftBounds, StepData};
use crate::solution::SolveStatus;

const UPPER: usize = 0;
const LOWER: usize = 1;
const SLACK: usize = 2;
/// Fraction of the distance to the boundary that a step may go.
const STEP_FRACTION: f64 = 0.99;
/// Reduced-accuracy factor on the tolerance.
const REDUCED_FACTOR: f64 = 100.0;
/// Smallest row slack and multiplier of a warm start (scaled units): the previous solution's
/// complementary pairs are pushed this far from zero so that the active set can change.
const WARM_START_THRESHOLD: f64 = 1e-2;
/// Smallest starting row slack and multiplier.
const MINIMUM_START: f64 = 1e-8;

/// `max_j -step_j / value_j` over positive `value`s (0 if no step decreases), with four
/// independent accumulators so that the loop is not one long dependency chain.
fn largest_decrease(values: &[f64], steps: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let mut value_chunks = values.chunks_exact(4);
    let mut step_chunks = steps.chunks_exact(4);
    for (value4, step4) in (&mut value_chunks).zip(&mut step_chunks) {
        for lane in 0..4 {
            let ratio = -step4[lane] / value4[lane];
            if ratio > lanes[lane] {
                lanes[lane] = ratio;
            }
        }
    }
    let mut largest = lanes[0].max(lanes[1]).max(lanes[2].max(lanes[3]));
    for (value, step) in value_chunks.remainder().iter().zip(step_chunks.remainder()) {
        let ratio = -step / value;
        if ratio > largest {
            largest = ratio;
        }
    }
    largest
}

/// Box rows of one group of variables (the states of stages `1..N`, or the inputs of stages
/// `0..N-1`), each row triple `[upper, lower, slack >= 0]` per (stage, slot).
#[derive(Debug, Clone)]
struct BoxGroup {
    slots: usize,
    /// Slot -> index of the variable in the state or input vector.
    variable: Vec<usize>,
    soft: bool,
    upper: Vec<f64>,
    lower: Vec<f64>,
    quadratic: Vec<f64>,
    linear: Vec<f64>,
    first_row: usize,
    /// Slack values and steps, `[stage * slots + slot]` (unused when hard).
    eps: Vec<f64>,
    d_eps: Vec<f64>,
    /// Elimination cache per (stage, slot): `1 / H_ee`, `H_ev`, and the linear term `g_e`.
    h_ee_inverse: Vec<f64>,
    h_ev: Vec<f64>,
    g_e: Vec<f64>,
}

impl BoxGroup {
    fn new(
        stages: usize,
        variable: Vec<usize>,
        soft: Option<&SoftBounds>,
        upper: &[f64],
        lower: &[f64],
        first_row: usize,
    ) -> Self {
        let slots = variable.len();
        let (quadratic, linear) = match soft {
            Some(soft) => (soft.quadratic.clone(), soft.linear.clone()),
            None => (vec![0.0; slots], vec![0.0; slots]),
        };
        Self {
            upper: variable.iter().map(|&i| upper[i]).collect(),
            lower: variable.iter().map(|&i| lower[i]).collect(),
            slots,
            variable,
            soft: soft.is_some(),
            quadratic,
            linear,
            first_row,
            eps: vec![0.0; stages * slots],
            d_eps: vec![0.0; stages * slots],
            h_ee_inverse: vec![0.0; stages * slots],
            h_ev: vec![0.0; stages * slots],
            g_e: vec![0.0; stages * slots],
        }
    }

    fn rows(&self, stages: usize) -> usize {
        3 * stages * self.slots
    }

    fn row(&self, stage: usize, slot: usize, kind: usize) -> usize {
        self.first_row + 3 * (stage * self.slots + slot) + kind
    }

    fn mark_active(&self, stages: usize, active: &mut [bool]) {
        for stage in 0..stages {
            for slot in 0..self.slots {
                active[self.row(stage, slot, UPPER)] = self.upper[slot].is_finite();
                active[self.row(stage, slot, LOWER)] = self.lower[slot].is_finite();
                active[self.row(stage, slot, SLACK)] = self.soft;
            }
        }
    }
}

/// The total-input rows of every stage: `c_i u_i - phi_i <= 0`, `-c_i u_i - phi_i <= 0`,
/// `sum_i phi_i <= 1`.
#[derive(Debug, Clone)]
struct TotalGroup {
    coefficient: Vec<f64>,
    first_row: usize,
    phi: Vec<f64>,
    d_phi: Vec<f64>,
    /// Elimination cache per stage: `1 / d_i`, `e_i` per input, `gamma`, `g_phi`.
    d_inverse: Vec<f64>,
    e: Vec<f64>,
    gamma: Vec<f64>,
    g_phi: Vec<f64>,
}

impl TotalGroup {
    fn stride(&self) -> usize {
        2 * self.coefficient.len() + 1
    }
    fn plus(&self, stage: usize, i: usize) -> usize {
        self.first_row + stage * self.stride() + i
    }
    fn minus(&self, stage: usize, i: usize) -> usize {
        self.first_row + stage * self.stride() + self.coefficient.len() + i
    }
    fn sum(&self, stage: usize) -> usize {
        self.first_row + stage * self.stride() + 2 * self.coefficient.len()
    }
}

/// Convergence measures of an iterate.
#[derive(Debug, Clone, Copy)]
struct Measures {
    primal: f64,
    dual: f64,
    /// Magnitude of the terms of the dual residual (cost gradient, multipliers), for the relative
    /// dual criterion.
    dual_scale: f64,
    gap: f64,
    objective: f64,
}

pub(crate) struct RiccatiBackend {
    n: usize,
    m: usize,
    horizon: usize,
    tolerance: f64,
    max_iterations: u32,
    /// Whether the iterate holds the solution of the previous step.
    has_previous: bool,
    /// Start from the previous solution (see [`crate::RiccatiSettings::warm_start`]).
    warm_start: bool,
    /// Scale of the bounds and of the linear cost terms, for the relative criteria.
    bound_scale: f64,
    linear_scale: f64,
    // Primal variables: u_k (k = 0..N-1), x_k (k = 0..N; x_0 fixed).
    u: Vec<DVector<f64>>,
    x: Vec<DVector<f64>>,
    du: Vec<DVector<f64>>,
    dx: Vec<DVector<f64>>,
    dv: DVector<f64>,
    states: BoxGroup,
    inputs: BoxGroup,
    total: Option<TotalGroup>,
    // Rows.
    active: Vec<bool>,
    active_count: usize,
    s: Vec<f64>,
    lambda: Vec<f64>,
    ds: Vec<f64>,
    dlambda: Vec<f64>,
    ds_affine: Vec<f64>,
    dlambda_affine: Vec<f64>,
    residual: Vec<f64>,
    complementarity: Vec<f64>,
    weight: Vec<f64>,
    inverse_s: Vec<f64>,
    y: Vec<f64>,
    /// 1 on active rows, 0 on inactive ones.
    activity: Vec<f64>,
    /// Row products `a_j' dz` of the current direction.
    product: Vec<f64>,
    // Gradients and costates (for the dual residual).
    gradient_x: Vec<DVector<f64>>,
    gradient_u: Vec<DVector<f64>>,
    costate: Vec<DVector<f64>>,
    // Newton system: diagonal state additions, dense input additions, linear terms.
    state_diagonal: Vec<DVector<f64>>,
    input_block: Vec<DMatrix<f64>>,
    linear_x: Vec<DVector<f64>>,
    linear_u: Vec<DVector<f64>>,
    // Riccati recursion.
    two_q: DMatrix<f64>,
    two_pf: DMatrix<f64>,
    two_r: DMatrix<f64>,
    two_s: DMatrix<f64>,
    pxx: Vec<DMatrix<f64>>,
    pxv: Vec<DMatrix<f64>>,
    pvv: Vec<DMatrix<f64>>,
    px: Vec<DVector<f64>>,
    pv: Vec<DVector<f64>>,
    /// Cholesky factor `L` of `H_uu` per stage.
    huu: Vec<DMatrix<f64>>,
    /// `L^-1 H_ux` per stage.
    yx: Vec<DMatrix<f64>>,
    /// `L^-1 H_uv` per stage.
    yv: Vec<DMatrix<f64>>,
    /// `L^-1 g_u` per stage (vector part).
    z: Vec<DVector<f64>>,
    two_r_plus_s: DMatrix<f64>,
    minus_two_s: DMatrix<f64>,
    work_nm: DMatrix<f64>,
    work_nn: DMatrix<f64>,
    work_nn_transposed: DMatrix<f64>,
    work_mn: DMatrix<f64>,
    work_mm: DMatrix<f64>,
    work_n: DVector<f64>,
    work_m: DVector<f64>,
}

impl RiccatiBackend {
    pub(crate) fn new(problem: &ProblemData, settings: &SolverSettings) -> Self {
        let (n, m, horizon) = (problem.n, problem.m, problem.horizon);
        let states = BoxGroup::new(
            horizon,
            problem.state_soft.indices.clone(),
            Some(&problem.state_soft),
            &problem.x_upper,
            &problem.x_lower,
            0,
        );
        let input_bounded: Vec<usize> = (0..m)
            .filter(|&i| problem.u_lower[i].is_finite() || problem.u_upper[i].is_finite())
            .collect();
        let input_variables = match &problem.input_soft {
            Some(soft) => soft.indices.clone(),
            None => input_bounded,
        };
        let inputs = BoxGroup::new(
            horizon,
            input_variables,
            problem.input_soft.as_ref(),
            &problem.u_upper,
            &problem.u_lower,
            states.rows(horizon),
        );
        let mut rows = states.rows(horizon) + inputs.rows(horizon);
        let total = problem.total_coefficients.as_ref().map(|coefficient| {
            let group = TotalGroup {
                coefficient: coefficient.clone(),
                first_row: rows,
                phi: vec![0.0; horizon * m],
                d_phi: vec![0.0; horizon * m],
                d_inverse: vec![0.0; horizon * m],
                e: vec![0.0; horizon * m],
                gamma: vec![0.0; horizon],
                g_phi: vec![0.0; horizon * m],
            };
            rows += horizon * group.stride();
            group
        });
        let mut active = vec![true; rows];
        states.mark_active(horizon, &mut active);
        inputs.mark_active(horizon, &mut active);
        let active_count = active.iter().filter(|&&flag| flag).count();
        let activity = active
            .iter()
            .map(|&flag| if flag { 1.0 } else { 0.0 })
            .collect();

        let finite_max = |values: &[f64]| {
            values
                .iter()
                .filter(|value| value.is_finite())
                .fold(0.0f64, |acc, value| acc.max(value.abs()))
        };
        let bound_scale = finite_max(&problem.x_upper)
            .max(finite_max(&problem.x_lower))
            .max(finite_max(&problem.u_upper))
            .max(finite_max(&problem.u_lower));
        let linear_scale = finite_max(&problem.state_soft.linear).max(
            problem
                .input_soft
                .as_ref()
                .map_or(0.0, |soft| finite_max(&soft.linear)),
        );

        let vectors = |count: usize, size: usize| vec![DVector::zeros(size); count];
        let matrices =
            |count: usize, rows: usize, cols: usize| vec![DMatrix::zeros(rows, cols); count];
        Self {
            n,
            m,
            horizon,
            tolerance: settings.tolerance,
            max_iterations: settings.max_iterations,
            has_previous: false,
            warm_start: settings.riccati.warm_start,
            bound_scale,
            linear_scale,
            u: vectors(horizon, m),
            x: vectors(horizon + 1, n),
            du: vectors(horizon, m),
            dx: vectors(horizon + 1, n),
            dv: DVector::zeros(m),
            states,
            inputs,
            total,
            active,
            active_count,
            s: vec![1.0; rows],
            lambda: vec![0.0; rows],
            ds: vec![0.0; rows],
            dlambda: vec![0.0; rows],
            ds_affine: vec![0.0; rows],
            dlambda_affine: vec![0.0; rows],
            residual: vec![0.0; rows],
            complementarity: vec![0.0; rows],
            weight: vec![0.0; rows],
            inverse_s: vec![0.0; rows],
            y: vec![0.0; rows],
            activity,
            product: vec![0.0; rows],
            gradient_x: vectors(horizon + 1, n),
            gradient_u: vectors(horizon, m),
            costate: vectors(horizon + 1, n),
            state_diagonal: vectors(horizon + 1, n),
            input_block: matrices(horizon, m, m),
            linear_x: vectors(horizon + 1, n),
            linear_u: vectors(horizon, m),
            two_q: &problem.q * 2.0,
            two_pf: &problem.pf * 2.0,
            two_r: &problem.r * 2.0,
            two_s: &problem.s * 2.0,
            pxx: matrices(horizon + 1, n, n),
            pxv: matrices(horizon + 1, n, m),
            pvv: matrices(horizon + 1, m, m),
            px: vectors(horizon + 1, n),
            pv: vectors(horizon + 1, m),
            huu: matrices(horizon, m, m),
            yx: matrices(horizon, m, n),
            yv: matrices(horizon, m, m),
            z: vectors(horizon, m),
            two_r_plus_s: (&problem.r + &problem.s) * 2.0,
            minus_two_s: &problem.s * -2.0,
            work_nm: DMatrix::zeros(n, m),
            work_nn: DMatrix::zeros(n, n),
            work_nn_transposed: DMatrix::zeros(n, n),
            work_mn: DMatrix::zeros(m, n),
            work_mm: DMatrix::zeros(m, m),
            work_n: DVector::zeros(n),
            work_m: DVector::zeros(m),
        }
    }

    /// Changes the iteration limit of the following solves.
    pub(crate) fn set_max_iterations(&mut self, max_iterations: u32) {
        self.max_iterations = max_iterations;
    }

    /// Drops the previous solution: the next solve starts from Mehrotra's cold point, as the
    /// first solve of a new backend does.
    pub(crate) fn forget(&mut self) {
        self.has_previous = false;
    }

    /// Runs the interior-point iterations; returns the status and the iteration count.
    pub(crate) fn solve(
        &mut self,
        problem: &ProblemData,
        data: &StepData,
        deadline: Option<Instant>,
        out: &mut ScaledSolution,
    ) -> (SolveStatus, u32) {
        let warm = self.warm_start && self.has_previous;
        if warm {
            self.warm_start_point(data, WARM_START_THRESHOLD);
        } else if !self.initialize(problem, data) {
            self.extract(out);
            self.has_previous = false;
            return (SolveStatus::NumericalError, 0);
        }
        let (mut status, mut iterations) = self.iterate(data, deadline, self.max_iterations);
        if warm && !matches!(status, SolveStatus::Solved | SolveStatus::TimeLimit) {
            // The previous solution was a bad start for this problem: start cold once.
            if self.initialize(problem, data) {
                let (cold_status, cold_iterations) = self.iterate(
                    data,
                    deadline,
                    self.max_iterations.saturating_sub(iterations),
                );
                status = cold_status;
                iterations += cold_iterations;
            }
        }
        self.extract(out);
        self.has_previous = status == SolveStatus::Solved;
        (status, iterations)
    }

    /// Interior-point iterations from the current point, at most `max_iterations`.
    fn iterate(
        &mut self,
        data: &StepData,
        deadline: Option<Instant>,
        max_iterations: u32,
    ) -> (SolveStatus, u32) {
        let mut iterations = 0;
        let status = loop {
            let measures = self.measure(data);
            if !(measures.primal.is_finite()
                && measures.dual.is_finite()
                && measures.gap.is_finite())
            {
                break SolveStatus::NumericalError;
            }
            if self.converged(measures, 1.0) {
                break SolveStatus::Solved;
            }
            let out_of_time = deadline.is_some_and(|deadline| Instant::now() >= deadline);
            if iterations >= max_iterations || out_of_time {
                break if self.converged(measures, REDUCED_FACTOR) {
                    SolveStatus::ReducedAccuracy
                } else if out_of_time {
                    SolveStatus::TimeLimit
                } else {
                    SolveStatus::IterationLimit
                };
            }
            iterations += 1;
            if !self.factor(data) {
                break SolveStatus::NumericalError;
            }
            let mu = measures.gap / self.active_count.max(1) as f64;

            // Predictor (affine scaling) direction.
            // (Inactive rows have s = 1, lambda = 0 and zero steps: they add nothing.)
            for ((complementarity, s), lambda) in self
                .complementarity
                .iter_mut()
                .zip(&self.s)
                .zip(&self.lambda)
            {
                *complementarity = s * lambda;
            }
            self.direction(data);
            let alpha_affine = self.step_length().min(1.0);
            let mut mu_affine = 0.0;
            for ((s, ds), (lambda, dlambda)) in self
                .s
                .iter()
                .zip(&self.ds)
                .zip(self.lambda.iter().zip(&self.dlambda))
            {
                mu_affine += (s + alpha_affine * ds) * (lambda + alpha_affine * dlambda);
            }
            mu_affine /= self.active_count.max(1) as f64;
            let sigma = if mu > 0.0 {
                (mu_affine / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };

            // Corrector (centring plus second-order) direction.
            self.ds_affine.copy_from_slice(&self.ds);
            self.dlambda_affine.copy_from_slice(&self.dlambda);
            let target = sigma * mu;
            for (((complementarity, (s, lambda)), (ds, dlambda)), activity) in self
                .complementarity
                .iter_mut()
                .zip(self.s.iter().zip(&self.lambda))
                .zip(self.ds_affine.iter().zip(&self.dlambda_affine))
                .zip(&self.activity)
            {
                *complementarity = s * lambda + ds * dlambda - target * activity;
            }
            self.direction(data);
            let alpha = (STEP_FRACTION * self.step_length()).min(1.0);
            self.take_step(alpha);
        };
        (status, iterations)
    }

    /// Starts from the previous solution shifted by one stage (states re-simulated from the new
    /// initial state so that the dynamics hold), with every slack and multiplier pushed up to at
    /// least `threshold`.
    fn warm_start_point(&mut self, data: &StepData, threshold: f64) {
        let (m, horizon) = (self.m, self.horizon);
        for k in 0..horizon.saturating_sub(1) {
            let (before, after) = self.u.split_at_mut(k + 1);
            before[k].copy_from(&after[0]);
        }
        self.x[0].copy_from(&data.initial_state);
        for k in 0..horizon {
            let (before, after) = self.x.split_at_mut(k + 1);
            gemv(0.0, &mut after[0], 1.0, &data.a[k], false, &before[k]);
            gemv(1.0, &mut after[0], 1.0, &data.b[k], false, &self.u[k]);
        }
        for group in [&mut self.states, &mut self.inputs] {
            let slots = group.slots;
            group.eps.copy_within(slots.., 0);
            let rows = 3 * slots * horizon;
            self.s.copy_within(
                group.first_row + 3 * slots..group.first_row + rows,
                group.first_row,
            );
            self.lambda.copy_within(
                group.first_row + 3 * slots..group.first_row + rows,
                group.first_row,
            );
        }
        if let Some(total) = &mut self.total {
            total.phi.copy_within(m.., 0);
            let stride = total.stride();
            let rows = stride * horizon;
            self.s.copy_within(
                total.first_row + stride..total.first_row + rows,
                total.first_row,
            );
            self.lambda.copy_within(
                total.first_row + stride..total.first_row + rows,
                total.first_row,
            );
        }
        for j in 0..self.s.len() {
            if self.active[j] {
                self.s[j] = self.s[j].max(threshold);
                self.lambda[j] = self.lambda[j].max(threshold);
            } else {
                self.s[j] = 1.0;
                self.lambda[j] = 0.0;
            }
        }
    }

    fn converged(&self, measures: Measures, factor: f64) -> bool {
        let tolerance = self.tolerance * factor;
        measures.primal <= tolerance * (1.0 + self.bound_scale)
            && measures.dual <= tolerance * (1.0 + measures.dual_scale)
            && measures.gap <= tolerance * measures.objective.abs().max(1.0)
    }

    /// Starting point by Mehrotra's heuristic.
    ///
    /// From any primal point that satisfies the dynamics (inputs at the admissible point closest
    /// to zero, states simulated from them), unit row slacks and multipliers, except the sign
    /// rows of the soft-constraint slacks whose multipliers start at the linear penalty (where
    /// the stationarity of `eps` puts them), one affine Newton step gives the minimiser of the
    /// cost plus a quadratic penalty on the row residuals, and estimates of the row slacks and
    /// multipliers. These are shifted to be positive and then balanced so that no
    /// complementarity product starts far from the mean. The dynamics hold exactly at the
    /// result; the rows may start infeasible.
    fn initialize(&mut self, problem: &ProblemData, data: &StepData) -> bool {
        let (m, horizon) = (self.m, self.horizon);
        for k in 0..horizon {
            for i in 0..m {
                self.u[k][i] = 0.0f64.clamp(problem.u_lower[i], problem.u_upper[i]);
            }
        }
        self.x[0].copy_from(&data.initial_state);
        for k in 0..horizon {
            let (before, after) = self.x.split_at_mut(k + 1);
            gemv(0.0, &mut after[0], 1.0, &data.a[k], false, &before[k]);
            gemv(1.0, &mut after[0], 1.0, &data.b[k], false, &self.u[k]);
        }
        for group in [&mut self.states, &mut self.inputs] {
            group.eps.fill(0.0);
        }
        if let Some(total) = &mut self.total {
            for stage in 0..horizon {
                for i in 0..m {
                    total.phi[stage * m + i] = total.coefficient[i] * self.u[stage][i].abs();
                }
            }
        }
        for j in 0..self.s.len() {
            self.s[j] = 1.0;
            self.lambda[j] = if self.active[j] { 1.0 } else { 0.0 };
        }
        for group in [&self.states, &self.inputs] {
            if group.soft {
                for index in 0..group.eps.len() {
                    self.lambda[group.first_row + 3 * index + SLACK] =
                        group.linear[index % group.slots].max(1.0);
                }
            }
        }

        // Affine Newton step.
        self.measure(data);
        if !self.factor(data) {
            return false;
        }
        for j in 0..self.s.len() {
            self.complementarity[j] = if self.active[j] {
                self.s[j] * self.lambda[j]
            } else {
                0.0
            };
        }
        self.direction(data);
        for k in 0..horizon {
            self.u[k] += &self.du[k];
            self.x[k + 1] += &self.dx[k + 1];
        }
        for group in [&mut self.states, &mut self.inputs] {
            if group.soft {
                for (eps, step) in group.eps.iter_mut().zip(&group.d_eps) {
                    *eps += step;
                }
            }
        }
        if let Some(total) = &mut self.total {
            for (phi, step) in total.phi.iter_mut().zip(&total.d_phi) {
                *phi += step;
            }
        }

        // Shift to positive, then balance.
        let (mut min_s, mut min_lambda) = (f64::INFINITY, f64::INFINITY);
        for j in 0..self.s.len() {
            if self.active[j] {
                self.s[j] += self.ds[j];
                self.lambda[j] += self.dlambda[j];
                min_s = min_s.min(self.s[j]);
                min_lambda = min_lambda.min(self.lambda[j]);
            }
        }
        let shift_s = (-1.5 * min_s).max(0.0);
        let shift_lambda = (-1.5 * min_lambda).max(0.0);
        let (mut product, mut sum_s, mut sum_lambda) = (0.0, 0.0, 0.0);
        for j in 0..self.s.len() {
            if self.active[j] {
                self.s[j] += shift_s;
                self.lambda[j] += shift_lambda;
                product += self.s[j] * self.lambda[j];
                sum_s += self.s[j];
                sum_lambda += self.lambda[j];
            }
        }
        let balance_s = 0.5 * product / sum_lambda.max(f64::MIN_POSITIVE);
        let balance_lambda = 0.5 * product / sum_s.max(f64::MIN_POSITIVE);
        for j in 0..self.s.len() {
            if self.active[j] {
                self.s[j] = (self.s[j] + balance_s).max(MINIMUM_START);
                self.lambda[j] = (self.lambda[j] + balance_lambda).max(MINIMUM_START);
            } else {
                self.s[j] = 1.0;
                self.lambda[j] = 0.0;
            }
        }
        true
    }

    /// Row residuals `A_in z + s - b`, cost gradients, costates and the convergence measures.
    fn measure(&mut self, data: &StepData) -> Measures {
        let (m, horizon) = (self.m, self.horizon);
        let mut primal: f64 = 0.0;
        let mut objective = 0.0;

        // Cost gradient and objective.
        for k in 1..=horizon {
            for i in 0..self.n {
                self.work_n[i] = self.x[k][i] - data.state_reference[k - 1][i];
            }
            let weight = if k == horizon {
                &self.two_pf
            } else {
                &self.two_q
            };
            gemv(
                0.0,
                &mut self.gradient_x[k],
                1.0,
                weight,
                false,
                &self.work_n,
            );
            objective += 0.5 * self.gradient_x[k].dot(&self.work_n);
        }
        for k in 0..horizon {
            for i in 0..m {
                self.work_m[i] = self.u[k][i] - data.input_reference[k][i];
            }
            gemv(
                0.0,
                &mut self.gradient_u[k],
                1.0,
                &self.two_r,
                false,
                &self.work_m,
            );
            objective += 0.5 * self.gradient_u[k].dot(&self.work_m);
            for i in 0..m {
                let previous = if k == 0 {
                    data.previous_input[i]
                } else {
                    self.u[k - 1][i]
                };
                self.work_m[i] = self.u[k][i] - previous;
            }
            gemv(
                1.0,
                &mut self.gradient_u[k],
                1.0,
                &self.two_s,
                false,
                &self.work_m,
            );
            let mut move_cost = 0.0;
            for i in 0..m {
                for j in 0..m {
                    move_cost += self.work_m[i] * self.two_s[(i, j)] * self.work_m[j];
                }
            }
            objective += 0.5 * move_cost;
            if k > 0 {
                // The move u_k - u_{k-1} also pulls on u_{k-1}.
                gemv(
                    1.0,
                    &mut self.gradient_u[k - 1],
                    -1.0,
                    &self.two_s,
                    false,
                    &self.work_m,
                );
            }
        }

        let mut dual_scale = self.linear_scale;
        for gradient in self.gradient_x.iter().skip(1).chain(&self.gradient_u) {
            dual_scale = dual_scale.max(gradient.amax());
        }
        dual_scale = self
            .lambda
            .iter()
            .fold(dual_scale, |acc, lambda| acc.max(*lambda));

        // Box rows.
        let mut slack_dual: f64 = 0.0;
        for (group_index, group) in [&mut self.states, &mut self.inputs].into_iter().enumerate() {
            let is_state = group_index == 0;
            for stage in 0..horizon {
                for slot in 0..group.slots {
                    let index = stage * group.slots + slot;
                    let variable = group.variable[slot];
                    let value = if is_state {
                        self.x[stage + 1][variable]
                    } else {
                        self.u[stage][variable]
                    };
                    let eps = if group.soft { group.eps[index] } else { 0.0 };
                    let (upper, lower, slack) = (
                        group.first_row + 3 * index + UPPER,
                        group.first_row + 3 * index + LOWER,
                        group.first_row + 3 * index + SLACK,
                    );
                    let mut pull = 0.0;
                    if self.active[upper] {
                        self.residual[upper] = value - eps + self.s[upper] - group.upper[slot];
                        primal = primal.max(self.residual[upper].abs());
                        pull += self.lambda[upper];
                    }
                    if self.active[lower] {
                        self.residual[lower] = -value - eps + self.s[lower] + group.lower[slot];
                        primal = primal.max(self.residual[lower].abs());
                        pull -= self.lambda[lower];
                    }
                    if is_state {
                        self.gradient_x[stage + 1][variable] += pull;
                    } else {
                        self.gradient_u[stage][variable] += pull;
                    }
                    if group.soft {
                        self.residual[slack] = -eps + self.s[slack];
                        primal = primal.max(self.residual[slack].abs());
                        let stationarity = 2.0 * group.quadratic[slot] * eps + group.linear[slot]
                            - self.lambda[upper]
                            - self.lambda[lower]
                            - self.lambda[slack];
                        slack_dual = slack_dual.max(stationarity.abs());
                        objective += group.quadratic[slot] * eps * eps + group.linear[slot] * eps;
                    }
                }
            }
        }
        if let Some(total) = &self.total {
            for stage in 0..horizon {
                let sum_row = total.sum(stage);
                let mut phi_sum = 0.0;
                for i in 0..m {
                    let (plus, minus) = (total.plus(stage, i), total.minus(stage, i));
                    let phi = total.phi[stage * m + i];
                    let value = total.coefficient[i] * self.u[stage][i];
                    self.residual[plus] = value - phi + self.s[plus];
                    self.residual[minus] = -value - phi + self.s[minus];
                    primal = primal
                        .max(self.residual[plus].abs())
                        .max(self.residual[minus].abs());
                    self.gradient_u[stage][i] +=
                        total.coefficient[i] * (self.lambda[plus] - self.lambda[minus]);
                    let stationarity =
                        -self.lambda[plus] - self.lambda[minus] + self.lambda[sum_row];
                    slack_dual = slack_dual.max(stationarity.abs());
                    phi_sum += phi;
                }
                self.residual[sum_row] = phi_sum + self.s[sum_row] - 1.0;
                primal = primal.max(self.residual[sum_row].abs());
            }
        }

        // Costates: nu_N = -g_N, nu_k = A_k' nu_{k+1} - g_k; dual residual on the inputs.
        let mut dual = slack_dual;
        self.costate[horizon].copy_from(&self.gradient_x[horizon]);
        self.costate[horizon].neg_mut();
        for k in (1..horizon).rev() {
            let (before, after) = self.costate.split_at_mut(k + 1);
            gemv(0.0, &mut before[k], 1.0, &data.a[k], true, &after[0]);
            before[k] -= &self.gradient_x[k];
        }
        for k in 0..horizon {
            self.work_m.copy_from(&self.gradient_u[k]);
            gemv(
                1.0,
                &mut self.work_m,
                -1.0,
                &data.b[k],
                true,
                &self.costate[k + 1],
            );
            dual = dual.max(self.work_m.amax());
        }

        let gap: f64 = self
            .s
            .iter()
            .zip(&self.lambda)
            .map(|(s, lambda)| s * lambda)
            .sum();
        Measures {
            primal,
            dual,
            dual_scale,
            gap,
            objective,
        }
    }

    /// Row weights `lambda / s`, the stage-local eliminations of `eps` and `phi` (matrix part)
    /// and the Riccati factorisation. Returns `false` on a non-positive-definite pivot.
    fn factor(&mut self, data: &StepData) -> bool {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        // Inactive rows: s = 1, lambda = 0, so the weight is zero.
        for ((inverse_s, weight), (s, lambda)) in self
            .inverse_s
            .iter_mut()
            .zip(self.weight.iter_mut())
            .zip(self.s.iter().zip(&self.lambda))
        {
            *inverse_s = 1.0 / s;
            *weight = lambda * *inverse_s;
        }
        for k in 0..=horizon {
            self.state_diagonal[k].fill(0.0);
        }
        for k in 0..horizon {
            self.input_block[k].fill(0.0);
        }
        for (group_index, group) in [&mut self.states, &mut self.inputs].into_iter().enumerate() {
            let is_state = group_index == 0;
            for stage in 0..horizon {
                for slot in 0..group.slots {
                    let index = stage * group.slots + slot;
                    let row = group.first_row + 3 * index;
                    let (w_upper, w_lower, w_slack) = (
                        self.weight[row + UPPER],
                        self.weight[row + LOWER],
                        self.weight[row + SLACK],
                    );
                    let mut addition = w_upper + w_lower;
                    if group.soft {
                        let h_ev = w_lower - w_upper;
                        let h_ee = 2.0 * group.quadratic[slot] + w_upper + w_lower + w_slack;
                        group.h_ev[index] = h_ev;
                        group.h_ee_inverse[index] = 1.0 / h_ee;
                        // (w+ + w-) - (w- - w+)^2 / h_ee, written without cancellation (the
                        // weights of active rows grow without bound near the solution).
                        let outer = 2.0 * group.quadratic[slot] + w_slack;
                        addition = ((w_upper + w_lower) * outer + 4.0 * w_upper * w_lower) / h_ee;
                    }
                    let variable = group.variable[slot];
                    if is_state {
                        self.state_diagonal[stage + 1][variable] += addition;
                    } else {
                        self.input_block[stage][(variable, variable)] += addition;
                    }
                }
            }
        }
        if let Some(total) = &mut self.total {
            for stage in 0..horizon {
                let w_sum = self.weight[total.sum(stage)];
                let mut inverse_sum = 0.0;
                for i in 0..m {
                    let (w_plus, w_minus) = (
                        self.weight[total.plus(stage, i)],
                        self.weight[total.minus(stage, i)],
                    );
                    let c = total.coefficient[i];
                    let d = w_plus + w_minus;
                    let e = c * (w_minus - w_plus);
                    total.d_inverse[stage * m + i] = 1.0 / d;
                    total.e[stage * m + i] = e;
                    inverse_sum += 1.0 / d;
                    // c^2 d - e^2 / d = 4 c^2 w+ w- / (w+ + w-).
                    self.input_block[stage][(i, i)] += 4.0 * c * c * w_plus * w_minus / d;
                }
                let gamma = w_sum / (1.0 + w_sum * inverse_sum);
                total.gamma[stage] = gamma;
                for i in 0..m {
                    let ratio_i = total.e[stage * m + i] * total.d_inverse[stage * m + i];
                    for j in 0..m {
                        let ratio_j = total.e[stage * m + j] * total.d_inverse[stage * m + j];
                        self.input_block[stage][(i, j)] += gamma * ratio_i * ratio_j;
                    }
                }
            }
        }

        // Riccati recursion, matrix part. Terminal value function on [x_N; v_N].
        self.pxx[horizon].copy_from(&self.two_pf);
        for i in 0..n {
            self.pxx[horizon][(i, i)] += self.state_diagonal[horizon][i];
        }
        self.pxv[horizon].fill(0.0);
        self.pvv[horizon].fill(0.0);
        for k in (0..horizon).rev() {
            let (a, b) = (&data.a[k], &data.b[k]);
            // work_nm = Pxx B + Pxv (the [x] rows of P [B; I]).
            self.work_nm.copy_from(&self.pxv[k + 1]);
            gemm(1.0, &mut self.work_nm, 1.0, &self.pxx[k + 1], false, b);
            // H_uu = 2R + 2S + input_block + B' (Pxx B + Pxv) + Pxv' B + Pvv.
            let huu = &mut self.huu[k];
            huu.copy_from(&self.pvv[k + 1]);
            *huu += &self.two_r_plus_s;
            *huu += &self.input_block[k];
            gemm(1.0, huu, 1.0, b, true, &self.work_nm);
            gemm(1.0, huu, 1.0, &self.pxv[k + 1], true, b);
            symmetrize(huu);
            // Near the solution the weights of active rows grow without bound and H_uu can lose
            // positive definiteness to rounding: then regularise it (the direction becomes an
            // inexact Newton step, which the iteration tolerates) and retry.
            self.work_mm.copy_from(huu);
            let mut factored = cholesky(huu).is_ok();
            let magnitude = 1.0 + (0..m).fold(0.0f64, |acc, i| acc.max(self.work_mm[(i, i)].abs()));
            let mut regularisation = 1e-12;
            while !factored && regularisation < 1e-5 {
                huu.copy_from(&self.work_mm);
                for i in 0..m {
                    huu[(i, i)] += regularisation * magnitude;
                }
                factored = cholesky(huu).is_ok();
                regularisation *= 100.0;
            }
            if !factored {
                return false;
            }
            // Y_x = L^-1 H_ux with H_ux = (Pxx B + Pxv)' A (computed as the transpose of
            // work_nm times A, which skips A's zeros), Y_v = L^-1 H_uv with H_uv = -2S.
            transpose_into(&self.work_nm, &mut self.work_mn);
            gemm(0.0, &mut self.yx[k], 1.0, &self.work_mn, false, a);
            forward_substitute_columns(&self.huu[k], &mut self.yx[k]);
            self.yv[k].copy_from(&self.minus_two_s);
            forward_substitute_columns(&self.huu[k], &mut self.yv[k]);
            if k == 0 {
                break;
            }
            // Value function of stage k: Pxx = Q + A' Pxx A - Yx' Yx, Pxv = -Yx' Yv,
            // Pvv = 2S - Yv' Yv (A' Pxx A as (Pxx A)' A, skipping A's zeros).
            gemm(0.0, &mut self.work_nn, 1.0, &self.pxx[k + 1], false, a);
            transpose_into(&self.work_nn, &mut self.work_nn_transposed);
            let (before, _) = self.pxx.split_at_mut(k + 1);
            let pxx = &mut before[k];
            pxx.copy_from(&self.two_q);
            for i in 0..n {
                pxx[(i, i)] += self.state_diagonal[k][i];
            }
            gemm(1.0, pxx, 1.0, &self.work_nn_transposed, false, a);
            gemm(1.0, pxx, -1.0, &self.yx[k], true, &self.yx[k]);
            symmetrize(pxx);
            gemm(0.0, &mut self.pxv[k], -1.0, &self.yx[k], true, &self.yv[k]);
            self.pvv[k].copy_from(&self.two_s);
            gemm(1.0, &mut self.pvv[k], -1.0, &self.yv[k], true, &self.yv[k]);
            symmetrize(&mut self.pvv[k]);
        }
        true
    }

    /// The Newton direction for the current `complementarity` targets.
    fn direction(&mut self, data: &StepData) {
        let (m, horizon) = (self.m, self.horizon);
        // y = lambda + (lambda res - complementarity) / s; zero on inactive rows, where lambda,
        // complementarity and the residual are zero.
        for ((((y, lambda), residual), complementarity), inverse_s) in self
            .y
            .iter_mut()
            .zip(&self.lambda)
            .zip(&self.residual)
            .zip(&self.complementarity)
            .zip(&self.inverse_s)
        {
            *y = lambda + (lambda * residual - complementarity) * inverse_s;
        }
        // Linear terms: cost gradient (without the lambda terms, which y replaces) + A_in' y,
        // with the eliminated eps and phi folded in.
        for k in 1..=horizon {
            self.linear_x[k].copy_from(&self.gradient_x[k]);
        }
        for k in 0..horizon {
            self.linear_u[k].copy_from(&self.gradient_u[k]);
        }
        let (y, lambda) = (&self.y[..], &self.lambda[..]);
        for (group_index, group) in [&mut self.states, &mut self.inputs].into_iter().enumerate() {
            let is_state = group_index == 0;
            let first_row = group.first_row;
            for stage in 0..horizon {
                let linear = if is_state {
                    &mut self.linear_x[stage + 1]
                } else {
                    &mut self.linear_u[stage]
                };
                for slot in 0..group.slots {
                    let index = stage * group.slots + slot;
                    let row = first_row + 3 * index;
                    let (y_upper, y_lower) = (y[row + UPPER], y[row + LOWER]);
                    let mut addition =
                        (y_upper - lambda[row + UPPER]) - (y_lower - lambda[row + LOWER]);
                    if group.soft {
                        let g_e = 2.0 * group.quadratic[slot] * group.eps[index]
                            + group.linear[slot]
                            - y_upper
                            - y_lower
                            - y[row + SLACK];
                        group.g_e[index] = g_e;
                        addition -= group.h_ev[index] * g_e * group.h_ee_inverse[index];
                    }
                    linear[group.variable[slot]] += addition;
                }
            }
        }
        if let Some(total) = &mut self.total {
            for stage in 0..horizon {
                let sum_row = total.sum(stage);
                let linear = &mut self.linear_u[stage];
                let mut weighted = 0.0;
                for i in 0..m {
                    let (plus, minus) = (total.plus(stage, i), total.minus(stage, i));
                    linear[i] += total.coefficient[i]
                        * ((y[plus] - lambda[plus]) - (y[minus] - lambda[minus]));
                    let g_phi = -y[plus] - y[minus] + y[sum_row];
                    total.g_phi[stage * m + i] = g_phi;
                    weighted += g_phi * total.d_inverse[stage * m + i];
                }
                let gamma_weighted = total.gamma[stage] * weighted;
                for i in 0..m {
                    let index = stage * m + i;
                    let solved = (total.g_phi[index] - gamma_weighted) * total.d_inverse[index];
                    linear[i] -= total.e[index] * solved;
                }
            }
        }

        // Riccati recursion, vector part: z_k = L^-1 (lin_u + pv + B' px),
        // px_k = lin_x + A' px - Yx' z, pv_k = -Yv' z.
        self.px[horizon].copy_from(&self.linear_x[horizon]);
        self.pv[horizon].fill(0.0);
        for k in (0..horizon).rev() {
            let z = &mut self.z[k];
            z.copy_from(&self.linear_u[k]);
            *z += &self.pv[k + 1];
            gemv(1.0, z, 1.0, &data.b[k], true, &self.px[k + 1]);
            forward_substitute(&self.huu[k], z.as_mut_slice());
            if k == 0 {
                break;
            }
            let (before, after) = self.px.split_at_mut(k + 1);
            let px = &mut before[k];
            px.copy_from(&self.linear_x[k]);
            gemv(1.0, px, 1.0, &data.a[k], true, &after[0]);
            gemv(1.0, px, -1.0, &self.yx[k], true, &self.z[k]);
            gemv(0.0, &mut self.pv[k], -1.0, &self.yv[k], true, &self.z[k]);
        }
        // Forward pass: du_k = -L^-T (Yx dx_k + Yv dv_k + z_k), dx_{k+1} = A dx_k + B du_k.
        self.dx[0].fill(0.0);
        self.dv.fill(0.0);
        for k in 0..horizon {
            let du = &mut self.du[k];
            du.copy_from(&self.z[k]);
            gemv(1.0, du, 1.0, &self.yx[k], false, &self.dx[k]);
            gemv(1.0, du, 1.0, &self.yv[k], false, &self.dv);
            backward_substitute(&self.huu[k], du.as_mut_slice());
            du.neg_mut();
            let (before, after) = self.dx.split_at_mut(k + 1);
            gemv(0.0, &mut after[0], 1.0, &data.a[k], false, &before[k]);
            gemv(1.0, &mut after[0], 1.0, &data.b[k], false, du);
            self.dv.copy_from(du);
        }

        // Recover the eliminated steps and the row products a_j' dz.
        let product = &mut self.product[..];
        for (group_index, group) in [&mut self.states, &mut self.inputs].into_iter().enumerate() {
            let is_state = group_index == 0;
            for stage in 0..horizon {
                let step = if is_state {
                    &self.dx[stage + 1]
                } else {
                    &self.du[stage]
                };
                for slot in 0..group.slots {
                    let index = stage * group.slots + slot;
                    let d_value = step[group.variable[slot]];
                    let d_eps = if group.soft {
                        -(group.g_e[index] + group.h_ev[index] * d_value)
                            * group.h_ee_inverse[index]
                    } else {
                        0.0
                    };
                    group.d_eps[index] = d_eps;
                    let row = group.first_row + 3 * index;
                    product[row + UPPER] = d_value - d_eps;
                    product[row + LOWER] = -d_value - d_eps;
                    product[row + SLACK] = -d_eps;
                }
            }
        }
        if let Some(total) = &mut self.total {
            for stage in 0..horizon {
                // d_phi = -M^-1 (g_phi + E du), M = D + w_sum 1 1'.
                let du = &self.du[stage];
                let mut weighted = 0.0;
                for i in 0..m {
                    let index = stage * m + i;
                    total.d_phi[index] = total.g_phi[index] + total.e[index] * du[i];
                    weighted += total.d_phi[index] * total.d_inverse[index];
                }
                let gamma_weighted = total.gamma[stage] * weighted;
                let mut phi_step_sum = 0.0;
                for i in 0..m {
                    let index = stage * m + i;
                    total.d_phi[index] =
                        -(total.d_phi[index] - gamma_weighted) * total.d_inverse[index];
                    phi_step_sum += total.d_phi[index];
                    let c_du = total.coefficient[i] * du[i];
                    product[total.plus(stage, i)] = c_du - total.d_phi[index];
                    product[total.minus(stage, i)] = -c_du - total.d_phi[index];
                }
                product[total.sum(stage)] = phi_step_sum;
            }
        }
        // ds = -residual - a' dz (zero on inactive rows), dlambda = -(complementarity + lambda ds) / s.
        for (
            (((((ds, dlambda), residual), product), activity), complementarity),
            (lambda, inverse_s),
        ) in self
            .ds
            .iter_mut()
            .zip(self.dlambda.iter_mut())
            .zip(&self.residual)
            .zip(&self.product)
            .zip(&self.activity)
            .zip(&self.complementarity)
            .zip(self.lambda.iter().zip(&self.inverse_s))
        {
            *ds = (-residual - product) * activity;
            *dlambda = -(complementarity + lambda * *ds) * inverse_s;
        }
    }

    /// The largest step in `(0, 1]` keeping every active `s` and `lambda` non-negative.
    fn step_length(&self) -> f64 {
        // 1 / alpha_max = max_j (-ds_j / s_j, -dlambda_j / lambda_j); inactive rows give 0 or
        // NaN (0 / 0), which the comparison ignores.
        let largest =
            largest_decrease(&self.s, &self.ds).max(largest_decrease(&self.lambda, &self.dlambda));
        if largest > STEP_FRACTION {
            1.0 / largest
        } else {
            1.0 / STEP_FRACTION
        }
    }

    fn take_step(&mut self, alpha: f64) {
        for k in 0..self.horizon {
            self.u[k].axpy(alpha, &self.du[k], 1.0);
            self.x[k + 1].axpy(alpha, &self.dx[k + 1], 1.0);
        }
        for group in [&mut self.states, &mut self.inputs] {
            if group.soft {
                for (eps, step) in group.eps.iter_mut().zip(&group.d_eps) {
                    *eps += alpha * step;
                }
            }
        }
        if let Some(total) = &mut self.total {
            for (phi, step) in total.phi.iter_mut().zip(&total.d_phi) {
                *phi += alpha * step;
            }
        }
        for ((s, ds), (lambda, dlambda)) in self
            .s
            .iter_mut()
            .zip(&self.ds)
            .zip(self.lambda.iter_mut().zip(&self.dlambda))
        {
            *s += alpha * ds;
            *lambda += alpha * dlambda;
        }
    }

    fn extract(&self, out: &mut ScaledSolution) {
        for k in 0..self.horizon {
            out.inputs[k].copy_from(&self.u[k]);
            out.states[k].copy_from(&self.x[k + 1]);
            for slot in 0..self.states.slots {
                out.state_slack[k][slot] = self.states.eps[k * self.states.slots + slot];
            }
            if self.inputs.soft {
                for slot in 0..self.inputs.slots {
                    out.input_slack[k][slot] = self.inputs.eps[k * self.inputs.slots + slot];
                }
            }
        }
    }
}
