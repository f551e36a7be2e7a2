//! What the controller optimises ([`MpcConfig`]) and how it solves ([`SolverSettings`]).
//!
//! Both are plain structs with public fields and documented defaults, in the style of Clarabel's
//! `DefaultSettings`: build them with struct-update syntax,
//! `SolverSettings { time_limit: Some(1e-3), ..SolverSettings::default() }`, or load them from a
//! file with serde (feature `serde`; unknown fields are rejected) and call
//! [`MpcConfig::validate`] / [`SolverSettings::validate`] right after loading. [`Mpc::new`]
//! validates both again.
//!
//! Units: every weight, limit and scale is in the units of your model's states and inputs (the
//! thesis uses SI: metres and m^3/s). The library scales the problem internally, so SI-sized
//! flows of 1e-4 m^3/s next to weights of 1e6 do not hurt the solver; results come back in
//! your units.
//!
//! [`Mpc::new`]: crate::Mpc::new

use nalgebra::DMatrix;

use crate::Error;

/// Any bound with an absolute value at or above this is treated as infinite (no bound).
///
/// Formats like JSON cannot write `inf`; write `1e20` (or larger) instead. RON accepts `inf`.
pub const INFINITE_BOUND: f64 = 1e20;

/// A weight matrix: a multiple of the identity, a diagonal, or a full symmetric matrix.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub enum Weight {
    /// `value * I`.
    Scalar(f64),
    /// `diag(values)`.
    Diagonal(Vec<f64>),
    /// A full symmetric matrix, given row by row.
    Matrix(Vec<Vec<f64>>),
}

impl Weight {
    /// The weight as a `dimension x dimension` matrix, checked for size and finiteness (not yet
    /// for definiteness: see [`MpcConfig::validate`]).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] or [`Error::NonFinite`], naming `field`.
    pub fn to_matrix(&self, field: &'static str, dimension: usize) -> Result<DMatrix<f64>, Error> {
        let matrix = match self {
            Weight::Scalar(value) => DMatrix::from_diagonal_element(dimension, dimension, *value),
            Weight::Diagonal(values) => {
                check_len(field, values, dimension)?;
                DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(values))
            }
            Weight::Matrix(rows) => {
                if rows.len() != dimension {
                    return Err(Error::DimensionMismatch {
                        field,
                        expected: dimension,
                        actual: rows.len(),
                    });
                }
                let mut matrix = DMatrix::zeros(dimension, dimension);
                for (i, row) in rows.iter().enumerate() {
                    if row.len() != dimension {
                        return Err(Error::DimensionMismatch {
                            field,
                            expected: dimension,
                            actual: row.len(),
                        });
                    }
                    for (j, value) in row.iter().enumerate() {
                        matrix[(i, j)] = *value;
                    }
                }
                matrix
            }
        };
        for (index, value) in matrix.transpose().iter().enumerate() {
            if !value.is_finite() {
                return Err(Error::NonFinite {
                    field,
                    index,
                    value: *value,
                });
            }
        }
        Ok(matrix)
    }

    /// The diagonal of a `Scalar` or `Diagonal` weight, checked for size, finiteness and
    /// non-negativity.
    ///
    /// # Errors
    /// [`Error::InvalidValue`] for a `Matrix` weight or a negative entry; size and finiteness
    /// errors as [`Weight::to_matrix`].
    pub fn to_diagonal(&self, field: &'static str, dimension: usize) -> Result<Vec<f64>, Error> {
        let values = match self {
            Weight::Scalar(value) => vec![*value; dimension],
            Weight::Diagonal(values) => {
                check_len(field, values, dimension)?;
                values.clone()
            }
            Weight::Matrix(_) => {
                return Err(Error::InvalidValue {
                    field,
                    index: 0,
                    value: f64::NAN,
                    reason: "must be a Scalar or Diagonal weight",
                });
            }
        };
        for (index, value) in values.iter().enumerate() {
            check_finite(field, index, *value)?;
            if *value < 0.0 {
                return Err(Error::InvalidValue {
                    field,
                    index,
                    value: *value,
                    reason: "must be >= 0",
                });
            }
        }
        Ok(values)
    }
}

