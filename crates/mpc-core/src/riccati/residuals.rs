//! The residuals of an iterate: the row residuals, the cost gradients, the costates of the
//! dual residual and the convergence measures.

use super::{LOWER, Measures, RiccatiBackend, SLACK, UPPER};
use crate::dense::gemv;
use crate::problem::StepData;

impl RiccatiBackend {
    /// Row residuals `A_in z + s - b`, cost gradients, costates and the convergence measures.
    pub(super) fn measure(&mut self, data: &StepData) -> Measures {
        let mut primal: f64 = 0.0;
        let mut objective = self.cost_gradient(data);
        let mut dual_scale = self.linear_scale;
        for gradient in self.gradient_x.iter().skip(1).chain(&self.gradient_u) {
            dual_scale = dual_scale.max(gradient.amax());
        }
        dual_scale = self
            .lambda
            .iter()
            .fold(dual_scale, |acc, lambda| acc.max(*lambda));

        let mut slack_dual: f64 = 0.0;
        self.box_rows(&mut primal, &mut slack_dual, &mut objective);
        self.total_rows(&mut primal, &mut slack_dual);
        let dual = self.input_dual(data, slack_dual);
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

    /// The cost's gradients (`gradient_x`, `gradient_u`) and its value at the iterate.
    fn cost_gradient(&mut self, data: &StepData) -> f64 {
        let (m, horizon) = (self.m, self.horizon);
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
        objective
    }

    /// The box rows' residuals, their multipliers' pull on the gradients and the soft slacks'
    /// stationarity and cost (`primal`, `slack_dual` and `objective` accumulate).
    fn box_rows(&mut self, primal: &mut f64, slack_dual: &mut f64, objective: &mut f64) {
        let horizon = self.horizon;
        // Box rows.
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
                        *primal = (*primal).max(self.residual[upper].abs());
                        pull += self.lambda[upper];
                    }
                    if self.active[lower] {
                        self.residual[lower] = -value - eps + self.s[lower] + group.lower[slot];
                        *primal = (*primal).max(self.residual[lower].abs());
                        pull -= self.lambda[lower];
                    }
                    if is_state {
                        self.gradient_x[stage + 1][variable] += pull;
                    } else {
                        self.gradient_u[stage][variable] += pull;
                    }
                    if group.soft {
                        self.residual[slack] = -eps + self.s[slack];
                        *primal = (*primal).max(self.residual[slack].abs());
                        let stationarity = 2.0 * group.quadratic[slot] * eps + group.linear[slot]
                            - self.lambda[upper]
                            - self.lambda[lower]
                            - self.lambda[slack];
                        *slack_dual = (*slack_dual).max(stationarity.abs());
                        *objective += group.quadratic[slot] * eps * eps + group.linear[slot] * eps;
                    }
                }
            }
        }
    }

    /// The total-input rows' residuals, their pull on the input gradients and the stationarity
    /// of `phi` (`primal` and `slack_dual` accumulate).
    fn total_rows(&mut self, primal: &mut f64, slack_dual: &mut f64) {
        let (m, horizon) = (self.m, self.horizon);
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
                    *primal = (*primal)
                        .max(self.residual[plus].abs())
                        .max(self.residual[minus].abs());
                    self.gradient_u[stage][i] +=
                        total.coefficient[i] * (self.lambda[plus] - self.lambda[minus]);
                    let stationarity =
                        -self.lambda[plus] - self.lambda[minus] + self.lambda[sum_row];
                    *slack_dual = (*slack_dual).max(stationarity.abs());
                    phi_sum += phi;
                }
                self.residual[sum_row] = phi_sum + self.s[sum_row] - 1.0;
                *primal = (*primal).max(self.residual[sum_row].abs());
            }
        }
    }

    /// The costates (backwards from the terminal gradient) and the largest dual residual on the
    /// inputs, at least `slack_dual`.
    fn input_dual(&mut self, data: &StepData, slack_dual: f64) -> f64 {
        let horizon = self.horizon;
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
        dual
    }
}
