//! The receding-horizon controller: set the model and references, solve, apply the first input.

use std::time::{Duration, Instant};

use nalgebra::DMatrix;

use crate::Error;
use crate::active_set::{ActiveSetBackend, RiccatiActiveSetBackend};
#[cfg(feature = "clarabel")]
use crate::backend_clarabel::ClarabelBackend;
#[cfg(feature = "osqp")]
use crate::backend_osqp::OsqpBackend;
use crate::config::{
    Backend, Fallback, MpcConfig, SolverSettings, check_iterations, check_len, check_time_limit,
};
use crate::discretize::{Discretizer, check_matrix_finite, check_shape};
use crate::problem::{ProblemData, ScaledSolution, StepData};
use crate::projection::InputProjector;
use crate::riccati::RiccatiBackend;
use crate::solution::{Failure, Solution, SolveInfo, SolveStatus};

/// The continuous model a stage's discrete model came from (to skip repeated discretisation).
#[derive(Debug, Clone)]
struct ContinuousCache {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    interval: f64,
    valid: bool,
}

enum BackendImpl {
    Riccati(Box<RiccatiBackend>),
    ActiveSet(Box<ActiveSetBackend>),
    RiccatiActiveSet(Box<RiccatiActiveSetBackend>),
    #[cfg(feature = "clarabel")]
    Clarabel(Box<ClarabelBackend>),
    #[cfg(feature = "osqp")]
    Osqp(Box<OsqpBackend>),
}