/// Lower and upper bounds on a vector (states or inputs), in the variables' units.
///
/// An entry at or beyond [`INFINITE_BOUND`] in absolute value (including `inf`) means "no
/// bound" on that side.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Limits {
    /// Lower bounds, one per variable.
    pub lower: Vec<f64>,
    /// Upper bounds, one per variable.
    pub upper: Vec<f64>,
}

impl Limits {
    /// Bounds `lower <= v <= upper`.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Self {
        Self { lower, upper }
    }

    /// Symmetric bounds `-magnitude <= v <= magnitude`.
    pub fn symmetric(magnitude: &[f64]) -> Self {
        Self {
            lower: magnitude.iter().map(|value| -value).collect(),
            upper: magnitude.to_vec(),
        }
    }

    /// Whether lower bound `i` is finite (a real bound).
    pub fn has_lower(&self, i: usize) -> bool {
        self.lower[i] > -INFINITE_BOUND
    }

    /// Whether upper bound `i` is finite (a real bound).
    pub fn has_upper(&self, i: usize) -> bool {
        self.upper[i] < INFINITE_BOUND
    }

    pub(crate) fn validate(&self, field: &'static str, dimension: usize) -> Result<(), Error> {
        check_len(field, &self.lower, dimension)?;
        check_len(field, &self.upper, dimension)?;
        for i in 0..dimension {
            let (lower, upper) = (self.lower[i], self.upper[i]);
            if lower.is_nan() || upper.is_nan() {
                return Err(Error::NonFinite {
                    field,
                    index: i,
                    value: f64::NAN,
                });
            }
            if lower > upper {
                return Err(Error::InvertedBounds {
                    field,
                    index: i,
                    lower,
                    upper,
                });
            }
            if lower >= INFINITE_BOUND || upper <= -INFINITE_BOUND {
                return Err(Error::InvalidValue {
                    field,
                    index: i,
                    value: if lower >= INFINITE_BOUND {
                        lower
                    } else {
                        upper
                    },
                    reason: "a lower bound of +inf or an upper bound of -inf admits nothing",
                });
            }
        }
        Ok(())
    }
}

/// Penalty on the slack variables that soften a box constraint (thesis eqs 3.60-3.62, 3.71-3.73).
///
/// A softened bound `lower - eps <= v <= upper + eps`, `eps >= 0`, adds
/// `quadratic * eps^2 + linear * eps` to the cost for each constrained variable and stage. The
/// thesis uses only the quadratic term (`Lambda`); a quadratic penalty alone lets the solver use
/// a little slack whenever a bound is active, so this crate adds the linear term of an exact
/// penalty: while the problem is feasible without slack and `linear` exceeds the bound's
/// Lagrange multiplier, the slack is exactly zero and the soft problem has the hard problem's
/// solution. Both terms are per unit of violation in the variable's own units.
///
/// The automatic values refer to the internally normalised problem (every variable divided by
/// its scale, the cost by `c`, the largest diagonal entry of the scaled stage weights
/// `D Q D`, `D P_f D`, `D (R + S) D`): per unit of scaled violation, the quadratic weight is 1
/// (a violation costs as much as the most expensive tracking error of the same scaled size) and
/// the linear weight is 1000 (far above the multipliers of a tracking problem, whose scaled
/// gradients are of order one).
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct SlackPenalty {
    /// `Lambda`: cost per (unit of violation)^2, a `Scalar` or a `Diagonal` over the variables.
    /// The thesis uses `Scalar(1e5)` in SI units (section 4.2). Default: `None`, automatic:
    /// `c / scale_i^2`.
    pub quadratic: Option<Weight>,
    /// Exact-penalty weight: cost per unit of violation, a `Scalar` or a `Diagonal`. Default:
    /// `None`, automatic: `1000 c / scale_i`.
    pub linear: Option<Weight>,
}

