//! The fault cases of `scenarios/faults/` through the closed loop: each case runs with the
//! controller's supervisor and, for the comparison, once more without it (its sensor checks and
//! safe stop off; the command and flow-reference guards stay on), to show what the supervisor
//! buys. [`run`] returns both runs and their figures ([`CaseReport`], serializable:
//! `sim_harness::report::FaultReport` and the unsupervised run's [`Unsupervised`]).

use serde::Serialize;
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::report::{FaultReport, Violations};
use sim_harness::scenario::Setup;

use crate::{Error, Result};

/// The study's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The error below which the arm counts as tracking again, for the time to recover \[m\].
    pub recovered_error_m: f64,
    /// Whether to run the case once more without the supervisor.
    pub comparison: bool,
}

/// Which of a case's runs a progress report is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Supervision {
    /// The run with the supervisor.
    On,
    /// The comparison run without it.
    Off,
}

/// The figures of the run without the supervisor.
#[derive(Debug, Clone, Serialize)]
pub struct Unsupervised {
    /// Whether the run reached the end of its script.
    pub completed: bool,
    /// Why it stopped early, if it did.
    pub stop_reason: Option<String>,
    /// The largest |controller reference - tool| in x, z and XZ \[m\].
    pub max_position_error_m: [f64; 3],
    /// The worst limit violations.
    pub worst_violation: Violations,
}

/// One case's figures (one entry of `cargo xtask faults`'s `report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct CaseReport {
    /// The supervised run's.
    #[serde(flatten)]
    pub supervised: FaultReport,
    /// The unsupervised run's, if it ran.
    pub without_supervisor: Option<Unsupervised>,
}

/// One case: its runs and its figures.
#[derive(Debug, Clone)]
pub struct Case {
    /// The figures.
    pub report: CaseReport,
    /// The run with the supervisor.
    pub supervised: RunResult,
    /// The run without it, if it ran.
    pub unsupervised: Option<RunResult>,
}

/// Runs the fault case `setup` with the supervisor and, if `settings.comparison`, without it;
/// `progress` hears which run and the fraction of it done.
///
/// # Errors
/// [`Error::Invalid`] for a recovery error that is not a positive length; [`Error::Case`] when
/// a run fails.
pub fn run(
    setup: &Setup,
    settings: &Settings,
    progress: &mut dyn FnMut(Supervision, f64),
) -> Result<Case> {
    let recovered = settings.recovered_error_m;
    if !(recovered.is_finite() && recovered > 0.0) {
        return Err(Error::Invalid {
            field: "recovered_error_m".to_owned(),
            value: recovered,
            expected: "a positive length [m]".to_owned(),
        });
    }
    let run_one =
        |setup: &Setup, which: Supervision, progress: &mut dyn FnMut(Supervision, f64)| {
            closed_loop::run(setup, &mut |fraction| progress(which, fraction)).map_err(|source| {
                Error::Case {
                    case: setup.scenario.name.clone(),
                    source: Box::new(source),
                }
            })
        };
    let supervised = run_one(setup, Supervision::On, progress)?;
    let unsupervised = if settings.comparison {
        let mut bare = setup.clone();
        bare.scenario.supervisor.enabled = false;
        Some(run_one(&bare, Supervision::Off, progress)?)
    } else {
        None
    };
    let report = CaseReport {
        supervised: FaultReport::new(setup, &supervised, recovered),
        without_supervisor: unsupervised.as_ref().map(|u| {
            let report = FaultReport::new(setup, u, recovered);
            Unsupervised {
                completed: report.completed,
                stop_reason: report.stop_reason,
                max_position_error_m: report.max_position_error_m,
                worst_violation: report.worst_violation,
            }
        }),
    };
    Ok(Case {
        report,
        supervised,
        unsupervised,
    })
}
