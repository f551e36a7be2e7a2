//! The uncondensed QP (thesis eqs 2.66-2.70, 3.57-3.77) as sparse matrices, built once and
//! updated in place; the form shared by the Clarabel and OSQP backends.
//!
//! ```text
//! min 1/2 z' P z + q' z   s.t.  A z + s = b,   s in {0}^(nN) x R+^(rows)
//! ```
//!
//! The decision vector is ordered stage by stage (an interleaved form of eq 2.66, which keeps
//! the KKT matrix banded): for `k = 0..N-1`,
//! `[u~_k, phi~_k (if a total-input limit), eps_u_k (if soft inputs), x~_{k+1}, eps_x_{k+1}]`.
//! The first `n N` rows are the dynamics (eq 2.69, `b = [A~_0 x~_0, 0, ..., 0]`), the rest are
//! inequalities `A z <= b`: bounds (eq 2.73) with slacks (eq 3.71), `eps >= 0` (eq 3.72), and the
//! total-input rows (eqs 3.63-3.66; `phi >= 0` is implied by `phi >= |u|` and left out).
//!
//! Only `q`, `b` and the model entries of `A` change between steps; `P` never does.

use crate::problem::{ProblemData, ScaledSolution, StepData};

/// A compressed-sparse-column matrix.
#[derive(Debug, Clone, Default)]
pub(crate) struct Csc {
    pub nrows: usize,
    pub ncols: usize,
    pub colptr: Vec<usize>,
    pub rowval: Vec<usize>,
    pub nzval: Vec<f64>,
}

#[derive(Default)]
struct Triplets {
    rows: Vec<usize>,
    cols: Vec<usize>,
    values: Vec<f64>,
}

impl Triplets {
    fn push(&mut self, row: usize, col: usize, value: f64) -> usize {
        self.rows.push(row);
        self.cols.push(col);
        self.values.push(value);
        self.rows.len() - 1
    }

    /// The CSC matrix and, for each triplet, its position in `nzval`. Triplets must be unique.
    fn build(self, nrows: usize, ncols: usize) -> (Csc, Vec<usize>) {
        let count = self.rows.len();
        let mut order: Vec<usize> = (0..count).collect();
        order.sort_by_key(|&t| (self.cols[t], self.rows[t]));
        let mut position = vec![0; count];
        let mut colptr = vec![0; ncols + 1];
        let mut rowval = Vec::with_capacity(count);
        let mut nzval = Vec::with_capacity(count);
        for (nz, &t) in order.iter().enumerate() {
            debug_assert!(
                nz == 0
                    || (self.cols[order[nz - 1]], self.rows[order[nz - 1]])
                        != (self.cols[t], self.rows[t]),
                "duplicate triplet"
            );
            position[t] = nz;
            colptr[self.cols[t] + 1] += 1;
            rowval.push(self.rows[t]);
            nzval.push(self.values[t]);
        }
        for col in 0..ncols {
            colptr[col + 1] += colptr[col];
        }
        (
            Csc {
                nrows,
                ncols,
                colptr,
                rowval,
                nzval,
            },
            position,
        )
    }
}

/// Offsets of the variables of one stage inside `z`.
#[derive(Debug, Clone, Copy)]
struct StageOffsets {
    input: usize,
    total: Option<usize>,
    input_slack: Option<usize>,
    state: usize,
    state_slack: usize,
}

/// The sparse QP and the maps needed to update it.
#[derive(Debug, Clone)]
pub(crate) struct SparseQp {
    pub p: Csc,
    pub q: Vec<f64>,
    pub a: Csc,
    pub b: Vec<f64>,
    /// Number of equality rows (the zero cone comes first).
    pub equalities: usize,
    /// Number of inequality rows.
    pub inequalities: usize,
    stages: Vec<StageOffsets>,
    /// Per stage, `(i, j, nz)` for every declared entry of `A~_k` (stage 0 has none: it is in `b`).
    a_positions: Vec<Vec<(usize, usize, usize)>>,
    /// Per stage, `(i, j, nz)` for every declared entry of `B~_k`.
    b_positions: Vec<Vec<(usize, usize, usize)>>,
}