/// Declared sparsity of the discrete model matrices `A` (`n x n`) and `B` (`n x m`).
///
/// The QP's structure is built once; later model updates may change values but not the
/// pattern. Entries outside the pattern must be zero in every update (an update that breaks this
/// is rejected with [`Error::OutsidePattern`]). The default is dense, which always works; a
/// sparse pattern (like the block-diagonal model of independent hydraulic cylinders) makes the
/// Clarabel and OSQP backends faster. The Riccati backend ignores sparsity.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ModelPattern {
    /// `(row, column)` of each entry of `A` that may be non-zero.
    pub a_entries: Vec<(usize, usize)>,
    /// `(row, column)` of each entry of `B` that may be non-zero.
    pub b_entries: Vec<(usize, usize)>,
}

impl ModelPattern {
    /// Every entry may be non-zero.
    pub fn dense(state_dimension: usize, input_dimension: usize) -> Self {
        let all = |rows: usize, cols: usize| {
            (0..rows)
                .flat_map(|i| (0..cols).map(move |j| (i, j)))
                .collect::<Vec<_>>()
        };
        Self {
            a_entries: all(state_dimension, state_dimension),
            b_entries: all(state_dimension, input_dimension),
        }
    }

    /// The union of the non-zero entries of example models (for instance the models of every
    /// operating point a scheduled system visits).
    pub fn from_models<'a>(
        models: impl IntoIterator<Item = (&'a DMatrix<f64>, &'a DMatrix<f64>)>,
    ) -> Self {
        let mut a_entries = Vec::new();
        let mut b_entries = Vec::new();
        for (a, b) in models {
            for j in 0..a.ncols() {
                for i in 0..a.nrows() {
                    if a[(i, j)] != 0.0 && !a_entries.contains(&(i, j)) {
                        a_entries.push((i, j));
                    }
                }
            }
            for j in 0..b.ncols() {
                for i in 0..b.nrows() {
                    if b[(i, j)] != 0.0 && !b_entries.contains(&(i, j)) {
                        b_entries.push((i, j));
                    }
                }
            }
        }
        Self {
            a_entries,
            b_entries,
        }
    }

    /// Boolean masks (column-major, `a` then `b`), checked against the dimensions.
    pub(crate) fn masks(&self, n: usize, m: usize) -> Result<(Vec<bool>, Vec<bool>), Error> {
        let mut a = vec![false; n * n];
        let mut b = vec![false; n * m];
        for &(i, j) in &self.a_entries {
            if i >= n || j >= n {
                return Err(Error::InvalidValue {
                    field: "model_pattern.a_entries",
                    index: i.max(j),
                    value: i.max(j) as f64,
                    reason: "index is outside the state dimension",
                });
            }
            a[i + j * n] = true;
        }
        for &(i, j) in &self.b_entries {
            if i >= n || j >= m {
                return Err(Error::InvalidValue {
                    field: "model_pattern.b_entries",
                    index: i.max(j),
                    value: if i >= n { i as f64 } else { j as f64 },
                    reason: "index is outside the state or input dimension",
                });
            }
            b[i + j * n] = true;
        }
        Ok((a, b))
    }
}

