//! ROS34PW2, the plant's own linearly implicit integrator ([`IntegrationMethod::Ros34Pw2`]).
//!
//! A Rosenbrock-W method of Rang and Angermann (2005): four stages, order 3 with an embedded
//! order-2 solution for the error estimate, L-stable and stiffly accurate. Each step solves
//! four linear systems with one matrix, `I - h gamma J`, factorised once per step; there is no
//! Newton iteration, so nothing can fail to converge. The method of Hairer and Wanner (Solving
//! ODEs II, section IV.7, eq 7.4) with the analytic Jacobian,
//!
//! ```text
//! (I - h gamma J) k_i = h f(y + sum_{j<i} alpha_ij k_j) + h J sum_{j<i} gamma_ij k_j
//! y_1 = y + sum_i b_i k_i,   error = sum_i (b_i - b_hat_i) k_i
//! ```
//!
//! is computed in the variables `u_i = sum_{j<=i} gamma_ij k_j` of their eq 7.3', which need
//! no product with `J` (three per step fewer; the same method, equal to rounding):
//!
//! ```text
//! (I - h gamma J) u_i = h gamma f(y + sum_{j<i} a_ij u_j) + gamma sum_{j<i} c_ij u_j
//! y_1 = y + sum_i m_i u_i,   error = sum_i (m_i - m_hat_i) u_i
//! ```
//!
//! A W-method keeps its order with any matrix in place of `J`, so the Jacobian is evaluated
//! once per control interval (the inputs are constant over it) and again after a rejected
//! step, and the LU is kept while the step size stays: the step size is left as it is while
//! the control would grow it by less than half.
//!
//! Why a method of the crate's own next to diffsol's: the closed loop changes the plant's inputs
//! every 20 ms and needs positions to a few micrometres, not the pressure ringing to 100 Pa. For
//! that a third-order one-step method takes fewer steps than TR-BDF2, and a step here is one
//! Jacobian, one LU of the 22 x 22 iteration matrix and four solves in buffers allocated once,
//! where diffsol rebuilds its solver every interval and clones in each linear solve (profile in
//! docs/hydraulics.md). The step size control is the standard one (Hairer and Wanner IV.8,
//! eq 8.21 with a safety factor), the error norm diffsol's weighted RMS norm, and the dense
//! output between steps a cubic Hermite interpolant on the end values and slopes.
//!
//! Without a rigid load the plant's Jacobian is an arrowhead (each cylinder's five states
//! couple to the others only through the pump's two): such a Jacobian, checked entry by entry,
//! is factorised by elimination within its blocks ([`Layout::Arrow`]), about a tenth of the
//! dense LU's work, and solved over its pattern only (docs/hydraulics.md, "The arrowhead
//! factorisation"); the plant's own sizes in the packed form of [`crate::arrowhead`].
//!
//! [`IntegrationMethod::Ros34Pw2`]: crate::IntegrationMethod::Ros34Pw2

use crate::arrowhead::PackedArrow;

/// gamma, the diagonal of the method.
const GAMMA: f64 = 4.358_665_215_084_59e-1;
/// The method in the transformed variables `u_i = sum_{j<=i} gamma_ij k_j` (Hairer and Wanner
/// IV.7, eq 7.3'), computed in exact rational arithmetic from Rang and Angermann's table
/// (`alpha`, `gamma_ij`, `b`, `b_hat`; kept in the tests, which check these against it) and
/// rounded once. `Gamma` is the lower triangle of `gamma_ij` with `gamma` on its diagonal;
/// `a = alpha Gamma^-1`, row by row: 21, 31, 32, 41, 42, 43.
const STAGE_A: [f64; 6] = [
    2.0,
    1.419_217_317_455_764_3,
    -0.259_232_211_672_969_84,
    4.184_760_482_319_16,
    -0.285_192_017_355_495_93,
    2.294_280_360_279_042,
];
/// `gamma c` with `c = diag(1 / gamma) - Gamma^-1` (strictly lower; row by row).
const STAGE_C: [f64; 6] = [
    -2.0,
    -1.823_996_994_774_513_6,
    0.124_305_652_566_720_08,
    -2.775_676_116_302_469_7,
    -2.961_983_662_554_789_3,
    1.250_979_895_056_060_2,
];
/// `m = b Gamma^-1`: `y_1 = y + sum m_i u_i` (stiffly accurate: the last row of `a`, then 1).
const SOLUTION_M: [f64; 4] = [
    4.184_760_482_319_16,
    -0.285_192_017_355_495_93,
    2.294_280_360_279_041_4,
    1.0,
];
/// `(b - b_hat) Gamma^-1`: the error estimate `sum (m_i - m_hat_i) u_i`.
const ERROR_M: [f64; 4] = [
    0.277_749_947_647_967_45,
    -1.403_239_895_175_999_5,
    1.772_630_127_667_550_7,
    0.5,
];

