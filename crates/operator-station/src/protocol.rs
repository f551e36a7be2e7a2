//! The messages between the page and the server: JSON text frames on the WebSocket, SI units on
//! the wire (the page converts to mm, bar and L/min for display).
//!
//! The page sends [`ClientMessage`]s; every one is parsed and validated
//! ([`ClientMessage::validate`]) with the failing field named: a stick value that is not a
//! number in \[-1, 1\] (JSON has no NaN: `JSON.stringify(NaN)` is `null`) is refused with one
//! line naming the field and the value. The server sends [`ServerMessage`]s: a greeting with
//! the machine's geometry and limits, one state frame per control interval, errors, notices.

use serde::{Deserialize, Serialize};

use sim_harness::arm_control::estimator::EstimatorKind;
use sim_harness::arm_control::worksite::Wall;
use sim_harness::ik_qp::ControlMode;

/// Largest size of one message from the page \[bytes\]; a longer one is refused before parsing.
pub const MAX_MESSAGE_BYTES: usize = 4096;

/// A message from the page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    /// The operator's sticks: x (right positive), z (up positive) and pitch rate, each in
    /// \[-1, 1\] of the station's full speed ([`crate::session::FULL_SPEED`]).
    Input {
        /// Tool x rate, fraction of full speed.
        x: f64,
        /// Tool z rate, fraction of full speed.
        z: f64,
        /// Tool pitch rate, fraction of full speed.
        pitch: f64,
    },
    /// Every input released: neutral, the controller holds the arm.
    Release,
    /// The control mode of thesis section 3.5.
    Mode {
        /// `AllTaskDof`, `LinearPitchFree` or `ToolFrame`.
        mode: ControlMode,
    },
    /// The task-space feedback (CLIK, K_p and K_i) on or off.
    Clik {
        /// On or off.
        enabled: bool,
    },
    /// The null-space objective (eq 3.31) on or off.
    NullSpace {
        /// On or off.
        enabled: bool,
    },
    /// The length and velocity estimator.
    Estimator {
        /// Which one.
        estimator: EstimatorChoice,
    },
    /// A fault button: inject this fault now.
    Fault {
        /// Which one.
        fault: FaultButton,
    },
    /// Save the session so far as a scenario named `name` in the station's record folder.
    Save {
        /// File stem: 1 to 64 of `A-Z a-z 0-9 _ -`.
        name: String,
    },
    /// Start over: the machine back at its start, the recording cleared (a latched emergency
    /// stop stays latched).
    Restart,
    /// The emergency stop (ISO 13850): a safe stop latched until `reset_stop`.
    Stop,
    /// Reset the emergency stop: accepted only with every input neutral; it starts nothing.
    ResetStop,
    /// Switch the controller: the CLIK-QP + MPC cascade or the unified task-space MPC, rebuilt
    /// at the machine's current state.
    Controller {
        /// Which one.
        controller: ControllerChoice,
    },
    /// Place a virtual wall across the tool's direction of travel, just ahead of it
    /// (`crate::walls`); refused with one line where it would not leave the whole arm clear.
    WallAtTool,
    /// Remove the walls the operator placed (the scenario's stay).
    ClearWalls,
}

/// The controllers the page offers (the scenario's `controller` field).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerChoice {
    /// The CLIK-QP + cylinder MPC cascade of thesis section 3.5.
    Cascade,
    /// The unified task-space MPC (docs/unified-mpc.md).
    Unified,
}

/// The estimators the page offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorChoice {
    /// Finite differences (the thesis).
    FiniteDifference,
    /// The constant-velocity Kalman filter, tuned to the scenario's length noise.
    Kalman,
}

