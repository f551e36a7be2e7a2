//! The factor of `Backend::RiccatiActiveSet`: the Hessian of the problem in the inputs `U`
//! (the states eliminated), factorised by a Riccati recursion over the stage-wise problem
//! instead of forming it. Cost and memory linear in the horizon, dense in the stage
//! dimensions.
//!
//! Move suppression couples `u_k` and `u_{k-1}`; the previous input is carried as a state
//! `w_k = u_{k-1}` (`w_0 = u_prev`), so that in `xi_k = (x_k, w_k)` the problem is a
//! linear-quadratic control problem with
//!
//! ```text
//! xi_{k+1} = [A_k 0; 0 0] xi_k + [B_k; I] u_k
//! 1/2 [xi; u]' [2Q~_k 0 0; 0 2S~ -2S~; 0 -2S~ 2(R~ + S~)] [xi; u]   (Q~_N = P_f~, no Q~_0)
//! ```
//!
//! The backward recursion (`factor`) gives per stage the Cholesky factor `L_k` of `H_uu`,
//! `Y_k = L_k^-1 [H_ux H_uw]`, and the value function `P_k`. It is a factorisation `H = L~ L~'`
//! whose inverse factor `L~^-1` is the backward vector pass: for linear terms `g` (per stage,
//! on `x_k` and `u_k`),
//!
//! ```text
//! z_k = L_k^-1 (g_u,k + p^w_{k+1} + B_k' p^x_{k+1}),
//! p^x_k = g_x,k + A_k' p^x_{k+1} - Y_x,k' z_k,   p^w_k = -Y_w,k' z_k,   p_N = (g_x,N, 0)
//! ```
//!
//! and `g' H^-1 g = sum_k |z_k|^2` (the optimal cost of the problem with these linear terms
//! from a zero start is `-1/2 sum_k |z_k|^2`). So `w = (z_0, ..., z_{N-1})` is a transformed
//! row of the dual iteration, zero after the row's stage (nothing above it has a linear term),
//! and the forward pass `u_k = -L_k^-T (Y_x,k x_k + Y_w,k w_k + z_k)` from `xi_0` gives the
//! minimiser. Transforming a row costs its stage times `O((n + m)^2)`; the dual Hessian's
//! products stop at the earlier of the two rows' stages.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use super::factor::Factor;
use super::rows::{Row, RowCatalogue};
use crate::dense::{
    backward_substitute, cholesky, forward_substitute, forward_substitute_columns, gemm, gemv,
    symmetrize, transpose_into,
};
use crate::problem::{ProblemData, StepData};

pub(crate) struct StageFactor {
    n: usize,
    m: usize,
    horizon: usize,
    two_q: DMatrix<f64>,
    two_pf: DMatrix<f64>,
    two_r: DMatrix<f64>,
    two_s: DMatrix<f64>,
    two_r_plus_s: DMatrix<f64>,
    minus_two_s: DMatrix<f64>,
    /// The model the factor is of, `A_k`, `B_k` (scaled).
    a: Vec<DMatrix<f64>>,
    b: Vec<DMatrix<f64>>,
    /// `L_k`, the Cholesky factor of `H_uu` per stage `0..N`.
    huu: Vec<DMatrix<f64>>,
    /// `L_k^-1 H_ux` per stage (`m x n`).
    yx: Vec<DMatrix<f64>>,
    /// `L_k^-1 H_uw` per stage (`m x m`).
    yw: Vec<DMatrix<f64>>,
    /// The value function of the next stage and of this one during the recursion.
    pxx: [DMatrix<f64>; 2],
    pxw: [DMatrix<f64>; 2],
    pww: [DMatrix<f64>; 2],
    work_nm: DMatrix<f64>,
    work_mn: DMatrix<f64>,
    work_nn: DMatrix<f64>,
    work_nn_transposed: DMatrix<f64>,
    /// Backward-pass vectors.
    px: DVector<f64>,
    pw: DVector<f64>,
    work_n: DVector<f64>,
    work_m: DVector<f64>,
    /// Forward-pass vectors.
    x: DVector<f64>,
    w: DVector<f64>,
    /// `v_0 = -z` of this step's linear terms.
    unconstrained: Vec<f64>,
    /// The unconstrained minimiser: inputs and the states `x_1..x_N` (stage-major).
    free_inputs: Vec<f64>,
    free_states: Vec<f64>,
}

