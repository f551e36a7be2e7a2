//! The crate's error type.

/// Everything that can go wrong in `hydro-model`: bad parameters or inputs (named by field, with
/// the offending value), unreadable parameter files, and failed integrations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter has an impossible value.
    #[error("invalid hydraulic parameter `{field}` = {}: {reason}", config_io::readable_number(*value))]
    InvalidParameter {
        /// Path of the field, for example `actuators[0].cylinder.rod_side_area`.
        field: String,
        /// The rejected value (SI units).
        value: f64,
        /// What was expected.
        reason: std::borrow::Cow<'static, str>,
    },
    /// The parameter set is inconsistent as a whole (for example no actuator at all, or a
    /// changed number of actuators on a running simulator).
    #[error("invalid hydraulic parameters: {0}")]
    InvalidStructure(String),
    /// A parameter file holds a value the model cannot use (the message names the field).
    #[error("{source_name}: {message}")]
    Parse {
        /// File name (or `<string>`).
        source_name: String,
        /// What is wrong, naming the field.
        message: String,
    },
    /// A parameter file could not be read or is not valid RON for the parameters (the message
    /// names the file, line and column and the field's path).
    #[error(transparent)]
    File(#[from] config_io::Error),
    /// An input given to the plant is unusable (NaN, infinite, wrong index or length).
    #[error("invalid plant input `{field}` = {value}: {reason}")]
    InvalidInput {
        /// Which input, for example `valve_commands[2]`.
        field: String,
        /// The rejected value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// A Table 3.1 parameter name that [`crate::HydraulicParameters::set_table_3_1`] does not
    /// know.
    #[error("unknown Table 3.1 parameter `{name}`; expected one of: {expected}")]
    UnknownParameter {
        /// The name given.
        name: String,
        /// The accepted names, comma separated.
        expected: String,
    },
    /// A per-actuator Table 3.1 parameter read from a system whose actuators disagree on it
    /// ([`crate::HydraulicParameters::get_table_3_1`]).
    #[error(
        "Table 3.1 parameter `{name}` differs between actuators (actuators[0]: {first}, \
         actuators[{index}]: {value}); read it per actuator"
    )]
    ParameterDiffers {
        /// The study name, for example `m_p`.
        name: String,
        /// Actuator 0's value (SI).
        first: f64,
        /// The first actuator that differs.
        index: usize,
        /// Its value (SI).
        value: f64,
    },
    /// The stiff integrator failed (too many steps, Newton or error-test failures, a
    /// non-finite state). Callers can count these: nothing panics.
    #[error("integration failed at t = {time} s: {message}")]
    Integration {
        /// Simulated time at which the failure happened \[s\].
        time: f64,
        /// The solver's explanation.
        message: String,
    },
}

/// Result type of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<config_io::FieldError> for Error {
    fn from(e: config_io::FieldError) -> Self {
        Self::InvalidParameter {
            field: e.field,
            value: e.value,
            reason: e.expected,
        }
    }
}

/// Checks that `value` is finite and strictly positive (`config_io::field::positive`).
pub(crate) fn positive(field: &str, value: f64) -> Result<()> {
    config_io::field::positive(field, value)?;
    Ok(())
}

/// Checks that `value` is finite and not negative (`config_io::field::non_negative`).
pub(crate) fn non_negative(field: &str, value: f64) -> Result<()> {
    config_io::field::non_negative(field, value)?;
    Ok(())
}

/// Checks that `value` is finite (`config_io::field::finite`).
pub(crate) fn finite(field: &str, value: f64) -> Result<()> {
    config_io::field::finite(field, value)?;
    Ok(())
}