/// The optimal control problem (thesis eqs 3.57-3.77): dimensions, horizon, weights, limits.
///
/// Over the horizon `k = 0..N-1` the controller minimises
///
/// ```text
///   sum_{k=1}^{N-1} (x_k - r_k)' Q (x_k - r_k) + (x_N - r_N)' P_f (x_N - r_N)
/// + sum_{k=0}^{N-1} (u_k - v_k)' R (u_k - v_k) + (u_k - u_{k-1})' S (u_k - u_{k-1})
/// + slack penalties
/// ```
///
/// subject to `x_{k+1} = A_k x_k + B_k u_k`, `x_0` measured, `u_{-1}` the last applied input,
/// the (softened) state box, the input box and `sum_i |u_{k,i}| <= total_input_limit`. `r_k` is
/// the state reference, `v_k` the input reference (zero unless set).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct MpcConfig {
    /// `n`, the number of states. No default (required).
    pub state_dimension: usize,
    /// `m`, the number of inputs. No default (required).
    pub input_dimension: usize,
    /// `N`, the prediction horizon in steps. Default: 10 (thesis section 4.2).
    #[cfg_attr(feature = "serde", serde(default = "default_horizon"))]
    pub horizon: usize,
    /// `Q`, the state tracking weight for stages `1..N-1` (symmetric positive semidefinite).
    /// Default: `Scalar(1.0)`.
    #[cfg_attr(feature = "serde", serde(default = "unit_weight"))]
    pub state_weight: Weight,
    /// `P_f`, the terminal weight on stage `N`. Default: `None`, meaning `P_f = Q` (as the
    /// thesis).
    #[cfg_attr(feature = "serde", serde(default))]
    pub terminal_weight: Option<Weight>,
    /// `R`, the input weight (symmetric positive semidefinite; `R + S` must be positive
    /// definite). Default: `Scalar(1.0)`.
    #[cfg_attr(feature = "serde", serde(default = "unit_weight"))]
    pub input_weight: Weight,
    /// `S`, the move-suppression weight on `u_k - u_{k-1}` (eqs 3.68-3.70; symmetric positive
    /// semidefinite). Default: `Scalar(0.0)` (no move suppression).
    #[cfg_attr(feature = "serde", serde(default = "zero_weight"))]
    pub input_rate_weight: Weight,
    /// Box on the predicted states `x_1..x_N`, softened by slacks (eq 3.61). Default: `None`
    /// (unbounded).
    #[cfg_attr(feature = "serde", serde(default))]
    pub state_limits: Option<Limits>,
    /// Box on the inputs `u_0..u_{N-1}` (eq 3.60); hard unless `input_slack` is set. The
    /// returned input always satisfies it. Default: `None` (unbounded).
    #[cfg_attr(feature = "serde", serde(default))]
    pub input_limits: Option<Limits>,
    /// `Q_p,max`: the limit on `sum_i |u_{k,i}|` at every stage (eqs 3.63-3.66), always hard.
    /// Default: `None` (no limit).
    #[cfg_attr(feature = "serde", serde(default))]
    pub total_input_limit: Option<f64>,
    /// Penalty on the slacks of the state box. Default: [`SlackPenalty::default`].
    #[cfg_attr(feature = "serde", serde(default))]
    pub state_slack: SlackPenalty,
    /// Penalty on slacks of the input box. Default: `None`, the input box is hard.
    ///
    /// With `Some`, the input box is softened as in the thesis (eq 3.60); the first input is
    /// still projected onto the hard box before it is returned, since a valve cannot deliver
    /// more than its limit. Hard limits lose nothing here: the input box and the total limit are
    /// checked to be jointly feasible when the controller is built and the state box is soft,
    /// so the QP is always feasible.
    #[cfg_attr(feature = "serde", serde(default))]
    pub input_slack: Option<SlackPenalty>,
    /// Typical magnitude of each state, used to scale the problem internally. Default: `None`,
    /// automatic: `max(|lower|, |upper|)` over the finite bounds of the state, else 1.
    #[cfg_attr(feature = "serde", serde(default))]
    pub state_scale: Option<Vec<f64>>,
    /// Typical magnitude of each input. Default: `None`, automatic as `state_scale`.
    #[cfg_attr(feature = "serde", serde(default))]
    pub input_scale: Option<Vec<f64>>,
    /// Declared sparsity of `A` and `B`. Default: `None`, dense.
    #[cfg_attr(feature = "serde", serde(default))]
    pub model_pattern: Option<ModelPattern>,
}

#[cfg(feature = "serde")]
fn default_horizon() -> usize {
    10
}
#[cfg(feature = "serde")]
fn unit_weight() -> Weight {
    Weight::Scalar(1.0)
}
#[cfg(feature = "serde")]
fn zero_weight() -> Weight {
    Weight::Scalar(0.0)
}