impl StageFactor {
    pub(crate) fn new(problem: &ProblemData) -> Self {
        let (n, m, horizon) = (problem.n, problem.m, problem.horizon);
        let matrices =
            |count: usize, rows: usize, cols: usize| vec![DMatrix::zeros(rows, cols); count];
        Self {
            n,
            m,
            horizon,
            two_q: &problem.q * 2.0,
            two_pf: &problem.pf * 2.0,
            two_r: &problem.r * 2.0,
            two_s: &problem.s * 2.0,
            two_r_plus_s: (&problem.r + &problem.s) * 2.0,
            minus_two_s: &problem.s * -2.0,
            a: matrices(horizon, n, n),
            b: matrices(horizon, n, m),
            huu: matrices(horizon, m, m),
            yx: matrices(horizon, m, n),
            yw: matrices(horizon, m, m),
            pxx: [DMatrix::zeros(n, n), DMatrix::zeros(n, n)],
            pxw: [DMatrix::zeros(n, m), DMatrix::zeros(n, m)],
            pww: [DMatrix::zeros(m, m), DMatrix::zeros(m, m)],
            work_nm: DMatrix::zeros(n, m),
            work_mn: DMatrix::zeros(m, n),
            work_nn: DMatrix::zeros(n, n),
            work_nn_transposed: DMatrix::zeros(n, n),
            px: DVector::zeros(n),
            pw: DVector::zeros(m),
            work_n: DVector::zeros(n),
            work_m: DVector::zeros(m),
            x: DVector::zeros(n),
            w: DVector::zeros(m),
            unconstrained: vec![0.0; horizon * m],
            free_inputs: vec![0.0; horizon * m],
            free_states: vec![0.0; horizon * n],
        }
    }

    /// The Riccati recursion's matrix part for the current model. Returns `false` if an
    /// `H_uu` is not numerically positive definite.
    pub(crate) fn update_model(&mut self, data: &StepData) -> bool {
        let (n, horizon) = (self.n, self.horizon);
        // Index 1 holds the next stage's value function, index 0 this stage's.
        self.pxx[1].copy_from(&self.two_pf);
        self.pxw[1].fill(0.0);
        self.pww[1].fill(0.0);
        for k in 0..horizon {
            self.a[k].copy_from(&data.a[k]);
            self.b[k].copy_from(&data.b[k]);
        }
        for k in (0..horizon).rev() {
            let (a, b) = (&self.a[k], &self.b[k]);
            let [_, pxx_next] = &self.pxx;
            let [_, pxw_next] = &self.pxw;
            let [_, pww_next] = &self.pww;
            // work_nm = Pxx B + Pxw (the x rows of P [B; I]).
            self.work_nm.copy_from(pxw_next);
            gemm(1.0, &mut self.work_nm, 1.0, pxx_next, false, b);
            // H_uu = 2(R + S) + B' (Pxx B + Pxw) + Pxw' B + Pww.
            let huu = &mut self.huu[k];
            huu.copy_from(pww_next);
            *huu += &self.two_r_plus_s;
            gemm(1.0, huu, 1.0, b, true, &self.work_nm);
            gemm(1.0, huu, 1.0, pxw_next, true, b);
            symmetrize(huu);
            if cholesky(huu).is_err() {
                return false;
            }
            // Y_x = L^-1 (Pxx B + Pxw)' A, Y_w = L^-1 (-2S).
            transpose_into(&self.work_nm, &mut self.work_mn);
            gemm(0.0, &mut self.yx[k], 1.0, &self.work_mn, false, a);
            forward_substitute_columns(&self.huu[k], &mut self.yx[k]);
            self.yw[k].copy_from(&self.minus_two_s);
            forward_substitute_columns(&self.huu[k], &mut self.yw[k]);
            if k == 0 {
                break;
            }
            // Pxx = 2Q + A' Pxx A - Yx' Yx, Pxw = -Yx' Yw, Pww = 2S - Yw' Yw.
            gemm(0.0, &mut self.work_nn, 1.0, pxx_next, false, a);
            transpose_into(&self.work_nn, &mut self.work_nn_transposed);
            let [pxx, _] = &mut self.pxx;
            pxx.copy_from(&self.two_q);
            gemm(1.0, pxx, 1.0, &self.work_nn_transposed, false, a);
            gemm(1.0, pxx, -1.0, &self.yx[k], true, &self.yx[k]);
            symmetrize(pxx);
            let [pxw, _] = &mut self.pxw;
            gemm(0.0, pxw, -1.0, &self.yx[k], true, &self.yw[k]);
            let [pww, _] = &mut self.pww;
            pww.copy_from(&self.two_s);
            gemm(1.0, pww, -1.0, &self.yw[k], true, &self.yw[k]);
            symmetrize(pww);
            self.pxx.swap(0, 1);
            self.pxw.swap(0, 1);
            self.pww.swap(0, 1);
        }
        debug_assert_eq!(self.two_q.nrows(), n);
        true
    }

