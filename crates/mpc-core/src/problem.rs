//! The validated, internally scaled problem that every backend solves.
//!
//! Scaling: `x = D_x x~`, `u = D_u u~` with diagonal `D_x`, `D_u` (the configured or automatic
//! scales), and the cost is divided by `cost_scale`, the largest diagonal entry of the scaled
//! stage weights, so that the scaled QP has weights and variables of order one. In scaled
//! variables the problem of [`MpcConfig`] reads
//!
//! ```text
//! min  sum_{k=1}^{N} (x~_k - r~_k)' Q~_k (x~_k - r~_k)
//!    + sum_{k=0}^{N-1} (u~_k - v~_k)' R~ (u~_k - v~_k) + (u~_k - u~_{k-1})' S~ (u~_k - u~_{k-1})
//!    + sum slack_quadratic * eps^2 + slack_linear * eps
//! s.t. x~_{k+1} = A~_k x~_k + B~_k u~_k,   A~ = D_x^-1 A D_x,  B~ = D_x^-1 B D_u
//!      x_lower~ - eps <= x~_k <= x_upper~ + eps,  eps >= 0        (soft, eq 3.61)
//!      u_lower~ <= u~_k <= u_upper~                               (hard, or soft as eq 3.60)
//!      phi~_{k,i} >= +-(D_u,i / c) u~_{k,i},  sum_i phi~_{k,i} <= 1   (eqs 3.63-3.66, phi~ = phi / c)
//! ```
//!
//! with `Q~_k = D_x Q D_x / cost_scale` for `k < N` and `D_x P_f D_x / cost_scale` for `k = N`.

use nalgebra::{DMatrix, DVector};

use crate::Error;
use crate::config::{MpcConfig, SlackPenalty, check_len};

/// Automatic exact-penalty (linear) slack weight in the normalised problem.
const AUTO_SLACK_LINEAR: f64 = 1e3;
/// Automatic quadratic slack weight in the normalised problem.
const AUTO_SLACK_QUADRATIC: f64 = 1.0;

/// Soft bounds of one group of variables (states or inputs) in scaled units.
#[derive(Debug, Clone)]
pub(crate) struct SoftBounds {
    /// Indices (into the state or input vector) that carry a slack: those with a finite bound.
    pub indices: Vec<usize>,
    /// Quadratic slack weight per entry of `indices`, normalised and scaled.
    pub quadratic: Vec<f64>,
    /// Linear slack weight per entry of `indices`, normalised and scaled.
    pub linear: Vec<f64>,
}

/// The problem in scaled, normalised form (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct ProblemData {
    pub n: usize,
    pub m: usize,
    pub horizon: usize,
    /// `D_x`.
    pub state_scale: Vec<f64>,
    /// `D_u`.
    pub input_scale: Vec<f64>,
    /// The divisor of the cost.
    pub cost_scale: f64,
    /// `Q~` (stages 1..N-1).
    pub q: DMatrix<f64>,
    /// `P_f~` (stage N).
    pub pf: DMatrix<f64>,
    /// `R~`.
    pub r: DMatrix<f64>,
    /// `S~`.
    pub s: DMatrix<f64>,
    /// Scaled state bounds (infinite where there is none).
    pub x_lower: Vec<f64>,
    /// Scaled state bounds.
    pub x_upper: Vec<f64>,
    /// Scaled input bounds.
    pub u_lower: Vec<f64>,
    /// Scaled input bounds.
    pub u_upper: Vec<f64>,
    /// The states with a finite bound, all softened.
    pub state_soft: SoftBounds,
    /// The inputs with a finite bound when they are softened; `None` when the input box is hard.
    pub input_soft: Option<SoftBounds>,
    /// `D_u,i / c` per input when a total-input limit `c` is set.
    pub total_coefficients: Option<Vec<f64>>,
    /// The limit `c` in user units.
    pub total_input_limit: Option<f64>,
    /// Declared sparsity masks of `A` and `B` (column-major).
    pub a_mask: Vec<bool>,
    /// Declared sparsity mask of `B`.
    pub b_mask: Vec<bool>,
    /// User-unit bounds, for the projection of returned inputs.
    pub user_input_lower: Vec<f64>,
    /// User-unit bounds.
    pub user_input_upper: Vec<f64>,
}

