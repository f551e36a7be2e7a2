//! The interior-point loop: cold (Mehrotra's) and warm starts, the predictor-corrector
//! iterations, the step length and the solution handed back.

use std::time::Instant;

use super::{
    MINIMUM_START, Measures, REDUCED_FACTOR, RiccatiBackend, SLACK, STEP_FRACTION,
    WARM_START_THRESHOLD,
};
use crate::dense::gemv;
use crate::problem::{ProblemData, ScaledSolution, StepData};
use crate::solution::SolveStatus;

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

impl RiccatiBackend {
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