    /// One stage of the backward pass: `z_k` from `work_m` (the linear term on `u_k`, replaced
    /// by `z_k`), `px`, `pw` (those of stage `k + 1`, replaced by stage `k`'s without its
    /// linear term on `x_k`).
    fn backward_stage(&mut self, k: usize) {
        let z = &mut self.work_m;
        *z += &self.pw;
        gemv(1.0, z, 1.0, &self.b[k], true, &self.px);
        forward_substitute(&self.huu[k], z.as_mut_slice());
        if k > 0 {
            gemv(0.0, &mut self.work_n, 1.0, &self.a[k], true, &self.px);
            gemv(1.0, &mut self.work_n, -1.0, &self.yx[k], true, z);
            std::mem::swap(&mut self.px, &mut self.work_n);
            gemv(0.0, &mut self.pw, -1.0, &self.yw[k], true, z);
        }
    }

    /// This step's `v_0` and unconstrained minimiser, from the references (the linear terms
    /// `-2 Q~_k r_k`, `-2 R~ v_k`), `x_0` and `u_prev` (the forward pass's start).
    pub(crate) fn update_vectors(&mut self, data: &StepData) {
        let (m, horizon) = (self.m, self.horizon);
        gemv(
            0.0,
            &mut self.px,
            -1.0,
            &self.two_pf,
            false,
            &data.state_reference[horizon - 1],
        );
        self.pw.fill(0.0);
        for k in (0..horizon).rev() {
            gemv(
                0.0,
                &mut self.work_m,
                -1.0,
                &self.two_r,
                false,
                &data.input_reference[k],
            );
            self.backward_stage(k);
            for (target, value) in self.unconstrained[k * m..(k + 1) * m]
                .iter_mut()
                .zip(self.work_m.iter())
            {
                *target = -value;
            }
            if k > 0 {
                gemv(
                    1.0,
                    &mut self.px,
                    -1.0,
                    &self.two_q,
                    false,
                    &data.state_reference[k - 1],
                );
            }
        }
        let mut inputs = std::mem::take(&mut self.free_inputs);
        let mut states = std::mem::take(&mut self.free_states);
        self.forward(data, &[], 1.0, &mut inputs, StatesOut::Flat(&mut states));
        self.free_inputs = inputs;
        self.free_states = states;
    }

