//! The stiff integrator wrapper: diffsol's variable-order BDF with a dense nalgebra LU and the
//! analytic Jacobian of [`HydraulicModel::jacobian`].
//!
//! Inputs (valve commands, external forces, pressure-reading offsets, rigid-load mass matrix)
//! are held over each call to [`Simulator::advance`] (zero-order hold). When an input or
//! a parameter changed since the last interval, the solver restarts cleanly: the derivative is
//! re-evaluated with the new inputs, the BDF history is dropped (first order) and the step size
//! is reset to [`SolverSettings::restart_step`]. Without changes it continues its history.
//!
//! diffsol's solver object borrows its problem, so it is rebuilt at every interval from the
//! state kept between intervals. That costs a few small allocations per control interval
//! (the Jacobian and its LU are recomputed anyway at a restart); nothing is allocated per
//! sample by this wrapper. The solver works on states scaled to order one
//! ([`HydraulicModel::state_scales`]); everything visible outside is SI.
//!
//! This file holds the settings and the [`Simulator`]; `simulator/equations.rs` the plant as
//! the methods' equations (scaling, work space, diffsol's operator traits), and
//! `simulator/interval.rs` one interval's integration per method with its observer.

use std::cell::RefCell;

use diffsol::{
    NalgebraContext, NalgebraLU, NalgebraMat, NalgebraVec, OdeBuilder, OdeSolverProblem, Vector,
};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, positive};
use crate::model::{
    CylinderOutputs, HydraulicModel, Inputs, Preload, PressureSensorOffsets, PumpOutputs, Scratch,
    validate_pressure_offsets,
};
use crate::params::HydraulicParameters;

mod equations;
mod interval;

use equations::{PlantEquations, Work};
use interval::{
    IntervalIo, IntervalSetup, SampledObserver, SolverState, fresh_state, run_interval,
};

type Mat = NalgebraMat<f64>;
type Vec64 = NalgebraVec<f64>;
type Lu = NalgebraLU<f64>;

/// The stiff integration method (all from diffsol, all with the analytic Jacobian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum IntegrationMethod {
    /// Variable-order (1-5) BDF. Fast, but its orders 3-5 are not A-stable: on lightly damped
    /// piston modes (hundreds of Hz, little damping) at loose tolerances it can sustain a
    /// spurious oscillation.
    Bdf,
    /// TR-BDF2, a one-step L-stable second-order SDIRK.
    TrBdf2,
    /// ESDIRK3(4), a one-step L-stable third-order SDIRK with an embedded fourth-order
    /// estimate.
    Esdirk34,
    /// ROS34PW2 (Rang and Angermann 2005), this crate's own linearly implicit method: a
    /// four-stage L-stable, stiffly accurate Rosenbrock-W method of order 3 with an embedded
    /// order-2 estimate. One Jacobian and one LU factorisation per step, no Newton iteration,
    /// every buffer allocated once; the dense output between steps is a cubic Hermite
    /// interpolant (module `rosenbrock`).
    Ros34Pw2,
}

/// Tolerances and limits of the integrator. All absolute tolerances in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// Integration method. Default [`IntegrationMethod::TrBdf2`] (cheapest per accuracy here,
    /// measured against BDF and ESDIRK3(4) on the step test and the four-cylinder benchmark).
    pub method: IntegrationMethod,
    /// Relative tolerance [-]. Default 1e-5.
    pub relative_tolerance: f64,
    /// Absolute tolerance on piston positions \[m\]. Default 1e-7.
    pub position_tolerance: f64,
    /// Absolute tolerance on piston velocities [m/s]. Default 1e-5.
    pub velocity_tolerance: f64,
    /// Absolute tolerance on pressures \[Pa\]. Default 100.
    pub pressure_tolerance: f64,
    /// Absolute tolerance on spool positions \[m\]. Default 1e-9.
    pub spool_tolerance: f64,
    /// Absolute tolerance on the swash angle [-]. Default 1e-7.
    pub swash_tolerance: f64,
    /// First step after a restart \[s\]. Default 1e-5.
    pub restart_step: f64,
    /// Most internal steps allowed in one call to `advance` before it fails. Default 200000.
    pub max_steps_per_interval: usize,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            method: IntegrationMethod::TrBdf2,
            relative_tolerance: 1.0e-5,
            position_tolerance: 1.0e-7,
            velocity_tolerance: 1.0e-5,
            pressure_tolerance: 100.0,
            spool_tolerance: 1.0e-9,
            swash_tolerance: 1.0e-7,
            restart_step: 1.0e-5,
            max_steps_per_interval: 200_000,
        }
    }
}

