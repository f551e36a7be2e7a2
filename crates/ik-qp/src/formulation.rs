//! The cylinder-space differential IK as a QP (eqs 3.27-3.31 with the factor conventions corrected),
//! on plain matrices: the caller supplies `J_bar`, the pose, the lengths, the stroke box and the task
//! velocity to realise, and gets the cylinder velocities and a report of the constraints.
//!
//! The cost, written without the 1/2 of eq 2.31 (the "V" form of eqs 3.30-3.31):
//!
//! ```text
//! V = |S (J_bar L_dot - x_dot)|^2                                   primary task (eq 3.30)
//!   + (P L_dot + k e_L)^T W (P L_dot + k e_L)                         null-space objective (eq 3.31)
//!   + gamma |P L_dot|^2                                               uniqueness regulariser
//!   + lambda^2 |L_dot|^2                                              damped least squares (eq 2.34)
//!   + sum_j (rho s_j^2 + 2 mu s_j)                                    slack penalty (eqs 3.71-3.73)
//! ```
//!
//! with `P = I - (S J_bar)^+ (S J_bar)` the null-space projector, `e_L = L - L_desired`, `S` the
//! task selection of the control mode. Expanding the second line gives exactly eq 3.31 for `k = 1`:
//! `L_dot^T P^T W P L_dot + L_dot^T P^T L_dot_*` with `L_dot_* = 2 W (L - L_desired)`. The solver
//! form (eq 2.31, with the 1/2) is `H = J^T S^2 J + P (W + gamma I) P + lambda^2 I`,
//! `f = -J^T S^2 x_dot + k P W e_L` on the cylinder block.
//!
//! Constraints (eqs 3.27-3.29) are merged per coordinate into one interval, which is the same
//! feasible set as the stacked rows of eq 3.29:
//!
//! * cylinder `i`: `max(-L_dot_max, (L_min - L)/h) <= L_dot_i <= min(L_dot_max, (L_max - L)/h)`, hard;
//! * task coordinate `j`: `max(-x_dot_max, (x_min - x)/h) <= (J_bar L_dot)_j <= min(x_dot_max,
//!   (x_max - x)/h)`, soft through one slack `s_j >= 0` per coordinate.
//!
//! When a measured length or pose lies so far outside its box that even full speed cannot bring it
//! back in one interval, the interval collapses to full speed inward (the velocity limit wins). The
//! cylinder box always contains a point, and the slacks make the cartesian rows always satisfiable,
//! so the QP is always feasible; a cylinder is never commanded past its stroke.

use nalgebra::{Matrix3x4, Matrix4, SMatrix, SVector, Vector3, Vector4};

use crate::Error;
use crate::config::{Damping, IkConfig};
use crate::qp::DenseQp;

/// Number of decision variables: four cylinder velocities and three slacks.
pub const VARIABLES: usize = 7;
/// Number of constraint rows: 8 cylinder bounds, 6 task bounds, 3 slack signs.
pub const ROWS: usize = 17;

/// Most extra rows ([`ExtraRow`]: virtual walls, the tipping guard) one solve takes.
pub const EXTRA_ROWS: usize = 12;
/// Variables of the QP with extra rows: one more slack, shared by the extra rows.
const EXTENDED_VARIABLES: usize = VARIABLES + 1;
/// Rows of the QP with extra rows: the extra rows and the sign of their slack.
const EXTENDED_ROWS: usize = ROWS + EXTRA_ROWS + 1;
/// The extra slack's penalties: an exact penalty far above any task cost, so an extra row
/// gives only where no cylinder velocity satisfies it (a point already past its wall and
/// held by a stroke limit).
const EXTRA_SLACK_QUADRATIC: f64 = 1e8;
const EXTRA_SLACK_LINEAR: f64 = 1e6;

const CYLINDER_UPPER: usize = 0;
const CYLINDER_LOWER: usize = 4;
const TASK_UPPER: usize = 8;
const TASK_LOWER: usize = 11;
const SLACK_SIGN: usize = 14;

