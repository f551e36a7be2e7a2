//! The Newton (KKT) system of an iteration: the row weights `lambda / s`, the stage-local
//! eliminations of the soft-constraint slacks and the total-input auxiliaries, the Riccati
//! factorisation over the horizon and the direction from it.

use super::{LOWER, RiccatiBackend, SLACK, UPPER};
use crate::dense::{
    backward_substitute, cholesky, forward_substitute, forward_substitute_columns, gemm, gemv,
    symmetrize, transpose_into,
};
use crate::problem::StepData;

impl RiccatiBackend {
    /// Row weights `lambda / s`, the stage-local eliminations of `eps` and `phi` (matrix part)
    /// and the Riccati factorisation. Returns `false` on a non-positive-definite pivot.
    pub(super) fn factor(&mut self, data: &StepData) -> bool {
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

    /// The Newton direction for the current `complementarity` targets: the linear terms, the
    /// Riccati solve over the horizon, then the eliminated and the row steps.
    pub(super) fn direction(&mut self, data: &StepData) {
        self.linear_terms();
        self.riccati_solve(data);
        self.row_steps();
    }

    /// The multiplier estimates `y` and the linear terms of the Newton system (the cost
    /// gradient plus `A_in' y`, with the eliminated `eps` and `phi` folded in).
    fn linear_terms(&mut self) {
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
    }

    /// The Riccati recursion's vector part backwards over the horizon, then the forward pass
    /// that gives the input and state steps `du`, `dx`.
    fn riccati_solve(&mut self, data: &StepData) {
        let horizon = self.horizon;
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
    }

    /// The eliminated steps (`d_eps`, `d_phi`), the row products `a_j' dz` and the row slack
    /// and multiplier steps `ds`, `dlambda`.
    fn row_steps(&mut self) {
        let (m, horizon) = (self.m, self.horizon);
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
}
