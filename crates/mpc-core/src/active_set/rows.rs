//! The constraint rows of the condensed problem, never stored as matrices: a row is named by
//! its kind, stage and index, and its coefficients are generated when it enters the working
//! set. The total-input limit is written as its `2^m` sign rows per stage (exact, strictly
//! convex, no auxiliaries); the most violated of them is found in `O(m)` from the signs of
//! the inputs. Soft rows (state box, softened input box) carry an implicit elastic slack with
//! penalty `1/2 h e^2 + rho e` (`h = 2 Lambda~`): see `dual.rs`.

use crate::problem::ProblemData;

/// What a row is. `upper` rows read `+signal <= bound`, lower rows `-signal <= -bound`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Row {
    /// `u~_{stage, index}` against its box.
    Input {
        stage: usize,
        index: usize,
        upper: bool,
    },
    /// `sum_i s_i c_i u~_{stage, i} <= 1`; bit `i` of `signs` set means `s_i = -1`.
    Total { stage: usize, signs: u32 },
    /// `x~_{stage, index}` (stage in `1..=N`) against its soft box.
    State {
        stage: usize,
        index: usize,
        upper: bool,
    },
}

impl Row {
    /// The same row one stage earlier (the horizon moved by one interval), `None` for a row
    /// of the first stage.
    pub(crate) fn earlier(self) -> Option<Self> {
        match self {
            Row::Input {
                stage,
                index,
                upper,
            } => stage.checked_sub(1).map(|stage| Row::Input {
                stage,
                index,
                upper,
            }),
            Row::Total { stage, signs } => stage
                .checked_sub(1)
                .map(|stage| Row::Total { stage, signs }),
            Row::State {
                stage,
                index,
                upper,
            } => (stage > 1).then(|| Row::State {
                stage: stage - 1,
                index,
                upper,
            }),
        }
    }
}

/// The static description of the rows: bounds, penalties, and the numbering used for the
/// membership table of the working set.
pub(crate) struct RowCatalogue {
    m: usize,
    n: usize,
    totals: usize,
    stride: usize,
    pub horizon: usize,
    /// Per state, `(rho, h)` of its soft bound, `None` without bounds.
    pub state_penalty: Vec<Option<(f64, f64)>>,
    /// Per input, `(rho, h)` when its box is soft.
    pub input_penalty: Vec<Option<(f64, f64)>>,
    pub u_lower: Vec<f64>,
    pub u_upper: Vec<f64>,
    pub x_lower: Vec<f64>,
    pub x_upper: Vec<f64>,
    pub total_coefficients: Option<Vec<f64>>,
}

impl RowCatalogue {
    pub(crate) fn new(problem: &ProblemData) -> Self {
        let (n, m) = (problem.n, problem.m);
        let totals = if problem.total_coefficients.is_some() {
            1 << m
        } else {
            0
        };
        let mut state_penalty = vec![None; n];
        for (slot, &i) in problem.state_soft.indices.iter().enumerate() {
            state_penalty[i] = Some((
                problem.state_soft.linear[slot],
                2.0 * problem.state_soft.quadratic[slot],
            ));
        }
        let mut input_penalty = vec![None; m];
        if let Some(soft) = &problem.input_soft {
            for (slot, &i) in soft.indices.iter().enumerate() {
                input_penalty[i] = Some((soft.linear[slot], 2.0 * soft.quadratic[slot]));
            }
        }
        Self {
            m,
            n,
            totals,
            stride: 2 * m + totals + 2 * n,
            horizon: problem.horizon,
            state_penalty,
            input_penalty,
            u_lower: problem.u_lower.clone(),
            u_upper: problem.u_upper.clone(),
            x_lower: problem.x_lower.clone(),
            x_upper: problem.x_upper.clone(),
            total_coefficients: problem.total_coefficients.clone(),
        }
    }

    /// Size of the row numbering.
    pub(crate) fn count(&self) -> usize {
        self.stride * self.horizon
    }