/// One extra linear constraint on the cylinder velocities, `a^T L_dot <= b`, in the QP beside
/// the stroke and cartesian rows: a virtual wall's velocity damper or the tipping guard (a
/// position limit turned into a velocity bound over a braking time, as the cartesian box is).
/// Softened by one slack shared by all extra rows with an exact penalty, so the QP stays
/// feasible.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ExtraRow {
    /// The row a \[per m/s of each cylinder\].
    pub row: Vector4<f64>,
    /// The bound b.
    pub bound: f64,
}

/// Which kind of limit binds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LimitKind {
    /// A position limit turned into a velocity bound over one interval (cylinder stroke, eq 3.27
    /// `b_cyl`, or the cartesian box, eq 3.27 `b_cart`).
    Position,
    /// A velocity limit (eq 3.28).
    Velocity,
}

/// The state of one bounded coordinate after a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub enum Binding {
    /// No bound is active.
    #[default]
    Free,
    /// The upper bound is active (the coordinate is held at it).
    Upper(LimitKind),
    /// The lower bound is active.
    Lower(LimitKind),
}

impl Binding {
    /// Whether a bound is active.
    pub fn is_active(self) -> bool {
        self != Binding::Free
    }
}

/// Which constraints were active or had to give in one solve.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct ConstraintReport {
    /// Active bound of each cylinder velocity (stroke or velocity limit).
    pub cylinders: [Binding; 4],
    /// Active bound of each task coordinate (x, z, pitch): cartesian box or velocity limit.
    pub task: [Binding; 3],
    /// How far each task interval had to give (the slack), [m/s, m/s, rad/s]; zero when it held.
    pub relaxed: [f64; 3],
    /// Cylinders measured so far outside the stroke that full speed inward is commanded.
    pub cylinder_recovery: [bool; 4],
    /// Task coordinates so far outside the cartesian box that full speed inward is demanded.
    pub task_recovery: [bool; 3],
    /// Task coordinates whose commanded velocity was not realised because a limit held the arm
    /// (this is what stops the CLIK integral, eq 3.32).
    pub saturated: [bool; 3],
    /// `Some(s)` when the solution asked for more than the total-flow budget
    /// ([`crate::Limits::total_flow_max`]) and was scaled by `s` in (0, 1) to fit it.
    pub flow_scaled: Option<f64>,
    /// Whether an extra row ([`ExtraRow`]: a virtual wall, the tipping guard) was active.
    pub extra_active: bool,
}

impl ConstraintReport {
    /// Whether any bound is active.
    pub fn any_active(&self) -> bool {
        self.cylinders.iter().any(|b| b.is_active())
            || self.task.iter().any(|b| b.is_active())
            || self.flow_scaled.is_some()
            || self.extra_active
    }
    /// Whether any cartesian constraint had to give.
    pub fn any_relaxed(&self) -> bool {
        self.relaxed.iter().any(|s| *s > 0.0)
    }
}

/// Data of one solve, in SI units, base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkInput {
    /// `J_bar = J xi`, d(x, z, pitch)/dL (eq 3.48).
    pub cylinder_jacobian: Matrix3x4<f64>,
    /// Current pose (x, z, pitch) [m, m, rad].
    pub pose: Vector3<f64>,
    /// Current cylinder lengths L \[m\].
    pub lengths: Vector4<f64>,
    /// Stroke minimum L_min \[m\].
    pub cylinder_min: Vector4<f64>,
    /// Stroke maximum L_max \[m\].
    pub cylinder_max: Vector4<f64>,
    /// Task velocity to realise, x_dot [m/s, m/s, rad/s]: the operator command plus the CLIK
    /// feedback of eq 3.32.
    pub task_velocity: Vector3<f64>,
    /// The configuration from which deviation is penalised, L_desired \[m\] (eq 3.31).
    pub desired_lengths: Vector4<f64>,
}