impl MpcConfig {
    /// A configuration with every optional field at its default: horizon 10, `Q = R = I`,
    /// `P_f = Q`, `S = 0`, no limits.
    pub fn new(state_dimension: usize, input_dimension: usize) -> Self {
        Self {
            state_dimension,
            input_dimension,
            horizon: 10,
            state_weight: Weight::Scalar(1.0),
            terminal_weight: None,
            input_weight: Weight::Scalar(1.0),
            input_rate_weight: Weight::Scalar(0.0),
            state_limits: None,
            input_limits: None,
            total_input_limit: None,
            state_slack: SlackPenalty::default(),
            input_slack: None,
            state_scale: None,
            input_scale: None,
            model_pattern: None,
        }
    }

    // `validate` lives in `problem.rs`, beside the checks it runs.
}

/// What a controller does when a step fails.
///
/// Every fallback is projected onto the input limits (box and total limit) before it is
/// returned, so it is always admissible.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub enum Fallback {
    /// Zero input (for flow-controlled hydraulics: zero flow, the cylinders hold still). If zero is
    /// outside the input box, the box point closest to zero. The default.
    #[default]
    Hold,
    /// A fixed input, in the input's units.
    Constant(Vec<f64>),
    /// The `u_prev` passed to the failing step.
    PreviousInput,
    /// The second input `u_1` of the last successful plan (the plan shifted by one step), or
    /// `Hold` if the previous step failed too.
    ShiftedPlan,
}

/// The QP solver a controller uses.
///
/// The enum is `#[non_exhaustive]`: backends behind cargo features (`clarabel`, `osqp`) add
/// variants, and a `match` in a downstream crate must not break when a feature is switched on
/// (match with a wildcard arm).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum Backend {
    /// The default: the exact active set wherever it applies (every soft bound has a positive
    /// quadratic weight, and at most 12 inputs when a total-input limit is set), otherwise
    /// [`Backend::Riccati`]. The active set is [`Backend::ActiveSet`] (condensed) up to
    /// [`CONDENSED_VARIABLES_MAX`](crate::CONDENSED_VARIABLES_MAX) inputs over the horizon
    /// (`horizon * input_dimension`; the thesis's MPC has 40) and
    /// [`Backend::RiccatiActiveSet`] (stage-wise) beyond: both are exact, equally fast at the
    /// thesis's size, where the condensed one bounds its worst step lower, and the stage-wise
    /// one is faster beyond with memory that grows more slowly (the measurements are in the
    /// crate's README). Chosen once, in [`Mpc::new`](crate::Mpc::new);
    /// [`Mpc::backend`](crate::Mpc::backend) tells which one runs. The interior point stays
    /// the answer for the problems the active set cannot take.
    #[default]
    Auto,
    /// A primal-dual interior-point method written for this problem's structure: the Newton
    /// system is solved by a Riccati recursion over the horizon (cost linear in `N`, dense in the
    /// stage dimensions), the slacks, the total-input auxiliaries and the bounds are eliminated
    /// stage by stage. Allocation-free per step. Its own settings:
    /// [`SolverSettings::riccati`].
    Riccati,
    /// An exact dual active-set method (in the manner of DAQP) on the condensed problem: the
    /// states eliminated through the model, the total-input limit as its `2^m` sign rows per
    /// stage (no auxiliaries), soft bounds through elastic slacks handled in the dual. The
    /// working set's `L D L'` factor is updated as rows enter and leave and kept from one
    /// step to the next while the model is unchanged (warm start); a model change rebuilds
    /// the condensed Hessian. It stops at the optimum up to rounding (no row violated by more
    /// than 1e-11 in scaled units), so [`SolverSettings::tolerance`] does not apply; its
    /// iteration limit (changes of the working set) is [`ActiveSetSettings::max_iterations`].
    /// Needs positive
    /// quadratic slack weights and at most 12 inputs with a total limit. Allocation-free per
    /// step.
    ActiveSet,
    /// The exact dual active set of [`Backend::ActiveSet`] on the stage-wise problem: the same
    /// iteration and the same answer, with the Hessian in the inputs factorised by a Riccati
    /// recursion over the horizon instead of being formed and factorised densely. A model
    /// change costs one recursion (linear in `N`) plus re-transforming the working set's rows
    /// (each linear in its stage); a row's transform and the dual Hessian's products stop at
    /// the row's stage. Each step starts from the previous working set, by stage or moved one
    /// stage earlier with the horizon ([`ActiveSetSettings::shift`]). The same
    /// requirements and settings as [`Backend::ActiveSet`]
    /// ([`ActiveSetSettings`]); allocation-free per step.
    RiccatiActiveSet,
    /// Clarabel (interior point, sparse LDL of the whole KKT matrix), on the sparse uncondensed
    /// QP built once and updated in place. Needs the `clarabel` feature (on by default). Its own
    /// settings: [`SolverSettings::clarabel`].
    #[cfg(feature = "clarabel")]
    Clarabel,
    /// OSQP 0.6 (ADMM), warm-started, with polishing. Needs the `osqp` feature (and cmake). Its
    /// own settings: [`SolverSettings::osqp`].
    #[cfg(feature = "osqp")]
    Osqp,
}