    /// The forward pass from `xi_0 = (x_0, u_prev)` with `z = sign v` (`v` empty: this step's
    /// `-v_0`, i.e. the unconstrained minimiser).
    fn forward(
        &mut self,
        data: &StepData,
        v: &[f64],
        sign: f64,
        inputs: &mut [f64],
        mut states: StatesOut<'_>,
    ) {
        let (n, m) = (self.n, self.m);
        self.x.copy_from(&data.initial_state);
        self.w.copy_from(&data.previous_input);
        for k in 0..self.horizon {
            let t = &mut self.work_m;
            if v.is_empty() {
                for (target, value) in t.iter_mut().zip(&self.unconstrained[k * m..(k + 1) * m]) {
                    *target = -value;
                }
            } else {
                for (target, value) in t.iter_mut().zip(&v[k * m..(k + 1) * m]) {
                    *target = sign * value;
                }
            }
            gemv(1.0, t, 1.0, &self.yx[k], false, &self.x);
            gemv(1.0, t, 1.0, &self.yw[k], false, &self.w);
            backward_substitute(&self.huu[k], t.as_mut_slice());
            t.neg_mut();
            inputs[k * m..(k + 1) * m].copy_from_slice(t.as_slice());
            gemv(0.0, &mut self.work_n, 1.0, &self.a[k], false, &self.x);
            let b = &self.b[k];
            for j in 0..m {
                let input = t[j];
                if input != 0.0 {
                    for i in 0..n {
                        self.work_n[i] += b[(i, j)] * input;
                    }
                }
            }
            std::mem::swap(&mut self.x, &mut self.work_n);
            self.w.copy_from(t);
            match &mut states {
                StatesOut::Flat(flat) => {
                    flat[k * n..(k + 1) * n].copy_from_slice(self.x.as_slice());
                }
                StatesOut::Vectors(vectors) => vectors[k].copy_from(&self.x),
            }
        }
    }
}

/// Where the forward pass writes the states.
enum StatesOut<'a> {
    Flat(&'a mut [f64]),
    Vectors(&'a mut [DVector<f64>]),
}

impl Factor for StageFactor {
    fn variables(&self) -> usize {
        self.horizon * self.m
    }

    fn factorise(&mut self, _: &ProblemData, data: &StepData) -> bool {
        self.update_model(data)
    }

    fn load_step(&mut self, _: &ProblemData, data: &StepData) {
        self.update_vectors(data);
    }

    fn transform_row(
        &mut self,
        row: Row,
        catalogue: &RowCatalogue,
        out: &mut [f64],
    ) -> Range<usize> {
        let m = self.m;
        self.px.fill(0.0);
        self.pw.fill(0.0);
        self.work_m.fill(0.0);
        // The last stage with a nonzero z.
        let last = match row {
            Row::Input {
                stage,
                index,
                upper,
            } => {
                self.work_m[index] = if upper { 1.0 } else { -1.0 };
                stage
            }
            Row::Total { stage, signs } => {
                let coefficients = catalogue.total_coefficients.as_deref().unwrap_or(&[]);
                for (i, coefficient) in coefficients.iter().enumerate() {
                    let sign = if signs & (1 << i) != 0 { -1.0 } else { 1.0 };
                    self.work_m[i] = sign * coefficient;
                }
                stage
            }
            Row::State {
                stage,
                index,
                upper,
            } => {
                self.px[index] = if upper { 1.0 } else { -1.0 };
                stage - 1
            }
        };
        for k in (0..=last).rev() {
            self.backward_stage(k);
            out[k * m..(k + 1) * m].copy_from_slice(self.work_m.as_slice());
            self.work_m.fill(0.0);
        }
        0..(last + 1) * m
    }

    fn gap(&self, row: Row, catalogue: &RowCatalogue, _: &[f64], _: Range<usize>) -> f64 {
        let (n, m) = (self.n, self.m);
        match row {
            Row::Input {
                stage,
                index,
                upper,
            } => {
                let u = self.free_inputs[stage * m + index];
                if upper {
                    catalogue.u_upper[index] - u
                } else {
                    u - catalogue.u_lower[index]
                }
            }
            Row::Total { stage, signs } => {
                let coefficients = catalogue.total_coefficients.as_deref().unwrap_or(&[]);
                let mut total = 0.0;
                for (i, coefficient) in coefficients.iter().enumerate() {
                    let sign = if signs & (1 << i) != 0 { -1.0 } else { 1.0 };
                    total += sign * coefficient * self.free_inputs[stage * m + i];
                }
                1.0 - total
            }
            Row::State {
                stage,
                index,
                upper,
            } => {
                let x = self.free_states[(stage - 1) * n + index];
                if upper {
                    catalogue.x_upper[index] - x
                } else {
                    x - catalogue.x_lower[index]
                }
            }
        }
    }

    fn unconstrained(&self) -> &[f64] {
        &self.unconstrained
    }

    fn primal(&mut self, data: &StepData, v: &[f64], u: &mut [f64], states: &mut [DVector<f64>]) {
        self.forward(data, v, -1.0, u, StatesOut::Vectors(states));
    }
}