/// Result of one solve.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IkSolution {
    /// Cylinder velocity reference L_dot_ref [m/s].
    pub cylinder_velocity: Vector4<f64>,
    /// The task velocity this produces, J_bar L_dot [m/s, m/s, rad/s].
    pub task_velocity: Vector3<f64>,
    /// Constraint activity.
    pub report: ConstraintReport,
    /// Smallest singular value of the selected task Jacobian `S J_bar` (over its selected rows).
    pub smallest_singular_value: f64,
    /// The damping lambda^2 applied (eq 2.34).
    pub damping: f64,
    /// Active-set iterations of the QP.
    pub iterations: usize,
}

/// The null-space projector `P = I - A^+ A` of `A` (eq 2.36), from the SVD with relative rank
/// tolerance `1e-9`. Returns the projector, the smallest retained singular value (0 if `A = 0`) and
/// the rank.
pub fn null_space_projector(matrix: &Matrix3x4<f64>) -> (Matrix4<f64>, f64, usize) {
    let svd = matrix.svd(false, true);
    let Some(v_t) = svd.v_t else {
        // nalgebra always returns V^T when asked; treat a missing one as rank zero.
        return (Matrix4::identity(), 0.0, 0);
    };
    let largest = svd.singular_values.max();
    let tolerance = 1e-9 * largest;
    let mut projector = Matrix4::identity();
    let mut smallest = 0.0f64;
    let mut rank = 0usize;
    for (index, &sigma) in svd.singular_values.iter().enumerate() {
        if largest > 0.0 && sigma > tolerance {
            let v = v_t.row(index).transpose();
            projector -= v * v.transpose();
            smallest = if rank == 0 {
                sigma
            } else {
                smallest.min(sigma)
            };
            rank += 1;
        }
    }
    (projector, smallest, rank)
}

/// The Moore-Penrose pseudo-inverse of a 3x4 matrix (eq 2.30), via SVD with relative rank
/// tolerance `1e-9`.
pub fn pseudo_inverse(matrix: &Matrix3x4<f64>) -> SMatrix<f64, 4, 3> {
    let svd = matrix.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return SMatrix::zeros();
    };
    let largest = svd.singular_values.max();
    let mut inverse = SMatrix::<f64, 4, 3>::zeros();
    for (index, &sigma) in svd.singular_values.iter().enumerate() {
        if largest > 0.0 && sigma > 1e-9 * largest {
            inverse += v_t.row(index).transpose() * u.column(index).transpose() / sigma;
        }
    }
    inverse
}

/// The damping lambda^2 of eq 2.34 for the given smallest singular value.
pub fn damping_factor(damping: &Damping, smallest_singular_value: f64) -> f64 {
    match *damping {
        Damping::Off => 0.0,
        Damping::Constant { lambda } => lambda * lambda,
        Damping::Adaptive {
            lambda_max,
            singular_value_threshold,
        } => {
            if smallest_singular_value >= singular_value_threshold {
                0.0
            } else {
                let ratio = smallest_singular_value / singular_value_threshold;
                lambda_max * lambda_max * (1.0 - ratio * ratio)
            }
        }
    }
}

/// Intersect a position bound turned velocity bound with a symmetric velocity limit; if the two
/// cannot meet, full speed inward. Returns (lower, upper, lower kind, upper kind, recovering).
fn merge_interval(
    position_lower: f64,
    position_upper: f64,
    velocity_limit: f64,
) -> (f64, f64, LimitKind, LimitKind, bool) {
    let (mut lower, lower_kind) = if position_lower > -velocity_limit {
        (position_lower, LimitKind::Position)
    } else {
        (-velocity_limit, LimitKind::Velocity)
    };
    let (mut upper, upper_kind) = if position_upper < velocity_limit {
        (position_upper, LimitKind::Position)
    } else {
        (velocity_limit, LimitKind::Velocity)
    };
    let mut recovering = false;
    if upper < -velocity_limit {
        upper = -velocity_limit;
        lower = -velocity_limit;
        recovering = true;
    } else if lower > velocity_limit {
        lower = velocity_limit;
        upper = velocity_limit;
        recovering = true;
    }
    (lower, upper, lower_kind, upper_kind, recovering)
}

