//! `Backend::ActiveSet` and `Backend::RiccatiActiveSet`: an exact dual active-set method over
//! a factor of the Hessian in the inputs, one concern per file:
//! - `factor.rs`: what the iteration needs of the factor (transformed rows `w = L^-1 g`, the
//!   gaps at the unconstrained minimiser, the primal of a transformed point);
//! - `condense.rs`: the condensed problem, states eliminated, `H = L L'` formed and factorised
//!   densely (`Backend::ActiveSet`);
//! - `stagewise.rs`: the stage-wise problem, the factor a Riccati recursion over the horizon
//!   (`Backend::RiccatiActiveSet`: linear in `N` where the condensed factor is cubic);
//! - `rows.rs`: the constraint rows (input box, the total limit as its sign rows, soft state
//!   box), generated on demand, and the search for the most violated one;
//! - `ldl.rs`: the `L D L'` factor of the working set's dual Hessian, updated per row;
//! - `dual.rs`: the iteration (soft rows as tight/elastic modes, dependent rows, warm start);
//! - this file: the backend glue (model changes, warm start, fallback to a cold start, the
//!   answer in the controller's form).
//!
//! The method stops when no row is violated by more than `1e-11` in scaled units (inputs are
//! of order one there): the answer is the exact optimum up to rounding, not to a tolerance,
//! and [`SolverSettings::tolerance`] does not apply. An iteration is one change of the working
//! set; [`ActiveSetSettings::max_iterations`](crate::ActiveSetSettings::max_iterations) limits
//! them. The condensed backend keeps the working set from step to step by stage. The
//! stage-wise one chooses per step ([`WorkingSetShift`], default `Detect`): by stage, or
//! moved one stage earlier with the horizon, whichever would have changed the last step's set
//! less (counting that moving it re-enters every row, which a model change does anyway). On
//! references that hold the operator's command relative to now the rows stay at their stages;
//! on references in absolute time (a path) they move one stage earlier every step, and a set
//! kept by stage then needs iterations in proportion to the horizon.

pub(crate) mod condense;
mod dual;
mod factor;
mod ldl;
mod rows;
mod stagewise;

use std::time::Instant;

use crate::Error;
use crate::config::{SolverSettings, WorkingSetShift};
use crate::problem::{ProblemData, ScaledSolution, StepData};
use crate::solution::SolveStatus;

use condense::Condensed;
use dual::DualActiveSet;
use factor::Factor;
use rows::RowCatalogue;
use stagewise::StageFactor;

/// The exact dual active set over one of the factors of `H`: the condensed problem's dense
/// Cholesky factor (`Backend::ActiveSet`) or the stage-wise Riccati factor
/// (`Backend::RiccatiActiveSet`).
pub(crate) struct DualBackend<F> {
    factor: F,
    catalogue: RowCatalogue,
    dual: DualActiveSet,
    /// `H` and its factor match the current model.
    has_model: bool,
    /// Give a warm start half the iteration limit before the cold start takes the rest (the
    /// stage-wise backend; the condensed one gives it all, as it always has).
    split_limit: bool,
    /// Where a warm start starts (the stage-wise backend; the condensed one always holds).
    shift: WorkingSetShift,
    /// After the last solve: how many rows its working set differed by from the one before,
    /// as that was and moved one stage earlier, and its size.
    shift_gain: (usize, usize, usize),
}

/// `Backend::ActiveSet`.
pub(crate) type ActiveSetBackend = DualBackend<Condensed>;
/// `Backend::RiccatiActiveSet`.
pub(crate) type RiccatiActiveSetBackend = DualBackend<StageFactor>;

fn positive_slack_weights(
    field: &'static str,
    soft: &crate::problem::SoftBounds,
) -> Result<(), Error> {
    for (&index, &weight) in soft.indices.iter().zip(&soft.quadratic) {
        if weight.is_nan() || weight <= 0.0 {
            return Err(Error::InvalidValue {
                field,
                index,
                value: weight,
                reason: "must be > 0 for Backend::ActiveSet (its dual needs the curvature)",
            });
        }
    }
    Ok(())
}

