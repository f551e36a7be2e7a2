//! Embeddable linear model predictive control (MPC) with soft state limits, move suppression and
//! a limit on the total absolute input, after sections 2.4 and 3.4 of the thesis
//! "Inverse kinematic optimization and MPC on a four-link hydraulic manipulator".
//!
//! `mpc-core` is a self-contained library: it depends on nalgebra and thiserror only (Clarabel,
//! serde and OSQP behind features) and knows nothing about hydraulics or arms. A machine
//! controller builds one [`Mpc`] at start-up; each control step then updates the model and the
//! references, solves, and applies the first input. Steps allocate nothing.
//!
//! # The problem
//!
//! For a discrete linear model (eq 3.58, possibly different at every stage)
//! `x_{k+1} = A_k x_k + B_k u_k`, `x_0` the measured state (eq 3.59) and `u_{-1}` the last
//! applied input, each step solves over the horizon `N`
//!
//! ```text
//! min  sum_{k=1}^{N-1} (x_k - r_k)' Q (x_k - r_k)  +  (x_N - r_N)' P_f (x_N - r_N)   (2.74, 3.67)
//!    + sum_{k=0}^{N-1} (u_k - v_k)' R (u_k - v_k)  +  (u_k - u_{k-1})' S (u_k - u_{k-1})   (3.68-3.70)
//!    + sum_k  Lambda eps_k^2 + rho eps_k                                         (3.73)
//! s.t. x_{k+1} = A_k x_k + B_k u_k,                      k = 0..N-1               (2.67-2.70)
//!      x_min - eps_k <= x_k <= x_max + eps_k,  eps_k >= 0,  k = 1..N               (3.61, 3.62)
//!      u_min <= u_k <= u_max                               (hard; soft as 3.60 on request)
//!      sum_i |u_{k,i}| <= c  (via phi_{k,i} >= +-u_{k,i}, sum_i phi_{k,i} <= c)     (3.63-3.66)
//! ```
//!
//! over the uncondensed decision vector of states, inputs, slacks and auxiliaries (eq 2.66):
//! `r_k` is the state reference (the deviation-state form of eq 3.67), `v_k` an optional input
//! reference (zero as in the thesis), `c` the total limit (the pump flow `Q_p,max` of a hydraulic
//! machine). A continuous model `(A_c, B_c)` is discretised by zero-order hold, exactly, through
//! the matrix exponential of the augmented matrix (eqs 2.63-2.65; [`discretize_zoh`],
//! [`Discretizer`], [`Mpc::set_continuous_model`]).
//!
//! Two changes to the thesis's formulation, both exact reformulations or strict improvements:
//! - The slack penalty has a linear term `rho` besides the quadratic `Lambda`. With the quadratic
//!   term alone the solver uses a little slack whenever a limit is active; with the linear term
//!   large enough (an exact penalty), the slack is zero whenever the problem is feasible without
//!   it, and the soft problem then has exactly the hard problem's solution. The default `rho`
//!   is automatic ([`SlackPenalty::linear`]).
//! - The input box is hard by default (softening it, eq 3.60, is available through
//!   [`MpcConfig::input_slack`]). A valve cannot deliver more than its limit, the input box and
//!   the total limit are checked to be jointly feasible when the controller is built, and the
//!   state box is soft, so the QP is always feasible: softening the inputs buys nothing and would
//!   let the plan use inputs the plant cannot produce. The total limit is hard for the same
//!   reason.
//!
//! # Main types
//!
//! - [`MpcConfig`]: dimensions, horizon, weights ([`Weight`]), limits ([`Limits`]), slack
//!   penalties ([`SlackPenalty`]), optional scales and model sparsity ([`ModelPattern`]).
//! - [`SolverSettings`]: backend ([`Backend`]), tolerance, iteration and time limits, fallback
//!   ([`Fallback`]).
//! - [`CondensedQp`] ([`Mpc::export_qp`]): a step's QP written out in condensed dense form, with
//!   its exact solution and KKT certificate ([`CondensedQp::certified_solution`], [`certify`]).
//! - [`Mpc`]: the controller. [`Mpc::solve`] returns a [`Solution`] or a [`Failure`];
//!   [`Mpc::solve_into`] writes the input to apply (the solution's or the fallback) into a
//!   buffer of yours and returns a [`SolveInfo`]. [`Mpc::set_time_limit`],
//!   [`Mpc::set_max_iterations`] and [`Mpc::forget_previous_solution`] change a running
//!   controller without rebuilding it.
//!
//! # Example: one hydraulic cylinder
//!
//! The first-order model of eq 3.26: state `[L, Q]` (cylinder length in m, valve flow in m^3/s),
//! input the valve flow reference `u` (m^3/s): `L' = Q / A_c`, `Q' = (u - Q) / tau_v`.
//!
//! ```
//! use mpc_core::nalgebra::DMatrix;
//! use mpc_core::{Limits, Mpc, MpcConfig, SolverSettings, Weight};
//!
//! let (area, tau, h) = (1.963e-3, 0.1, 0.02); // m^2, s, s
//! let config = MpcConfig {
//!     horizon: 10,
//!     state_weight: Weight::Diagonal(vec![1e3, 1e6]),
//!     input_weight: Weight::Scalar(1.0),
//!     input_rate_weight: Weight::Scalar(1e6),
//!     state_limits: Some(Limits::new(vec![1.2, -4.6e-4], vec![1.55, 4.6e-4])),
//!     input_limits: Some(Limits::symmetric(&[4.6e-4])),
//!     ..MpcConfig::new(2, 1)
//! };
//! let mut mpc = Mpc::new(config, SolverSettings::default())?;
//! let a_c = DMatrix::from_row_slice(2, 2, &[0.0, 1.0 / area, 0.0, -1.0 / tau]);
//! let b_c = DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / tau]);
//! mpc.set_continuous_model(&a_c, &b_c, h)?;
//! mpc.set_constant_reference(&[1.5, 0.0])?; // extend to 1.5 m and stop there
//!
//! let (mut x, mut u) = (vec![1.3, 0.0], vec![0.0]);
//! for _ in 0..200 {
//!     u = match mpc.solve(&x, &u) {
//!         Ok(solution) => solution.first_input().to_vec(),
//!         Err(failure) => failure.fallback_input.to_vec(), // always admissible
//!     };
//!     // The plant (here: the model itself, integrated exactly over h).
//!     let (a, b) = mpc_core::discretize_zoh(&a_c, &b_c, h)?;
//!     let next = &a * mpc_core::nalgebra::DVector::from_column_slice(&x) + &b * u[0];
//!     x = next.as_slice().to_vec();
//!     assert!(u[0].abs() <= 4.6e-4);
//! }
//! assert!((x[0] - 1.5).abs() < 1e-3, "settled at {} m", x[0]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! `examples/worst_case.rs` runs the thesis-sized problem (four cylinders, pump limit, area
//! scheduled on the flow direction) in closed loop under random joystick sessions:
//! `cargo run --release -p mpc-core --example worst_case`.
//!
//! # Infeasibility and failure
//!
//! - The state limits are soft, so the QP always has a solution. When the state box cannot be met
//!   (a measured state already outside it, or a reference that drives the state out faster than
//!   the inputs can follow), the plan uses slack: [`Solution::max_slack`] and
//!   [`Solution::state_slack`] say how much, in the state's units.
//! - [`Mpc::solve_into`] is the shortest safe loop: whatever happens it writes an admissible
//!   input into your buffer and tells you which one it wrote.
//! - Every returned first input is finite and admissible: inside the input box and within the
//!   total limit (it is projected onto them; the correction, zero or at the solver's tolerance, is
//!   [`Solution::first_input_correction`]).
//! - A step fails, returning a [`Failure`] with an [`Error`] and a fallback input, when its data
//!   is bad (wrong size, NaN or infinite state, reference, model or previous input; a model stage
//!   never set), or when the solver stops without a solution: iteration limit, the time limit of
//!   [`SolverSettings::time_limit`], numerical trouble. The fallback follows
//!   [`SolverSettings::fallback`] (by default [`Fallback::Hold`]: zero input, i.e. zero flow,
//!   the cylinders hold still) and is projected onto the input limits, so it is always safe to
//!   apply. A setter given bad data leaves its stage marked invalid, so a caller that ignores the
//!   setter's error still gets a failure (not a solution for stale data) until it sets that stage
//!   again.
//! - Configuration errors ([`Mpc::new`], [`MpcConfig::validate`]) name the field and the value.
//!
//! # Solvers
//!
//! The default, [`Backend::Auto`], takes the exact active set below wherever it applies
//! (condensed, [`Backend::ActiveSet`], up to [`CONDENSED_VARIABLES_MAX`] inputs over the
//! horizon; stage-wise, [`Backend::RiccatiActiveSet`], beyond) and the Riccati interior point
//! otherwise; [`Mpc::backend`] tells which one runs.
//! [`Backend::Riccati`] is an interior-point method written for this structure:
//! Mehrotra predictor-corrector steps whose Newton systems are solved by a Riccati recursion over
//! the horizon, with the slacks, the total-limit auxiliaries and the move-suppression coupling
//! eliminated stage by stage; it never forms the whole QP and allocates nothing per step. In a
//! receding-horizon loop it starts each solve from the previous solution shifted by one stage
//! ([`RiccatiSettings::warm_start`]).
//! [`Backend::ActiveSet`] is exact: a dual active-set method (in the manner of DAQP) on the
//! condensed problem, the states eliminated, the total limit written as its `2^m` sign rows per
//! stage (a strictly convex form without auxiliaries), the soft bounds' slacks brought in only
//! when their row is violated; the working set's `L D L'` factor is updated row by row and
//! kept from step to step while the model is unchanged, and each solve starts from the previous
//! working set. It stops at the optimum up to rounding (settings: [`ActiveSetSettings`]).
//! [`Backend::RiccatiActiveSet`] runs the same iteration on the stage-wise problem: the
//! Hessian in the inputs is factorised by a Riccati recursion over the horizon instead of
//! being formed and factorised densely, a row's transform is the recursion's backward pass
//! from the row's stage, and the dual Hessian's products stop at the earlier of two rows'
//! stages, so a model change costs time linear in `N` (plus the working set's rows), where the
//! condensed factor costs `N^3`. Its warm start is the previous working set by stage or
//! moved one stage earlier with the horizon, as detected from the last steps
//! ([`WorkingSetShift`]).
//! `Backend::Clarabel` (feature `clarabel`, on by default) solves the sparse uncondensed QP with
//! Clarabel, set up once (presolve off) and updated in place each step (`update_A` when the
//! model changed, `update_q`, `update_b`). `Backend::Osqp` (feature `osqp`) gives the same
//! sparse QP to OSQP. Settings that only one backend reads live in that backend's struct
//! ([`RiccatiSettings`], [`ActiveSetSettings`], [`ClarabelSettings`], [`OsqpSettings`]). All
//! solve the same scaled problem; the crate's benchmark (`cargo bench -p mpc-core`, with
//! `--features osqp` for OSQP) compares them on the thesis-sized problem.
//!
//! # Units and scaling
//!
//! Weights, limits and references are in your model's units (the thesis: SI, flows around
//! 1e-4 m^3/s with weights of 1e6). Internally every state and input is divided by a scale (its
//! largest bound magnitude unless given) and the cost by its largest scaled weight, so the solver
//! sees numbers of order one; results are returned in your units.
//!
//! # Features
//!
//! - `clarabel` (default): the Clarabel backend. Without it (`default-features = false`) the
//!   crate builds and tests with nalgebra and thiserror alone; [`Backend`] is
//!   `#[non_exhaustive]`, so a `match` on it in your crate keeps compiling when a feature adds
//!   a variant.
//! - `serde`: `Serialize`/`Deserialize` for the configuration and settings (unknown fields are
//!   rejected; validate after loading).
//! - `osqp`: the OSQP backend (builds OSQP 0.6 from source; needs cmake).