/// The cylinder-space IK QP with its structure built once; [`IkQp::solve`] only rewrites data.
#[derive(Debug, Clone)]
pub struct IkQp {
    qp: DenseQp<VARIABLES, ROWS>,
    /// The QP with extra rows (boxed: it is large; built with the QP, so a solve allocates
    /// nothing; `None` only while it solves).
    extended: Option<Box<DenseQp<EXTENDED_VARIABLES, EXTENDED_ROWS>>>,
    extra: [ExtraRow; EXTRA_ROWS],
    extra_count: usize,
    interval: f64,
    /// max(h, braking time): the time over which a position limit becomes a velocity bound.
    braking_time: f64,
    cartesian_min: Vector3<f64>,
    cartesian_max: Vector3<f64>,
    cartesian_velocity_max: Vector3<f64>,
    cylinder_velocity_max: Vector4<f64>,
    null_space_weights: Vector4<f64>,
    null_space_gain: f64,
    null_space_regularisation: f64,
    damping: Damping,
    slack_quadratic: f64,
    slack_linear: f64,
    task_selection: Vector3<f64>,
    task_weights: Vector3<f64>,
    lower_kinds: ([LimitKind; 4], [LimitKind; 3]),
    upper_kinds: ([LimitKind; 4], [LimitKind; 3]),
    solution: IkSolution,
}

