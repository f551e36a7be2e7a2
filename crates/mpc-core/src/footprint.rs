//! What a configuration costs before anything is built: an upper estimate of the bytes a
//! controller allocates ([`Mpc::new`](crate::Mpc::new) and its first solves) and of the
//! floating-point work of one step, per backend.
//!
//! [`Mpc::new`](crate::Mpc::new) checks both against [`SolverSettings::memory_limit`] and
//! [`SolverSettings::work_limit`] before it allocates anything that grows with the problem, and
//! refuses with [`Error::TooLarge`] naming the field that makes the problem large (`horizon`,
//! `state_dimension` or `input_dimension`) and its value, so that a caller can name its own
//! field instead. The estimate reads only the configuration's sizes (dimensions, horizon, which
//! variables are bounded, whether a total limit is set), never its matrices.
//!
//! The byte counts mirror the buffers each backend allocates, with every allocation counted at
//! its requested size plus [`ALLOCATION_OVERHEAD`]; the temporaries of the set-up (the weight
//! checks) are included. `tests/footprint.rs` checks with a counting allocator that the estimate
//! bounds what [`Mpc::new`](crate::Mpc::new) and a first solve really allocate, and is not far
//! above it. The work is an order of magnitude: floating-point operations of a step whose model
//! changed, with the iterations a warm-started tracking step typically takes.

use crate::Error;
use crate::config::{Backend, INFINITE_BOUND, MpcConfig, SolverSettings};

/// Bytes counted per allocation on top of the requested size (the headers of the matrices and
/// vectors that hold it, rounded up).
pub const ALLOCATION_OVERHEAD: f64 = 64.0;

/// Largest number of inputs for which the exact active set writes the total limit as its
/// `2^m` sign rows.
const SIGN_ROW_INPUTS: usize = crate::condensed_qp::MAX_SIGN_ROW_INPUTS;

/// The estimated cost of a configuration with one backend (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// The backend the estimate is for ([`Backend::Auto`] resolved).
    pub backend: Backend,
    /// Bytes the controller allocates when it is built and on its first solves (an upper
    /// estimate).
    pub bytes: f64,
    /// Floating-point operations of one step that rebuilds the model (an order of magnitude).
    pub work: f64,
}

/// What resource an estimate exceeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resource {
    /// Bytes, against [`SolverSettings::memory_limit`].
    Memory,
    /// Floating-point operations per step, against [`SolverSettings::work_limit`].
    Work,
}

impl std::fmt::Display for Resource {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.write_str(match self {
            Resource::Memory => "memory (bytes)",
            Resource::Work => "work per step (floating-point operations)",
        })
    }
}

/// The sizes an estimate reads.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    n: f64,
    m: f64,
    horizon: f64,
    /// States with a finite bound (each carries a slack).
    soft_states: f64,
    /// Inputs with a finite bound.
    bounded_inputs: f64,
    /// Whether the input box is softened.
    soft_inputs: bool,
    total: bool,
}

impl Sizes {
    fn of(config: &MpcConfig) -> Self {
        let bounded = |limits: Option<&crate::Limits>, dimension: usize| {
            limits.map_or(0, |limits| {
                (0..dimension)
                    .filter(|&i| {
                        limits.lower.get(i).is_some_and(|v| *v > -INFINITE_BOUND)
                            || limits.upper.get(i).is_some_and(|v| *v < INFINITE_BOUND)
                    })
                    .count()
            }) as f64
        };
        Self {
            n: config.state_dimension as f64,
            m: config.input_dimension as f64,
            horizon: config.horizon as f64,
            soft_states: bounded(config.state_limits.as_ref(), config.state_dimension),
            bounded_inputs: bounded(config.input_limits.as_ref(), config.input_dimension),
            soft_inputs: config.input_slack.is_some(),
            total: config.total_input_limit.is_some(),
        }
    }

    fn soft_inputs(&self) -> f64 {
        if self.soft_inputs {
            self.bounded_inputs
        } else {
            0.0
        }
    }
}

/// `count` allocations of `words` f64 each.
fn words(count: f64, words: f64) -> f64 {
    count * (8.0 * words + ALLOCATION_OVERHEAD)
}

