//! The project's studies of the closed loop, as a library: each runs the simulated machine
//! (`sim-harness`: the nonlinear plant of thesis eqs 3.1-3.17, the arm's loads, the sensors and
//! the fault injector) with a controller (`arm-control`: the supervisor around the CLIK-QP of
//! eqs 3.27-3.32 and the MPC of eqs 3.57-3.77, or the unified task-space MPC) to answer one
//! question, and returns a serializable report that the command line (`cargo xtask`), the
//! tests and the Python module print, check or plot. The library does no terminal I/O and
//! draws nothing.
//!
//! # Main types
//! - [`safety`]: the safety case's fault matrix. [`safety::SafetyMatrix`] (the FMEA's failure
//!   modes, the operating points and the controllers, `scenarios/safety/matrix.ron`) expands
//!   to [`safety::RowSpec`]s; [`safety::run`] runs each with and without supervision (rayon)
//!   and returns a [`safety::SafetyReport`] (its rows and the diagnostic coverage);
//!   [`safety::report`] writes it as `safety.csv` and `report.md`.
//! - [`walls`]: the virtual walls' campaign: randomized full-stick approaches to a wall
//!   (random pose, direction, speed, payload, sensor noise, both controllers);
//!   [`walls::run`] returns a [`walls::WallsReport`] (penetration, stopping distance, slide,
//!   chatter per approach).
//! - [`faults`]: the fault cases through the closed loop with and without the supervisor;
//!   [`faults::run`] returns both runs and their [`faults::CaseReport`];
//!   [`faults::report_markdown`] is the cases' markdown report.
//! - [`lookahead`]: the operator look-ahead's trade-off; [`lookahead::run`] sweeps the added
//!   delay of three shaping families ([`lookahead::Family`]) and returns one [`lookahead::Row`]
//!   per run (contour and time-indexed errors).
//! - [`stability`]: the stability and feasibility map of the unconstrained MPC + CLIK loop;
//!   [`stability::run`] returns a [`stability::Report`] (the map and its rho = 1 boundaries).
//! - [`tipping`]: the tipping margin under three null-space objectives
//!   ([`tipping::Objective`]); [`tipping::run`] returns a [`tipping::Run`] each (the margin over
//!   time); [`tipping::csv`] and [`tipping::markdown`] are its tables.
//! - [`estimators`]: finite differences against the Kalman filter over the MPC's rate penalty S
//!   (thesis 6.2); [`estimators::run`] returns one [`estimators::Row`] per run,
//!   [`estimators::csv`] and [`estimators::markdown`] its tables.
//! - [`end_stop`]: the end-stop guard with its valve model alone and with its meter-out gain;
//!   [`end_stop::run`] returns cylinder 3's approach to its lower end per guard.
//! - [`robustness`]: the whole machine's Morris screening and Monte Carlo run of the closed
//!   loop, whole or by shard; [`robustness::plan`], [`robustness::evaluate`] and
//!   [`robustness::report`] ([`robustness::RobustnessReport`], [`robustness::ShardReport`]).
//! - [`workspace`]: the machine at a glance: the cylinder box sampled, the linkage margins, the
//!   gravity-holding cylinder forces (eqs 3.49-3.56) and a square traced from the home pose;
//!   [`workspace::run`] returns a [`workspace::Workspace`], its summary
//!   [`workspace::Workspace::report`].
//! - [`Error`]: every failure names its field or file.
//!
//! rand and rand_chacha draw the walls' approaches from seeded streams; rayon runs the rows in parallel (results written back by index, identical for any thread
//! count); serde carries the reports to JSON; the matrix file is RON, read through
//! `config-io`.

pub mod end_stop;
pub mod error;
pub mod estimators;
pub mod faults;
pub mod lookahead;
pub mod robustness;
pub mod safety;
pub mod stability;
pub mod tipping;
pub mod walls;
pub mod workspace;

pub use error::{Error, Result};