impl IkQp {
    /// Build the QP from a validated configuration (the interval, the limits, the null-space
    /// weights, damping, slack weights and the task selection of the control mode).
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] if the configuration does not validate.
    pub fn new(config: &IkConfig) -> Result<Self, Error> {
        config.validate()?;
        let mut qp = DenseQp::<VARIABLES, ROWS>::new();
        fixed_structure(&mut qp);
        let null_space = &config.null_space;
        let weights = if null_space.enabled {
            Vector4::from(null_space.weights)
        } else {
            Vector4::zeros()
        };
        let largest_weight = weights.max();
        Ok(Self {
            qp,
            extended: Some({
                let mut extended = Box::<DenseQp<EXTENDED_VARIABLES, EXTENDED_ROWS>>::default();
                fixed_structure(extended.as_mut());
                extended
            }),
            extra: [ExtraRow::default(); EXTRA_ROWS],
            extra_count: 0,
            interval: config.interval,
            braking_time: config.interval.max(config.limits.braking_time),
            cartesian_min: Vector3::from(config.limits.cartesian_min),
            cartesian_max: Vector3::from(config.limits.cartesian_max),
            cartesian_velocity_max: Vector3::from(config.limits.cartesian_velocity_max),
            cylinder_velocity_max: Vector4::from(config.limits.cylinder_velocity_max),
            null_space_weights: weights,
            null_space_gain: null_space.gain,
            // With W the null block is already definite and gamma only breaks ties; without it,
            // gamma alone selects the minimum-norm null component (any gamma > 0 gives J^+ x_dot
            // when nothing binds), and 1 keeps the Hessian well conditioned.
            null_space_regularisation: if largest_weight > 0.0 {
                1e-6 * largest_weight
            } else {
                1.0
            },
            damping: config.damping,
            slack_quadratic: config.slack.quadratic_weight,
            slack_linear: config.slack.linear_weight,
            task_selection: config.mode.task_selection(),
            task_weights: Vector3::from(config.task_weights),
            lower_kinds: ([LimitKind::Velocity; 4], [LimitKind::Velocity; 3]),
            upper_kinds: ([LimitKind::Velocity; 4], [LimitKind::Velocity; 3]),
            solution: IkSolution::default(),
        })
    }

    /// The control interval h \[s\].
    pub fn interval(&self) -> f64 {
        self.interval
    }

    /// The time max(h, T_b) \[s\] over which position limits become velocity bounds.
    pub fn braking_time(&self) -> f64 {
        self.braking_time
    }

    /// The task selection `S` (diagonal): 1 for a controlled task coordinate, 0 for a free one.
    pub fn task_selection(&self) -> Vector3<f64> {
        self.task_selection
    }

    /// Replace the task selection (used when the control mode changes).
    pub fn set_task_selection(&mut self, selection: Vector3<f64>) {
        self.task_selection = selection;
    }

    /// The last solution.
    pub fn solution(&self) -> &IkSolution {
        &self.solution
    }

    /// The extra rows of the following solves (at most [`EXTRA_ROWS`]; more are dropped, so
    /// the caller sorts them by urgency). Without any, the QP is the thesis's, bit for bit.
    /// A row that is not finite is dropped.
    pub fn set_extra_rows(&mut self, rows: &[ExtraRow]) {
        self.extra_count = 0;
        for row in rows.iter().take(EXTRA_ROWS) {
            if row.bound.is_finite() && row.row.iter().all(|v| v.is_finite()) {
                self.extra[self.extra_count] = *row;
                self.extra_count += 1;
            }
        }
    }

    /// Assemble and solve the QP of eq 3.31 under the constraints of eq 3.29 (merged intervals,
    /// slack-relaxed cartesian rows).
    ///
    /// # Errors
    /// [`Error::NonFinite`] for NaN or infinite input, [`Error::Qp`] if the solver fails (it
    /// cannot be infeasible by construction; a failure means a degenerate Hessian, e.g. a zero
    /// Jacobian with the null-space term off and no damping is still fine, but NaN data is not).
    pub fn solve(&mut self, input: &IkInput) -> Result<&IkSolution, Error> {
        check_finite("cylinder_jacobian", input.cylinder_jacobian.as_slice())?;
        check_finite("pose", input.pose.as_slice())?;
        check_finite("lengths", input.lengths.as_slice())?;
        check_finite("task_velocity", input.task_velocity.as_slice())?;
        check_finite("desired_lengths", input.desired_lengths.as_slice())?;
        check_finite("cylinder_min", input.cylinder_min.as_slice())?;
        check_finite("cylinder_max", input.cylinder_max.as_slice())?;

        // The extended QP is `None` only while it solves, so the plain branch never stands in
        // for it.
        match self.extended.take() {
            Some(mut qp) if self.extra_count > 0 => {
                let extra = self.extra;
                let result = self.solve_in(qp.as_mut(), input, &extra[..self.extra_count]);
                self.extended = Some(qp);
                result?;
            }
            extended => {
                self.extended = extended;
                let mut qp = std::mem::take(&mut self.qp);
                let result = self.solve_in(&mut qp, input, &[]);
                self.qp = qp;
                result?;
            }
        }
        Ok(&self.solution)
    }

    /// Writes the Hessian (its cylinder block `cylinder_block`, symmetrised, and the slacks')
    /// and the linear cost (`cylinder_cost` and the slacks') of `qp`.
    fn write_cost<const V: usize, const R: usize>(
        &self,
        qp: &mut DenseQp<V, R>,
        cylinder_block: &Matrix4<f64>,
        cylinder_cost: &Vector4<f64>,
    ) {
        {
            let hessian = qp.hessian_mut();
            hessian.fill(0.0);
            for r in 0..4 {
                for c in 0..4 {
                    // Symmetrise against rounding.
                    hessian[(r, c)] = 0.5 * (cylinder_block[(r, c)] + cylinder_block[(c, r)]);
                }
            }
            for j in 0..3 {
                hessian[(4 + j, 4 + j)] = self.slack_quadratic;
            }
            if V > VARIABLES {
                hessian[(VARIABLES, VARIABLES)] = EXTRA_SLACK_QUADRATIC;
            }
        }
        {
            let cost = qp.linear_cost_mut();
            for i in 0..4 {
                cost[i] = cylinder_cost[i];
            }
            for j in 0..3 {
                cost[4 + j] = self.slack_linear;
            }
            if V > VARIABLES {
                cost[VARIABLES] = EXTRA_SLACK_LINEAR;
            }
        }
    }

    /// [`IkQp::solve`] in `qp`: the thesis's QP (`V = VARIABLES`, `R = ROWS`) or the one with
    /// the extra rows and their slack.
    fn solve_in<const V: usize, const R: usize>(
        &mut self,
        qp: &mut DenseQp<V, R>,
        input: &IkInput,
        extra: &[ExtraRow],
    ) -> Result<(), Error> {
        // Position limits become velocity bounds over max(h, T_b) (eq 3.27 for T_b <= h).
        let braking = self.braking_time;
        let jacobian = &input.cylinder_jacobian;
        let selection = self.task_selection;
        let selected = Matrix3x4::from_fn(|r, c| selection[r] * jacobian[(r, c)]);
        let (projector, smallest, _rank) = null_space_projector(&selected);
        let damping = damping_factor(&self.damping, smallest);
        // The primary cost |W_t S (J_bar L_dot - x_dot)|^2: the weights scale the selected rows
        // (the null space and the singular values used for damping stay those of S J_bar).
        let row_weights = selection.component_mul(&self.task_weights);
        let weighted = Matrix3x4::from_fn(|r, c| row_weights[r] * jacobian[(r, c)]);

        // Hessian (solver form, eq 2.31 with the 1/2).
        let weights = Matrix4::from_diagonal(&self.null_space_weights);
        let regularised = weights + Matrix4::identity() * self.null_space_regularisation;
        let cylinder_block = weighted.transpose() * weighted
            + projector * regularised * projector
            + Matrix4::identity() * damping;
        let deviation = input.lengths - input.desired_lengths;
        let cylinder_cost = -(weighted.transpose()
            * row_weights.component_mul(&input.task_velocity))
            + projector * weights * deviation * self.null_space_gain;
        self.write_cost(qp, &cylinder_block, &cylinder_cost);

        // Constraint data.
        let mut cylinder_recovery = [false; 4];
        let mut task_recovery = [false; 3];
        let mut bounds = SVector::<f64, R>::zeros();
        for i in 0..4 {
            let (lower, upper, lower_kind, upper_kind, recovering) = merge_interval(
                (input.cylinder_min[i] - input.lengths[i]) / braking,
                (input.cylinder_max[i] - input.lengths[i]) / braking,
                self.cylinder_velocity_max[i],
            );
            bounds[CYLINDER_UPPER + i] = upper;
            bounds[CYLINDER_LOWER + i] = -lower;
            self.lower_kinds.0[i] = lower_kind;
            self.upper_kinds.0[i] = upper_kind;
            cylinder_recovery[i] = recovering;
        }
        let mut task_lower = Vector3::zeros();
        let mut task_upper = Vector3::zeros();
        for j in 0..3 {
            let (lower, upper, lower_kind, upper_kind, recovering) = merge_interval(
                (self.cartesian_min[j] - input.pose[j]) / braking,
                (self.cartesian_max[j] - input.pose[j]) / braking,
                self.cartesian_velocity_max[j],
            );
            task_lower[j] = lower;
            task_upper[j] = upper;
            bounds[TASK_UPPER + j] = upper;
            bounds[TASK_LOWER + j] = -lower;
            self.lower_kinds.1[j] = lower_kind;
            self.upper_kinds.1[j] = upper_kind;
            task_recovery[j] = recovering;
        }
        {
            let a = qp.constraint_matrix_mut();
            for j in 0..3 {
                for c in 0..4 {
                    a[(TASK_UPPER + j, c)] = jacobian[(j, c)];
                    a[(TASK_LOWER + j, c)] = -jacobian[(j, c)];
                }
            }
            // The extra rows a^T L_dot - s_e <= b; unused ones 0 <= 1.
            if R > ROWS {
                write_extra_rows(a, &mut bounds, extra);
            }
        }
        *qp.constraint_bound_mut() = bounds;

        qp.solve()?;
        let z = *qp.solution();
        let active = *qp.active();
        let cylinder_velocity = Vector4::new(z[0], z[1], z[2], z[3]);
        let slack = Vector3::new(z[4], z[5], z[6]);
        let task_velocity = jacobian * cylinder_velocity;

        let mut report = ConstraintReport {
            cylinder_recovery,
            task_recovery,
            extra_active: (0..extra.len()).any(|k| active[ROWS + k]),
            ..Default::default()
        };
        for i in 0..4 {
            report.cylinders[i] = if active[CYLINDER_UPPER + i] {
                Binding::Upper(self.upper_kinds.0[i])
            } else if active[CYLINDER_LOWER + i] {
                Binding::Lower(self.lower_kinds.0[i])
            } else {
                Binding::Free
            };
        }
        let slack_tolerance = 1e-9;
        for j in 0..3 {
            report.task[j] = if active[TASK_UPPER + j] {
                Binding::Upper(self.upper_kinds.1[j])
            } else if active[TASK_LOWER + j] {
                Binding::Lower(self.lower_kinds.1[j])
            } else {
                Binding::Free
            };
            report.relaxed[j] = if slack[j] > slack_tolerance {
                slack[j]
            } else {
                0.0
            };
        }
        // Saturation (anti-windup): a limit is active and the selected task coordinate is not
        // realised.
        if report.any_active() || report.any_relaxed() {
            report.saturated = unrealised(&selection, &task_velocity, &input.task_velocity);
        }

        self.solution = IkSolution {
            cylinder_velocity,
            task_velocity,
            report,
            smallest_singular_value: smallest,
            damping,
            iterations: qp.iterations(),
        };
        Ok(())
    }
}