/// What every backend shares: the scaled problem and the set-up's temporaries, the step data,
/// the solutions, the caches of [`Mpc`](crate::Mpc).
fn common_bytes(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let error = std::mem::size_of::<Option<Error>>() as f64;
    // ProblemData with the weight checks' temporaries (transposes, sums, eigenvalues).
    let problem = words(40.0, n * n) + words(60.0, m * m) + words(40.0, n + m) + 2.0 * n * n;
    let step_data = words(horizon, n * n) + words(horizon, n * m) + words(2.0 * horizon, n + m);
    let scaled = words(4.0 * horizon, n + m);
    let solution = words(6.0, horizon * (n + m));
    let cache = words(horizon, n * n) + words(horizon, n * m);
    let errors = 3.0 * (horizon * error + ALLOCATION_OVERHEAD);
    let discretizer = words(4.0, (n + m) * (n + m)) + words(2.0, n * n + n * m);
    problem + step_data + scaled + solution + cache + errors + discretizer + words(8.0, m)
}

/// The Riccati interior point's rows: box triples of the soft states and the bounded inputs,
/// and the `2m + 1` total-limit rows per stage.
fn riccati_rows(s: &Sizes) -> f64 {
    let total = if s.total { 2.0 * s.m + 1.0 } else { 0.0 };
    s.horizon * (3.0 * s.soft_states + 3.0 * s.bounded_inputs + total)
}

fn riccati_bytes(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let rows = riccati_rows(s);
    let stages = horizon + 1.0;
    // 13 f64 and one flag per row.
    let row_vectors = words(13.0, rows) + rows + ALLOCATION_OVERHEAD;
    let groups =
        words(10.0, horizon * (s.soft_states + s.bounded_inputs)) + words(8.0, horizon * m);
    let per_stage = words(stages, n * n)
        + words(2.0 * stages, n * m)
        + words(4.0 * stages, m * m)
        + words(10.0 * stages, n + m);
    let small = words(12.0, (n + m) * (n + m));
    row_vectors + groups + per_stage + small
}

fn riccati_work(s: &Sizes) -> f64 {
    let (n, m) = (s.n, s.m);
    let per_stage = 4.0 * n * n * n + 8.0 * n * n * m + 6.0 * n * m * m + m * m * m;
    let per_iteration = s.horizon * per_stage + 60.0 * riccati_rows(s);
    // Warm-started tracking steps take 5-15 iterations.
    15.0 * per_iteration
}

/// The dual active set's working-set capacity: every variable of `U` plus two rows per soft
/// row (the row and its slack's bound).
fn active_set_capacity(s: &Sizes) -> f64 {
    let soft_rows = 2.0 * s.horizon * (s.soft_states + s.soft_inputs());
    s.horizon * s.m + 2.0 * soft_rows
}

fn active_set_bytes(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let variables = horizon * m;
    let capacity = active_set_capacity(s);
    let totals = if s.total { 2f64.powf(m) } else { 0.0 };
    let row_count = horizon * (2.0 * m + totals + 2.0 * n);
    let condensed = words(horizon, n * variables)
        + words(2.0, variables * variables)
        + words(horizon + 2.0, n)
        + words(4.0, variables)
        + words(1.0, n * variables);
    let catalogue = words(8.0, n + m) + totals;
    let dual = words(1.0, capacity * capacity / 2.0)
        + words(10.0, capacity)
        + capacity * 104.0
        + words(1.0, capacity * variables)
        + 2.0 * (4.0 * row_count + ALLOCATION_OVERHEAD)
        + words(3.0, variables)
        + words(horizon, n);
    condensed + catalogue + dual
}

fn active_set_work(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let variables = horizon * m;
    // Gamma, H (lower triangle) and its Cholesky factor on a model change.
    let rebuild = horizon * horizon * m * n * n
        + horizon * horizon * horizon * m * m * n / 3.0
        + variables * variables * variables / 3.0;
    // Ten working-set changes, each a forward substitution and products with the set.
    rebuild + 10.0 * 4.0 * variables * variables
}

/// The stage-wise active set's working-set capacity (its `stagewise_capacity`).
fn stagewise_capacity(s: &Sizes) -> f64 {
    s.horizon * s.m + 2.0 * s.horizon * (s.soft_states + s.soft_inputs())
}