/// Settings of [`Backend::Riccati`] only (the other backends ignore them).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct RiccatiSettings {
    /// Start each solve from the previous solution shifted by one stage (states re-simulated
    /// from the new measured state, slacks and multipliers pushed away from zero), instead of
    /// Mehrotra's cold starting point. In a receding-horizon loop consecutive problems differ
    /// little and this saves iterations; if a warm-started solve fails it
    /// is repeated once from the cold start. [`Mpc::forget_previous_solution`] makes the next
    /// solve start cold. Default: `true`.
    ///
    /// [`Mpc::forget_previous_solution`]: crate::Mpc::forget_previous_solution
    pub warm_start: bool,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self { warm_start: true }
    }
}

/// Settings of [`Backend::Clarabel`] only (the other backends ignore them). The struct exists
/// without the `clarabel` feature too, so that a settings file stays readable whichever
/// features a build has.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct ClarabelSettings {
    /// Iterative refinement of each KKT solve (Clarabel's `iterative_refinement_enable`).
    /// Default: `false` (on this kind of small, well-scaled problem it costs time and gains
    /// nothing).
    pub iterative_refinement: bool,
}

/// Settings of [`Backend::ActiveSet`] only (the other backends ignore them).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct ActiveSetSettings {
    /// Limit on the iterations of one solve, each a change of the working set (a row enters
    /// or leaves). A warm-started step of a tracking loop needs a few; a cold start needs
    /// about as many as the rows active at the optimum plus those it tries and drops, which on
    /// badly scaled problems can exceed a hundred ([`SolverSettings::max_iterations`] is for
    /// the interior-point backends). A live controller's limit can be changed with
    /// [`Mpc::set_max_iterations`](crate::Mpc::set_max_iterations). Default: 1000.
    pub max_iterations: u32,
    /// Where `Backend::RiccatiActiveSet` starts a step from: the previous step's working set
    /// by stage, or moved one stage earlier with the horizon. Default:
    /// [`WorkingSetShift::Detect`]. `Backend::ActiveSet` always keeps it by stage.
    pub shift: WorkingSetShift,
}

impl Default for ActiveSetSettings {
    fn default() -> Self {
        Self {
            max_iterations: 1000,
            shift: WorkingSetShift::Detect,
        }
    }
}