/// A linear MPC controller (thesis sections 2.4 and 3.4) with its QP built once.
///
/// Per control step:
/// 1. give the model, for all stages ([`Mpc::set_model`], [`Mpc::set_continuous_model`]) or per
///    stage ([`Mpc::set_stage_model`]) when it varies over the horizon;
/// 2. give the references `x_ref[k]`, `k = 1..N` ([`Mpc::set_reference`],
///    [`Mpc::set_reference_trajectory`], [`Mpc::set_constant_reference`]; zero until set), and
///    optionally input references ([`Mpc::set_input_reference`]);
/// 3. call [`Mpc::solve`] with the measured state and the last applied input.
///
/// Only what changed needs to be set again; everything else is kept. No step allocates.
///
/// A setter that receives bad data (wrong size, NaN) returns the error and marks that stage
/// invalid: every following [`Mpc::solve`] fails with that error (and returns the fallback) until
/// the stage is set again with valid data, so stale data is never used silently.
pub struct Mpc {
    config: MpcConfig,
    settings: SolverSettings,
    problem: ProblemData,
    data: StepData,
    scaled: ScaledSolution,
    solution: Solution,
    backend: BackendImpl,
    projector: InputProjector,
    discretizer: Discretizer,
    work_a: DMatrix<f64>,
    work_b: DMatrix<f64>,
    continuous_cache: Vec<ContinuousCache>,
    model_errors: Vec<Option<Error>>,
    reference_errors: Vec<Option<Error>>,
    input_reference_errors: Vec<Option<Error>>,
    fallback: Vec<f64>,
    shifted_plan: Vec<f64>,
    shifted_plan_valid: bool,
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("Mpc")
            .field("config", &self.config)
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl Mpc {
    /// Validates `config` and `settings` and builds the QP structure once.
    ///
    /// The model of every stage must be set before the first [`Mpc::solve`].
    ///
    /// # Errors
    /// A configuration variant of [`Error`] naming the bad field, or [`Error::SolverSetup`].
    pub fn new(config: MpcConfig, settings: SolverSettings) -> Result<Self, Error> {
        settings.validate()?;
        crate::problem::check_sizes(&config)?;
        // Before anything that grows with the problem is allocated.
        crate::footprint::check(&config, &settings)?;
        let problem = ProblemData::from_config(&config)?;
        if let Fallback::Constant(values) = &settings.fallback {
            check_len("fallback", values, problem.m)?;
        }
        let (n, m, horizon) = (problem.n, problem.m, problem.horizon);
        let data = StepData::new(&problem);
        let backend_kind = match crate::footprint::resolve(settings.backend, &config) {
            // The configuration's weights are positive but vanish in the scaled problem.
            Backend::ActiveSet | Backend::RiccatiActiveSet
                if settings.backend == Backend::Auto && !ActiveSetBackend::applies(&problem) =>
            {
                Backend::Riccati
            }
            chosen => chosen,
        };
        let backend = match backend_kind {
            Backend::Auto | Backend::Riccati => {
                BackendImpl::Riccati(Box::new(RiccatiBackend::new(&problem, &settings)))
            }
            Backend::ActiveSet => {
                BackendImpl::ActiveSet(Box::new(ActiveSetBackend::new(&problem, &settings)?))
            }
            Backend::RiccatiActiveSet => BackendImpl::RiccatiActiveSet(Box::new(
                RiccatiActiveSetBackend::new(&problem, &settings)?,
            )),
            #[cfg(feature = "clarabel")]
            Backend::Clarabel => {
                BackendImpl::Clarabel(Box::new(ClarabelBackend::new(&problem, &data, &settings)?))
            }
            #[cfg(feature = "osqp")]
            Backend::Osqp => {
                BackendImpl::Osqp(Box::new(OsqpBackend::new(&problem, &data, &settings)?))
            }
        };
        let projector = InputProjector::new(
            problem.user_input_lower.clone(),
            problem.user_input_upper.clone(),
            problem.total_input_limit,
        );
        let mut fallback = vec![0.0; m];
        projector.hold(&mut fallback);
        Ok(Self {
            scaled: ScaledSolution::new(&problem),
            solution: Solution::new(n, m, horizon),
            config,
            settings,
            data,
            backend,
            projector,
            discretizer: Discretizer::new(n, m),
            work_a: DMatrix::zeros(n, n),
            work_b: DMatrix::zeros(n, m),
            continuous_cache: (0..horizon)
                .map(|_| ContinuousCache {
                    a: DMatrix::zeros(n, n),
                    b: DMatrix::zeros(n, m),
                    interval: 0.0,
                    valid: false,
                })
                .collect(),
            model_errors: (0..horizon)
                .map(|stage| {
                    Some(Error::MissingData {
                        field: "model",
                        stage,
                    })
                })
                .collect(),
            reference_errors: vec![None; horizon],
            input_reference_errors: vec![None; horizon],
            fallback,
            shifted_plan: vec![0.0; m],
            shifted_plan_valid: false,
            problem,
        })
    }

    /// The configuration the controller was built with.
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// The solver settings, as given (with [`Backend::Auto`] if that was asked for).
    pub fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    /// The backend that solves this controller's QPs: [`SolverSettings::backend`], with
    /// [`Backend::Auto`] resolved to the one it chose.
    pub fn backend(&self) -> Backend {
        match &self.backend {
            BackendImpl::Riccati(_) => Backend::Riccati,
            BackendImpl::ActiveSet(_) => Backend::ActiveSet,
            BackendImpl::RiccatiActiveSet(_) => Backend::RiccatiActiveSet,
            #[cfg(feature = "clarabel")]
            BackendImpl::Clarabel(_) => Backend::Clarabel,
            #[cfg(feature = "osqp")]
            BackendImpl::Osqp(_) => Backend::Osqp,
        }
    }

    /// `n`.
    pub fn state_dimension(&self) -> usize {
        self.problem.n
    }

    /// `m`.
    pub fn input_dimension(&self) -> usize {
        self.problem.m
    }

    /// `N`.
    pub fn horizon(&self) -> usize {
        self.problem.horizon
    }

    /// The QP's size for the Clarabel and OSQP backends: (variables, equality rows, inequality
    /// rows); `None` for the Riccati backend, which never forms the whole QP.
    pub fn qp_dimensions(&self) -> Option<(usize, usize, usize)> {
        match &self.backend {
            #[cfg(feature = "clarabel")]
            BackendImpl::Clarabel(backend) => Some(backend.dimensions()),
            #[cfg(feature = "osqp")]
            BackendImpl::Osqp(backend) => Some(backend.dimensions()),
            BackendImpl::Riccati(_)
            | BackendImpl::ActiveSet(_)
            | BackendImpl::RiccatiActiveSet(_) => None,
        }
    }

    /// Sets the discrete model `x_{k+1} = A x_k + B u_k` of every stage.
    ///
    /// # Errors
    /// As [`Mpc::set_stage_model`]; on error every stage is marked invalid.
    pub fn set_model(&mut self, a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(), Error> {
        let mut result = Ok(());
        for stage in 0..self.problem.horizon {
            if let Err(error) = self.set_stage_model(stage, a, b) {
                result = Err(error);
            }
        }
        result
    }

    /// Sets the discrete model `x_{k+1} = A_k x_k + B_k u_k` of stage `k` in `0..N` (eq 3.58),
    /// for models that vary over the horizon (for example a piston area scheduled on the sign of
    /// the reference flow at each stage).
    ///
    /// # Errors
    /// [`Error::StageOutOfRange`], [`Error::DimensionMismatch`], [`Error::NonFinite`],
    /// [`Error::OutsidePattern`]; the stage is then invalid until set again.
    pub fn set_stage_model(
        &mut self,
        stage: usize,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
    ) -> Result<(), Error> {
        self.check_stage("stage", stage, 0)?;
        self.continuous_cache[stage].valid = false;
        let result = self.write_stage_model(stage, a, b);
        self.model_errors[stage] = result.clone().err();
        result
    }

    fn write_stage_model(
        &mut self,
        stage: usize,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
    ) -> Result<(), Error> {
        let (n, m) = (self.problem.n, self.problem.m);
        check_shape("model_a", a, n, n)?;
        check_shape("model_b", b, n, m)?;
        check_matrix_finite("model_a", a)?;
        check_matrix_finite("model_b", b)?;
        // Column-major slices: the same arithmetic as indexing entry by entry, without the
        // bounds checks (this runs for every stage of every step).
        let pattern = |field: &'static str, mask: &[bool], values: &[f64]| match mask
            .iter()
            .zip(values)
            .position(|(&allowed, &v)| !allowed && v != 0.0)
        {
            Some(index) => Err(Error::OutsidePattern {
                field,
                row: index % n,
                col: index / n,
                value: values[index],
            }),
            None => Ok(()),
        };
        pattern("model_a", &self.problem.a_mask, a.as_slice())?;
        pattern("model_b", &self.problem.b_mask, b.as_slice())?;
        let state_scale = &self.problem.state_scale;
        let input_scale = &self.problem.input_scale;
        // Only a real change counts: the sparse backends then skip their matrix update.
        let mut changed = false;
        let scaled_a = self.data.a[stage].as_mut_slice();
        for ((target, column), &scale_j) in scaled_a
            .chunks_exact_mut(n)
            .zip(a.as_slice().chunks_exact(n))
            .zip(state_scale.iter())
        {
            for ((t, &v), &scale_i) in target.iter_mut().zip(column).zip(state_scale.iter()) {
                let value = v * scale_j / scale_i;
                changed |= *t != value;
                *t = value;
            }
        }
        let scaled_b = self.data.b[stage].as_mut_slice();
        for ((target, column), &scale_j) in scaled_b
            .chunks_exact_mut(n)
            .zip(b.as_slice().chunks_exact(n))
            .zip(input_scale.iter())
        {
            for ((t, &v), &scale_i) in target.iter_mut().zip(column).zip(state_scale.iter()) {
                let value = v * scale_j / scale_i;
                changed |= *t != value;
                *t = value;
            }
        }
        self.data.model_changed |= changed;
        Ok(())
    }

    /// Discretises `(A_c, B_c)` by zero-order hold over `interval` seconds (eqs 2.63-2.65) and
    /// sets it as the model of every stage. Allocation-free; a model identical to the one each
    /// stage already has from this function is not discretised again (so a scheduled model that
    /// rarely switches costs almost nothing per step).
    ///
    /// # Errors
    /// As [`Discretizer::discretize`] and [`Mpc::set_model`].
    pub fn set_continuous_model(
        &mut self,
        continuous_a: &DMatrix<f64>,
        continuous_b: &DMatrix<f64>,
        interval: f64,
    ) -> Result<(), Error> {
        if (0..self.problem.horizon)
            .all(|stage| self.cached(stage, continuous_a, continuous_b, interval))
        {
            return Ok(());
        }
        let discretized = self.discretizer.discretize(
            continuous_a,
            continuous_b,
            interval,
            &mut self.work_a,
            &mut self.work_b,
        );
        if let Err(error) = discretized {
            for stage in 0..self.problem.horizon {
                self.model_errors[stage] = Some(error.clone());
                self.continuous_cache[stage].valid = false;
            }
            return Err(error);
        }
        let mut result = Ok(());
        for stage in 0..self.problem.horizon {
            if let Err(error) =
                self.install_discretized(stage, continuous_a, continuous_b, interval)
            {
                result = Err(error);
            }
        }
        result
    }

    /// As [`Mpc::set_continuous_model`], for stage `k` in `0..N` only.
    ///
    /// # Errors
    /// As [`Discretizer::discretize`] and [`Mpc::set_stage_model`].
    pub fn set_stage_continuous_model(
        &mut self,
        stage: usize,
        continuous_a: &DMatrix<f64>,
        continuous_b: &DMatrix<f64>,
        interval: f64,
    ) -> Result<(), Error> {
        self.check_stage("stage", stage, 0)?;
        if self.cached(stage, continuous_a, continuous_b, interval) {
            return Ok(());
        }
        let discretized = self.discretizer.discretize(
            continuous_a,
            continuous_b,
            interval,
            &mut self.work_a,
            &mut self.work_b,
        );
        if let Err(error) = discretized {
            self.model_errors[stage] = Some(error.clone());
            self.continuous_cache[stage].valid = false;
            return Err(error);
        }
        self.install_discretized(stage, continuous_a, continuous_b, interval)
    }

    /// Whether stage `stage` holds, valid, the discretisation of exactly this continuous model.
    fn cached(
        &self,
        stage: usize,
        continuous_a: &DMatrix<f64>,
        continuous_b: &DMatrix<f64>,
        interval: f64,
    ) -> bool {
        let cache = &self.continuous_cache[stage];
        cache.valid
            && self.model_errors[stage].is_none()
            && cache.interval == interval
            && cache.a == *continuous_a
            && cache.b == *continuous_b
    }

    /// Installs `work_a`, `work_b` (just discretised from the given continuous model) as the
    /// model of `stage` and remembers the continuous model.
    fn install_discretized(
        &mut self,
        stage: usize,
        continuous_a: &DMatrix<f64>,
        continuous_b: &DMatrix<f64>,
        interval: f64,
    ) -> Result<(), Error> {
        let (a, b) = (
            std::mem::take(&mut self.work_a),
            std::mem::take(&mut self.work_b),
        );
        let result = self.write_stage_model(stage, &a, &b);
        (self.work_a, self.work_b) = (a, b);
        self.model_errors[stage] = result.clone().err();
        let cache = &mut self.continuous_cache[stage];
        cache.valid = result.is_ok();
        if cache.valid {
            // The discretisation succeeded, so the shapes match the cache's.
            cache.a.copy_from(continuous_a);
            cache.b.copy_from(continuous_b);
            cache.interval = interval;
        }
        result
    }

    /// Sets the state reference `x_ref[k]` of stage `k` in `1..=N` (eq 3.67).
    ///
    /// # Errors
    /// [`Error::StageOutOfRange`], [`Error::DimensionMismatch`], [`Error::NonFinite`]; the stage
    /// is then invalid until set again.
    pub fn set_reference(&mut self, stage: usize, reference: &[f64]) -> Result<(), Error> {
        self.check_stage("stage", stage, 1)?;
        let result = write_scaled(
            "reference",
            reference,
            &self.problem.state_scale,
            self.data.state_reference[stage - 1].as_mut_slice(),
        );
        self.reference_errors[stage - 1] = result.clone().err();
        result
    }

    /// Sets the whole reference trajectory, stage-major: `[x_ref[1], ..., x_ref[N]]` (`N n`
    /// values).
    ///
    /// # Errors
    /// As [`Mpc::set_reference`].
    pub fn set_reference_trajectory(&mut self, trajectory: &[f64]) -> Result<(), Error> {
        let (n, horizon) = (self.problem.n, self.problem.horizon);
        if trajectory.len() != n * horizon {
            let error = Error::DimensionMismatch {
                field: "reference",
                expected: n * horizon,
                actual: trajectory.len(),
            };
            for slot in &mut self.reference_errors {
                *slot = Some(error.clone());
            }
            return Err(error);
        }
        let mut result = Ok(());
        for stage in 1..=horizon {
            if let Err(error) = self.set_reference(stage, &trajectory[(stage - 1) * n..stage * n]) {
                result = Err(error);
            }
        }
        result
    }

    /// Sets the same state reference for every stage (a set point).
    ///
    /// # Errors
    /// As [`Mpc::set_reference`].
    pub fn set_constant_reference(&mut self, reference: &[f64]) -> Result<(), Error> {
        let mut result = Ok(());
        for stage in 1..=self.problem.horizon {
            if let Err(error) = self.set_reference(stage, reference) {
                result = Err(error);
            }
        }
        result
    }

    /// Sets the input reference `v_k` of stage `k` in `0..N` (the input the `R` term pulls toward;
    /// zero until set, as in the thesis).
    ///
    /// # Errors
    /// As [`Mpc::set_reference`].
    pub fn set_input_reference(&mut self, stage: usize, reference: &[f64]) -> Result<(), Error> {
        self.check_stage("stage", stage, 0)?;
        let result = write_scaled(
            "input_reference",
            reference,
            &self.problem.input_scale,
            self.data.input_reference[stage].as_mut_slice(),
        );
        self.input_reference_errors[stage] = result.clone().err();
        result
    }

    fn check_stage(&self, field: &'static str, stage: usize, first: usize) -> Result<(), Error> {
        let last = first + self.problem.horizon - 1;
        if (first..=last).contains(&stage) {
            Ok(())
        } else {
            Err(Error::StageOutOfRange {
                field,
                stage,
                first,
                last,
            })
        }
    }

    /// Solves the QP for the measured state `x0` (eq 3.59) and the last applied input `u_prev`
    /// (for move suppression, eqs 3.68-3.70).
    ///
    /// On success the [`Solution`] holds the first input (always admissible), the plan, the
    /// slack, the status, iterations and time. On any failure (invalid data, a non-finite
    /// `x0` or `u_prev`, a solver status other than solved, the time limit) the [`Failure`]
    /// holds the error and the fallback input, which is always finite and admissible.
    ///
    /// Both borrow the controller: copy the input out (or call [`Mpc::last_solution`] later) before
    /// calling other methods, or use [`Mpc::solve_into`], which writes the input to apply into
    /// a buffer of yours.
    ///
    /// # Errors
    /// A [`Failure`] as described.
    pub fn solve(&mut self, x0: &[f64], u_prev: &[f64]) -> Result<&Solution, Failure<'_>> {
        match self.run_step(x0, u_prev, Instant::now()) {
            Ok(()) => Ok(&self.solution),
            Err(error) => Err(self.fail(error, u_prev)),
        }
    }

    /// Solves as [`Mpc::solve`] and writes the input to apply into `u`: the solution's first
    /// input, or on any failure the fallback of [`SolverSettings::fallback`]. Either is finite,
    /// inside the input box and within the total-input limit, so `u` can go to the actuators
    /// whatever happened; the returned [`SolveInfo`] says what did (status, iterations, time,
    /// the error if the fallback was written). Allocation-free like [`Mpc::solve`]; the plan
    /// stays available through [`Mpc::last_solution`].
    ///
    /// `u` and `u_prev` are separate buffers (keep two and swap them between steps). The one
    /// case in which `u` is left untouched is a buffer of the wrong length (the info then
    /// carries [`Error::DimensionMismatch`] for `u` and status
    /// [`SolveStatus::InvalidData`]).
    pub fn solve_into(&mut self, x0: &[f64], u_prev: &[f64], u: &mut [f64]) -> SolveInfo {
        let start = Instant::now();
        if u.len() != self.problem.m {
            return SolveInfo::failed(
                Error::DimensionMismatch {
                    field: "u",
                    expected: self.problem.m,
                    actual: u.len(),
                },
                start.elapsed(),
            );
        }
        match self.run_step(x0, u_prev, start) {
            Ok(()) => {
                u.copy_from_slice(&self.solution.first_input);
                SolveInfo {
                    status: self.solution.status,
                    iterations: self.solution.iterations,
                    solve_time: self.solution.solve_time,
                    max_slack: self.solution.max_slack(),
                    first_input_correction: self.solution.first_input_correction,
                    error: None,
                }
            }
            Err(error) => {
                let failure = self.fail(error, u_prev);
                u.copy_from_slice(failure.fallback_input);
                SolveInfo::failed(failure.error, start.elapsed())
            }
        }
    }

    /// One step up to (not including) the fallback: loads `x0` and `u_prev`, runs the backend,
    /// and on success fills `self.solution`.
    fn run_step(&mut self, x0: &[f64], u_prev: &[f64], start: Instant) -> Result<(), Error> {
        // A limit too large for a `Duration` (or for the clock) is no limit.
        let deadline = self.settings.time_limit.and_then(|limit| {
            Duration::try_from_secs_f64(limit)
                .ok()
                .and_then(|limit| start.checked_add(limit))
        });
        self.check_step_data(x0, u_prev)?;
        for ((target, value), scale) in self
            .data
            .initial_state
            .iter_mut()
            .zip(x0)
            .zip(&self.problem.state_scale)
        {
            *target = value / scale;
        }
        for ((target, value), scale) in self
            .data
            .previous_input
            .iter_mut()
            .zip(u_prev)
            .zip(&self.problem.input_scale)
        {
            *target = value / scale;
        }
        let (status, iterations) = match &mut self.backend {
            BackendImpl::Riccati(backend) => {
                backend.solve(&self.problem, &self.data, deadline, &mut self.scaled)
            }
            BackendImpl::ActiveSet(backend) => {
                backend.solve(&self.problem, &self.data, deadline, &mut self.scaled)
            }
            BackendImpl::RiccatiActiveSet(backend) => {
                backend.solve(&self.problem, &self.data, deadline, &mut self.scaled)
            }
            #[cfg(feature = "clarabel")]
            BackendImpl::Clarabel(backend) => {
                backend.solve(&self.problem, &self.data, deadline, &mut self.scaled)
            }
            #[cfg(feature = "osqp")]
            BackendImpl::Osqp(backend) => {
                backend.solve(&self.problem, &self.data, deadline, &mut self.scaled)
            }
        };
        self.data.model_changed = false;
        let accepted = status == SolveStatus::Solved
            || (status == SolveStatus::ReducedAccuracy && self.settings.accept_reduced_accuracy);
        if !accepted {
            return Err(Error::SolverFailed { status, iterations });
        }
        self.unscale_solution();
        if !self
            .solution
            .first_input
            .iter()
            .all(|value| value.is_finite())
        {
            return Err(Error::NonFiniteSolution);
        }
        self.solution.first_input_correction =
            self.projector.project(&mut self.solution.first_input);
        self.solution.cost = self.cost();
        self.solution.status = status;
        self.solution.iterations = iterations;
        let m = self.problem.m;
        let next = if self.problem.horizon > 1 { 1 } else { 0 };
        self.shifted_plan
            .copy_from_slice(&self.solution.inputs[next * m..(next + 1) * m]);
        self.shifted_plan_valid = self.shifted_plan.iter().all(|value| value.is_finite());
        self.solution.solve_time = start.elapsed();
        Ok(())
    }

    /// Changes the wall-clock limit per solve of this controller ([`SolverSettings::time_limit`];
    /// `None`: no limit), effective from the next solve. Nothing else changes: in particular
    /// the warm start is kept (see [`Mpc::forget_previous_solution`]).
    ///
    /// # Errors
    /// [`Error::InvalidValue`] for `time_limit` (not finite, or not above zero); the limit is
    /// then unchanged.
    pub fn set_time_limit(&mut self, time_limit: Option<f64>) -> Result<(), Error> {
        check_time_limit("time_limit", time_limit)?;
        self.settings.time_limit = time_limit;
        #[cfg(feature = "osqp")]
        if let BackendImpl::Osqp(backend) = &mut self.backend {
            backend.set_time_limit(time_limit);
        }
        Ok(())
    }

    /// Changes the iteration limit per solve of this controller
    /// ([`SolverSettings::max_iterations`]; for [`Backend::ActiveSet`] it replaces
    /// [`ActiveSetSettings::max_iterations`](crate::ActiveSetSettings::max_iterations); OSQP
    /// keeps its own ADMM limit), effective from the
    /// next solve. The warm start is kept (see [`Mpc::forget_previous_solution`]).
    ///
    /// # Errors
    /// [`Error::InvalidValue`] for `max_iterations` = 0; the limit is then unchanged.
    pub fn set_max_iterations(&mut self, max_iterations: u32) -> Result<(), Error> {
        check_iterations("max_iterations", max_iterations)?;
        match &mut self.backend {
            BackendImpl::Riccati(backend) => backend.set_max_iterations(max_iterations),
            BackendImpl::ActiveSet(backend) => {
                backend.set_max_iterations(max_iterations);
                self.settings.active_set.max_iterations = max_iterations;
            }
            BackendImpl::RiccatiActiveSet(backend) => {
                backend.set_max_iterations(max_iterations);
                self.settings.active_set.max_iterations = max_iterations;
            }
            #[cfg(feature = "clarabel")]
            BackendImpl::Clarabel(backend) => backend.set_max_iterations(max_iterations)?,
            #[cfg(feature = "osqp")]
            BackendImpl::Osqp(_) => {}
        }
        self.settings.max_iterations = max_iterations;
        Ok(())
    }

    /// Forgets everything the controller carries from one solve to the next: the warm start
    /// of the backend, the last solution ([`Mpc::last_solution`] reads `NotRun` again) and the
    /// plan behind [`Fallback::ShiftedPlan`]. The next solve then starts cold and gives
    /// bit for bit what a freshly built controller with the same settings, models and
    /// references would give. Models and references are kept.
    ///
    /// With [`Mpc::set_time_limit`] and [`Mpc::set_max_iterations`] this replaces rebuilding
    /// the controller to change its limits (for example to inject a solver fault), without
    /// the allocations of [`Mpc::new`].
    pub fn forget_previous_solution(&mut self) {
        match &mut self.backend {
            BackendImpl::Riccati(backend) => backend.forget(),
            BackendImpl::ActiveSet(backend) => backend.forget(),
            BackendImpl::RiccatiActiveSet(backend) => backend.forget(),
            #[cfg(feature = "clarabel")]
            BackendImpl::Clarabel(_) => {}
            #[cfg(feature = "osqp")]
            BackendImpl::Osqp(backend) => backend.forget(),
        }
        // A fresh controller loads its models into a sparse backend on the first solve.
        self.data.model_changed = true;
        self.shifted_plan_valid = false;
        self.solution.reset();
    }

    /// The QP the next [`Mpc::solve`] with this `x0` and `u_prev` would solve, written out in
    /// condensed dense form ([`CondensedQp`](crate::CondensedQp): states eliminated, the total limit as sign rows,
    /// scaled) from the current models and references, for other solvers and for
    /// [`CondensedQp::certified_solution`](crate::CondensedQp::certified_solution). Allocates; not meant for the control loop.
    ///
    /// # Errors
    /// As the data checks of [`Mpc::solve`] (sizes, non-finite values, a stage not set), and
    /// [`Error::InvalidValue`] for `input_dimension` above 12 with a total limit.
    pub fn export_qp(&self, x0: &[f64], u_prev: &[f64]) -> Result<crate::CondensedQp, Error> {
        self.check_step_data(x0, u_prev)?;
        let mut data = self.data.clone();
        for i in 0..self.problem.n {
            data.initial_state[i] = x0[i] / self.problem.state_scale[i];
        }
        for i in 0..self.problem.m {
            data.previous_input[i] = u_prev[i] / self.problem.input_scale[i];
        }
        crate::CondensedQp::from_problem(&self.problem, &data)
    }

    /// The last successful solution (its status is `NotRun` before the first success).
    pub fn last_solution(&self) -> &Solution {
        &self.solution
    }

    /// The fallback input the configured [`Fallback`] gives now, for the given `u_prev`
    /// (always admissible).
    pub fn fallback_input(&mut self, u_prev: &[f64]) -> &[f64] {
        self.compute_fallback(u_prev);
        &self.fallback
    }

    /// Whether `u` is finite, inside the input box and within the total-input limit.
    pub fn is_admissible_input(&self, u: &[f64]) -> bool {
        u.len() == self.problem.m && self.projector.is_admissible(u)
    }

    fn check_step_data(&self, x0: &[f64], u_prev: &[f64]) -> Result<(), Error> {
        check_len("x0", x0, self.problem.n)?;
        check_len("u_prev", u_prev, self.problem.m)?;
        crate::config::check_all_finite("x0", x0)?;
        crate::config::check_all_finite("u_prev", u_prev)?;
        for errors in [
            &self.model_errors,
            &self.reference_errors,
            &self.input_reference_errors,
        ] {
            if let Some(error) = errors.iter().flatten().next() {
                return Err(error.clone());
            }
        }
        Ok(())
    }

    fn fail(&mut self, error: Error, u_prev: &[f64]) -> Failure<'_> {
        self.compute_fallback(u_prev);
        self.shifted_plan_valid = false;
        Failure {
            error,
            fallback_input: &self.fallback,
        }
    }