impl EstimatorChoice {
    /// The estimator's settings for sensors of length noise `length_std_m` \[m\]: the Kalman
    /// filter assumes at least 0.1 mm (a filter that trusts a noiseless sensor completely is a
    /// finite difference with extra steps). CHOICE: acceleration density 1 m^2/s^3 (no scenario
    /// sets one): light filtering, so a switch while driving keeps the arm on its path
    /// (tests/session.rs drives 0.2 m with it to within 10 mm).
    pub fn kind(self, length_std_m: f64) -> EstimatorKind {
        match self {
            Self::FiniteDifference => EstimatorKind::FiniteDifference,
            Self::Kalman => EstimatorKind::Kalman {
                measurement_std_m: length_std_m.max(1e-4),
                acceleration_psd: 1.0,
            },
        }
    }
}

/// The fault buttons: the cases of scenarios/faults/ a person can watch the supervisor act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultButton {
    /// Cylinder 3's length sensor 10x noisier (2 mm) for 1 s (scenarios/faults/sensor_noise.ron).
    SensorNoise,
    /// Cylinder 3's length sensor stuck for 0.5 s (scenarios/faults/sensor_stuck.ron).
    SensorStuck,
    /// Cylinder 3's valve at half its flow for 1.5 s (scenarios/faults/valve_half_flow.ron).
    ValveHalfFlow,
}

/// One line naming the field, the value and what was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad message: {0}")]
pub struct BadMessage(pub String);

impl ClientMessage {
    /// Parses and validates one text frame from the page.
    ///
    /// # Errors
    /// A frame longer than [`MAX_MESSAGE_BYTES`], JSON that is not a message (the field named),
    /// or a value out of range (the field and value named).
    pub fn parse(text: &str) -> Result<Self, BadMessage> {
        if text.len() > MAX_MESSAGE_BYTES {
            return Err(BadMessage(format!(
                "{} bytes, more than the {MAX_MESSAGE_BYTES} a message may have",
                text.len()
            )));
        }
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| BadMessage(format!("not a JSON message: {e}")))?;
        // The sticks' fields are checked by name first: serde's internally tagged enums lose
        // the path of a failing field, and JSON.stringify(NaN) arrives as null.
        if value.get("type").and_then(serde_json::Value::as_str) == Some("input") {
            for field in ["x", "z", "pitch"] {
                match value.get(field) {
                    Some(serde_json::Value::Number(_)) => {}
                    Some(other) => {
                        return Err(BadMessage(format!(
                            "field `{field}` = {other}: a stick value must be a number in [-1, 1] (NaN arrives as null)"
                        )));
                    }
                    None => return Err(BadMessage(format!("field `{field}` is missing"))),
                }
            }
        }
        let message: Self = serde_json::from_value(value).map_err(|e| BadMessage(e.to_string()))?;
        message.validate()?;
        Ok(message)
    }

    /// Checks the values: stick values finite and in \[-1, 1\], a save name of 1 to 64 of
    /// `A-Z a-z 0-9 _ -`.
    ///
    /// # Errors
    /// The field and value named.
    pub fn validate(&self) -> Result<(), BadMessage> {
        match self {
            Self::Input { x, z, pitch } => {
                for (field, v) in [("x", x), ("z", z), ("pitch", pitch)] {
                    if !(v.is_finite() && (-1.0..=1.0).contains(v)) {
                        return Err(BadMessage(format!(
                            "field `{field}` = {v}: a stick value must be a number in [-1, 1]"
                        )));
                    }
                }
                Ok(())
            }
            Self::Save { name } => {
                let ok = (1..=64).contains(&name.len())
                    && name
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                if ok {
                    Ok(())
                } else {
                    Err(BadMessage(format!(
                        "field `name` = {name:?}: 1 to 64 of A-Z a-z 0-9 _ -"
                    )))
                }
            }
            _ => Ok(()),
        }
    }
}

/// A 2-D point (x, z) \[m\].
pub type Xz = [f64; 2];

/// The arm's drawing at one instant (arm-kinematics' `Skeleton`, in the XZ plane) \[m\].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Drawing {
    /// The base pivot.
    pub ground: Xz,
    /// The joints 1 to 4.
    pub joints: [Xz; 4],
    /// The tool point.
    pub tool: Xz,
    /// Each cylinder's two pins (barrel end, rod end).
    pub cylinders: [[Xz; 2]; 4],
    /// The tool four-bar's three moving points.
    pub four_bar: [Xz; 3],
}