impl SparseQp {
    /// Builds the structure for `problem`; model values come from `data`.
    pub(crate) fn new(problem: &ProblemData, data: &StepData) -> Self {
        let (n, m, horizon) = (problem.n, problem.m, problem.horizon);
        let soft_states = problem.state_soft.indices.len();
        let soft_inputs = problem
            .input_soft
            .as_ref()
            .map_or(0, |soft| soft.indices.len());
        let has_total = problem.total_coefficients.is_some();

        let mut stages = Vec::with_capacity(horizon);
        let mut next = 0;
        for _ in 0..horizon {
            let input = next;
            next += m;
            let total = has_total.then(|| {
                let offset = next;
                next += m;
                offset
            });
            let input_slack = problem.input_soft.as_ref().map(|_| {
                let offset = next;
                next += soft_inputs;
                offset
            });
            let state = next;
            next += n;
            let state_slack = next;
            next += soft_states;
            stages.push(StageOffsets {
                input,
                total,
                input_slack,
                state,
                state_slack,
            });
        }
        let variables = next;

        // Cost.
        let mut p = Triplets::default();
        for (k, stage) in stages.iter().enumerate() {
            for j in 0..m {
                for i in 0..=j {
                    let mut value = problem.r[(i, j)] + problem.s[(i, j)];
                    if k + 1 < horizon {
                        value += problem.s[(i, j)];
                    }
                    if value != 0.0 {
                        p.push(stage.input + i, stage.input + j, 2.0 * value);
                    }
                }
            }
            if k + 1 < horizon {
                let next_stage = stages[k + 1];
                for j in 0..m {
                    for i in 0..m {
                        let value = problem.s[(i, j)];
                        if value != 0.0 {
                            p.push(stage.input + i, next_stage.input + j, -2.0 * value);
                        }
                    }
                }
            }
            let weight = problem.stage_state_weight(k + 1);
            for j in 0..n {
                for i in 0..=j {
                    if weight[(i, j)] != 0.0 {
                        p.push(stage.state + i, stage.state + j, 2.0 * weight[(i, j)]);
                    }
                }
            }
            for (slot, weight) in problem.state_soft.quadratic.iter().enumerate() {
                if *weight != 0.0 {
                    p.push(
                        stage.state_slack + slot,
                        stage.state_slack + slot,
                        2.0 * weight,
                    );
                }
            }
            if let (Some(offset), Some(soft)) = (stage.input_slack, &problem.input_soft) {
                for (slot, weight) in soft.quadratic.iter().enumerate() {
                    if *weight != 0.0 {
                        p.push(offset + slot, offset + slot, 2.0 * weight);
                    }
                }
            }
        }
        let (p, _) = p.build(variables, variables);

        // Constraints.
        let mut a = Triplets::default();
        let mut b = Vec::new();
        let mut a_triplets = vec![Vec::new(); horizon];
        let mut b_triplets = vec![Vec::new(); horizon];
        for (k, stage) in stages.iter().enumerate() {
            for i in 0..n {
                a.push(k * n + i, stage.state + i, 1.0);
            }
            if k > 0 {
                let previous = stages[k - 1].state;
                for j in 0..n {
                    for i in 0..n {
                        if problem.a_mask[i + j * n] {
                            let t = a.push(k * n + i, previous + j, 0.0);
                            a_triplets[k].push((i, j, t));
                        }
                    }
                }
            }
            for j in 0..m {
                for i in 0..n {
                    if problem.b_mask[i + j * n] {
                        let t = a.push(k * n + i, stage.input + j, 0.0);
                        b_triplets[k].push((i, j, t));
                    }
                }
            }
        }
        b.resize(n * horizon, 0.0);
        let equalities = n * horizon;
        let mut row = equalities;
        let mut inequality =
            |a: &mut Triplets, b: &mut Vec<f64>, entries: &[(usize, f64)], bound: f64| {
                for &(col, value) in entries {
                    a.push(row, col, value);
                }
                b.push(bound);
                row += 1;
            };
        for stage in &stages {
            // Input box (eq 3.60), hard or soft.
            for i in 0..m {
                let slack = problem.input_soft.as_ref().and_then(|soft| {
                    soft.indices
                        .iter()
                        .position(|&index| index == i)
                        .map(|slot| stage.input_slack.unwrap_or(0) + slot)
                });
                if problem.u_upper[i].is_finite() {
                    let mut entries = vec![(stage.input + i, 1.0)];
                    if let Some(col) = slack {
                        entries.push((col, -1.0));
                    }
                    inequality(&mut a, &mut b, &entries, problem.u_upper[i]);
                }
                if problem.u_lower[i].is_finite() {
                    let mut entries = vec![(stage.input + i, -1.0)];
                    if let Some(col) = slack {
                        entries.push((col, -1.0));
                    }
                    inequality(&mut a, &mut b, &entries, -problem.u_lower[i]);
                }
                if let Some(col) = slack {
                    inequality(&mut a, &mut b, &[(col, -1.0)], 0.0);
                }
            }
            // Total-input limit (eqs 3.63, 3.64, 3.66).
            if let (Some(offset), Some(coefficients)) = (stage.total, &problem.total_coefficients) {
                for (i, coefficient) in coefficients.iter().enumerate() {
                    inequality(
                        &mut a,
                        &mut b,
                        &[(stage.input + i, *coefficient), (offset + i, -1.0)],
                        0.0,
                    );
                    inequality(
                        &mut a,
                        &mut b,
                        &[(stage.input + i, -*coefficient), (offset + i, -1.0)],
                        0.0,
                    );
                }
                let entries: Vec<(usize, f64)> = (0..m).map(|i| (offset + i, 1.0)).collect();
                inequality(&mut a, &mut b, &entries, 1.0);
            }
            // Soft state box (eqs 3.61, 3.62).
            for (slot, &i) in problem.state_soft.indices.iter().enumerate() {
                let slack = stage.state_slack + slot;
                if problem.x_upper[i].is_finite() {
                    inequality(
                        &mut a,
                        &mut b,
                        &[(stage.state + i, 1.0), (slack, -1.0)],
                        problem.x_upper[i],
                    );
                }
                if problem.x_lower[i].is_finite() {
                    inequality(
                        &mut a,
                        &mut b,
                        &[(stage.state + i, -1.0), (slack, -1.0)],
                        -problem.x_lower[i],
                    );
                }
                inequality(&mut a, &mut b, &[(slack, -1.0)], 0.0);
            }
        }
        let rows = row;
        let (a, position) = a.build(rows, variables);
        let a_positions = a_triplets
            .into_iter()
            .map(|list| {
                list.into_iter()
                    .map(|(i, j, t)| (i, j, position[t]))
                    .collect()
            })
            .collect();
        let b_positions = b_triplets
            .into_iter()
            .map(|list| {
                list.into_iter()
                    .map(|(i, j, t)| (i, j, position[t]))
                    .collect()
            })
            .collect();

        let mut qp = Self {
            p,
            q: vec![0.0; variables],
            a,
            b,
            equalities,
            inequalities: rows - equalities,
            stages,
            a_positions,
            b_positions,
        };
        qp.update_model(data);
        qp.update_vectors(problem, data);
        qp
    }