mod active_set;
#[cfg(feature = "clarabel")]
mod backend_clarabel;
#[cfg(feature = "osqp")]
mod backend_osqp;
mod certify;
mod condensed_qp;
mod config;
mod controller;
mod dense;
mod discretize;
mod error;
mod footprint;
mod problem;
mod projection;
mod riccati;
mod solution;
#[cfg(any(feature = "clarabel", feature = "osqp"))]
mod sparse_qp;

/// The dense factorisations of the exact active set, public so that they can be measured
/// against other libraries' (`benches/factorisations.rs` compares them with faer's and
/// nalgebra's) and used on their own. Both factorise a symmetric positive definite matrix in
/// place (its lower triangle), allocate nothing, and return the failing pivot on a matrix that
/// is not positive definite.
pub mod kernels {
    pub use crate::active_set::condense::cholesky_by_supports;
    pub use crate::dense::{NotPositiveDefinite, cholesky};
}

pub use certify::{CertifiedSolution, KktCertificate, certify};
pub use condensed_qp::{CondensedQp, RowKind};
pub use config::{
    ActiveSetSettings, Backend, ClarabelSettings, DEFAULT_MEMORY_LIMIT, DEFAULT_WORK_LIMIT,
    Fallback, INFINITE_BOUND, Limits, ModelPattern, MpcConfig, OsqpSettings, RiccatiSettings,
    SlackPenalty, SolverSettings, Weight, WorkingSetShift,
};
pub use controller::Mpc;
pub use discretize::{Discretizer, discretize_zoh};
pub use error::Error;
pub use footprint::{ALLOCATION_OVERHEAD, CONDENSED_VARIABLES_MAX, Footprint, Resource, footprint};
/// The linear-algebra crate of this API (matrices are `nalgebra::DMatrix<f64>`).
pub use nalgebra;
pub use solution::{Failure, Solution, SolveInfo, SolveStatus};
