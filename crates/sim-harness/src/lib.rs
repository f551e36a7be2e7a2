//! Closed-loop simulation of the hydraulic arm: scenarios, plant, sensors, controller, metrics and
//! result files.
//!
//! This crate composes the others; `xtask` reaches every library of the workspace through the
//! re-exports below, so the command line depends on this crate and `sensitivity` only.
//!
//! Modules:
//! - [`step`]: the thesis's open-loop step test of one actuator (eqs 3.18-3.19) with the
//!   spool-controlled, flow-controlled and first-order models, and its metrics (rise time,
//!   eq 3.23 RMSE, plausibility), as used by `cargo xtask step` and the sensitivity study.
//! - [`study`]: the hydraulic sensitivity study (sections 3.1.2-3.1.3, Table 3.1, eqs
//!   3.20-3.23): the step test as a model over the ten Table 3.1 parameters, OAT for both
//!   valve variants and Morris screening, as used by `cargo xtask oat` and `cargo xtask morris`.
//!
//! - [`scenario`]: one RON file per simulated case (`scenarios/square/`), loaded with its robot and
//!   hydraulics files into a [`scenario::Setup`], every value validated with the field named;
//!   [`scenario::Scenario::controller_config`] is the `arm-control` configuration it runs.
//! - [`plant`]: the simulated machine behind one type ([`plant::SimulatedMachine`]): the
//!   four-cylinder plant of `hydro-model` under gravity on the arm (`arm-dynamics`), its
//!   [`sensors`] and the [`fault`] injector; it gives the truth, what the sensors deliver
//!   (`arm_control::Measurement`), applies a valve command and advances.
//! - [`closed_loop`]: the closed loop of section 3.5 (Figure 3.4): any `arm_control::Controller`
//!   (by default the `CartesianController`: supervisor, estimator, CLIK-QP, MPC) against the
//!   simulated machine, driven by a scripted [`operator`]; its records, `summary.json` and CSV,
//!   as used by `cargo xtask square`.
//! - [`fault`]: the faults a scenario injects (sensor, actuator, supply, operator and solver
//!   faults as the scenario option `faults`) and the machine-side injector; the supervisor
//!   that must detect them lives in `arm-control`, which never sees a fault flag.
//! - [`report`]: the per-fault report of `cargo xtask faults` (`scenarios/faults/`,
//!   `docs/faults.md`).
//! - [`robustness`]: the closed loop's robustness over the whole machine: Morris
//!   screening and Monte Carlo over every actuator's Table 3.1 parameters, the pump, the tool's
//!   mass and the sensor noise, each run a closed-loop scenario, as used by
//!   `cargo xtask robustness`.
//! - [`stability`]: the stability and feasibility map of the unconstrained MPC + CLIK loop on
//!   the first-order model over a grid of model errors, its eigenvalues checked
//!   against simulations of the same controller code, as used by `cargo xtask stability`.
//!
//! Main types: [`scenario::Scenario`], [`scenario::Setup`], [`plant::SimulatedMachine`],
//! [`closed_loop::run`] and [`closed_loop::run_with`] -> [`closed_loop::RunResult`]
//! ([`closed_loop::Record`] per step, [`closed_loop::Summary`]), [`step::StepTestParameters`],
//! [`study::HydraulicStudy`], [`fault::Fault`], [`fault::injector::FaultInjector`],
//! [`report::FaultReport`], [`Error`].
//!
//! Thesis equations used here (implemented in the crates below): the flow estimate
//! Q = A_c L_dot of eq 3.24, F_ext = xi^T g(q) of eq 3.51 (or eq 3.55 in full), the first-order
//! model of eq 3.26 discretised by eq 2.65, the step test of eqs 3.18-3.19 and the metrics of
//! section 3.1.3 and eq 3.23.

pub use arm_control;
pub use arm_dynamics;
pub use arm_kinematics;
pub use hydro_model;
pub use ik_qp;
pub use mpc_core;
pub use sensitivity;

mod capacity;
pub mod closed_loop;
pub mod error;
pub mod fault;
pub mod operator;
pub mod plant;
pub mod report;
pub mod robustness;
pub mod scenario;
pub mod sensors;
pub mod stability;
pub mod step;
pub mod study;

pub use error::Error;
