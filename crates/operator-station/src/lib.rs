//! The operator station: drive the simulated hydraulic arm from a browser in real time, with
//! two sticks in cartesian coordinates as the thesis intends (section 3.5, Figure 3.4: the
//! operator commands the tool's velocity, the CLIK-QP of eqs 3.27-3.32 and the MPC of eqs
//! 3.57-3.77 move the cylinders).
//!
//! `cargo xtask operator [--scenario FILE] [--port N] [--link-timeout-ms T] [--bind IP]` runs
//! it: a local web server on 127.0.0.1 that serves one page (static HTML, CSS and JavaScript with
//! a canvas, embedded in the binary with `include_str!`, no build step) and a WebSocket over
//! which the page sends the operator's commands and switches and receives one state frame per
//! control interval. It is a remote control a site could allow (docs/station.md): a random
//! session token in the printed URL, `Host` and `Origin` checked, a stop on a silent link (ISO
//! 15817), an emergency stop latched until a reset in neutral (ISO 13850), one driving page that
//! a new page with the token takes over from, abusive pages closed with a reason.
//!
//! Modules and main types:
//! - [`access`]: [`access::Token`] (random, compared in constant time) and [`access::Access`]
//!   (the token, `Host` and `Origin` checks; a refusal is a one-line HTTP 403).
//! - [`link`]: [`link::StationSettings`] (the link timeout, default 200 ms, the message budget,
//!   the bound address), [`link::LinkWatch`] (hold to run: neutral on a silent link, re-armed
//!   only by a neutral command) and [`link::MessageBudget`].
//! - [`protocol`]: the JSON messages, [`protocol::ClientMessage`] (validated: a stick value that
//!   is not a number in \[-1, 1\] is refused with the field named) and
//!   [`protocol::ServerMessage`] ([`protocol::Hello`], [`protocol::Frame`]); SI units on the wire.
//! - [`session`]: [`session::Session`], the closed loop of `sim-harness` stepped one interval
//!   at a time through `sim_harness::closed_loop::Stepper` (the same step a scripted run takes),
//!   neutral on release, the emergency stop (kept across rebuilds of the controller), switches,
//!   fault buttons, and the recording as a scenario that `cargo xtask square --scenario FILE`
//!   replays.
//! - [`server`]: [`server::Station`] (the one session, the one driving page), the simulation
//!   thread paced by the wall clock and checking the link, and the axum app ([`server::app`],
//!   [`server::serve`]).
//!
//! Community crates: axum (HTTP and the WebSocket, on tokio; default features off, only HTTP/1,
//! tokio and ws), tokio (the runtime, sockets, a broadcast channel for the frames, a watch
//! channel for who drives), serde_json (the messages), ron (the recorded scenario, the format
//! every scenario of the project is written in), getrandom (the token from the operating
//! system's randomness), subtle (its constant-time comparison), thiserror.
//!
//! Layers: this crate depends on `sim-harness` (and through it on the controller); nothing but
//! `xtask` depends on it, and the controller (`arm-control`) knows nothing of it.

pub mod access;
pub mod link;
pub mod protocol;
pub mod server;
pub mod session;
pub mod walls;

pub use access::Token;
pub use link::StationSettings;
pub use protocol::{ClientMessage, ServerMessage};
pub use server::{Station, app, bind, run_blocking, serve};
pub use session::{FULL_SPEED, Session};