impl SolverSettings {
    /// Settings for closed-loop simulation, about four times faster than [`Self::default`] at
    /// the same position accuracy: TR-BDF2 with relative tolerance 1e-4, pressures to 1e4 Pa,
    /// velocities to 1e-3 m/s, and a first step of 1 ms after each input change (the error test
    /// shrinks it where the change needs). The default resolves the ringing of the lightly
    /// damped piston modes (hundreds of Hz) that every input change excites to 100 Pa; these
    /// settings let the L-stable method damp what the positions do not feel. Its steps and
    /// errors against a tight reference are measured in docs/hydraulics.md.
    pub fn fast() -> Self {
        Self {
            relative_tolerance: 1.0e-4,
            pressure_tolerance: 1.0e4,
            velocity_tolerance: 1.0e-3,
            restart_step: 1.0e-3,
            ..Self::default()
        }
    }

    /// The closed loop's settings (the scenarios' default `plant_solver`): the crate's own
    /// [`IntegrationMethod::Ros34Pw2`] with relative tolerance 1e-5 (as the default, so the
    /// positions keep the default's accuracy), pressures to 1e3 Pa, velocities to 1e-4 m/s and
    /// a first step of 1 ms after each input change. Its accuracy against tight ESDIRK3(4)
    /// references (test `closed_loop_settings_track_a_tight_reference`) and its cost are
    /// measured in docs/hydraulics.md.
    pub fn closed_loop() -> Self {
        Self {
            method: IntegrationMethod::Ros34Pw2,
            pressure_tolerance: 1.0e3,
            velocity_tolerance: 1.0e-4,
            restart_step: 1.0e-3,
            ..Self::default()
        }
    }

    /// Checks that every tolerance is positive and finite.
    pub fn validate(&self) -> Result<()> {
        positive("solver.relative_tolerance", self.relative_tolerance)?;
        positive("solver.position_tolerance", self.position_tolerance)?;
        positive("solver.velocity_tolerance", self.velocity_tolerance)?;
        positive("solver.pressure_tolerance", self.pressure_tolerance)?;
        positive("solver.spool_tolerance", self.spool_tolerance)?;
        positive("solver.swash_tolerance", self.swash_tolerance)?;
        positive("solver.restart_step", self.restart_step)?;
        if self.max_steps_per_interval == 0 {
            return Err(Error::InvalidParameter {
                field: "solver.max_steps_per_interval".into(),
                value: 0.0,
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// Counters of the integration, for reports and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SimulatorStatistics {
    /// Accepted internal steps.
    pub steps: usize,
    /// Calls to `advance` that integrated a non-empty interval.
    pub intervals: usize,
    /// Intervals that began with a restart (input or parameter change).
    pub restarts: usize,
    /// Newton iterations (each one linear solve with the factorised iteration matrix).
    pub newton_iterations: usize,
    /// Jacobian evaluations with LU factorisations.
    pub linear_solver_setups: usize,
    /// Steps rejected by the local error test.
    pub error_test_failures: usize,
    /// Newton convergence failures.
    pub newton_failures: usize,
}

/// What an observer of [`Simulator::advance_observed`] is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObservationKind {
    /// A point of the requested uniform sample grid (interpolated by the BDF polynomial).
    Sample,
    /// The end of an accepted internal step (for extremes that fall between samples).
    Step,
}

/// A state seen during integration.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Time \[s\].
    pub time: f64,
    /// The full state vector (SI, layout of [`crate::model`]).
    pub state: &'a [f64],
    /// Sample or internal step.
    pub kind: ObservationKind,
}

/// A running simulation of a [`HydraulicModel`]: holds the state between control intervals.
pub struct Simulator {
    problem: OdeSolverProblem<PlantEquations>,
    solver_state: Option<SolverState>,
    time: f64,
    state: Vec<f64>,
    interpolated: Vec64,
    interpolated_si: Vec<f64>,
    restart: bool,
    settings: SolverSettings,
    statistics: SimulatorStatistics,
    cylinder_outputs: Vec<CylinderOutputs>,
    pump_outputs: PumpOutputs,
    output_scratch: Scratch,
    /// Work space of the load-matrix check (N * N).
    load_work: Vec<f64>,
}

impl std::fmt::Debug for Simulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulator")
            .field("time", &self.time)
            .field("state", &self.state)
            .field("inputs", &self.problem.eqn.inputs)
            .field("statistics", &self.statistics)
            .finish_non_exhaustive()
    }
}

