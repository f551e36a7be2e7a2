//! The interior point's workspace: the row groups' layout and every vector and matrix of
//! [`RiccatiBackend`], allocated once from the problem's sizes.

use nalgebra::{DMatrix, DVector};

use super::{BoxGroup, LOWER, RiccatiBackend, SLACK, TotalGroup, UPPER};
use crate::config::SolverSettings;
use crate::problem::{ProblemData, SoftBounds};

impl BoxGroup {
    pub(super) fn new(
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

    pub(super) fn rows(&self, stages: usize) -> usize {
        3 * stages * self.slots
    }

    pub(super) fn row(&self, stage: usize, slot: usize, kind: usize) -> usize {
        self.first_row + 3 * (stage * self.slots + slot) + kind
    }

    pub(super) fn mark_active(&self, stages: usize, active: &mut [bool]) {
        for stage in 0..stages {
            for slot in 0..self.slots {
                active[self.row(stage, slot, UPPER)] = self.upper[slot].is_finite();
                active[self.row(stage, slot, LOWER)] = self.lower[slot].is_finite();
                active[self.row(stage, slot, SLACK)] = self.soft;
            }
        }
    }
}

impl TotalGroup {
    pub(super) fn stride(&self) -> usize {
        2 * self.coefficient.len() + 1
    }
    pub(super) fn plus(&self, stage: usize, i: usize) -> usize {
        self.first_row + stage * self.stride() + i
    }
    pub(super) fn minus(&self, stage: usize, i: usize) -> usize {
        self.first_row + stage * self.stride() + self.coefficient.len() + i
    }
    pub(super) fn sum(&self, stage: usize) -> usize {
        self.first_row + stage * self.stride() + 2 * self.coefficient.len()
    }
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
}