/// Writes the extra rows `a^T L_dot - s_e <= b` of `extra` into rows `ROWS..` of the constraint
/// matrix `a` and of `bounds`; the unused ones become `0 <= 1`.
fn write_extra_rows<const V: usize, const R: usize>(
    a: &mut SMatrix<f64, R, V>,
    bounds: &mut SVector<f64, R>,
    extra: &[ExtraRow],
) {
    for k in 0..EXTRA_ROWS {
        let row = ROWS + k;
        match extra.get(k) {
            Some(e) => {
                for c in 0..4 {
                    a[(row, c)] = e.row[c];
                }
                bounds[row] = e.bound;
            }
            None => {
                for c in 0..4 {
                    a[(row, c)] = 0.0;
                }
                bounds[row] = 1.0;
            }
        }
    }
}

/// The fixed structure of the constraint matrix: identity blocks for the cylinders and the slack
/// signs; with the extra rows, their shared slack's column and its sign row.
fn fixed_structure<const V: usize, const R: usize>(qp: &mut DenseQp<V, R>) {
    let a = qp.constraint_matrix_mut();
    a.fill(0.0);
    for i in 0..4 {
        a[(CYLINDER_UPPER + i, i)] = 1.0;
        a[(CYLINDER_LOWER + i, i)] = -1.0;
    }
    for j in 0..3 {
        a[(TASK_UPPER + j, 4 + j)] = -1.0;
        a[(TASK_LOWER + j, 4 + j)] = -1.0;
        a[(SLACK_SIGN + j, 4 + j)] = -1.0;
    }
    if V > VARIABLES && R > ROWS {
        for k in 0..EXTRA_ROWS {
            a[(ROWS + k, VARIABLES)] = -1.0;
        }
        a[(ROWS + EXTRA_ROWS, VARIABLES)] = -1.0;
    }
    qp.constraint_bound_mut().fill(0.0);
}

/// Which selected task coordinates a solution's task velocity does not realise, to
/// `1e-6 + 1e-3 |commanded|`.
pub(crate) fn unrealised(
    selection: &Vector3<f64>,
    realised: &Vector3<f64>,
    commanded: &Vector3<f64>,
) -> [bool; 3] {
    std::array::from_fn(|j| {
        let residual = selection[j] * (realised[j] - commanded[j]);
        residual.abs() > 1e-6 + 1e-3 * commanded[j].abs()
    })
}

/// Reject NaN and infinite values, naming the field, the index and the value.
pub(crate) fn check_finite(field: &'static str, values: &[f64]) -> Result<(), Error> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            field,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}
