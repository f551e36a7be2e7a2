//! ROS34PW2, the plant's own linearly implicit integrator ([`IntegrationMethod::Ros34Pw2`]).
//!
//! A Rosenbrock-W method of Rang and Angermann (2005): four stages, order 3 with an embedded
//! order-2 solution for the error estimate, L-stable and stiffly accurate. Each step solves
//! four linear systems with one matrix, `I - h gamma J`, factorised once per step; there is no
//! Newton iteration, so nothing can fail to converge. Written in the form of Hairer and Wanner
//! (Solving ODEs II, section IV.7, eq 7.4) with the analytic Jacobian:
//!
//! ```text
//! (I - h gamma J) k_i = h f(y + sum_{j<i} alpha_ij k_j) + h J sum_{j<i} gamma_ij k_j
//! y_1 = y + sum_i b_i k_i,   error = sum_i (b_i - b_hat_i) k_i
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
//! [`IntegrationMethod::Ros34Pw2`]: crate::IntegrationMethod::Ros34Pw2

/// gamma, the diagonal of the method.
const GAMMA: f64 = 4.358_665_215_084_59e-1;
/// alpha_ij (strictly lower triangular, row by row: 21, 31, 32, 41, 42, 43).
const ALPHA: [f64; 6] = [
    8.717_330_430_169_18e-1,
    8.445_706_001_536_942e-1,
    -1.129_906_423_648_419e-1,
    0.0,
    0.0,
    1.0,
];
/// gamma_ij below the diagonal (row by row: 21, 31, 32, 41, 42, 43).
const GAMMA_LOWER: [f64; 6] = [
    -8.717_330_430_169_18e-1,
    -9.033_805_701_304_408e-1,
    5.418_067_238_809_533e-2,
    2.421_238_070_609_535e-1,
    -1.223_250_583_904_515,
    5.452_602_553_351_021e-1,
];
/// b_i, the order-3 weights (stiffly accurate: b_i = alpha_4i + gamma_4i).
const B: [f64; 4] = [
    2.421_238_070_609_535e-1,
    -1.223_250_583_904_515,
    1.545_260_255_335_102,
    4.358_665_215_084_59e-1,
];
/// b_hat_i, the embedded order-2 weights.
const B_HAT: [f64; 4] = [
    3.781_090_314_581_937e-1,
    -9.604_229_221_242_318e-2,
    5.0e-1,
    2.179_332_607_542_295e-1,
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
}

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
    /// LU factors of `I - h gamma J` (column-major) and the row permutation.
    lu: Vec<f64>,
    pivots: Vec<usize>,
    k: [Vec<f64>; 4],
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
            lu: vec![0.0; n * n],
            pivots: vec![0; n],
            k: [zeros(), zeros(), zeros(), zeros()],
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
                self.jac.copy_from_slice(&self.lu);
                self.jacobian_current = true;
            } else {
                self.last_failure = "a non-finite Jacobian entry";
            }
            self.jacobian_valid = true;
            self.factored_h = f64::NAN;
        }
        if self.factored_h != h {
            // I - h gamma J
            for (w, j) in self.lu.iter_mut().zip(&self.jac) {
                *w = -h * GAMMA * j;
            }
            for i in 0..n {
                self.lu[i * n + i] += 1.0;
            }
            counters.factorisations += 1;
            if !lu_factor(&mut self.lu, &mut self.pivots, n) {
                self.factored_h = f64::NAN;
                self.jacobian_valid = false;
                self.last_failure = "a singular iteration matrix";
                return f64::INFINITY;
            }
            self.factored_h = h;
        }
        for stage in 0..4_usize {
            let row = stage * stage.saturating_sub(1) / 2; // offset of (stage, 0) in the tables
            let (done, rest) = self.k.split_at_mut(stage);
            let k = &mut rest[0];
            if stage == 0 {
                k.copy_from_slice(&self.f);
            } else {
                // stage state y + sum alpha k and the coupling sum gamma k
                self.stage.copy_from_slice(&self.y);
                self.sum.fill(0.0);
                for (j, kj) in done.iter().enumerate() {
                    let (alpha, gamma) = (ALPHA[row + j], GAMMA_LOWER[row + j]);
                    for ((st, su), v) in self.stage.iter_mut().zip(self.sum.iter_mut()).zip(kj) {
                        *st += alpha * v;
                        *su += gamma * v;
                    }
                }
                eqn.rhs(&self.stage, k);
                // + J sum, accumulated column by column
                for (column, &s) in self.jac.chunks_exact(n).zip(&self.sum) {
                    if s != 0.0 {
                        for (x, j) in k.iter_mut().zip(column) {
                            *x += j * s;
                        }
                    }
                }
            }
            k.iter_mut().for_each(|x| *x *= h);
            lu_solve(&self.lu, &self.pivots, n, k);
        }
        // y_1 = y + sum b k, error = sum (b - b_hat) k
        self.y_new.copy_from_slice(&self.y);
        self.sum.fill(0.0);
        for (s, ks) in self.k.iter().enumerate() {
            let (b, e) = (B[s], B[s] - B_HAT[s]);
            for ((y1, err), v) in self.y_new.iter_mut().zip(self.sum.iter_mut()).zip(ks) {
                *y1 += b * v;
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

/// In-place LU factorisation with partial pivoting of the column-major `a` (n x n); `false` if
/// a pivot is zero or not finite.
fn lu_factor(a: &mut [f64], pivots: &mut [usize], n: usize) -> bool {
    for col in 0..n {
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
fn lu_solve(lu: &[f64], pivots: &[usize], n: usize, b: &mut [f64]) {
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
mod tests {
    use super::*;

    /// y' = A y with a stiff, lightly damped oscillator and a slow mode.
    struct Linear {
        a: [f64; 9],
    }

    impl Equations for Linear {
        fn rhs(&self, y: &[f64], out: &mut [f64]) {
            for (i, o) in out.iter_mut().enumerate() {
                *o = (0..3).map(|c| self.a[c * 3 + i] * y[c]).sum();
            }
        }
        fn jacobian(&self, _y: &[f64], out: &mut [f64]) {
            out.copy_from_slice(&self.a);
        }
    }

    #[test]
    fn coefficients_meet_the_order_conditions() {
        // order 3 of y_1 (Hairer-Wanner IV.7 table 7.1, with beta_ij = alpha_ij + gamma_ij)
        let alpha = |i: usize, j: usize| {
            if j < i {
                ALPHA[i * (i - 1) / 2 + j]
            } else {
                0.0
            }
        };
        let beta = |i: usize, j: usize| {
            if j < i {
                ALPHA[i * (i - 1) / 2 + j] + GAMMA_LOWER[i * (i - 1) / 2 + j]
            } else if i == j {
                GAMMA
            } else {
                0.0
            }
        };
        let row = |f: &dyn Fn(usize, usize) -> f64, i: usize| (0..4).map(|j| f(i, j)).sum::<f64>();
        let sum_b: f64 = B.iter().sum();
        assert!((sum_b - 1.0).abs() < 1e-14);
        let beta_prime = |i: usize| row(&beta, i) - GAMMA;
        let o2: f64 = (0..4).map(|i| B[i] * beta_prime(i)).sum();
        assert!((o2 - (0.5 - GAMMA)).abs() < 1e-14, "{o2}");
        let o3a: f64 = (0..4).map(|i| B[i] * row(&alpha, i).powi(2)).sum();
        assert!((o3a - 1.0 / 3.0).abs() < 1e-14, "{o3a}");
        let o3b: f64 = (0..4)
            .map(|i| B[i] * (0..4).map(|k| beta(i, k) * beta_prime(k)).sum::<f64>())
            .sum::<f64>()
            - GAMMA * (0.5 - GAMMA);
        assert!(
            (o3b - (1.0 / 6.0 - GAMMA + GAMMA * GAMMA)).abs() < 1e-14,
            "{o3b}"
        );
        // the embedded solution: order 2
        let e1: f64 = B_HAT.iter().sum();
        assert!((e1 - 1.0).abs() < 1e-14);
        let e2: f64 = (0..4).map(|i| B_HAT[i] * beta_prime(i)).sum();
        assert!((e2 - (0.5 - GAMMA)).abs() < 1e-14, "{e2}");
        // stiffly accurate
        for (j, b) in B.iter().enumerate() {
            assert!((beta(3, j) - b).abs() < 1e-14);
        }
    }

    #[test]
    fn linear_system_matches_its_matrix_exponential() {
        // x1'' + 2 zeta w x1' + w^2 x1 = 0 (w = 2 pi 300 Hz, zeta = 1e-3), x3' = -x3 / 0.1
        let w = 2.0 * std::f64::consts::PI * 300.0;
        let zeta = 1e-3;
        let eqn = Linear {
            a: [0.0, -w * w, 0.0, 1.0, -2.0 * zeta * w, 0.0, 0.0, 0.0, -10.0],
        };
        let y0 = [1e-3, 0.0, 1.0];
        let mut integrator = Ros34Pw2::new(&y0, 1e-5, 1e-8, &[1e-12, 1e-9, 1e-12]);
        let mut counters = Counters::default();
        integrator
            .integrate(&eqn, 0.0, 0.05, 100_000, &mut counters, |_| {})
            .expect("integrates");
        let t: f64 = 0.05;
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let x1 = 1e-3 * (-zeta * w * t).exp() * ((wd * t).cos() + zeta * w / wd * (wd * t).sin());
        let y = integrator.state();
        assert!((y[0] - x1).abs() < 1e-8, "{} vs {x1}", y[0]);
        assert!((y[2] - (-t / 0.1).exp()).abs() < 1e-8, "{}", y[2]);
        assert!(counters.steps > 10, "{counters:?}");
        // the factorised matrix is kept while the step size stays
        assert!(
            counters.factorisations < counters.steps + counters.rejected,
            "{counters:?}"
        );
    }

    #[test]
    fn global_error_falls_with_the_third_power_of_the_step() {
        // a nonlinear two-state system with a faster second mode
        struct Nonlinear;
        impl Equations for Nonlinear {
            fn rhs(&self, y: &[f64], out: &mut [f64]) {
                out[0] = -y[0] * y[0] + y[1];
                out[1] = -5.0 * (y[1] - y[0].sin());
            }
            fn jacobian(&self, y: &[f64], out: &mut [f64]) {
                out.copy_from_slice(&[-2.0 * y[0], 5.0 * y[0].cos(), 1.0, -5.0]);
            }
        }
        // fixed steps: each interval one step of its whole length (tolerances never binding)
        let run = |steps: usize| {
            let dt = 1.0 / steps as f64;
            let mut integrator = Ros34Pw2::new(&[1.0, 0.0], dt, 1e30, &[1e30; 2]);
            let mut counters = Counters::default();
            for k in 0..steps {
                integrator.restart(dt);
                let t = k as f64 * dt;
                integrator
                    .integrate(&Nonlinear, t, t + dt, 1, &mut counters, |_| {})
                    .expect("integrates");
            }
            assert_eq!(counters.steps, steps);
            integrator.state()[0]
        };
        let reference = {
            let mut integrator = Ros34Pw2::new(&[1.0, 0.0], 1e-6, 1e-13, &[1e-15; 2]);
            let mut counters = Counters::default();
            integrator
                .integrate(&Nonlinear, 0.0, 1.0, 1_000_000, &mut counters, |_| {})
                .expect("integrates");
            integrator.state()[0]
        };
        let e1 = (run(40) - reference).abs();
        let e2 = (run(80) - reference).abs();
        let ratio = e1 / e2;
        assert!(ratio > 6.5 && ratio < 10.0, "{e1:e} {e2:e} ratio {ratio}");
    }

    #[test]
    fn hermite_reproduces_a_cubic() {
        let p = |t: f64| 1.0 + 2.0 * t - t * t + 0.5 * t * t * t;
        let dp = |t: f64| 2.0 - 2.0 * t + 1.5 * t * t;
        let (t0, t1) = (0.2, 0.7);
        let view = StepView {
            t0,
            t1,
            y0: &[p(t0)],
            y1: &[p(t1)],
            f0: &[dp(t0)],
            f1: &[dp(t1)],
        };
        let mut out = [0.0];
        for t in [0.2, 0.3, 0.45, 0.69, 0.7] {
            hermite(&view, t, &mut out);
            assert!((out[0] - p(t)).abs() < 1e-14);
        }
    }

    #[test]
    fn lu_solves_a_system_that_needs_pivoting() {
        let a = [0.0, 1.0, 2.0, 1.0, 1.0, 0.0, 3.0, -1.0, 1.0]; // column-major
        let x = [1.0, -2.0, 0.5];
        let mut b = [0.0; 3];
        for (i, bi) in b.iter_mut().enumerate() {
            *bi = (0..3).map(|c| a[c * 3 + i] * x[c]).sum();
        }
        let mut lu = a;
        let mut piv = [0; 3];
        assert!(lu_factor(&mut lu, &mut piv, 3));
        lu_solve(&lu, &piv, 3, &mut b);
        for (u, v) in b.iter().zip(&x) {
            assert!((u - v).abs() < 1e-14);
        }
        let mut singular = [1.0, 2.0, 2.0, 4.0];
        assert!(!lu_factor(&mut singular, &mut [0; 2], 2));
    }
}