fn stagewise_bytes(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let variables = horizon * m;
    let capacity = stagewise_capacity(s);
    let totals = if s.total { 2f64.powf(m) } else { 0.0 };
    let row_count = horizon * (2.0 * m + totals + 2.0 * n);
    let factor = words(horizon, n * n)
        + words(2.0 * horizon, n * m)
        + words(2.0 * horizon, m * m)
        + words(16.0, (n + m) * (n + m))
        + words(3.0, variables)
        + words(1.0, horizon * n)
        + words(8.0, n + m);
    let catalogue = words(8.0, n + m) + totals;
    let dual = words(1.0, capacity * capacity / 2.0)
        + words(10.0, capacity)
        + capacity * 120.0
        + words(1.0, capacity * variables)
        + 2.0 * (4.0 * row_count + ALLOCATION_OVERHEAD)
        + words(3.0, variables)
        + words(horizon, n);
    factor + catalogue + dual
}

fn stagewise_work(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let stage = n + m;
    let recursion = horizon * (4.0 * n * n * n + 8.0 * n * n * m + 6.0 * n * m * m + m * m * m);
    // A working set of about one row per input and stage, each re-transformed over half the
    // horizon on a model change; ten changes of the set, each a transform, products with the
    // set and a forward pass.
    let rows = 0.5 * horizon * m;
    let pass = horizon * 4.0 * stage * stage;
    recursion + rows * 0.5 * pass + 10.0 * (2.0 * pass + rows * horizon * m)
}

/// The sparse QP of the general solvers (Clarabel, OSQP): variables and nonzeros, and what
/// their factorisations hold, as a multiple of the KKT matrix's nonzeros.
#[cfg(any(feature = "clarabel", feature = "osqp"))]
fn sparse_bytes(s: &Sizes) -> f64 {
    let (n, m, horizon) = (s.n, s.m, s.horizon);
    let total = if s.total { m + 1.0 } else { 0.0 };
    let variables = horizon * (n + m + s.soft_states + s.soft_inputs() + total);
    let nonzeros = horizon
        * (n * n
            + n * m
            + 2.0 * n
            + m * m
            + 6.0 * (s.soft_states + s.bounded_inputs)
            + 4.0 * total);
    // The triplets, the CSC matrices and the KKT factor with its fill (banded by stage).
    words(64.0, nonzeros) + words(64.0, variables) + 48.0 * 8.0 * horizon * (n + 2.0 * m).powi(2)
}

#[cfg(any(feature = "clarabel", feature = "osqp"))]
fn sparse_work(s: &Sizes) -> f64 {
    let (n, m) = (s.n, s.m);
    // A banded LDL per iteration, about 15 iterations.
    15.0 * s.horizon * 4.0 * (2.0 * n + 3.0 * m).powi(3)
}

/// Whether [`Backend::ActiveSet`] takes this configuration, read from the configuration alone
/// (what [`Backend::Auto`] decides on): a positive quadratic weight on every soft bound (or the
/// automatic one), and at most 12 inputs with a total limit.
pub(crate) fn active_set_applies(config: &MpcConfig) -> bool {
    let positive = |penalty: &crate::SlackPenalty| match &penalty.quadratic {
        None => true,
        Some(crate::Weight::Scalar(value)) => *value > 0.0,
        Some(crate::Weight::Diagonal(values)) => values.iter().all(|value| *value > 0.0),
        Some(crate::Weight::Matrix(_)) => false,
    };
    positive(&config.state_slack)
        && config.input_slack.as_ref().is_none_or(positive)
        && (config.total_input_limit.is_none() || config.input_dimension <= SIGN_ROW_INPUTS)
}

/// The largest condensed problem (`horizon * input_dimension` variables) on which
/// [`Backend::Auto`] takes the condensed active set; beyond it the stage-wise one. Up to 64
/// variables the condensed Hessian is factorised by its supports and the two run equally fast
/// (the thesis's 40: 0.93 of the median, 0.93 of the p99, side by side in `benches/scaling.rs`),
/// and the condensed one bounds its worst step lower (300 iterations against 896 on the 100 000
/// random steps of `examples/worst_case.rs`); from 80 variables on the stage-wise one is faster
/// (0.79 of the condensed median at 80, 0.22 at 320; the crate's README).
pub const CONDENSED_VARIABLES_MAX: usize = 64;

