//! The studies' errors: every one names the field or the file it is about.

/// What went wrong in a study.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A setting has a value outside its domain.
    #[error("invalid value for `{field}`: {value} (expected {expected})")]
    Invalid {
        /// The setting's path, e.g. `failure_modes[3].magnitudes`.
        field: String,
        /// The offending value (NaN where it is not a number).
        value: f64,
        /// What would have been accepted.
        expected: String,
    },
    /// A file's content is unusable: `message` names the field.
    #[error("{source_name}: {message}")]
    Parse {
        /// The file.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A scenario does not suit the study: `message` says why.
    #[error("scenario `{case}`: {message}")]
    Scenario {
        /// The scenario's name.
        case: String,
        /// What the study needs of it.
        message: String,
    },
    /// A file could not be read, or is not valid RON for what it should hold.
    #[error(transparent)]
    File(#[from] config_io::Error),
    /// A design, a table or an analysis of the sensitivity studies failed.
    #[error(transparent)]
    Sensitivity(#[from] sensitivity::Error),
    /// A table could not be written as CSV.
    #[error("writing a CSV table")]
    Csv(#[from] csv::Error),
    /// A stage of a study failed: `stage` says which.
    #[error("{stage}")]
    Stage {
        /// What the study was doing.
        stage: &'static str,
        /// Why it failed.
        #[source]
        source: sim_harness::Error,
    },
    /// A fault case's closed-loop run failed.
    #[error("running fault case {case}")]
    Case {
        /// The case's name.
        case: String,
        /// Why the run failed.
        #[source]
        source: Box<sim_harness::Error>,
    },
    /// The square of the workspace study left the reachable set.
    #[error("tracing the {side_m} m square from the home pose")]
    Square {
        /// The square's side \[m\].
        side_m: f64,
        /// Why the pose solver failed.
        #[source]
        source: arm_kinematics::Error,
    },
    /// The robot's kinematics failed (a bad description, a pose outside the linkage's domain).
    #[error(transparent)]
    Kinematics(#[from] arm_kinematics::Error),
    /// The robot's dynamics failed.
    #[error(transparent)]
    Dynamics(#[from] arm_dynamics::Error),
    /// A scenario, the simulated machine or the controller failed.
    #[error(transparent)]
    Simulation(#[from] sim_harness::Error),
}

/// The studies' result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