fn integration_error(time: f64, e: impl std::fmt::Display) -> Error {
    Error::Integration {
        time,
        message: e.to_string(),
    }
}

impl Simulator {
    /// A simulator of `params` starting at time 0 from the SI state `initial`, with zero inputs.
    pub fn new(
        params: HydraulicParameters,
        initial: &[f64],
        settings: SolverSettings,
    ) -> Result<Self> {
        settings.validate()?;
        let model = HydraulicModel::new(params)?;
        let n = model.state_len();
        if initial.len() != n {
            return Err(Error::InvalidInput {
                field: "initial".into(),
                value: initial.len() as f64,
                reason: "length must be 5 * actuators + 2",
            });
        }
        if let Some((i, v)) = initial.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::InvalidInput {
                field: format!("initial[{i}]"),
                value: *v,
                reason: "must be finite",
            });
        }
        let mut scales = vec![0.0; n];
        model.state_scales(&mut scales);
        let atol: Vec<f64> = scales
            .iter()
            .enumerate()
            .map(|(i, s)| settings_tolerance(&model, &settings, i) / s)
            .collect();
        let actuators = model.actuator_count();
        let jacobian_scales = (0..n * n).map(|i| scales[i / n] / scales[i % n]).collect();
        let eqn = PlantEquations {
            jacobian_scales,
            inverse_scales: scales.iter().map(|s| 1.0 / s).collect(),
            inputs: Inputs::zeros(actuators),
            initial: initial.iter().zip(&scales).map(|(x, s)| x / s).collect(),
            work: RefCell::new(Work {
                x: vec![0.0; n],
                dx: vec![0.0; n],
                jac: vec![0.0; n * n],
                scratch: Scratch::new(actuators),
            }),
            scales,
            model,
            ctx: NalgebraContext::default(),
        };
        let mut problem = OdeBuilder::<Mat>::new()
            .rtol(settings.relative_tolerance)
            .atol(atol)
            .h0(settings.restart_step)
            .build_from_eqn(eqn)
            .map_err(|e| integration_error(0.0, e))?;
        problem.ode_options.max_number_timesteps = settings.max_steps_per_interval;
        let solver_state = Some(fresh_state(
            &problem,
            settings.method,
            0.0,
            settings.restart_step,
        )?);
        Ok(Self {
            interpolated: Vec64::zeros(n, *problem.context()),
            problem,
            solver_state,
            time: 0.0,
            state: initial.to_vec(),
            interpolated_si: vec![0.0; n],
            restart: true,
            settings,
            statistics: SimulatorStatistics::default(),
            cylinder_outputs: vec![CylinderOutputs::default(); actuators],
            pump_outputs: PumpOutputs::default(),
            output_scratch: Scratch::new(actuators),
            load_work: vec![0.0; actuators * actuators],
        })
    }

    /// A simulator starting from [`HydraulicModel::rest_state`] with the given piston positions
    /// \[m\] and external forces \[N\] (the forces are also set as the held inputs).
    pub fn at_rest(
        params: HydraulicParameters,
        positions: &[f64],
        forces: &[f64],
        settings: SolverSettings,
    ) -> Result<Self> {
        let model = HydraulicModel::new(params.clone())?;
        let mut x = vec![0.0; model.state_len()];
        model.rest_state(positions, forces, &mut x)?;
        let mut sim = Self::new(params, &x, settings)?;
        sim.set_inputs(&vec![0.0; forces.len()], forces)?;
        Ok(sim)
    }

    /// A simulator of a machine at rest with its valves closed
    /// ([`HydraulicModel::equilibrium_state`]): pistons still at `positions` \[m\], chamber
    /// pressures balancing `forces` \[N\] as `preload` says, spools centred, the pump at
    /// stand-by. The forces are also set as the held inputs, with zero valve commands.
    pub fn at_equilibrium(
        params: HydraulicParameters,
        positions: &[f64],
        forces: &[f64],
        preload: Preload,
        settings: SolverSettings,
    ) -> Result<Self> {
        let model = HydraulicModel::new(params.clone())?;
        let mut x = vec![0.0; model.state_len()];
        model.equilibrium_state(positions, forces, preload, &mut x)?;
        let mut sim = Self::new(params, &x, settings)?;
        sim.set_inputs(&vec![0.0; forces.len()], forces)?;
        Ok(sim)
    }

    /// Simulated time \[s\].
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The current state (SI, layout of [`crate::model`]).
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// The model (parameters, right-hand side, Jacobian).
    pub fn model(&self) -> &HydraulicModel {
        &self.problem.eqn.model
    }

    /// The held inputs.
    pub fn inputs(&self) -> &Inputs {
        &self.problem.eqn.inputs
    }

    /// Integration counters.
    pub fn statistics(&self) -> SimulatorStatistics {
        self.statistics
    }

    /// Number of actuators.
    pub fn actuator_count(&self) -> usize {
        self.problem.eqn.model.actuator_count()
    }

    fn check_index(&self, name: &str, i: usize, value: f64) -> Result<()> {
        if i >= self.actuator_count() {
            return Err(Error::InvalidInput {
                field: format!("{name}[{i}]"),
                value,
                reason: "no such actuator",
            });
        }
        if !value.is_finite() {
            return Err(Error::InvalidInput {
                field: format!("{name}[{i}]"),
                value,
                reason: "must be finite",
            });
        }
        Ok(())
    }

    /// Sets the command of valve `i` (x_v,ref \[m\] or Q_v,ref [m^3/s] by its control mode),
    /// held from now on. NaN or infinite values are rejected.
    pub fn set_valve_command(&mut self, i: usize, value: f64) -> Result<()> {
        self.check_index("valve_commands", i, value)?;
        let slot = &mut self.problem.eqn.inputs.valve_commands[i];
        if *slot != value {
            *slot = value;
            self.restart = true;
        }
        Ok(())
    }

    /// Sets the external force on cylinder `i` \[N\], held from now on.
    pub fn set_external_force(&mut self, i: usize, value: f64) -> Result<()> {
        self.check_index("external_forces", i, value)?;
        let slot = &mut self.problem.eqn.inputs.external_forces[i];
        if *slot != value {
            *slot = value;
            self.restart = true;
        }
        Ok(())
    }

    /// Sets every valve command and external force at once (slices of length N); nothing is
    /// changed if any value is rejected.
    pub fn set_inputs(&mut self, valve_commands: &[f64], external_forces: &[f64]) -> Result<()> {
        crate::model::validate_inputs(valve_commands, external_forces, self.actuator_count())?;
        for i in 0..self.actuator_count() {
            self.set_valve_command(i, valve_commands[i])?;
            self.set_external_force(i, external_forces[i])?;
        }
        Ok(())
    }

    /// Closes (`true`) or opens the lock valves of the actuators that have them, held from now
    /// on ([`crate::params::ActuatorParameters::lock_valves`]). Allocates nothing.
    pub fn set_work_lines_locked(&mut self, locked: bool) {
        let held = &mut self.problem.eqn.inputs.work_lines_locked;
        self.restart |= *held != locked;
        *held = locked;
    }

    /// Sets the offsets of the pressure readings that each flow-controlled valve's
    /// feed-forward uses (one entry per valve, \[Pa\]; see [`PressureSensorOffsets`]), held from
    /// now on. They change the spool references only, never the physics. Nothing is changed
    /// if any value is rejected (wrong length, NaN or infinite, naming the entry). Allocates
    /// nothing.
    pub fn set_pressure_offsets(&mut self, offsets: &[PressureSensorOffsets]) -> Result<()> {
        validate_pressure_offsets(offsets, self.actuator_count())?;
        let held = &mut self.problem.eqn.inputs.pressure_offsets;
        if held.as_slice() != offsets {
            held.copy_from_slice(offsets);
            self.restart = true;
        }
        Ok(())
    }

    /// Sets the mass matrix M_load of a rigid load carried by the rods \[kg\], held from now on:
    /// column-major N x N (nalgebra's layout; the matrix is symmetric, so row-major is the
    /// same), and the piston accelerations then solve
    /// `(diag(m_p) + M_load) dv/dt = F_hyd - F_frict - F_drag - F_ext + F_stop` for all
    /// cylinders at once ([`crate::load`]). An empty slice or an all-zero matrix removes the
    /// load (each piston obeys eq 3.2 alone, exactly as without this input).
    ///
    /// Rejected, leaving the held load as it was, with an error naming the entry and the value:
    /// a length other than 0 or N^2, a non-finite entry, an asymmetry beyond
    /// [`crate::load::LOAD_MASS_SYMMETRY_TOLERANCE`], a `diag(m_p) + M_load` that is not
    /// positive definite. Allocates nothing.
    pub fn set_load_mass(&mut self, load_mass: &[f64]) -> Result<()> {
        self.problem
            .eqn
            .model
            .check_load_mass_in(load_mass, &mut self.load_work)?;
        let load: &[f64] = if load_mass.iter().all(|m| *m == 0.0) {
            &[]
        } else {
            load_mass
        };
        let held = &mut self.problem.eqn.inputs.load_mass;
        if held.as_slice() != load {
            held.clear();
            held.extend_from_slice(load);
            self.restart = true;
        }
        Ok(())
    }

    /// The held rigid-load mass matrix (empty: no load) \[kg\], column-major N x N.
    pub fn load_mass(&self) -> &[f64] {
        &self.problem.eqn.inputs.load_mass
    }

    /// The parameters in use.
    pub fn parameters(&self) -> &HydraulicParameters {
        self.problem.eqn.model.parameters()
    }

    /// Replaces the parameters between two intervals (fault knobs, for example); validated
    /// first, the number of actuators must stay, and a held rigid load must stay valid with
    /// the new piston masses. The next interval restarts the solver.
    pub fn set_parameters(&mut self, params: HydraulicParameters) -> Result<()> {
        params.validate()?;
        let n = self.actuator_count();
        let load = &self.problem.eqn.inputs.load_mass;
        if params.actuators.len() == n && !load.is_empty() {
            crate::load::check_load_mass(
                load,
                |i| params.actuators[i].cylinder.piston_mass,
                n,
                &mut self.load_work,
            )?;
        }
        self.problem.eqn.model.set_parameters(params)?;
        self.restart = true;
        Ok(())
    }

    /// Edits a copy of the parameters with `edit`, validates and applies it (a `params_mut`
    /// that cannot leave the model invalid).
    pub fn update_parameters(&mut self, edit: impl FnOnce(&mut HydraulicParameters)) -> Result<()> {
        let mut params = self.parameters().clone();
        edit(&mut params);
        self.set_parameters(params)
    }

    /// Outputs (flows, sensed pressure, end-stop forces) at the current state and inputs.
    pub fn outputs(&mut self) -> (&[CylinderOutputs], &PumpOutputs) {
        let eqn = &self.problem.eqn;
        eqn.model.outputs(
            &self.state,
            &eqn.inputs,
            &mut self.cylinder_outputs,
            &mut self.pump_outputs,
            &mut self.output_scratch,
        );
        (&self.cylinder_outputs, &self.pump_outputs)
    }

    /// Integrates `duration` seconds with the held inputs.
    pub fn advance(&mut self, duration: f64) -> Result<()> {
        self.advance_impl(duration, None)
    }

    /// Integrates `duration` seconds with the held inputs, showing `observer` every internal
    /// step and every point `k * sample_interval` (absolute time) inside `(t, t + duration]`.
    pub fn advance_observed(
        &mut self,
        duration: f64,
        sample_interval: f64,
        observer: &mut dyn FnMut(Observation<'_>),
    ) -> Result<()> {
        positive("sample_interval", sample_interval).map_err(|_| Error::InvalidInput {
            field: "sample_interval".into(),
            value: sample_interval,
            reason: "must be finite and > 0",
        })?;
        self.advance_impl(duration, Some((sample_interval, observer)))
    }

    fn advance_impl(&mut self, duration: f64, mut observer: SampledObserver<'_>) -> Result<()> {
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(Error::InvalidInput {
                field: "duration".into(),
                value: duration,
                reason: "must be finite and >= 0",
            });
        }
        let t_end = self.time + duration;
        if duration <= 1e-12 * (1.0 + self.time.abs()) {
            return Ok(());
        }
        let Some(state) = self.solver_state.take() else {
            return Err(integration_error(
                self.time,
                "no solver state (internal error)",
            ));
        };
        let result = run_interval(
            &self.problem,
            state,
            IntervalSetup {
                t_end,
                restart: self.restart,
                restart_step: self.settings.restart_step,
                start: self.time,
            },
            IntervalIo {
                scales: &self.problem.eqn.scales,
                si_state: &mut self.state,
                interpolated: &mut self.interpolated,
                interpolated_si: &mut self.interpolated_si,
                observer: &mut observer,
                statistics: &mut self.statistics,
            },
        );
        match result {
            Ok(state) => {
                self.solver_state = Some(state);
                self.statistics.intervals += 1;
                if self.restart {
                    self.statistics.restarts += 1;
                }
                self.restart = false;
                self.time = t_end;
                Ok(())
            }
            Err((time, message)) => {
                // Rebuild a solver state from the last accepted state so that the caller may
                // continue (for example with other inputs) after counting the failure.
                let eqn = &mut self.problem.eqn;
                eqn.initial = self
                    .state
                    .iter()
                    .zip(&eqn.scales)
                    .map(|(x, s)| x / s)
                    .collect();
                self.solver_state = Some(fresh_state(
                    &self.problem,
                    self.settings.method,
                    self.time,
                    self.settings.restart_step,
                )?);
                self.restart = true;
                Err(Error::Integration { time, message })
            }
        }
    }
}

fn settings_tolerance(model: &HydraulicModel, s: &SolverSettings, index: usize) -> f64 {
    let pump = model.supply_pressure_index();
    if index == pump {
        s.pressure_tolerance
    } else if index == pump + 1 {
        s.swash_tolerance
    } else {
        match index % crate::model::CYLINDER_STATES {
            crate::model::POSITION => s.position_tolerance,
            crate::model::VELOCITY => s.velocity_tolerance,
            crate::model::SPOOL => s.spool_tolerance,
            _ => s.pressure_tolerance,
        }
    }
}