/// Safety factor of the step size control.
const SAFETY: f64 = 0.9;
/// Largest growth of the step size from one step to the next.
const MAX_GROWTH: f64 = 5.0;
/// Largest reduction after a rejected step.
const MIN_SHRINK: f64 = 0.2;

/// The right-hand side and Jacobian of an autonomous ODE `y' = f(y)` (inputs held).
pub(crate) trait Equations {
    /// `f(y)` into `out`.
    fn rhs(&self, y: &[f64], out: &mut [f64]);
    /// `df/dy` at `y` into the column-major `out` (n * n).
    fn jacobian(&self, y: &[f64], out: &mut [f64]);
    /// The Jacobian's expected block structure, if it has one: `(size, count)` diagonal
    /// blocks of `size` states first, coupled only through the `n - size * count` border
    /// states that follow (an arrowhead). It is a hint: each Jacobian is checked against it
    /// entry by entry before the structure is used.
    fn blocks(&self) -> Option<(usize, usize)> {
        None
    }
}

/// Counters of one call to [`Ros34Pw2::integrate`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Counters {
    /// Accepted steps.
    pub steps: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// LU factorisations of the iteration matrix.
    pub factorisations: usize,
    /// Of those, the ones done densely although the Jacobian had its arrowhead structure
    /// (a block pivot too small against the border rows; see [`Layout`]).
    pub dense_fallbacks: usize,
}

/// The sparsity of the iteration matrix that the factorisation and the solves exploit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Layout {
    /// No structure used: dense LU with partial pivoting.
    Dense,
    /// An arrowhead: `count` diagonal blocks of `size` states (a cylinder's five), coupled
    /// only through the border states after them (the pump's two). Gaussian elimination
    /// pivots within each block, then among the border rows, and creates no fill outside
    /// that pattern: for the four-cylinder plant about a tenth of the dense LU's work.
    Arrow { size: usize, count: usize },
}

/// Threshold of the block pivots (threshold partial pivoting, as sparse LU codes use): a
/// block's pivot must be at least this fraction of the largest entry of its column, border
/// rows included, or the matrix is factorised densely. It bounds the growth of the entries to
/// `1 + 1 / PIVOT_THRESHOLD` per elimination step.
const PIVOT_THRESHOLD: f64 = 0.1;

/// What the integrator shows its caller after each accepted step: the step's start and end
/// (time, state, slope), from which [`hermite`] interpolates.
pub(crate) struct StepView<'a> {
    /// Start time.
    pub t0: f64,
    /// End time.
    pub t1: f64,
    /// State at the start.
    pub y0: &'a [f64],
    /// State at the end.
    pub y1: &'a [f64],
    /// Slope at the start.
    pub f0: &'a [f64],
    /// Slope at the end.
    pub f1: &'a [f64],
}

