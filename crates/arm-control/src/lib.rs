//! The cartesian controller of a four-cylinder hydraulic manipulator, as a machine embeds it:
//! the operator commands the tool's velocity (x, z, pitch rates) with joysticks, and every
//! control interval the controller turns the machine's measurement into four valve-flow
//! references that are always finite and admissible.
//!
//! It holds the controller side of the thesis "Inverse kinematic optimization and MPC on a
//! four-link hydraulic manipulator" (section 3.5, Figure 3.4), and the supervisor that a machine
//! needs around it:
//! - the **supervisor** ([`supervisor`]): plausibility checks of every sample, bridging of
//!   rejected samples by the valve model, valve-consistency, sensor-noise (a force step in the
//!   chamber pressures told from sensor noise) and pump-margin checks, the chamber transducers
//!   against the arm's statics (eq 3.51 with a payload: [`supervisor::ForceBalance`]), command screening, the
//!   flow guard, safe stop and restart; its events are returned to the caller
//!   ([`Controller::events`]);
//! - the **estimator** ([`estimator`]): finite differences (the thesis) or a Kalman filter;
//! - the **inverse kinematics** (`ik-qp`): the cylinder-space CLIK-QP of eqs 3.27-3.32 with the
//!   null-space objective, integrating the operator's command, and its targets over the horizon;
//! - the **MPC** (`mpc-core`, eqs 3.57-3.77) on the first-order model of eq 3.26 (area scheduled
//!   on the flow direction, eq 3.24; discretised by eq 2.65), with the stroke projection of the
//!   start state and the fallback ([`mpc_setup`]);
//! - the **unified task-space MPC** ([`unified`]): the IK and the MPC replaced by one
//!   QP per step over the cylinder states of eq 3.26 whose cost is the tool's tracking error,
//!   the forward kinematics (eq 3.48) linearised stage by stage by real-time iteration, with a
//!   flow-disturbance model as its integral action, behind the same supervisor and flow guard
//!   ([`UnifiedController`]; a scenario selects it with [`ControllerKind`]).
//!
//! It depends on nothing that simulates: `ik-qp`, `mpc-core`, `arm-kinematics`, and
//! `hydro-model` without its `simulator` feature (the parameters and the first-order model
//! only). `cargo tree -p arm-control -e normal` shows no integrator, no rayon, no csv, no random
//! numbers; the only file format is RON, for the robot and hydraulics files a machine reads
//! at start-up (through `config-io`).
//!
//! # Main types
//! - [`CartesianController`]: [`CartesianController::new`] (settings, robot, hydraulics),
//!   [`Controller::reset`] at the measured state, [`Controller::step`] once per interval.
//! - [`Controller`]: the trait a simulation loop or a machine's control task runs; other
//!   controllers plug in through it.
//! - [`UnifiedController`] ([`UnifiedSettings`]): the unified task-space MPC, the same API.
//! - [`Measurement`] (cylinder lengths; chamber, supply and load-sense pressures where fitted),
//!   [`OperatorCommand`], [`ValveCommand`].
//! - [`ControllerConfig`] ([`MpcSettings`], [`SensorSpec`], `ik_qp::IkConfig`,
//!   [`supervisor::SupervisorConfig`], [`estimator::EstimatorKind`]), serde/RON.
//! - [`StepReport`] and [`supervisor::Event`]: what each step did.
//! - [`path::TaskPath`] (waypoints with speeds, `ControllerConfig::path`) and its compiled
//!   [`path::PathPlan`]: a predefined path instead of the joystick (thesis section 5.1.3).
//! - [`shaping::CommandShaping`] (`ControllerConfig::shaping`: a delay and moving averages of
//!   the operator's command) and its [`shaping::Shaper`]: the operator look-ahead of thesis
//!   sections 5.1.3 and 6.2, the shaped command's future handed to the IK over the horizon.
//! - [`worksite::Worksite`] (`ControllerConfig::worksite`, all off by default): the work-site
//!   functions beyond the thesis: the tool's mass read off the chamber pressures
//!   ([`payload::ToolMassEstimator`], eq 3.51 solved for a payload), virtual walls
//!   ([`worksite::Wall`]: velocity dampers in the IK over a braking time as the cartesian box
//!   of eq 3.27, and the supervisor's crossing check [`wall_check::WallCheck`]) and the
//!   tipping guard ([`worksite::TippingGuard`]).
//! - [`Error`]: construction and configuration errors (a step never fails).
//!
//! `examples/embed.rs` runs the controller against a stand-in plant and shows the whole API a
//! machine integrator needs.

pub mod cascade;
pub mod config;
pub mod controller;
pub mod error;
pub mod estimator;
pub mod machine;
pub mod measurement;
pub mod mpc_setup;
pub mod path;
pub mod payload;
pub mod shaping;
pub mod supervised;
pub mod supervisor;
pub mod unified;
pub mod wall_check;
pub mod worksite;

pub use cascade::{CartesianController, CascadePlanner};
pub use config::{ControllerConfig, MAX_HORIZON, MpcSettings};
pub use controller::{Controller, StepReport};
pub use error::{Error, Result};
pub use machine::{MachineModel, valve_capacity};
pub use measurement::{Measurement, OperatorCommand, SensorSpec, ValveCommand};
pub use supervised::{Plan, PlanInput, Planner, Supervised};
pub use unified::{
    ControllerKind, SelectedController, UnifiedController, UnifiedPlanner, UnifiedSettings,
};

pub use arm_kinematics;
pub use hydro_model;
pub use ik_qp;
pub use mpc_core;
