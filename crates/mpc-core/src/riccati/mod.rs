//! A primal-dual interior-point method for the MPC QP whose Newton systems are solved by a
//! Riccati recursion over the horizon.
//!
//! The scaled problem is the one of [`crate::problem`]. Every inequality is a row
//! `a_j' z <= b_j` with a slack `s_j > 0` and a multiplier `lambda_j > 0`; the method is
//! Mehrotra's predictor-corrector on the perturbed KKT conditions
//!
//! ```text
//! grad J(z) + A_eq' nu + A_in' lambda = 0,   A_eq z = b_eq,   A_in z + s = b_in,   s o lambda = mu
//! ```
//!
//! Structure used:
//! - the dynamics hold exactly at every iterate: the states are simulated from the inputs at
//!   the start, and each Newton direction satisfies the linearised (= exact) dynamics, so the
//!   equality multipliers never need to be stored (they are recovered by a backward costate
//!   recursion only to measure the dual residual);
//! - every inequality touches one stage; after eliminating the slack and multiplier steps its
//!   Hessian term `a_j (lambda_j / s_j) a_j'` is stage-local. The soft-constraint slacks `eps`
//!   (one per constrained variable) are eliminated per variable (a 2x2 Schur complement, which
//!   adds to the diagonal), the total-input auxiliaries `phi` per stage (diagonal plus rank one,
//!   by Sherman-Morrison, which adds a dense `m x m` term to the input block);
//! - move suppression couples `u_k` and `u_{k-1}`: the previous input is carried as an extra
//!   state `v_k = u_{k-1}` (with `v_0 = u_prev`), so the Newton system is a linear-quadratic
//!   control problem in `(x_k, v_k; u_k)` solved by the Riccati recursion with the block
//!   structure of the augmented model `[x; v]+ = [A 0; 0 0][x; v] + [B; I] u` written out.
//!
//! One iteration costs one Riccati factorisation (`O(N (n^3 + n^2 m + m^3))`) and two
//! back-substitutions; nothing is allocated after construction.
//!
//! The files: this one the iterate's storage ([`RiccatiBackend`] and its row groups);
//! `workspace.rs` its allocation from the problem's sizes (everything a solve touches is
//! allocated there, once); `ipm.rs` the interior-point loop (cold and warm starts, Mehrotra's
//! predictor-corrector, step lengths, the solution out); `residuals.rs` the residuals and
//! convergence measures of an iterate; `kkt.rs` the Newton system: the row weights, the
//! stage-local eliminations and the Riccati factorisation and solve.

mod ipm;
mod kkt;
mod residuals;
mod workspace;

use nalgebra::{DMatrix, DVector};

const UPPER: usize = 0;
const LOWER: usize = 1;
const SLACK: usize = 2;
/// Fraction of the distance to the boundary that a step may go.
const STEP_FRACTION: f64 = 0.99;
/// Reduced-accuracy factor on the tolerance.
const REDUCED_FACTOR: f64 = 100.0;
/// Smallest row slack and multiplier of a warm start (scaled units): the previous solution's
/// complementary pairs are pushed this far from zero so that the active set can change.
const WARM_START_THRESHOLD: f64 = 1e-2;
/// Smallest starting row slack and multiplier.
const MINIMUM_START: f64 = 1e-8;

/// Box rows of one group of variables (the states of stages `1..N`, or the inputs of stages
/// `0..N-1`), each row triple `[upper, lower, slack >= 0]` per (stage, slot).
#[derive(Debug, Clone)]
struct BoxGroup {
    slots: usize,
    /// Slot -> index of the variable in the state or input vector.
    variable: Vec<usize>,
    soft: bool,
    upper: Vec<f64>,
    lower: Vec<f64>,
    quadratic: Vec<f64>,
    linear: Vec<f64>,
    first_row: usize,
    /// Slack values and steps, `[stage * slots + slot]` (unused when hard).
    eps: Vec<f64>,
    d_eps: Vec<f64>,
    /// Elimination cache per (stage, slot): `1 / H_ee`, `H_ev`, and the linear term `g_e`.
    h_ee_inverse: Vec<f64>,
    h_ev: Vec<f64>,
    g_e: Vec<f64>,
}

