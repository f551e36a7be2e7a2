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
    /// The hydraulic plant rejected its parameters or inputs, or its integration failed.
    #[error(transparent)]
    Hydraulics(#[from] hydro_model::Error),
    /// A parameter name that a study does not know.
    #[error("unknown parameter `{name}`; expected one of: {expected}")]
    UnknownParameter {
        /// The name given.
        name: String,
        /// The accepted names, comma separated.
        expected: String,
    },
    /// A file could not be parsed; `message` holds line and column where known.
    #[error("{source_name}: {message}")]
    Parse {
        /// File name (or `<string>`).
        source_name: String,
        /// Parser message with position, or the rejected field.
        message: String,
    },
    /// A file could not be read.
    #[error("reading {path}: {message}")]
    Io {
        /// The path that failed.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// The robot description or its kinematics failed.
    #[error("kinematics: {0}")]
    Kinematics(#[from] arm_kinematics::Error),
    /// The arm's dynamics failed.
    #[error("dynamics: {0}")]
    Dynamics(#[from] arm_dynamics::Error),
    /// The IK rejected its settings or input.
    #[error("ik: {0}")]
    Ik(#[from] ik_qp::Error),
    /// The MPC rejected its settings or data.
    #[error("mpc: {0}")]
    Mpc(#[from] mpc_core::Error),
    /// The sensitivity method rejected its settings or sizes.
    #[error("sensitivity: {0}")]
    Sensitivity(#[from] sensitivity::Error),
    /// A metric could not be computed from the given series.
    #[error("metric: {0}")]
    Metric(String),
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

/// Result type of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