    /// Writes the model entries `-A~_k`, `-B~_k` into `A`.
    pub(crate) fn update_model(&mut self, data: &StepData) {
        for (k, positions) in self.a_positions.iter().enumerate() {
            for &(i, j, nz) in positions {
                self.a.nzval[nz] = -data.a[k][(i, j)];
            }
        }
        for (k, positions) in self.b_positions.iter().enumerate() {
            for &(i, j, nz) in positions {
                self.a.nzval[nz] = -data.b[k][(i, j)];
            }
        }
    }

    /// Writes `q` (references, previous input, slack penalties) and the first `n` entries of `b`
    /// (`A~_0 x~_0`).
    pub(crate) fn update_vectors(&mut self, problem: &ProblemData, data: &StepData) {
        let (n, m) = (problem.n, problem.m);
        for (k, stage) in self.stages.iter().enumerate() {
            for i in 0..m {
                self.q[stage.input + i] = problem.input_linear_term(data, k, i);
            }
            let weight = problem.stage_state_weight(k + 1);
            for i in 0..n {
                let mut value = 0.0;
                for j in 0..n {
                    value -= 2.0 * weight[(i, j)] * data.state_reference[k][j];
                }
                self.q[stage.state + i] = value;
            }
            for (slot, weight) in problem.state_soft.linear.iter().enumerate() {
                self.q[stage.state_slack + slot] = *weight;
            }
            if let (Some(offset), Some(soft)) = (stage.input_slack, &problem.input_soft) {
                for (slot, weight) in soft.linear.iter().enumerate() {
                    self.q[offset + slot] = *weight;
                }
            }
        }
        for i in 0..n {
            let mut value = 0.0;
            for j in 0..n {
                value += data.a[0][(i, j)] * data.initial_state[j];
            }
            self.b[i] = value;
        }
    }

    /// Copies a primal solution `z` into `out`.
    pub(crate) fn extract(&self, problem: &ProblemData, z: &[f64], out: &mut ScaledSolution) {
        for (k, stage) in self.stages.iter().enumerate() {
            for i in 0..problem.m {
                out.inputs[k][i] = z[stage.input + i];
            }
            for i in 0..problem.n {
                out.states[k][i] = z[stage.state + i];
            }
            for slot in 0..problem.state_soft.indices.len() {
                out.state_slack[k][slot] = z[stage.state_slack + slot];
            }
            if let Some(offset) = stage.input_slack {
                for slot in 0..out.input_slack[k].len() {
                    out.input_slack[k][slot] = z[offset + slot];
                }
            }
        }
    }

    /// Number of decision variables.
    pub(crate) fn variables(&self) -> usize {
        self.q.len()
    }
}