/// The total-input rows of every stage: `c_i u_i - phi_i <= 0`, `-c_i u_i - phi_i <= 0`,
/// `sum_i phi_i <= 1`.
#[derive(Debug, Clone)]
struct TotalGroup {
    coefficient: Vec<f64>,
    first_row: usize,
    phi: Vec<f64>,
    d_phi: Vec<f64>,
    /// Elimination cache per stage: `1 / d_i`, `e_i` per input, `gamma`, `g_phi`.
    d_inverse: Vec<f64>,
    e: Vec<f64>,
    gamma: Vec<f64>,
    g_phi: Vec<f64>,
}

/// Convergence measures of an iterate.
#[derive(Debug, Clone, Copy)]
struct Measures {
    primal: f64,
    dual: f64,
    /// Magnitude of the terms of the dual residual (cost gradient, multipliers), for the relative
    /// dual criterion.
    dual_scale: f64,
    gap: f64,
    objective: f64,
}

/// The interior-point method's iterate, its directions and the Newton system's storage, for
/// one problem size (made by `new` in `workspace.rs`).
pub(crate) struct RiccatiBackend {
    n: usize,
    m: usize,
    horizon: usize,
    tolerance: f64,
    max_iterations: u32,
    /// Whether the iterate holds the solution of the previous step.
    has_previous: bool,
    /// Start from the previous solution (see [`crate::RiccatiSettings::warm_start`]).
    warm_start: bool,
    /// Scale of the bounds and of the linear cost terms, for the relative criteria.
    bound_scale: f64,
    linear_scale: f64,
    // Primal variables: u_k (k = 0..N-1), x_k (k = 0..N; x_0 fixed).
    u: Vec<DVector<f64>>,
    x: Vec<DVector<f64>>,
    du: Vec<DVector<f64>>,
    dx: Vec<DVector<f64>>,
    dv: DVector<f64>,
    states: BoxGroup,
    inputs: BoxGroup,
    total: Option<TotalGroup>,
    // Rows.
    active: Vec<bool>,
    active_count: usize,
    s: Vec<f64>,
    lambda: Vec<f64>,
    ds: Vec<f64>,
    dlambda: Vec<f64>,
    ds_affine: Vec<f64>,
    dlambda_affine: Vec<f64>,
    residual: Vec<f64>,
    complementarity: Vec<f64>,
    weight: Vec<f64>,
    inverse_s: Vec<f64>,
    y: Vec<f64>,
    /// 1 on active rows, 0 on inactive ones.
    activity: Vec<f64>,
    /// Row products `a_j' dz` of the current direction.
    product: Vec<f64>,
    // Gradients and costates (for the dual residual).
    gradient_x: Vec<DVector<f64>>,
    gradient_u: Vec<DVector<f64>>,
    costate: Vec<DVector<f64>>,
    // Newton system: diagonal state additions, dense input additions, linear terms.
    state_diagonal: Vec<DVector<f64>>,
    input_block: Vec<DMatrix<f64>>,
    linear_x: Vec<DVector<f64>>,
    linear_u: Vec<DVector<f64>>,
    // Riccati recursion.
    two_q: DMatrix<f64>,
    two_pf: DMatrix<f64>,
    two_r: DMatrix<f64>,
    two_s: DMatrix<f64>,
    pxx: Vec<DMatrix<f64>>,
    pxv: Vec<DMatrix<f64>>,
    pvv: Vec<DMatrix<f64>>,
    px: Vec<DVector<f64>>,
    pv: Vec<DVector<f64>>,
    /// Cholesky factor `L` of `H_uu` per stage.
    huu: Vec<DMatrix<f64>>,
    /// `L^-1 H_ux` per stage.
    yx: Vec<DMatrix<f64>>,
    /// `L^-1 H_uv` per stage.
    yv: Vec<DMatrix<f64>>,
    /// `L^-1 g_u` per stage (vector part).
    z: Vec<DVector<f64>>,
    two_r_plus_s: DMatrix<f64>,
    minus_two_s: DMatrix<f64>,
    work_nm: DMatrix<f64>,
    work_nn: DMatrix<f64>,
    work_nn_transposed: DMatrix<f64>,
    work_mn: DMatrix<f64>,
    work_mm: DMatrix<f64>,
    work_n: DVector<f64>,
    work_m: DVector<f64>,
}