impl<F> DualBackend<F> {
    /// Whether this backend can take `problem` (what [`ActiveSetBackend::new`] checks): a
    /// positive quadratic weight on every soft bound, and at most
    /// [`MAX_SIGN_ROW_INPUTS`](crate::condensed_qp::MAX_SIGN_ROW_INPUTS) inputs when a total
    /// limit is set. [`Backend::Auto`](crate::Backend::Auto) chooses it then.
    pub(crate) fn applies(problem: &ProblemData) -> bool {
        let positive =
            |soft: &crate::problem::SoftBounds| soft.quadratic.iter().all(|&weight| weight > 0.0);
        positive(&problem.state_soft)
            && problem.input_soft.as_ref().is_none_or(positive)
            && (problem.total_coefficients.is_none()
                || problem.m <= crate::condensed_qp::MAX_SIGN_ROW_INPUTS)
    }

    fn check(problem: &ProblemData) -> Result<(), Error> {
        positive_slack_weights("state_slack.quadratic", &problem.state_soft)?;
        if let Some(soft) = &problem.input_soft {
            positive_slack_weights("input_slack.quadratic", soft)?;
        }
        if problem.total_coefficients.is_some()
            && problem.m > crate::condensed_qp::MAX_SIGN_ROW_INPUTS
        {
            return Err(Error::InvalidValue {
                field: "input_dimension",
                index: 0,
                value: problem.m as f64,
                reason: "the active sets write the total limit as 2^m sign rows: at most 12 inputs",
            });
        }
        Ok(())
    }
}

impl ActiveSetBackend {
    pub(crate) fn new(problem: &ProblemData, settings: &SolverSettings) -> Result<Self, Error> {
        Self::check(problem)?;
        let condensed = Condensed::new(problem);
        let catalogue = RowCatalogue::new(problem);
        let soft_inputs = problem
            .input_soft
            .as_ref()
            .map_or(0, |soft| soft.indices.len());
        // A working set is linearly independent in (U, e): at most one row per variable of
        // U and two per soft row (the row and its bound row, each soft row bringing its own
        // slack).
        let soft_rows = 2 * problem.horizon * (problem.state_soft.indices.len() + soft_inputs);
        let capacity = condensed.variables + 2 * soft_rows;
        let mut dual = DualActiveSet::new(
            condensed.variables,
            problem.n,
            problem.horizon,
            &catalogue,
            capacity,
        );
        dual.max_iterations = settings.active_set.max_iterations;
        Ok(Self {
            factor: condensed,
            catalogue,
            dual,
            has_model: false,
            split_limit: false,
            shift: WorkingSetShift::Hold,
            shift_gain: (0, 0, 0),
        })
    }
}

/// The working-set capacity of the stage-wise backend: a working set is linearly independent
/// in `(U, e)`, whose dimension is `N m` plus one slack per soft row in the set.
pub(crate) fn stagewise_capacity(problem: &ProblemData) -> usize {
    let soft_inputs = problem
        .input_soft
        .as_ref()
        .map_or(0, |soft| soft.indices.len());
    let soft_rows = 2 * problem.horizon * (problem.state_soft.indices.len() + soft_inputs);
    problem.horizon * problem.m + soft_rows
}

impl RiccatiActiveSetBackend {
    pub(crate) fn new(problem: &ProblemData, settings: &SolverSettings) -> Result<Self, Error> {
        Self::check(problem)?;
        let factor = StageFactor::new(problem);
        let catalogue = RowCatalogue::new(problem);
        let mut dual = DualActiveSet::new(
            factor.variables(),
            problem.n,
            problem.horizon,
            &catalogue,
            stagewise_capacity(problem),
        );
        dual.max_iterations = settings.active_set.max_iterations;
        Ok(Self {
            factor,
            catalogue,
            dual,
            has_model: false,
            split_limit: true,
            shift: settings.active_set.shift,
            shift_gain: (0, 0, 0),
        })
    }
}

impl<F: Factor> DualBackend<F> {
    pub(crate) fn set_max_iterations(&mut self, max_iterations: u32) {
        self.dual.max_iterations = max_iterations;
    }