    /// The row's number in `0..count()`.
    pub(crate) fn id(&self, row: Row) -> usize {
        match row {
            Row::Input {
                stage,
                index,
                upper,
            } => stage * self.stride + 2 * index + usize::from(!upper),
            Row::Total { stage, signs } => stage * self.stride + 2 * self.m + signs as usize,
            Row::State {
                stage,
                index,
                upper,
            } => {
                (stage - 1) * self.stride
                    + 2 * self.m
                    + self.totals
                    + 2 * index
                    + usize::from(!upper)
            }
        }
    }

    /// `(rho, h)` of a soft row, `None` for a hard one.
    pub(crate) fn penalty(&self, row: Row) -> Option<(f64, f64)> {
        match row {
            Row::Input { index, .. } => self.input_penalty[index],
            Row::Total { .. } => None,
            Row::State { index, .. } => self.state_penalty[index],
        }
    }

    /// The row's coefficients `g` in `U` (length `N m`).
    pub(crate) fn coefficients(
        &self,
        row: Row,
        condensed: &super::condense::Condensed,
        out: &mut [f64],
    ) {
        let m = self.m;
        match row {
            Row::Input {
                stage,
                index,
                upper,
            } => {
                out.fill(0.0);
                out[stage * m + index] = if upper { 1.0 } else { -1.0 };
            }
            Row::Total { stage, signs } => {
                out.fill(0.0);
                let coefficients = self.total_coefficients.as_deref().unwrap_or(&[]);
                for (i, coefficient) in coefficients.iter().enumerate() {
                    let sign = if signs & (1 << i) != 0 { -1.0 } else { 1.0 };
                    out[stage * m + i] = sign * coefficient;
                }
            }
            Row::State {
                stage,
                index,
                upper,
            } => condensed.state_row(stage, index, if upper { 1.0 } else { -1.0 }, out),
        }
    }

    /// The row's right-hand side `b` this step (state rows move with `c_k`).
    pub(crate) fn bound(&self, row: Row, condensed: &super::condense::Condensed) -> f64 {
        match row {
            Row::Input { index, upper, .. } => {
                if upper {
                    self.u_upper[index]
                } else {
                    -self.u_lower[index]
                }
            }
            Row::Total { .. } => 1.0,
            Row::State {
                stage,
                index,
                upper,
            } => {
                let offset = condensed.offset(stage, index);
                if upper {
                    self.x_upper[index] - offset
                } else {
                    offset - self.x_lower[index]
                }
            }
        }
    }

    /// The most violated row at `(u, states)` that `skip` does not exclude: `(row, g'U - b)`
    /// with the largest positive violation, or `None`.
    pub(crate) fn most_violated(
        &self,
        u: &[f64],
        states: &[nalgebra::DVector<f64>],
        skip: impl Fn(Row) -> bool,
    ) -> Option<(Row, f64)> {
        let (m, n) = (self.m, self.n);
        let mut best: Option<(Row, f64)> = None;
        let mut consider = |row: Row, violation: f64| {
            if violation > best.map_or(0.0, |(_, worst)| worst) && !skip(row) {
                best = Some((row, violation));
            }
        };
        for stage in 0..self.horizon {
            let inputs = &u[stage * m..(stage + 1) * m];
            for (index, &value) in inputs.iter().enumerate() {
                consider(
                    Row::Input {
                        stage,
                        index,
                        upper: true,
                    },
                    value - self.u_upper[index],
                );
                consider(
                    Row::Input {
                        stage,
                        index,
                        upper: false,
                    },
                    self.u_lower[index] - value,
                );
            }
            if let Some(coefficients) = &self.total_coefficients {
                let mut signs = 0u32;
                let mut total = -1.0;
                for (i, (&value, coefficient)) in inputs.iter().zip(coefficients).enumerate() {
                    if value < 0.0 {
                        signs |= 1 << i;
                    }
                    total += coefficient * value.abs();
                }
                consider(Row::Total { stage, signs }, total);
            }
            let state = &states[stage];
            for index in 0..n {
                if self.state_penalty[index].is_none() {
                    continue;
                }
                consider(
                    Row::State {
                        stage: stage + 1,
                        index,
                        upper: true,
                    },
                    state[index] - self.x_upper[index],
                );
                consider(
                    Row::State {
                        stage: stage + 1,
                        index,
                        upper: false,
                    },
                    self.x_lower[index] - state[index],
                );
            }
        }
        best
    }
}
