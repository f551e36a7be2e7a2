//! The operator station: drive the simulated hydraulic arm from a browser in real time, with
//! two sticks in cartesian coordinates as the thesis intends (section 3.5, Figure 3.4: the
//! operator commands the tool's velocity, the CLIK-QP of eqs 3.27-3.32 and the MPC of eqs
//! 3.57-3.77 move the cylinders).
//!
//! `cargo xtask operator [--scenario FILE] [--port N]` runs it: a local web server on 127.0.0.1
//! that serves one page (static HTML and JavaScript with a canvas, embedded in the binary with
//! `include_str!`, no build step) and a WebSocket over which the page sends the operator's
//! commands and switches and receives one state frame per control interval.
//!
//! Modules and main types:
//! - [`protocol`]: the JSON messages, [`protocol::ClientMessage`] (validated: a stick value that
//!   is not a number in \[-1, 1\] is refused with the field named) and
//!   [`protocol::ServerMessage`] ([`protocol::Hello`], [`protocol::Frame`]); SI units on the wire.
//! - [`session`]: [`session::Session`], the closed loop of `sim-harness` stepped one interval
//!   at a time through `sim_harness::closed_loop::Stepper` (the same step a scripted run takes),
//!   neutral on release, switches, fault buttons, and the recording as a scenario that
//!   `cargo xtask square --scenario FILE` replays.
//! - [`server`]: [`server::Station`] (the one session, the one driving page), the simulation
//!   thread paced by the wall clock, and the axum app ([`server::app`], [`server::serve`]).
//!
//! Community crates: axum (HTTP and the WebSocket, on tokio; default features off, only HTTP/1,
//! tokio and ws), tokio (the runtime, sockets, a broadcast channel for the frames), serde_json (the
//! messages), ron (the recorded
//! scenario, the format every scenario of the project is written in), thiserror.
//!
//! Layers: this crate depends on `sim-harness` (and through it on the controller); nothing but
//! `xtask` depends on it, and the controller (`arm-control`) knows nothing of it.

pub mod protocol;
pub mod server;
pub mod session;

pub use protocol::{ClientMessage, ServerMessage};
pub use server::{Station, app, bind, run_blocking, serve};
pub use session::{FULL_SPEED, Session};
