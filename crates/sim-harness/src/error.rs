//! The error type of the harness.

use thiserror::Error;

/// Everything that can go wrong while loading a scenario or running a simulation.
#[derive(Debug, Error)]
pub enum Error {
    /// A setting has a value outside its domain.
    #[error("invalid value for `{field}`: {value} (expected {expected})")]
    Invalid {
        /// The setting's path, e.g. `operator.side_m`.
        field: String,
        /// The offending value.
        value: f64,
        /// What would have been accepted.
        expected: String,
    },
}

impl Error {
    /// An [`Error::Invalid`] for `field`.
    pub fn invalid(field: impl Into<String>, value: f64, expected: impl Into<String>) -> Self {
        Self::Invalid {
            field: field.into(),
            value,
            expected: expected.into(),
        }
    }
}