    /// The next solve starts from an empty working set.
    pub(crate) fn forget(&mut self) {
        self.dual.clear(&self.catalogue);
        self.dual.remember();
        self.shift_gain = (0, 0, 0);
    }

    /// After a solve: what the next warm start would save by moving the working set.
    fn compare_starts(&mut self) {
        if self.shift == WorkingSetShift::Detect {
            let (held, moved) = self.dual.changes_since(&self.catalogue);
            self.shift_gain = (held, moved, self.dual.len());
            self.dual.remember();
        }
    }

    /// Whether this step's warm start moves the working set one stage earlier.
    fn shifts(&self, model_changed: bool) -> bool {
        if self.dual.len() == 0 {
            return false;
        }
        match self.shift {
            WorkingSetShift::Hold => false,
            WorkingSetShift::Shift => true,
            WorkingSetShift::Detect => {
                // The last step's changes to the set, held and moved, stand for this one's.
                // Moving re-enters every row (about half an iteration's work per row); a
                // model change makes holding do the same.
                let (held, moved, size) = self.shift_gain;
                let reentry = if model_changed { 0 } else { size / 2 };
                moved + reentry < held
            }
        }
    }

    pub(crate) fn solve(
        &mut self,
        problem: &ProblemData,
        data: &StepData,
        deadline: Option<Instant>,
        out: &mut ScaledSolution,
    ) -> (SolveStatus, u32) {
        let shift = self.shifts(data.model_changed || !self.has_model);
        if data.model_changed || !self.has_model {
            self.has_model = self.factor.factorise(problem, data);
            if !self.has_model {
                self.dual.clear(&self.catalogue);
                self.dual.remember();
                return (SolveStatus::NumericalError, 0);
            }
            if !shift {
                self.dual.refactor(&mut self.factor, &self.catalogue);
            }
        }
        if shift {
            self.dual.shift(&mut self.factor, &self.catalogue);
        }
        self.factor.load_step(problem, data);
        let warm = self.dual.len() > 0;
        let limit = self.dual.max_iterations;
        if warm && self.split_limit {
            // A warm start that needs more than half the limit has met a degenerate stretch
            // (seen once in 100 000 random steps, after 1000 iterations); the cold start that
            // follows takes the same steps as a fresh controller.
            self.dual.max_iterations = (limit / 2).max(1);
        }
        let (mut status, mut iterations) =
            self.dual
                .solve(&mut self.factor, &self.catalogue, data, deadline);
        self.dual.max_iterations = limit;
        if warm
            && matches!(
                status,
                SolveStatus::IterationLimit | SolveStatus::NumericalError
            )
        {
            // The previous working set was a bad start for this problem: start cold once.
            self.dual.clear(&self.catalogue);
            self.dual.max_iterations = limit.saturating_sub(iterations).max(1);
            let (cold_status, cold_iterations) =
                self.dual
                    .solve(&mut self.factor, &self.catalogue, data, deadline);
            self.dual.max_iterations = limit;
            status = cold_status;
            iterations += cold_iterations;
        }
        if status != SolveStatus::Solved {
            self.dual.clear(&self.catalogue);
            self.dual.remember();
            return (status, iterations);
        }
        self.compare_starts();
        self.extract(problem, out);
        (status, iterations)
    }

    fn extract(&self, problem: &ProblemData, out: &mut ScaledSolution) {
        let m = problem.m;
        for k in 0..problem.horizon {
            out.inputs[k]
                .as_mut_slice()
                .copy_from_slice(&self.dual.u[k * m..(k + 1) * m]);
            out.states[k].copy_from(&self.dual.states[k]);
            for (slot, &i) in problem.state_soft.indices.iter().enumerate() {
                let x = out.states[k][i];
                out.state_slack[k][slot] = (x - problem.x_upper[i])
                    .max(problem.x_lower[i] - x)
                    .max(0.0);
            }
            if let Some(soft) = &problem.input_soft {
                for (slot, &i) in soft.indices.iter().enumerate() {
                    let u = out.inputs[k][i];
                    out.input_slack[k][slot] = (u - problem.u_upper[i])
                        .max(problem.u_lower[i] - u)
                        .max(0.0);
                }
            }
        }
    }
}