/// A virtual wall's region in the arm's x/z plane \[m\] (arm-control's `worksite::Wall`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WallShape {
    /// Everything on the far side of a line.
    HalfPlane {
        /// A point on the line.
        point: Xz,
        /// The unit normal, into the allowed side.
        normal: Xz,
    },
    /// The inside of a convex polygon.
    Polygon {
        /// The corners, in order.
        corners: Vec<Xz>,
    },
}

impl WallShape {
    /// The shape of `wall` (a half-plane's normal made unit).
    pub fn of(wall: &Wall) -> Self {
        match wall {
            Wall::HalfPlane { point, normal } => {
                let n = normal[0].hypot(normal[1]);
                Self::HalfPlane {
                    point: *point,
                    normal: [normal[0] / n, normal[1] / n],
                }
            }
            Wall::Polygon { corners } => Self::Polygon {
                corners: corners.clone(),
            },
        }
    }
}

/// A virtual wall in force, as the page draws it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WallView {
    /// Whether the operator placed it (`clear_walls` removes these; the scenario's stay).
    pub placed: bool,
    /// Its region (`kind`: `half_plane` or `polygon`, with their fields).
    #[serde(flatten)]
    pub shape: WallShape,
}

/// The controller settings in force, as the page shows them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Settings {
    /// Control mode.
    pub mode: ControlMode,
    /// CLIK on.
    pub clik: bool,
    /// Null-space objective on.
    pub null_space: bool,
    /// Estimator.
    pub estimator: EstimatorChoice,
    /// Which controller runs: the scenario's `controller` field until switched.
    pub controller: ControllerChoice,
}

/// What the page needs once: the machine's geometry and limits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hello {
    /// Scenario name.
    pub scenario: String,
    /// Control interval h \[s\].
    pub control_interval_s: f64,
    /// Full stick speed (x, z \[m/s\], pitch \[rad/s\]).
    pub full_speed: [f64; 3],
    /// L_min per cylinder \[m\].
    pub l_min: [f64; 4],
    /// L_max per cylinder \[m\].
    pub l_max: [f64; 4],
    /// The IK's cartesian box, lower corner (x, z, pitch) \[m, m, rad\].
    pub cartesian_min: [f64; 3],
    /// The IK's cartesian box, upper corner.
    pub cartesian_max: [f64; 3],
    /// The reachable workspace: tool points (x, z) \[m\] over a grid of the cylinders' stroke
    /// box (arm-kinematics' `sample_box`); the page shades them, so its edge is the boundary.
    pub workspace: Vec<Xz>,
    /// Q_p,max, the pump flow limit of the MPC \[m^3/s\].
    pub pump_flow_limit: f64,
    /// The settings at the start.
    pub settings: Settings,
    /// The longest the server holds a command without a message from the page \[s\]; then
    /// neutral.
    pub link_timeout_s: f64,
    /// How often the page sends its stick state while any input is held \[s\].
    pub send_interval_s: f64,
}