fn check_symmetric_psd(
    field: &'static str,
    matrix: &DMatrix<f64>,
    definite: bool,
) -> Result<(), Error> {
    let magnitude = matrix.amax().max(f64::MIN_POSITIVE);
    let asymmetry = (matrix - matrix.transpose()).amax();
    if asymmetry > 1e-9 * magnitude {
        return Err(Error::NotPositive {
            field,
            kind: if definite { "definite" } else { "semidefinite" },
            min_eigenvalue: f64::NAN,
        });
    }
    let symmetric = (matrix + matrix.transpose()) * 0.5;
    let eigenvalues = symmetric.symmetric_eigenvalues();
    let smallest = eigenvalues.min();
    let threshold = if definite {
        1e-12 * magnitude
    } else {
        -1e-10 * magnitude
    };
    if smallest < threshold || (definite && smallest <= 0.0) {
        return Err(Error::NotPositive {
            field,
            kind: if definite { "definite" } else { "semidefinite" },
            min_eigenvalue: smallest,
        });
    }
    Ok(())
}

fn automatic_scale(limits: Option<&crate::Limits>, i: usize) -> f64 {
    let Some(limits) = limits else { return 1.0 };
    let mut scale: f64 = 0.0;
    if limits.has_lower(i) {
        scale = scale.max(limits.lower[i].abs());
    }
    if limits.has_upper(i) {
        scale = scale.max(limits.upper[i].abs());
    }
    if scale > 0.0 { scale } else { 1.0 }
}

fn scales(
    field: &'static str,
    given: Option<&Vec<f64>>,
    limits: Option<&crate::Limits>,
    dimension: usize,
) -> Result<Vec<f64>, Error> {
    match given {
        Some(values) => {
            check_len(field, values, dimension)?;
            for (index, value) in values.iter().enumerate() {
                if !(value.is_finite() && *value > 0.0) {
                    return Err(Error::InvalidValue {
                        field,
                        index,
                        value: *value,
                        reason: "a scale must be finite and > 0",
                    });
                }
            }
            Ok(values.clone())
        }
        None => Ok((0..dimension).map(|i| automatic_scale(limits, i)).collect()),
    }
}

fn scaled_weight(weight: &DMatrix<f64>, scale: &[f64], cost_scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(weight.nrows(), weight.ncols(), |i, j| {
        weight[(i, j)] * scale[i] * scale[j] / cost_scale
    })
}

/// Bounds in scaled units (`inf` where absent) and the indices that have any finite bound.
fn scaled_bounds(
    limits: Option<&crate::Limits>,
    scale: &[f64],
) -> (Vec<f64>, Vec<f64>, Vec<usize>) {
    let dimension = scale.len();
    let mut lower = vec![f64::NEG_INFINITY; dimension];
    let mut upper = vec![f64::INFINITY; dimension];
    let mut bounded = Vec::new();
    if let Some(limits) = limits {
        for i in 0..dimension {
            if limits.has_lower(i) {
                lower[i] = limits.lower[i] / scale[i];
            }
            if limits.has_upper(i) {
                upper[i] = limits.upper[i] / scale[i];
            }
            if limits.has_lower(i) || limits.has_upper(i) {
                bounded.push(i);
            }
        }
    }
    (lower, upper, bounded)
}

fn soft_bounds(
    penalty: &SlackPenalty,
    quadratic_field: &'static str,
    linear_field: &'static str,
    indices: Vec<usize>,
    scale: &[f64],
    cost_scale: f64,
) -> Result<SoftBounds, Error> {
    let dimension = scale.len();
    let quadratic_user = match &penalty.quadratic {
        Some(weight) => Some(weight.to_diagonal(quadratic_field, dimension)?),
        None => None,
    };
    let linear_user = match &penalty.linear {
        Some(weight) => Some(weight.to_diagonal(linear_field, dimension)?),
        None => None,
    };
    let quadratic = indices
        .iter()
        .map(|&i| match &quadratic_user {
            Some(values) => values[i] * scale[i] * scale[i] / cost_scale,
            None => AUTO_SLACK_QUADRATIC,
        })
        .collect();
    let linear = indices
        .iter()
        .map(|&i| match &linear_user {
            Some(values) => values[i] * scale[i] / cost_scale,
            None => AUTO_SLACK_LINEAR,
        })
        .collect();
    Ok(SoftBounds {
        indices,
        quadratic,
        linear,
    })
}

/// The sizes alone: at least one state, one input and one stage, at most 100000 stages (what
/// [`crate::Mpc::new`] checks before its memory estimate).
pub(crate) fn check_sizes(config: &MpcConfig) -> Result<(), Error> {
    let (n, m, horizon) = (
        config.state_dimension,
        config.input_dimension,
        config.horizon,
    );
    if n == 0 {
        return Err(Error::InvalidValue {
            field: "state_dimension",
            index: 0,
            value: 0.0,
            reason: "must be at least 1",
        });
    }
    if m == 0 {
        return Err(Error::InvalidValue {
            field: "input_dimension",
            index: 0,
            value: 0.0,
            reason: "must be at least 1",
        });
    }
    if horizon == 0 || horizon > 100_000 {
        return Err(Error::InvalidValue {
            field: "horizon",
            index: 0,
            value: horizon as f64,
            reason: "must be in 1..=100000",
        });
    }
    Ok(())
}

