//! [`SelectedController`]: the controller a scenario's `controller` field names
//! ([`ControllerKind`]), as one concrete type for the front ends that drive a controller
//! interactively (the operator station, the Python module). They need more than the
//! [`Controller`] trait: a start at known reference lengths (`reset_at`), the control mode and
//! which controller runs; a `Box<dyn Controller>` cannot give them.

use arm_kinematics::Robot;
use hydro_model::HydraulicParameters;
use ik_qp::ControlMode;
use nalgebra::Vector4;

use super::{ControllerKind, UnifiedController, UnifiedSettings};
use crate::cascade::CartesianController;
use crate::config::ControllerConfig;
use crate::controller::{Controller, StepReport};
use crate::error::Result;
use crate::machine::N;
use crate::measurement::{Measurement, OperatorCommand, ValveCommand};
use crate::supervisor::Event;

/// The cascade or the unified MPC, as [`ControllerKind`] selects (see the module docs).
#[derive(Debug)]
pub enum SelectedController {
    /// The CLIK-QP + MPC cascade.
    Cascade(Box<CartesianController>),
    /// The unified task-space MPC.
    Unified(Box<UnifiedController>),
}

impl SelectedController {
    /// The controller `kind` names, with `config` for the arm `robot` and the nominal
    /// `hydraulics`, not started.
    ///
    /// # Errors
    /// Settings outside their domain (the field named), or a robot and hydraulics that do not
    /// describe one machine.
    pub fn new(
        config: ControllerConfig,
        kind: &ControllerKind,
        robot: &Robot,
        hydraulics: &HydraulicParameters,
    ) -> Result<Self> {
        Ok(match kind {
            ControllerKind::Cascade => Self::Cascade(Box::new(CartesianController::new(
                config, robot, hydraulics,
            )?)),
            ControllerKind::Unified(settings) => Self::Unified(Box::new(UnifiedController::new(
                config,
                settings.clone(),
                robot,
                hydraulics,
            )?)),
        })
    }

    /// `"cascade"` or `"unified"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cascade(_) => "cascade",
            Self::Unified(_) => "unified",
        }
    }

    /// The [`ControllerKind`] that builds this controller again (its settings as built).
    pub fn kind(&self) -> ControllerKind {
        match self {
            Self::Cascade(_) => ControllerKind::Cascade,
            Self::Unified(u) => ControllerKind::Unified(u.settings().clone()),
        }
    }

    /// The unified controller's own settings, when it is the unified one.
    pub fn unified_settings(&self) -> Option<&UnifiedSettings> {
        match self {
            Self::Cascade(_) => None,
            Self::Unified(u) => Some(u.settings()),
        }
    }

    /// The settings both controllers share.
    pub fn config(&self) -> &ControllerConfig {
        match self {
            Self::Cascade(c) => c.config(),
            Self::Unified(u) => u.config(),
        }
    }

    /// The control mode of thesis section 3.5.
    pub fn mode(&self) -> ControlMode {
        match self {
            Self::Cascade(c) => c.mode(),
            Self::Unified(u) => u.mode(),
        }
    }

    /// Switches the control mode (the task reference stays where it is).
    pub fn set_mode(&mut self, mode: ControlMode) {
        match self {
            Self::Cascade(c) => c.set_mode(mode),
            Self::Unified(u) => u.set_mode(mode),
        }
    }

    /// Starts at `measurement` with the task reference (and the null-space target, unless
    /// configured) at `reference_lengths` \[m\]: [`CartesianController::reset_at`] or
    /// [`UnifiedController::reset_at`].
    ///
    /// # Errors
    /// As [`Controller::reset`].
    pub fn reset_at(
        &mut self,
        measurement: &Measurement,
        reference_lengths: &Vector4<f64>,
    ) -> Result<()> {
        match self {
            Self::Cascade(c) => c.reset_at(measurement, reference_lengths),
            Self::Unified(u) => u.reset_at(measurement, reference_lengths),
        }
    }

    /// Replaces the virtual walls at run time, every other state kept:
    /// [`crate::Supervised::set_walls`].
    ///
    /// # Errors
    /// As [`crate::Supervised::set_walls`] (the walls then unchanged).
    pub fn set_walls(&mut self, walls: Vec<crate::worksite::Wall>) -> Result<()> {
        match self {
            Self::Cascade(c) => c.set_walls(walls),
            Self::Unified(u) => u.set_walls(walls),
        }
    }

    /// The one behind the [`Controller`] trait.
    pub fn as_dyn(&self) -> &dyn Controller {
        match self {
            Self::Cascade(c) => c.as_ref(),
            Self::Unified(u) => u.as_ref(),
        }
    }

    /// The one behind the [`Controller`] trait, mutable.
    pub fn as_dyn_mut(&mut self) -> &mut dyn Controller {
        match self {
            Self::Cascade(c) => c.as_mut(),
            Self::Unified(u) => u.as_mut(),
        }
    }
}

impl Controller for SelectedController {
    fn reset(&mut self, measurement: &Measurement) -> Result<()> {
        self.as_dyn_mut().reset(measurement)
    }

    fn step(
        &mut self,
        t: f64,
        measurement: &Measurement,
        command: &OperatorCommand,
    ) -> &ValveCommand {
        self.as_dyn_mut().step(t, measurement, command)
    }

    fn report(&self) -> &StepReport {
        self.as_dyn().report()
    }

    fn events(&self) -> &[Event] {
        self.as_dyn().events()
    }

    fn desired_lengths(&self) -> [f64; N] {
        self.as_dyn().desired_lengths()
    }

    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()> {
        self.as_dyn_mut()
            .set_solver_limits(time_limit_s, max_iterations)
    }

    fn operator_stop(&mut self) {
        self.as_dyn_mut().operator_stop();
    }

    fn release_operator_stop(&mut self, command: &OperatorCommand) -> bool {
        self.as_dyn_mut().release_operator_stop(command)
    }

    fn operator_stop_latched(&self) -> bool {
        self.as_dyn().operator_stop_latched()
    }
}