/// One control interval as the page draws it (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Frame {
    /// Interval start \[s\].
    pub t: f64,
    /// Tool pose (x, z, pitch) \[m, m, rad\].
    pub pose: [f64; 3],
    /// The operator's path, the reference the run is scored against \[m, m, rad\].
    pub reference: [f64; 3],
    /// The stick command held \[m/s, m/s, rad/s\].
    pub command: [f64; 3],
    /// The command the supervisor accepted \[m/s, m/s, rad/s\].
    pub accepted: [f64; 3],
    /// Position error |reference - pose| in x/z \[m\].
    pub error_m: f64,
    /// Cylinder lengths \[m\].
    pub lengths: [f64; 4],
    /// The arm.
    pub drawing: Drawing,
    /// Valve flows (positive into the cap side) \[m^3/s\].
    pub valve_flows: [f64; 4],
    /// The flow references the controller sent to the valves \[m^3/s\] (all zero in a stop).
    pub flow_references: [f64; 4],
    /// Pump flow \[m^3/s\].
    pub pump_flow: f64,
    /// Cap-side pressures \[Pa\].
    pub cap_pressures: [f64; 4],
    /// Rod-side pressures \[Pa\].
    pub rod_pressures: [f64; 4],
    /// Supply pressure \[Pa\].
    pub supply_pressure: f64,
    /// The supervisor's events of this interval (onsets), one line each.
    pub events: Vec<String>,
    /// Whether the supervisor holds the arm in safe stop.
    pub safe_stop: bool,
    /// Whether the emergency stop is latched (until the operator resets it).
    pub emergency_stop: bool,
    /// Whether the link to the driving page was lost (neutral until it sends a release).
    pub link_lost: bool,
    /// Whether an injected fault is active.
    pub fault_active: bool,
    /// The settings in force.
    pub settings: Settings,
    /// How far the simulation is behind the wall clock \[s\] (0 when it keeps up).
    pub lag_s: f64,
    /// The virtual walls in force: the scenario's, then those the operator placed.
    pub walls: Vec<WallView>,
    /// The arm's smallest clearance from any wall \[m\]: its four links and the tool point at
    /// the true lengths, negative past one (`null` without walls).
    pub wall_clearance_m: Option<f64>,
    /// The supervisor's wall-crossing stop while it holds the arm, one line (`null`: none).
    pub wall_stop: Option<String>,
}

/// A message to the page.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    /// The greeting, first on every connection.
    Hello(Box<Hello>),
    /// One control interval.
    State(Box<Frame>),
    /// A message or action the server refused, or a server error; the session goes on.
    Error {
        /// One line.
        message: String,
    },
    /// Something the page should show (a setting changed, a fault injected, a restart).
    Notice {
        /// One line.
        message: String,
    },
    /// The session was saved.
    Saved {
        /// The scenario file written.
        path: String,
        /// Control intervals recorded.
        steps: usize,
    },
    /// The run stopped (a stop rule of the scenario); `restart` starts over.
    Stopped {
        /// Why.
        reason: String,
    },
    /// The connection is refused and closed (sent before the close).
    Refused {
        /// One line.
        message: String,
    },
    /// Another page with the station's token took over: this one no longer drives and is
    /// closed (it should not reconnect by itself).
    TakenOver {
        /// One line.
        message: String,
    },
    /// No message from the page for longer than the link timeout while a command was held:
    /// the server went neutral.
    LinkLost {
        /// One line.
        message: String,
    },
}