    fn compute_fallback(&mut self, u_prev: &[f64]) {
        let m = self.problem.m;
        match &self.settings.fallback {
            Fallback::Hold => self.projector.hold(&mut self.fallback),
            Fallback::Constant(values) => self.fallback.copy_from_slice(values),
            Fallback::PreviousInput => {
                if u_prev.len() == m {
                    self.fallback.copy_from_slice(u_prev);
                } else {
                    self.projector.hold(&mut self.fallback);
                }
            }
            Fallback::ShiftedPlan => {
                if self.shifted_plan_valid {
                    self.fallback.copy_from_slice(&self.shifted_plan);
                } else {
                    self.projector.hold(&mut self.fallback);
                }
            }
        }
        self.projector.project(&mut self.fallback);
    }

    fn unscale_solution(&mut self) {
        let (n, m) = (self.problem.n, self.problem.m);
        let solution = &mut self.solution;
        for k in 0..self.problem.horizon {
            for i in 0..m {
                solution.inputs[k * m + i] = self.scaled.inputs[k][i] * self.problem.input_scale[i];
            }
            for i in 0..n {
                solution.states[k * n + i] = self.scaled.states[k][i] * self.problem.state_scale[i];
                solution.state_slack[k * n + i] = 0.0;
            }
            for (slot, &i) in self.problem.state_soft.indices.iter().enumerate() {
                solution.state_slack[k * n + i] =
                    self.scaled.state_slack[k][slot].max(0.0) * self.problem.state_scale[i];
            }
            for i in 0..m {
                solution.input_slack[k * m + i] = 0.0;
            }
            if let Some(soft) = &self.problem.input_soft {
                for (slot, &i) in soft.indices.iter().enumerate() {
                    solution.input_slack[k * m + i] =
                        self.scaled.input_slack[k][slot].max(0.0) * self.problem.input_scale[i];
                }
            }
        }
        solution.first_input.copy_from_slice(&solution.inputs[..m]);
    }

