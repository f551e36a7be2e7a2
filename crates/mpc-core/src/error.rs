//! The crate's error type.

use crate::solution::SolveStatus;

/// Everything that can go wrong in `mpc-core`.
///
/// Configuration errors name the offending field and value; step errors (returned inside a
/// [`Failure`](crate::Failure) together with a safe fallback input) say which data was bad or how
/// the solver stopped. The type is small and `Clone`, and building one never allocates, so a failing
/// control step stays allocation-free.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A vector or matrix has the wrong size.
    #[error("`{field}` has {actual} entries, expected {expected}")]
    DimensionMismatch {
        /// Name of the field or argument.
        field: &'static str,
        /// The size that was expected.
        expected: usize,
        /// The size that was given.
        actual: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("`{field}[{index}]` = {value} is not finite")]
    NonFinite {
        /// Name of the field or argument.
        field: &'static str,
        /// Flat index of the entry (row-major for matrices; stage-major for horizon data).
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A scalar setting or an entry of a vector is outside its allowed range.
    #[error("`{field}[{index}]` = {value} is invalid: {reason}")]
    InvalidValue {
        /// Name of the field or argument.
        field: &'static str,
        /// Index of the entry (0 for scalars).
        index: usize,
        /// The offending value.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
    /// A weight matrix is not symmetric positive semidefinite (or, for the input weight, the
    /// combination `R + S` is not positive definite).
    #[error(
        "`{field}` must be symmetric positive {kind}; its smallest eigenvalue is {min_eigenvalue}"
    )]
    NotPositive {
        /// Name of the weight.
        field: &'static str,
        /// "semidefinite" or "definite".
        kind: &'static str,
        /// The smallest eigenvalue found (or the largest asymmetry for a non-symmetric matrix).
        min_eigenvalue: f64,
    },
    /// A lower bound is above its upper bound.
    #[error("`{field}[{index}]`: lower bound {lower} is above upper bound {upper}")]
    InvertedBounds {
        /// Name of the bound pair (`state_limits` or `input_limits`).
        field: &'static str,
        /// Index of the variable.
        index: usize,
        /// The lower bound.
        lower: f64,
        /// The upper bound.
        upper: f64,
    },
    /// The input box and the total-input limit have no common point: even the input closest to
    /// zero inside the box has `sum_i |u_i|` above the limit.
    #[error(
        "input limits leave no admissible input: the smallest sum |u_i| in the box is {minimum_total}, above total_input_limit = {total_input_limit}"
    )]
    NoAdmissibleInput {
        /// `sum_i min_{u_i in box} |u_i|`.
        minimum_total: f64,
        /// The configured total-input limit.
        total_input_limit: f64,
    },
    /// A horizon stage index is out of range.
    #[error("`{field}`: stage {stage} is out of range {first}..={last}")]
    StageOutOfRange {
        /// Name of the argument.
        field: &'static str,
        /// The index given.
        stage: usize,
        /// First valid stage.
        first: usize,
        /// Last valid stage.
        last: usize,
    },
    /// An entry of a model matrix is non-zero outside the sparsity pattern declared when the
    /// controller was built (see [`ModelPattern`](crate::ModelPattern)).
    #[error("`{field}` entry ({row}, {col}) = {value} is outside the declared sparsity pattern")]
    OutsidePattern {
        /// `model_a` or `model_b`.
        field: &'static str,
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// Its value.
        value: f64,
    },
    /// Data that a step needs was never given (for example the model of a stage).
    #[error("`{field}` of stage {stage} has not been set")]
    MissingData {
        /// What is missing.
        field: &'static str,
        /// The stage.
        stage: usize,
    },
    /// The problem is too large: the estimate of its memory or of its work per step
    /// ([`footprint`](crate::footprint)) exceeds [`SolverSettings::memory_limit`] or
    /// [`SolverSettings::work_limit`](crate::SolverSettings::work_limit). Nothing was allocated.
    /// `field` is the size that makes it large (`horizon`, `state_dimension` or
    /// `input_dimension`), so a caller can report its own name for it.
    ///
    /// [`SolverSettings::memory_limit`]: crate::SolverSettings::memory_limit
    #[error(
        "`{field}` = {value} is too large: the problem needs about {estimate:.3e} of {resource}, above the limit of {limit:.3e}"
    )]
    TooLarge {
        /// The configuration field that makes the problem large.
        field: &'static str,
        /// Its value.
        value: usize,
        /// Which estimate is over its limit.
        resource: crate::Resource,
        /// The estimate.
        estimate: f64,
        /// The limit it exceeds.
        limit: f64,
    },
    /// The QP solver could not be set up (this happens only when a controller is built).
    #[error("QP solver setup failed: {0}")]
    SolverSetup(&'static str),
    /// The QP solver stopped without a solution of the requested accuracy.
    #[error("QP solver stopped with status {status:?} after {iterations} iterations")]
    SolverFailed {
        /// How the solver stopped.
        status: SolveStatus,
        /// Iterations done.
        iterations: u32,
    },
    /// The solver reported success but its first input is not finite.
    #[error("QP solver returned a non-finite first input")]
    NonFiniteSolution,
}