/// The cubic Hermite interpolant of `step` at time `t` into `out`.
pub(crate) fn hermite(step: &StepView<'_>, t: f64, out: &mut [f64]) {
    let h = step.t1 - step.t0;
    let s = if h > 0.0 {
        ((t - step.t0) / h).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let h00 = (1.0 + 2.0 * s) * (1.0 - s) * (1.0 - s);
    let h10 = s * (1.0 - s) * (1.0 - s);
    let h01 = s * s * (3.0 - 2.0 * s);
    let h11 = s * s * (s - 1.0);
    for i in 0..out.len() {
        out[i] = h00 * step.y0[i] + h10 * h * step.f0[i] + h01 * step.y1[i] + h11 * h * step.f1[i];
    }
}

/// The integrator's state between intervals and its work space, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct Ros34Pw2 {
    n: usize,
    /// Current state and its slope (valid unless `slope_stale`).
    y: Vec<f64>,
    f: Vec<f64>,
    slope_stale: bool,
    /// Step size proposed for the next step.
    h: f64,
    /// Whether `jac` holds a Jacobian of the current inputs, and whether it was evaluated at
    /// the current state.
    jacobian_valid: bool,
    jacobian_current: bool,
    /// The step size `lu` was factorised for (NaN: none).
    factored_h: f64,
    /// Why the last step was rejected (for the error message when the step size collapses).
    last_failure: &'static str,
    rtol: f64,
    atol: Vec<f64>,
    jac: Vec<f64>,
    /// The structure `jac` has (checked entry by entry at each evaluation).
    jac_layout: Layout,
    /// LU factors of `I - h gamma J` (column-major), the row permutation, and the structure
    /// the factorisation used.
    lu: Vec<f64>,
    pivots: Vec<usize>,
    lu_layout: Layout,
    /// The plant-sized arrowhead ([`PLANT_BLOCK`], [`PLANT_BORDER`]) in packed form: the
    /// Jacobian (valid while `jac_layout` is that arrowhead, see [`plant_arrow`]) and the LU
    /// factors (valid while `lu_layout` is); allocated at the first such Jacobian.
    packed: Option<Box<(PlantArrow, PlantArrow)>>,
    /// The stages in the transformed variables `u_i`.
    u: [Vec<f64>; 4],
    stage: Vec<f64>,
    sum: Vec<f64>,
    y_new: Vec<f64>,
    f_new: Vec<f64>,
}

impl Ros34Pw2 {
    /// An integrator at state `y` with first step `h`, tolerances `rtol` and `atol` (one per
    /// state).
    pub(crate) fn new(y: &[f64], h: f64, rtol: f64, atol: &[f64]) -> Self {
        let n = y.len();
        let zeros = || vec![0.0; n];
        Self {
            n,
            y: y.to_vec(),
            f: zeros(),
            slope_stale: true,
            h,
            jacobian_valid: false,
            jacobian_current: false,
            factored_h: f64::NAN,
            last_failure: "none",
            rtol,
            atol: atol.to_vec(),
            jac: vec![0.0; n * n],
            jac_layout: Layout::Dense,
            lu: vec![0.0; n * n],
            pivots: vec![0; n],
            lu_layout: Layout::Dense,
            packed: None,
            u: [zeros(), zeros(), zeros(), zeros()],
            stage: zeros(),
            sum: zeros(),
            y_new: zeros(),
            f_new: zeros(),
        }
    }

    /// The current state.
    pub(crate) fn state(&self) -> &[f64] {
        &self.y
    }

    /// After an input or parameter change: the slope is re-evaluated and the next step is `h`.
    pub(crate) fn restart(&mut self, h: f64) {
        self.slope_stale = true;
        self.jacobian_valid = false;
        self.h = h;
    }

