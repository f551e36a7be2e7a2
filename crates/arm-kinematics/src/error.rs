//! The error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong when loading a robot description or evaluating its kinematics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The file could not be read, or its text is not valid RON for a robot description
    /// (syntax, unknown or missing field, wrong type): the message names the file, line and
    /// column and the full path of the field.
    #[error(transparent)]
    File(#[from] config_io::Error),
    /// A field has a value the model cannot use.
    #[error("invalid robot description: field `{field}` = {value}: {reason}")]
    Invalid {
        /// The field, as a path into the description (for example `linkages.joint1.length_max`).
        field: String,
        /// The offending value, formatted.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// An error in a named file (its text is the inner error's; no `source()`, so a chain
    /// printer shows it once).
    #[error("{}: {error}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What went wrong in it.
        error: Box<Error>,
    },
    /// A cylinder length for which the linkage triangles of the joint cannot be closed.
    #[error("cylinder {cylinder} length {length} m is outside the linkage domain: {reason}")]
    OutsideLinkage {
        /// Cylinder number, 1 to 4.
        cylinder: usize,
        /// The length \[m\].
        length: f64,
        /// Which triangle fails.
        reason: &'static str,
    },
    /// A joint angle that no cylinder length of the linkage can produce.
    #[error("joint {joint} angle {angle} rad is outside the linkage domain: {reason}")]
    OutsideJointRange {
        /// Joint number, 1 to 4.
        joint: usize,
        /// The angle \[rad\].
        angle: f64,
        /// Which triangle fails.
        reason: &'static str,
    },
    /// An input that is NaN or infinite.
    #[error("input `{name}` is not finite: {value}")]
    NonFinite {
        /// The argument, with the component index (for example `lengths[2]`).
        name: String,
        /// The value.
        value: f64,
    },
    /// The position-level inverse kinematics reached the target only outside the stroke box.
    #[error("the pose needs cylinder lengths {lengths:?} m, outside the stroke box")]
    OutsideStroke {
        /// The solution found \[m\].
        lengths: [f64; 4],
    },
    /// The position-level inverse kinematics did not reach the target.
    #[error(
        "inverse kinematics did not converge: task error {residual} after {iterations} iterations"
    )]
    NoConvergence {
        /// Norm of the remaining (x, z, pitch) error [m, m, rad mixed].
        residual: f64,
        /// Iterations spent.
        iterations: usize,
    },
}

impl Error {
    /// An [`Error::Invalid`] for `field` with the displayed `value`.
    pub(crate) fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

impl From<config_io::FieldError> for Error {
    fn from(e: config_io::FieldError) -> Self {
        Self::invalid(
            e.field,
            config_io::readable_number(e.value),
            e.expected.into_owned(),
        )
    }
}