impl ProblemData {
    /// Validates `config` and builds the scaled problem.
    pub(crate) fn from_config(config: &MpcConfig) -> Result<Self, Error> {
        let n = config.state_dimension;
        let m = config.input_dimension;
        let horizon = config.horizon;
        check_sizes(config)?;
        let user_q = config.state_weight.to_matrix("state_weight", n)?;
        check_symmetric_psd("state_weight", &user_q, false)?;
        let user_pf = match &config.terminal_weight {
            Some(weight) => {
                let matrix = weight.to_matrix("terminal_weight", n)?;
                check_symmetric_psd("terminal_weight", &matrix, false)?;
                matrix
            }
            None => user_q.clone(),
        };
        let user_r = config.input_weight.to_matrix("input_weight", m)?;
        check_symmetric_psd("input_weight", &user_r, false)?;
        let user_s = config.input_rate_weight.to_matrix("input_rate_weight", m)?;
        check_symmetric_psd("input_rate_weight", &user_s, false)?;
        check_symmetric_psd(
            "input_weight + input_rate_weight",
            &(&user_r + &user_s),
            true,
        )?;

        if let Some(limits) = &config.state_limits {
            limits.validate("state_limits", n)?;
        }
        if let Some(limits) = &config.input_limits {
            limits.validate("input_limits", m)?;
        }
        let state_scale = scales(
            "state_scale",
            config.state_scale.as_ref(),
            config.state_limits.as_ref(),
            n,
        )?;
        let input_scale = scales(
            "input_scale",
            config.input_scale.as_ref(),
            config.input_limits.as_ref(),
            m,
        )?;

        let mut cost_scale: f64 = 0.0;
        for i in 0..n {
            let s2 = state_scale[i] * state_scale[i];
            cost_scale = cost_scale
                .max(user_q[(i, i)] * s2)
                .max(user_pf[(i, i)] * s2);
        }
        for i in 0..m {
            cost_scale =
                cost_scale.max((user_r[(i, i)] + user_s[(i, i)]) * input_scale[i] * input_scale[i]);
        }
        if !(cost_scale.is_finite() && cost_scale > 0.0) {
            cost_scale = 1.0;
        }

        let (x_lower, x_upper, state_bounded) =
            scaled_bounds(config.state_limits.as_ref(), &state_scale);
        let (u_lower, u_upper, input_bounded) =
            scaled_bounds(config.input_limits.as_ref(), &input_scale);
        let state_soft = soft_bounds(
            &config.state_slack,
            "state_slack.quadratic",
            "state_slack.linear",
            state_bounded,
            &state_scale,
            cost_scale,
        )?;
        let input_soft = match &config.input_slack {
            Some(penalty) => Some(soft_bounds(
                penalty,
                "input_slack.quadratic",
                "input_slack.linear",
                input_bounded,
                &input_scale,
                cost_scale,
            )?),
            None => None,
        };

        let user_input_lower: Vec<f64> = (0..m)
            .map(|i| match &config.input_limits {
                Some(limits) if limits.has_lower(i) => limits.lower[i],
                _ => f64::NEG_INFINITY,
            })
            .collect();
        let user_input_upper: Vec<f64> = (0..m)
            .map(|i| match &config.input_limits {
                Some(limits) if limits.has_upper(i) => limits.upper[i],
                _ => f64::INFINITY,
            })
            .collect();

        let total_coefficients = match config.total_input_limit {
            Some(limit) => {
                if !(limit.is_finite() && limit > 0.0) {
                    return Err(Error::InvalidValue {
                        field: "total_input_limit",
                        index: 0,
                        value: limit,
                        reason: "must be finite and > 0",
                    });
                }
                let minimum_total: f64 = (0..m)
                    .map(|i| 0.0f64.clamp(user_input_lower[i], user_input_upper[i]).abs())
                    .sum();
                if minimum_total > limit {
                    return Err(Error::NoAdmissibleInput {
                        minimum_total,
                        total_input_limit: limit,
                    });
                }
                Some(input_scale.iter().map(|scale| scale / limit).collect())
            }
            None => None,
        };

        let (a_mask, b_mask) = match &config.model_pattern {
            Some(pattern) => pattern.masks(n, m)?,
            None => (vec![true; n * n], vec![true; n * m]),
        };

        Ok(Self {
            n,
            m,
            horizon,
            q: scaled_weight(&user_q, &state_scale, cost_scale),
            pf: scaled_weight(&user_pf, &state_scale, cost_scale),
            r: scaled_weight(&user_r, &input_scale, cost_scale),
            s: scaled_weight(&user_s, &input_scale, cost_scale),
            state_scale,
            input_scale,
            cost_scale,
            x_lower,
            x_upper,
            u_lower,
            u_upper,
            state_soft,
            input_soft,
            total_coefficients,
            total_input_limit: config.total_input_limit,
            a_mask,
            b_mask,
            user_input_lower,
            user_input_upper,
        })
    }