/// How the stage-wise active set ([`ActiveSetSettings::shift`]) warm-starts a step from the
/// previous step's working set. Either start is exact (the iteration ends at the optimum);
/// they differ in the iterations they need. References that hold the operator's command
/// relative to now keep the active rows at the same stages from step to step; references in
/// absolute time (a path, a recorded trajectory) move them one stage earlier every step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum WorkingSetShift {
    /// After every solve, compare the new working set with the previous one as it was and
    /// moved one stage earlier, and start the next step from the start that would have been
    /// closer (fewer rows to add and drop). Moving the set re-enters all its rows, as a model
    /// change does anyway; without a model change the move must save more than half the
    /// set's size. Ties keep it by stage.
    #[default]
    Detect,
    /// Always by stage, as it was.
    Hold,
    /// Always moved one stage earlier (the first stage's rows dropped).
    Shift,
}

/// Settings of `Backend::Osqp` only (the other backends ignore them). The struct exists
/// without the `osqp` feature too, so that a settings file stays readable whichever features
/// a build has.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct OsqpSettings {
    /// ADMM iteration limit per solve (ADMM needs far more, and far cheaper, iterations than
    /// an interior-point method; [`SolverSettings::max_iterations`] does not apply to OSQP).
    /// Default: 4000 (OSQP's own default).
    pub max_iterations: u32,
}

impl Default for OsqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 4000,
        }
    }
}

/// The default of [`SolverSettings::memory_limit`]: 256 MiB.
pub const DEFAULT_MEMORY_LIMIT: u64 = 256 << 20;

/// The default of [`SolverSettings::work_limit`]: 1e9 floating-point operations per step.
pub const DEFAULT_WORK_LIMIT: f64 = 1e9;

/// How the QP is solved: backend, tolerances, limits, fallback, and the settings that belong to
/// one backend only, each in its own struct (in the style of Clarabel's settings).
///
/// A file written with serde (feature `serde`) reads, in RON:
/// `(backend: Riccati, time_limit: Some(1e-3), riccati: (warm_start: false))`; omitted fields
/// take the defaults documented here, unknown fields are rejected.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct SolverSettings {
    /// Which QP solver. Default: [`Backend::Auto`] (the active set where it applies, else the
    /// Riccati interior point).
    pub backend: Backend,
    /// Convergence tolerance on the internally scaled problem: relative duality gap and
    /// primal/dual residuals for the interior-point backends, `eps_abs = eps_rel` for OSQP.
    /// Default: `1e-8`.
    pub tolerance: f64,
    /// Iteration limit per solve of the interior-point backends (OSQP and the active-set
    /// backend have their own, [`OsqpSettings::max_iterations`] and
    /// [`ActiveSetSettings::max_iterations`]). Default: 100 (they need 10-20 on tracking problems,
    /// up to about 70 on badly scaled ones). A live controller's limit can be changed with
    /// [`Mpc::set_max_iterations`](crate::Mpc::set_max_iterations).
    pub max_iterations: u32,
    /// Wall-clock limit per solve, in seconds, measured by this crate from the start of the
    /// solve. `None`: no limit. Default: `None`. A solve that hits it fails with
    /// [`SolveStatus::TimeLimit`](crate::SolveStatus::TimeLimit) and returns the fallback. A
    /// live controller's limit can be changed with
    /// [`Mpc::set_time_limit`](crate::Mpc::set_time_limit).
    pub time_limit: Option<f64>,
    /// Accept a solution that met only the backend's reduced tolerances (Clarabel's
    /// `AlmostSolved`; for the Riccati backend, 100 times `tolerance`) when the iteration or
    /// time limit is hit. Default: `false`: anything but a full solve is a failure.
    pub accept_reduced_accuracy: bool,
    /// What to return when a step fails. Default: [`Fallback::Hold`].
    pub fallback: Fallback,
    /// The most bytes a controller may allocate, against the estimate of
    /// [`footprint`](crate::footprint): [`Mpc::new`](crate::Mpc::new) refuses a larger problem
    /// with [`Error::TooLarge`] before allocating anything that grows with it. `None`: no
    /// limit. Default: [`DEFAULT_MEMORY_LIMIT`] (256 MiB).
    pub memory_limit: Option<u64>,
    /// The most floating-point operations one step may take, against the estimate of
    /// [`footprint`](crate::footprint) (a step that rebuilds the model, with a warm start's
    /// typical iterations): [`Mpc::new`](crate::Mpc::new) refuses a larger problem with
    /// [`Error::TooLarge`]. `None`: no limit. Default: [`DEFAULT_WORK_LIMIT`] (1e9, about a
    /// second of one core: no control interval is that long).
    pub work_limit: Option<f64>,
    /// Settings of the Riccati backend. Default: [`RiccatiSettings::default`].
    pub riccati: RiccatiSettings,
    /// Settings of the Clarabel backend. Default: [`ClarabelSettings::default`].
    pub clarabel: ClarabelSettings,
    /// Settings of the OSQP backend. Default: [`OsqpSettings::default`].
    pub osqp: OsqpSettings,
    /// Settings of the active-set backend. Default: [`ActiveSetSettings::default`].
    pub active_set: ActiveSetSettings,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            backend: Backend::default(),
            tolerance: 1e-8,
            max_iterations: 100,
            time_limit: None,
            accept_reduced_accuracy: false,
            fallback: Fallback::Hold,
            memory_limit: Some(DEFAULT_MEMORY_LIMIT),
            work_limit: Some(DEFAULT_WORK_LIMIT),
            riccati: RiccatiSettings::default(),
            clarabel: ClarabelSettings::default(),
            osqp: OsqpSettings::default(),
            active_set: ActiveSetSettings::default(),
        }
    }
}