impl ServerMessage {
    /// The message as JSON text (serialisation of these plain types cannot fail; should it, the
    /// page gets an error message instead).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| {
            format!(r#"{{"type":"error","message":"the server could not encode a message: {e}"}}"#)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(text: &str) -> String {
        match ClientMessage::parse(text) {
            Ok(m) => panic!("accepted {text}: {m:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn stick_values_are_checked_and_the_field_named() {
        assert_eq!(
            ClientMessage::parse(r#"{"type":"input","x":0.5,"z":-1,"pitch":0}"#),
            Ok(ClientMessage::Input {
                x: 0.5,
                z: -1.0,
                pitch: 0.0
            })
        );
        let m = refused(r#"{"type":"input","x":0.5,"z":1.5,"pitch":0}"#);
        assert!(m.contains("`z`") && m.contains("1.5"), "{m}");
        // JSON.stringify(NaN) is null.
        let m = refused(r#"{"type":"input","x":null,"z":0,"pitch":0}"#);
        assert!(m.contains("`x`") && m.contains("null"), "{m}");
        let m = refused(r#"{"type":"input","x":0,"z":0}"#);
        assert!(m.contains("pitch"), "{m}");
        let m = refused(r#"{"type":"input","x":0,"z":0,"pitch":0,"yaw":1}"#);
        assert!(m.contains("yaw"), "{m}");
        // Numbers JSON cannot hold as f64.
        let m = refused(r#"{"type":"input","x":1e400,"z":0,"pitch":0}"#);
        assert!(m.contains("out of range"), "{m}");
        let m = refused(r#"{"type":"input","x":"fast","z":0,"pitch":0}"#);
        assert!(m.contains("`x`") && m.contains("fast"), "{m}");
        // Programmatic callers get the same check.
        let nan = ClientMessage::Input {
            x: f64::NAN,
            z: 0.0,
            pitch: 0.0,
        };
        let m = nan
            .validate()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(m.contains("`x` = NaN"), "{m}");
    }

    #[test]
    fn other_messages_are_checked() {
        let m = refused(r#"{"type":"fly"}"#);
        assert!(m.contains("fly"), "{m}");
        let m = refused("not json");
        assert!(m.starts_with("bad message"), "{m}");
        let m = refused(r#"{"type":"save","name":"../etc/passwd"}"#);
        assert!(m.contains("`name`") && m.contains("passwd"), "{m}");
        let m = refused(r#"{"type":"fault","fault":"meteor"}"#);
        assert!(m.contains("meteor") && m.contains("sensor_noise"), "{m}");
        let m = refused(r#"{"type":"mode","mode":"Sideways"}"#);
        assert!(m.contains("Sideways") && m.contains("ToolFrame"), "{m}");
        let long = format!(r#"{{"type":"save","name":"{}"}}"#, "a".repeat(5000));
        assert!(refused(&long).contains("4096"));
        assert_eq!(
            ClientMessage::parse(r#"{"type":"mode","mode":"ToolFrame"}"#),
            Ok(ClientMessage::Mode {
                mode: ControlMode::ToolFrame
            })
        );
        assert_eq!(
            ClientMessage::parse(r#"{"type":"controller","controller":"unified"}"#),
            Ok(ClientMessage::Controller {
                controller: ControllerChoice::Unified
            })
        );
        let m = refused(r#"{"type":"controller","controller":"pid"}"#);
        assert!(
            m.contains("pid") && m.contains("cascade") && m.contains("unified"),
            "{m}"
        );
        assert_eq!(
            ClientMessage::parse(r#"{"type":"estimator","estimator":"kalman"}"#),
            Ok(ClientMessage::Estimator {
                estimator: EstimatorChoice::Kalman
            })
        );
    }

    #[test]
    fn walls_go_both_ways_as_the_page_reads_them() {
        assert_eq!(
            ClientMessage::parse(r#"{"type":"wall_at_tool"}"#),
            Ok(ClientMessage::WallAtTool)
        );
        assert_eq!(
            ClientMessage::parse(r#"{"type":"clear_walls"}"#),
            Ok(ClientMessage::ClearWalls)
        );
        let m = refused(r#"{"type":"wall_at_tools"}"#);
        assert!(
            m.contains("wall_at_tools") && m.contains("clear_walls"),
            "{m}"
        );
        // A half-plane's normal goes out unit; a polygon's corners as they are.
        let ceiling = WallShape::of(&Wall::HalfPlane {
            point: [0.5, 2.0],
            normal: [0.0, -4.0],
        });
        let view = WallView {
            placed: true,
            shape: ceiling,
        };
        let json: serde_json::Value =
            serde_json::from_str(&serde_json::to_string(&view).expect("JSON")).expect("parses");
        assert_eq!(
            json,
            serde_json::json!({"placed": true, "kind": "half_plane", "point": [0.5, 2.0], "normal": [0.0, -1.0]})
        );
        let cab = WallView {
            placed: false,
            shape: WallShape::of(&Wall::Polygon {
                corners: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]],
            }),
        };
        let json: serde_json::Value =
            serde_json::from_str(&serde_json::to_string(&cab).expect("JSON")).expect("parses");
        assert_eq!(
            json,
            serde_json::json!({"placed": false, "kind": "polygon", "corners": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]})
        );
    }
}