    /// Integrates from `t` to `t_end` with at most `max_steps` accepted steps, calling
    /// `on_step` after each. On failure: the time reached and why (the state stays at the
    /// last accepted step).
    pub(crate) fn integrate(
        &mut self,
        eqn: &impl Equations,
        t: f64,
        t_end: f64,
        max_steps: usize,
        counters: &mut Counters,
        mut on_step: impl FnMut(&StepView<'_>),
    ) -> Result<(), (f64, String)> {
        let mut t = t;
        if self.slope_stale {
            eqn.rhs(&self.y, &mut self.f);
            self.slope_stale = false;
        }
        let span = (t_end - t).abs().max(1.0);
        let mut accepted = 0;
        while t < t_end {
            if accepted >= max_steps {
                return Err((t, format!("more than {max_steps} steps in one interval")));
            }
            let remaining = t_end - t;
            // Land on t_end exactly; a rest of less than 1e-12 (1 + |t_end|) s after this
            // step is merged into it (a rest of a few ulps of t would be a step too small).
            let last = self.h >= remaining - 1e-12 * (1.0 + t_end.abs());
            let h = if last { remaining } else { self.h };
            if h.is_nan() || h <= 1e-14 * span {
                return Err((
                    t,
                    format!(
                        "step size {h:e} s too small (last rejection: {})",
                        self.last_failure
                    ),
                ));
            }
            let error = self.try_step(eqn, h, counters);
            let factor = if error.is_finite() && error > 0.0 {
                (SAFETY * error.powf(-1.0 / 3.0)).clamp(MIN_SHRINK, MAX_GROWTH)
            } else if error == 0.0 {
                MAX_GROWTH
            } else {
                MIN_SHRINK
            };
            if error.is_finite() && error <= 1.0 {
                eqn.rhs(&self.y_new, &mut self.f_new);
                if self.f_new.iter().any(|v| !v.is_finite()) {
                    counters.rejected += 1;
                    self.last_failure = "a non-finite slope at the step's end";
                    self.h = h * MIN_SHRINK;
                    continue;
                }
                let t_new = if last { t_end } else { t + h };
                on_step(&StepView {
                    t0: t,
                    t1: t_new,
                    y0: &self.y,
                    y1: &self.y_new,
                    f0: &self.f,
                    f1: &self.f_new,
                });
                std::mem::swap(&mut self.y, &mut self.y_new);
                std::mem::swap(&mut self.f, &mut self.f_new);
                t = t_new;
                accepted += 1;
                counters.steps += 1;
                self.jacobian_current = false;
                // Keep the factorised step while the control would grow it by less than
                // half, and a step shortened to land on t_end does not shrink the
                // next proposal.
                let proposal = if (1.0..=1.5).contains(&factor) {
                    h
                } else {
                    h * factor
                };
                self.h = if last { self.h.max(proposal) } else { proposal };
            } else {
                counters.rejected += 1;
                self.last_failure = if error.is_finite() {
                    "the error test"
                } else if self.last_failure.starts_with("a singular") {
                    self.last_failure
                } else {
                    "a non-finite stage"
                };
                if !self.jacobian_current {
                    self.jacobian_valid = false;
                }
                self.h = h * factor;
            }
        }
        Ok(())
    }

    /// One step of size `h` from `y` (slope `f`) into `y_new`; returns the weighted RMS norm of
    /// the error estimate (infinite or NaN if the step produced non-finite values or a
    /// singular matrix).
    fn try_step(&mut self, eqn: &impl Equations, h: f64, counters: &mut Counters) -> f64 {
        let n = self.n;
        if !self.jacobian_valid {
            // Into the LU buffer first: a Jacobian with a non-finite entry (a derivative that
            // is infinite at a clamp, say) is not taken; the last finite one stays, which a
            // W-method may use (or none: J = 0, explicit stages, small steps).
            eqn.jacobian(&self.y, &mut self.lu);
            if self.lu.iter().all(|v| v.is_finite()) {
                // the LU buffer is formed anew before its next use (factored_h is reset)
                std::mem::swap(&mut self.jac, &mut self.lu);
                self.jac_layout = layout_of(&self.jac, n, eqn.blocks());
                if let Some(count) = plant_arrow(self.jac_layout, n) {
                    // n is the integrator's, so the count never changes once allocated
                    let packed = self.packed.get_or_insert_with(|| {
                        Box::new((PlantArrow::new(count), PlantArrow::new(count)))
                    });
                    if !packed.0.pack(&self.jac) {
                        self.jac_layout = Layout::Dense;
                    }
                }
                self.jacobian_current = true;
            } else {
                self.last_failure = "a non-finite Jacobian entry";
            }
            self.jacobian_valid = true;
            self.factored_h = f64::NAN;
        }
        if self.factored_h != h {
            counters.factorisations += 1;
            self.lu_layout = self.jac_layout;
            let plant = plant_arrow(self.jac_layout, n).is_some();
            let structured = match (self.jac_layout, self.packed.as_deref_mut()) {
                (Layout::Arrow { .. }, Some((jac, lu))) if plant => {
                    // the plant's arrowhead, formed and factorised in packed form
                    lu.set_iteration_matrix(jac, h, GAMMA);
                    lu.factor(PIVOT_THRESHOLD)
                }
                (Layout::Arrow { size, count }, _) => {
                    iteration_matrix(&mut self.lu, &self.jac, h, n);
                    arrow_lu_factor(&mut self.lu, &mut self.pivots, n, size, count)
                }
                (Layout::Dense, _) => true,
            };
            if !structured {
                // a block pivot too small (or zero): start again, densely
                counters.dense_fallbacks += 1;
                self.lu_layout = Layout::Dense;
            }
            if self.lu_layout == Layout::Dense {
                iteration_matrix(&mut self.lu, &self.jac, h, n);
                if !lu_factor(&mut self.lu, &mut self.pivots, n) {
                    self.factored_h = f64::NAN;
                    self.jacobian_valid = false;
                    self.last_failure = "a singular iteration matrix";
                    return f64::INFINITY;
                }
            }
            self.factored_h = h;
        }
        // the stages in the transformed variables u_i = sum_{j<=i} gamma_ij k_j (Hairer and
        // Wanner IV.7, eq 7.3'): (I - h gamma J) u_i = h gamma f(y + sum_{j<i} a_ij u_j)
        // + gamma sum_{j<i} c_ij u_j, which needs no product with J
        let hg = h * GAMMA;
        for stage in 0..4_usize {
            let row = stage * stage.saturating_sub(1) / 2; // offset of (stage, 0) in the tables
            let (done, rest) = self.u.split_at_mut(stage);
            let u = &mut rest[0];
            if stage == 0 {
                for (u, f) in u.iter_mut().zip(&self.f) {
                    *u = hg * f;
                }
            } else {
                // stage state y + sum a u and the coupling gamma sum c u
                self.stage.copy_from_slice(&self.y);
                self.sum.fill(0.0);
                for (j, uj) in done.iter().enumerate() {
                    let (a, c) = (STAGE_A[row + j], STAGE_C[row + j]);
                    for ((st, su), v) in self.stage.iter_mut().zip(self.sum.iter_mut()).zip(uj) {
                        *st += a * v;
                        *su += c * v;
                    }
                }
                eqn.rhs(&self.stage, u);
                for (u, su) in u.iter_mut().zip(&self.sum) {
                    *u = hg * *u + su;
                }
            }
            match (self.lu_layout, self.packed.as_deref()) {
                (Layout::Arrow { .. }, Some((_, lu)))
                    if plant_arrow(self.lu_layout, n).is_some() =>
                {
                    lu.solve(u)
                }
                (Layout::Arrow { size, count }, _) => {
                    arrow_lu_solve(&self.lu, &self.pivots, n, size, count, u)
                }
                (Layout::Dense, _) => lu_solve(&self.lu, &self.pivots, n, u),
            }
        }
        // y_1 = y + sum m u, error = sum (m - m_hat) u
        self.y_new.copy_from_slice(&self.y);
        self.sum.fill(0.0);
        for (s, us) in self.u.iter().enumerate() {
            let (m, e) = (SOLUTION_M[s], ERROR_M[s]);
            for ((y1, err), v) in self.y_new.iter_mut().zip(self.sum.iter_mut()).zip(us) {
                *y1 += m * v;
                *err += e * v;
            }
        }
        let mut norm = 0.0;
        for (((y0, y1), err), atol) in self
            .y
            .iter()
            .zip(&self.y_new)
            .zip(&self.sum)
            .zip(&self.atol)
        {
            let scale = atol + self.rtol * y0.abs().max(y1.abs());
            norm += (err / scale).powi(2);
        }
        (norm / n as f64).sqrt()
    }
}

/// `I - h gamma J` into `out` (column-major, n x n).
fn iteration_matrix(out: &mut [f64], jac: &[f64], h: f64, n: usize) {
    for (w, j) in out.iter_mut().zip(jac) {
        *w = -h * GAMMA * j;
    }
    for i in 0..n {
        out[i * n + i] += 1.0;
    }
}

/// The rows of column `col` that can hold nonzeros under `layout`: its own block's rows
/// `(start, end)` and the border rows from `border` on (a border column: every row).
fn column_rows(layout: Layout, n: usize, col: usize) -> ((usize, usize), usize) {
    match layout {
        Layout::Dense => ((0, n), n),
        Layout::Arrow { size, count } => {
            let border = size * count;
            if col >= border {
                ((0, n), n)
            } else {
                let start = col / size * size;
                ((start, start + size), border)
            }
        }
    }
}

/// `hint`'s arrowhead if every entry of `jac` outside it is zero, else [`Layout::Dense`].
fn layout_of(jac: &[f64], n: usize, hint: Option<(usize, usize)>) -> Layout {
    let Some((size, count)) = hint else {
        return Layout::Dense;
    };
    if size == 0 || count == 0 || size.saturating_mul(count) > n {
        return Layout::Dense;
    }
    let layout = Layout::Arrow { size, count };
    for (col, column) in jac.chunks_exact(n).enumerate() {
        let ((start, end), border) = column_rows(layout, n, col);
        let outside = column[..start]
            .iter()
            .chain(&column[end..border])
            .any(|v| *v != 0.0);
        if outside {
            return Layout::Dense;
        }
    }
    layout
}

/// In-place LU factorisation of the column-major arrowhead `a` (n x n; `count` diagonal
/// blocks of `size`, then the border): partial pivoting within each block, then among the
/// border rows. The factors have the dense [`lu_factor`]'s form (`P A = L U` with the row
/// interchanges in `pivots`), so [`lu_solve`] could use them too; [`arrow_lu_solve`] skips
/// their zeros. `false` if a block pivot is below [`PIVOT_THRESHOLD`] of its column (border
/// rows included) or a pivot is zero or not finite; `a` is then partly eliminated.
fn arrow_lu_factor(
    a: &mut [f64],
    pivots: &mut [usize],
    n: usize,
    size: usize,
    count: usize,
) -> bool {
    let border = size * count;
    for block in 0..count {
        let end = (block + 1) * size;
        for col in block * size..end {
            let column = &a[col * n..(col + 1) * n];
            let (mut best, mut best_abs) = (col, column[col].abs());
            for (row, v) in column[col + 1..end].iter().enumerate() {
                if v.abs() > best_abs {
                    best = col + 1 + row;
                    best_abs = v.abs();
                }
            }
            let border_abs = column[border..].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            if !(best_abs.is_finite() && best_abs > 0.0 && best_abs >= PIVOT_THRESHOLD * border_abs)
            {
                return false;
            }
            pivots[col] = best;
            if best != col {
                // the two rows are zero outside this block's and the border's columns
                for c in (block * size..end).chain(border..n) {
                    a.swap(c * n + col, c * n + best);
                }
            }
            let (left, right) = a.split_at_mut((col + 1) * n);
            let pivot_column = &mut left[col * n..];
            let inv = 1.0 / pivot_column[col];
            for v in &mut pivot_column[col + 1..end] {
                *v *= inv;
            }
            for v in &mut pivot_column[border..] {
                *v *= inv;
            }
            let pivot_column = &*pivot_column;
            // the columns right of `col` that can be nonzero in its rows: the rest of the
            // block and the border
            for c in (col + 1..end).chain(border..n) {
                let column = &mut right[(c - col - 1) * n..(c - col) * n];
                let factor = column[col];
                if factor != 0.0 {
                    for (v, m) in column[col + 1..end]
                        .iter_mut()
                        .zip(&pivot_column[col + 1..end])
                    {
                        *v -= m * factor;
                    }
                    for (v, m) in column[border..].iter_mut().zip(&pivot_column[border..]) {
                        *v -= m * factor;
                    }
                }
            }
        }
    }
    // the border's Schur complement, densely, rows swapped across every column
    dense_lu_columns(a, pivots, n, border)
}

/// Solves `A x = b` in place with the factors of [`arrow_lu_factor`], touching only the
/// entries the arrowhead can fill.
fn arrow_lu_solve(
    lu: &[f64],
    pivots: &[usize],
    n: usize,
    size: usize,
    count: usize,
    b: &mut [f64],
) {
    let border = size * count;
    for (col, &p) in pivots.iter().enumerate().take(n) {
        b.swap(col, p);
    }
    // L: a block column reaches the rest of its block and the border rows
    {
        let (head, tail) = b.split_at_mut(border);
        for block in 0..count {
            let end = (block + 1) * size;
            for col in block * size..end {
                let v = head[col];
                if v == 0.0 {
                    continue;
                }
                let column = &lu[col * n..(col + 1) * n];
                for (x, l) in head[col + 1..end].iter_mut().zip(&column[col + 1..end]) {
                    *x -= l * v;
                }
                for (x, l) in tail.iter_mut().zip(&column[border..]) {
                    *x -= l * v;
                }
            }
        }
    }
    for col in border..n {
        let v = b[col];
        if v != 0.0 {
            let column = &lu[col * n..(col + 1) * n];
            for (x, l) in b[col + 1..].iter_mut().zip(&column[col + 1..]) {
                *x -= l * v;
            }
        }
    }
    // U: a border column reaches every row above it, a block column its own block's
    for col in (border..n).rev() {
        let column = &lu[col * n..(col + 1) * n];
        b[col] *= 1.0 / column[col];
        let v = b[col];
        if v != 0.0 {
            for (x, u) in b[..col].iter_mut().zip(&column[..col]) {
                *x -= u * v;
            }
        }
    }
    for block in (0..count).rev() {
        let start = block * size;
        for col in (start..start + size).rev() {
            let column = &lu[col * n..(col + 1) * n];
            b[col] *= 1.0 / column[col];
            let v = b[col];
            if v != 0.0 {
                for (x, u) in b[start..col].iter_mut().zip(&column[start..col]) {
                    *x -= u * v;
                }
            }
        }
    }
}

/// The plant's arrowhead: a cylinder's five states, the pump's two. Iteration matrices of this
/// shape are formed, factorised and solved in the packed form of [`crate::arrowhead`]; other
/// arrowheads take the general loops over the dense buffer.
const PLANT_BLOCK: usize = 5;
/// The plant's border: supply pressure and swash angle.
const PLANT_BORDER: usize = 2;
/// The packed arrowhead of the plant's sizes.
type PlantArrow = PackedArrow<PLANT_BLOCK, PLANT_BORDER>;

/// The block count if `layout` is the plant's arrowhead for `n` states (the packed form then
/// holds the matrix of that layout), else `None`.
fn plant_arrow(layout: Layout, n: usize) -> Option<usize> {
    match layout {
        Layout::Arrow { size, count }
            if size == PLANT_BLOCK && n == size * count + PLANT_BORDER =>
        {
            Some(count)
        }
        _ => None,
    }
}

/// In-place LU factorisation with partial pivoting of the column-major `a` (n x n); `false` if
/// a pivot is zero or not finite.
pub fn lu_factor(a: &mut [f64], pivots: &mut [usize], n: usize) -> bool {
    dense_lu_columns(a, pivots, n, 0)
}

/// Gaussian elimination with partial pivoting of columns `from..n` of the column-major `a`
/// (rows `from..n`; interchanges swap whole rows); `false` if a pivot is zero or not finite.
/// The dense LU is `from = 0`; the arrowhead's border block is `from` = its first border state.
fn dense_lu_columns(a: &mut [f64], pivots: &mut [usize], n: usize, from: usize) -> bool {
    for col in from..n {
        let (mut best, mut best_abs) = (col, a[col * n + col].abs());
        for (row, v) in a[col * n + col + 1..(col + 1) * n].iter().enumerate() {
            if v.abs() > best_abs {
                best = col + 1 + row;
                best_abs = v.abs();
            }
        }
        if best_abs.is_nan() || best_abs <= 0.0 || best_abs.is_infinite() {
            return false;
        }
        pivots[col] = best;
        if best != col {
            for column in a.chunks_exact_mut(n) {
                column.swap(col, best);
            }
        }
        let (left, right) = a.split_at_mut((col + 1) * n);
        let pivot_column = &mut left[col * n..];
        let inv = 1.0 / pivot_column[col];
        for v in &mut pivot_column[col + 1..] {
            *v *= inv;
        }
        let multipliers = &pivot_column[col + 1..];
        for column in right.chunks_exact_mut(n) {
            let factor = column[col];
            if factor != 0.0 {
                for (v, m) in column[col + 1..].iter_mut().zip(multipliers) {
                    *v -= m * factor;
                }
            }
        }
    }
    true
}

/// Solves `A x = b` in place with the factors of [`lu_factor`].
pub fn lu_solve(lu: &[f64], pivots: &[usize], n: usize, b: &mut [f64]) {
    for (col, &p) in pivots.iter().enumerate().take(n) {
        b.swap(col, p);
    }
    for (col, column) in lu.chunks_exact(n).enumerate() {
        let v = b[col];
        if v != 0.0 {
            for (x, l) in b[col + 1..].iter_mut().zip(&column[col + 1..]) {
                *x -= l * v;
            }
        }
    }
    for (col, column) in lu.chunks_exact(n).enumerate().rev() {
        b[col] /= column[col];
        let v = b[col];
        if v != 0.0 {
            for (x, u) in b[..col].iter_mut().zip(&column[..col]) {
                *x -= u * v;
            }
        }
    }
}

#[cfg(test)]
mod tests;