/// Checks an iteration limit.
pub(crate) fn check_iterations(field: &'static str, value: u32) -> Result<(), Error> {
    if value == 0 {
        return Err(Error::InvalidValue {
            field,
            index: 0,
            value: 0.0,
            reason: "must be at least 1",
        });
    }
    Ok(())
}

/// Checks a time limit in seconds.
pub(crate) fn check_time_limit(field: &'static str, value: Option<f64>) -> Result<(), Error> {
    if let Some(limit) = value
        && !(limit > 0.0 && limit.is_finite())
    {
        return Err(Error::InvalidValue {
            field,
            index: 0,
            value: limit,
            reason: "must be finite and > 0 seconds",
        });
    }
    Ok(())
}

impl SolverSettings {
    /// Checks every field, the backend-specific ones included (an error names them as
    /// `osqp.max_iterations`).
    ///
    /// # Errors
    /// [`Error::InvalidValue`] or [`Error::NonFinite`] naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(Error::InvalidValue {
                field: "tolerance",
                index: 0,
                value: self.tolerance,
                reason: "must be in (0, 1)",
            });
        }
        check_iterations("max_iterations", self.max_iterations)?;
        check_time_limit("time_limit", self.time_limit)?;
        if let Some(limit) = self.work_limit
            && !(limit.is_finite() && limit > 0.0)
        {
            return Err(Error::InvalidValue {
                field: "work_limit",
                index: 0,
                value: limit,
                reason: "must be finite and > 0 floating-point operations",
            });
        }
        if let Fallback::Constant(values) = &self.fallback {
            for (index, value) in values.iter().enumerate() {
                check_finite("fallback", index, *value)?;
            }
        }
        // RiccatiSettings and ClarabelSettings hold only flags (every value is valid).
        check_iterations("osqp.max_iterations", self.osqp.max_iterations)?;
        check_iterations("active_set.max_iterations", self.active_set.max_iterations)?;
        Ok(())
    }
}

pub(crate) fn check_len(field: &'static str, values: &[f64], expected: usize) -> Result<(), Error> {
    if values.len() == expected {
        Ok(())
    } else {
        Err(Error::DimensionMismatch {
            field,
            expected,
            actual: values.len(),
        })
    }
}

pub(crate) fn check_finite(field: &'static str, index: usize, value: f64) -> Result<(), Error> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::NonFinite {
            field,
            index,
            value,
        })
    }
}

pub(crate) fn check_all_finite(field: &'static str, values: &[f64]) -> Result<(), Error> {
    for (index, value) in values.iter().enumerate() {
        check_finite(field, index, *value)?;
    }
    Ok(())
}