    /// The linear cost term of input `i` of stage `k` (`0..N`): `-2 (R~ v~_k)_i` from the input
    /// reference and, at stage 0, `-2 (S~ u~_{-1})_i` from the rate penalty against the previous
    /// input. The sparse QP and the condensed QP of the active-set backend both take it from here.
    pub(crate) fn input_linear_term(&self, data: &StepData, k: usize, i: usize) -> f64 {
        let mut value = 0.0;
        for j in 0..self.m {
            value -= 2.0 * self.r[(i, j)] * data.input_reference[k][j];
            if k == 0 {
                value -= 2.0 * self.s[(i, j)] * data.previous_input[j];
            }
        }
        value
    }

    /// `Q~_k` for stage `k` in `1..=N`.
    pub(crate) fn stage_state_weight(&self, stage: usize) -> &DMatrix<f64> {
        if stage == self.horizon {
            &self.pf
        } else {
            &self.q
        }
    }
}

/// The data that changes from step to step, in scaled units. Pre-allocated once.
#[derive(Debug, Clone)]
pub(crate) struct StepData {
    /// `A~_k`, `k = 0..N-1`.
    pub a: Vec<DMatrix<f64>>,
    /// `B~_k`, `k = 0..N-1`.
    pub b: Vec<DMatrix<f64>>,
    /// `r~_k` for `k = 1..N`, stored at index `k - 1`.
    pub state_reference: Vec<DVector<f64>>,
    /// `v~_k` for `k = 0..N-1`.
    pub input_reference: Vec<DVector<f64>>,
    /// `x~_0`.
    pub initial_state: DVector<f64>,
    /// `u~_{-1}`.
    pub previous_input: DVector<f64>,
    /// Set when any model changed since the last solve (backends that copy the model into their
    /// own matrices refresh them then).
    pub model_changed: bool,
}

impl StepData {
    pub(crate) fn new(problem: &ProblemData) -> Self {
        let (n, m, horizon) = (problem.n, problem.m, problem.horizon);
        Self {
            a: vec![DMatrix::zeros(n, n); horizon],
            b: vec![DMatrix::zeros(n, m); horizon],
            state_reference: vec![DVector::zeros(n); horizon],
            input_reference: vec![DVector::zeros(m); horizon],
            initial_state: DVector::zeros(n),
            previous_input: DVector::zeros(m),
            model_changed: true,
        }
    }
}

/// A backend's answer in scaled units, pre-allocated once.
#[derive(Debug, Clone)]
pub(crate) struct ScaledSolution {
    /// `u~_k`, `k = 0..N-1`.
    pub inputs: Vec<DVector<f64>>,
    /// `x~_k`, `k = 1..N` at index `k - 1`.
    pub states: Vec<DVector<f64>>,
    /// State slacks per stage `1..N` (index `k - 1`), one per entry of `state_soft.indices`.
    pub state_slack: Vec<DVector<f64>>,
    /// Input slacks per stage `0..N-1`, one per entry of `input_soft.indices` (empty if hard).
    pub input_slack: Vec<DVector<f64>>,
}

impl ScaledSolution {
    pub(crate) fn new(problem: &ProblemData) -> Self {
        let soft_inputs = problem
            .input_soft
            .as_ref()
            .map_or(0, |soft| soft.indices.len());
        Self {
            inputs: vec![DVector::zeros(problem.m); problem.horizon],
            states: vec![DVector::zeros(problem.n); problem.horizon],
            state_slack: vec![DVector::zeros(problem.state_soft.indices.len()); problem.horizon],
            input_slack: vec![DVector::zeros(soft_inputs); problem.horizon],
        }
    }
}

impl MpcConfig {
    /// Checks every field; returns the first problem found, naming the field and the value.
    /// (It builds the scaled problem data once, so these are exactly the checks
    /// [`crate::Mpc::new`] runs.)
    ///
    /// # Errors
    /// Any configuration variant of [`Error`].
    pub fn validate(&self) -> Result<(), Error> {
        ProblemData::from_config(self).map(|_| ())
    }
}