/// The backend [`Backend::Auto`] chooses for `config`; any other backend unchanged.
pub(crate) fn resolve(backend: Backend, config: &MpcConfig) -> Backend {
    match backend {
        Backend::Auto
            if active_set_applies(config)
                && config.horizon.saturating_mul(config.input_dimension)
                    <= CONDENSED_VARIABLES_MAX =>
        {
            Backend::ActiveSet
        }
        Backend::Auto if active_set_applies(config) => Backend::RiccatiActiveSet,
        Backend::Auto => Backend::Riccati,
        chosen => chosen,
    }
}

/// The estimate for `config` solved by `backend` ([`Backend::Auto`] is resolved as
/// [`Mpc::new`](crate::Mpc::new) resolves it). Reads only the sizes of the configuration, so it
/// is cheap and allocates nothing, whatever the sizes.
pub fn footprint(config: &MpcConfig, backend: Backend) -> Footprint {
    estimate(&Sizes::of(config), resolve(backend, config))
}

fn estimate(sizes: &Sizes, backend: Backend) -> Footprint {
    let (bytes, work) = match backend {
        Backend::ActiveSet => (active_set_bytes(sizes), active_set_work(sizes)),
        Backend::RiccatiActiveSet => (stagewise_bytes(sizes), stagewise_work(sizes)),
        #[cfg(feature = "clarabel")]
        Backend::Clarabel => (sparse_bytes(sizes), sparse_work(sizes)),
        #[cfg(feature = "osqp")]
        Backend::Osqp => (sparse_bytes(sizes), sparse_work(sizes)),
        _ => (riccati_bytes(sizes), riccati_work(sizes)),
    };
    Footprint {
        backend,
        bytes: common_bytes(sizes) + bytes,
        work,
    }
}

/// Refuses a configuration whose estimate exceeds the settings' limits, naming the field that
/// makes it large: `horizon` if the problem fits with a horizon of one step, else the larger
/// of the dimensions.
pub(crate) fn check(config: &MpcConfig, settings: &SolverSettings) -> Result<Footprint, Error> {
    let backend = resolve(settings.backend, config);
    let sizes = Sizes::of(config);
    let over = |footprint: &Footprint| {
        if let Some(limit) = settings.memory_limit
            && footprint.bytes > limit as f64
        {
            Some((Resource::Memory, footprint.bytes, limit as f64))
        } else if let Some(limit) = settings.work_limit
            && footprint.work > limit
        {
            Some((Resource::Work, footprint.work, limit))
        } else {
            None
        }
    };
    let footprint = estimate(&sizes, backend);
    let Some((resource, value, limit)) = over(&footprint) else {
        return Ok(footprint);
    };
    let one_step = Sizes {
        horizon: 1.0,
        ..sizes
    };
    let (field, size) = if over(&estimate(&one_step, backend)).is_none() {
        ("horizon", config.horizon)
    } else if config.state_dimension >= config.input_dimension {
        ("state_dimension", config.state_dimension)
    } else {
        ("input_dimension", config.input_dimension)
    };
    Err(Error::TooLarge {
        field,
        value: size,
        resource,
        estimate: value,
        limit,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_horizon_of_a_thousand_on_the_active_set_is_the_ten_gigabytes_it_tried() {
        let mut config = MpcConfig::new(8, 4);
        config.horizon = 1000;
        config.state_limits = Some(crate::Limits::symmetric(&[1.0; 8]));
        config.input_limits = Some(crate::Limits::symmetric(&[1.0; 4]));
        config.total_input_limit = Some(2.0);
        let estimate = footprint(&config, Backend::ActiveSet);
        // The working set's factor, which is what the allocation failed on, (N m + 4 N n)^2 f64
        // = 36000^2 * 8 bytes = 10.4 GB unpacked, now packed: 5.2 GB; its transformed rows
        // add 1.2 GB.
        assert!(
            estimate.bytes > 6.3e9 && estimate.bytes < 7.0e9,
            "{}",
            estimate.bytes
        );
    }
}