    /// The cost `V` of the current plan in user units (the scaled objective times the cost scale,
    /// plus the constant terms).
    fn cost(&self) -> f64 {
        let problem = &self.problem;
        let data = &self.data;
        let scaled = &self.scaled;
        let quadratic = |weight: &DMatrix<f64>, x: &[f64], r: &[f64]| {
            // the same order of terms as entry by entry; the weight's zeros add nothing
            let (n, values) = (x.len(), weight.as_slice());
            let mut total = 0.0;
            for i in 0..n {
                for j in 0..n {
                    let w = values[i + j * n];
                    if w != 0.0 {
                        total += (x[i] - r[i]) * w * (x[j] - r[j]);
                    }
                }
            }
            total
        };
        let mut total = 0.0;
        for k in 0..problem.horizon {
            total += quadratic(
                problem.stage_state_weight(k + 1),
                scaled.states[k].as_slice(),
                data.state_reference[k].as_slice(),
            );
            total += quadratic(
                &problem.r,
                scaled.inputs[k].as_slice(),
                data.input_reference[k].as_slice(),
            );
            let previous = if k == 0 {
                data.previous_input.as_slice()
            } else {
                scaled.inputs[k - 1].as_slice()
            };
            total += quadratic(&problem.s, scaled.inputs[k].as_slice(), previous);
            for (slot, eps) in scaled.state_slack[k].iter().enumerate() {
                let eps = eps.max(0.0);
                total += problem.state_soft.quadratic[slot] * eps * eps
                    + problem.state_soft.linear[slot] * eps;
            }
            if let Some(soft) = &problem.input_soft {
                for (slot, eps) in scaled.input_slack[k].iter().enumerate() {
                    let eps = eps.max(0.0);
                    total += soft.quadratic[slot] * eps * eps + soft.linear[slot] * eps;
                }
            }
        }
        total * problem.cost_scale
    }
}

fn write_scaled(
    field: &'static str,
    values: &[f64],
    scale: &[f64],
    out: &mut [f64],
) -> Result<(), Error> {
    check_len(field, values, scale.len())?;
    crate::config::check_all_finite(field, values)?;
    for i in 0..values.len() {
        out[i] = values[i] / scale[i];
    }
    Ok(())
}
