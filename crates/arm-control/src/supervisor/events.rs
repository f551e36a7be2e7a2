//! What the supervisor reports: the kinds of condition ([`EventKind`]), one onset ([`Event`])
//! with its figures ([`EventDetail`]), the controller's [`Mode`], and the set of kinds that held
//! in an interval ([`EventSet`]).
//!
//! Details are numbers, not text: an event costs no allocation in the control step, and a
//! machine integrator can act on the values. [`Event`]'s `Display` (and its serialised `detail`)
//! writes them for people, units in the text (mm, bar, L/min).

use ik_qp::Binding;
use serde::{Deserialize, Serialize};

/// What the supervisor noticed or did. Detections come first, then actions and limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum EventKind {
    /// A length sample was NaN or infinite.
    SensorNonFinite,
    /// A length sample lay outside the stroke by more than the tolerance.
    SensorOutsideStroke,
    /// A length sample jumped further from the prediction than any cylinder can move.
    SensorJump,
    /// A length sample repeated the previous one exactly while the cylinder moved.
    SensorStale,
    /// A sensor's innovation level is several times its nominal noise.
    SensorNoisy,
    /// The two channels of a length measurement disagree (a drifting, biased, scaled or
    /// stuck channel).
    SensorMismatch,
    /// A cylinder did not follow its valve (stuck sensor, jammed cylinder, dead valve).
    NotFollowingValve,
    /// A cylinder moved clearly less than its valve was told to deliver.
    ActuatorWeak,
    /// A cylinder moved clearly more than its valve was told to deliver.
    ActuatorFast,
    /// The pump's load-sensing margin was lost while flow was demanded.
    PumpSaturated,
    /// A pressure transducer's reading is implausible: not finite, outside the physical range,
    /// repeating exactly (stuck, or its samples lost), or noisy beyond any pressure dynamics.
    PressureSensorFault,
    /// A cylinder moved unlike what its valve was told (the motion residual beyond its
    /// threshold): a drifting, biased or scaled length sensor, a jammed, reversed, slow or
    /// leaking valve, a leaking piston.
    MotionResidual,
    /// A chamber pressure of a cylinder changed by more than `force_step_pa` in one interval:
    /// a force acted on the machine (a load landing on the tool, a collision). Not a fault: the
    /// cylinder rings for a few intervals, which the noise check does not read as sensor noise.
    ForceStep,
    /// The operator's command was NaN or infinite, or implausibly large: replaced by zero.
    CommandRejected,
    /// The operator link's telegram counter stood still for longer than `link_timeout_s` (a
    /// lost link, a frozen remote): the arm is held until the counter moves with every stick
    /// neutral.
    LinkLost,
    /// The two tracks of a dual-channel joystick disagree (a stuck, frozen or broken stick
    /// signal): the arm is held.
    StickImplausible,
    /// The operator's command exceeded the velocity limit: scaled down to it.
    CommandSaturated,
    /// The IK rejected its input or failed: its safe reference went to the MPC.
    IkFailed,
    /// The MPC failed: its fallback went to the valves.
    MpcFailed,
    /// The flow-reference guard had to change a reference (non-finite or outside its limits).
    FlowReferenceGuarded,
    /// The supervisor stopped the arm (zero flow to every valve).
    SafeStop,
    /// The supervisor restarted the arm.
    Resumed,
    /// A cartesian limit of the IK was active.
    CartesianLimit,
    /// A stroke limit of the IK was active.
    StrokeLimit,
    /// The operator pressed the emergency stop: a safe stop latched until the operator
    /// releases it (ISO 13850).
    EmergencyStop,
    /// A valve's spool position feedback left the position its reference drives the spool to
    /// (a jammed, reversed or failed valve).
    SpoolMismatch,
}

impl EventKind {
    /// Every kind, in order.
    pub const ALL: [EventKind; 26] = [
        Self::SensorNonFinite,
        Self::SensorOutsideStroke,
        Self::SensorJump,
        Self::SensorStale,
        Self::SensorNoisy,
        Self::SensorMismatch,
        Self::NotFollowingValve,
        Self::ActuatorWeak,
        Self::ActuatorFast,
        Self::PumpSaturated,
        Self::PressureSensorFault,
        Self::MotionResidual,
        Self::ForceStep,
        Self::CommandRejected,
        Self::LinkLost,
        Self::StickImplausible,
        Self::CommandSaturated,
        Self::IkFailed,
        Self::MpcFailed,
        Self::FlowReferenceGuarded,
        Self::SafeStop,
        Self::Resumed,
        Self::CartesianLimit,
        Self::StrokeLimit,
        Self::EmergencyStop,
        Self::SpoolMismatch,
    ];

    /// Whether the kind is a detection of something wrong (not an action or an active limit).
    pub fn is_detection(self) -> bool {
        !matches!(
            self,
            Self::SafeStop
                | Self::Resumed
                | Self::CartesianLimit
                | Self::StrokeLimit
                | Self::EmergencyStop
        )
    }

    /// Position in [`EventKind::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A set of [`EventKind`]s (which kinds held in one interval).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct EventSet(u32);

impl EventSet {
    /// The empty set.
    pub const EMPTY: Self = Self(0);

    /// Adds `kind`.
    pub fn insert(&mut self, kind: EventKind) {
        self.0 |= 1 << kind.index();
    }

    /// Whether `kind` is in the set.
    pub fn contains(self, kind: EventKind) -> bool {
        self.0 & (1 << kind.index()) != 0
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The kinds in the set, in [`EventKind::ALL`] order.
    pub fn iter(self) -> impl Iterator<Item = EventKind> {
        EventKind::ALL
            .into_iter()
            .filter(move |k| self.contains(*k))
    }
}

/// Why a length sample was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Rejection {
    /// NaN or infinite.
    NonFinite,
    /// Outside the stroke by more than the tolerance.
    OutsideStroke,
    /// Further from the prediction than any cylinder can move.
    Jump,
    /// The previous sample repeated exactly while the cylinder moved.
    Stale,
}

impl Rejection {
    /// The event kind of the rejection.
    pub fn kind(self) -> EventKind {
        match self {
            Self::NonFinite => EventKind::SensorNonFinite,
            Self::OutsideStroke => EventKind::SensorOutsideStroke,
            Self::Jump => EventKind::SensorJump,
            Self::Stale => EventKind::SensorStale,
        }
    }
}

/// Why a pressure transducer's reading is implausible.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PressureCheck {
    /// NaN or infinite.
    NonFinite,
    /// Outside the physical range (below the cavitation floor, above the reliefs).
    OutsideRange,
    /// The same reading, to the bit, several intervals in a row (a noisy transducer never
    /// repeats).
    Stale,
    /// Its second difference's level is beyond any pressure dynamics of the machine.
    Noisy,
    /// The cylinder's measured force does not carry the arm's load (the cross-check of
    /// `supervisor::force_balance`): one of its two chamber transducers reads wrong. Reported
    /// on the cap side's index.
    ForceBalance,
}

impl PressureCheck {
    /// The name of transducer `sensor` (0-3 the cap sides, 4-7 the rod sides, 8 the supply,
    /// 9 the load sense).
    pub fn sensor_name(sensor: usize) -> String {
        match sensor {
            0..=3 => format!("cap {}", sensor + 1),
            4..=7 => format!("rod {}", sensor - 3),
            8 => "supply".into(),
            _ => "load sense".into(),
        }
    }
}

/// Which part of the controller failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    /// The inverse kinematics.
    Ik,
    /// The MPC.
    Mpc,
}

/// Why the supervisor stopped the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum StopReason {
    /// A cylinder's length samples were rejected for longer than the bridging limit.
    NoPlausibleSample {
        /// Cylinder, 0-based.
        cylinder: usize,
        /// How long it was bridged \[s\].
        bridged_s: f64,
        /// Why the last sample was rejected.
        last: Rejection,
    },
    /// More than the bridging budget of a cylinder's samples were rejected within the
    /// rejection window, not all in a row (an intermittent fault such as large noise).
    IntermittentSamples {
        /// Cylinder, 0-based.
        cylinder: usize,
        /// Rejected samples in the window, times the interval \[s\].
        rejected_s: f64,
        /// The window \[s\].
        window_s: f64,
        /// Why the last sample was rejected.
        last: Rejection,
    },
    /// A length sensor's innovation level is several times its nominal noise.
    Noise {
        /// Cylinder, 0-based.
        cylinder: usize,
        /// Innovation RMS over its nominal value.
        ratio: f64,
    },
    /// The two channels of a cylinder's length measurement disagree.
    LengthMismatch {
        /// Cylinder, 0-based.
        cylinder: usize,
        /// The first channel minus the second \[m\].
        difference_m: f64,
    },
    /// The IK or the MPC failed for longer than the bridging limit.
    ControllerFailing {
        /// Which one (the MPC when both failed).
        stage: Stage,
        /// For how long \[s\].
        failing_s: f64,
    },
    /// The arm could not be restarted at the measured lengths (the IK rejected them).
    RestartFailed,
    /// The operator's emergency stop (latched until released with every input neutral).
    Operator,
    /// A point of the arm is past a virtual wall (`crate::wall_check`).
    WallCrossed {
        /// The wall, 0-based in `worksite.walls`.
        wall: usize,
        /// How far past it \[m\].
        depth_m: f64,
    },
    /// A pressure transducer's reading is implausible.
    PressureSensor {
        /// Which (see [`PressureCheck::sensor_name`]: 0-3 the cap sides, 4-7 the rod sides, 8
        /// the supply, 9 the load sense).
        sensor: usize,
        /// Why.
        check: PressureCheck,
    },
    /// A valve's spool is not where its reference drives it (spool position feedback).
    SpoolMismatch {
        /// Cylinder, 0-based.
        cylinder: usize,
        /// The spool position measured \[m\].
        measured_m: f64,
        /// Where the valve's reference drives it \[m\].
        expected_m: f64,
    },
    /// A cylinder moved unlike what its valve was told, beyond the motion residual's
    /// threshold.
    MotionResidual {
        /// Cylinder, 0-based.
        cylinder: usize,
        /// The residual: measured minus the valve's displacement \[m\].
        residual_m: f64,
        /// Over this window \[s\].
        window_s: f64,
    },
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::NoPlausibleSample {
                cylinder,
                bridged_s,
                last,
            } => write!(
                f,
                "cylinder {}: no plausible length sample for {:.0} ms (last: {last:?})",
                cylinder + 1,
                bridged_s * 1e3
            ),
            Self::IntermittentSamples {
                cylinder,
                rejected_s,
                window_s,
                last,
            } => write!(
                f,
                "cylinder {}: {:.0} ms of samples rejected within {:.0} ms (last: {last:?})",
                cylinder + 1,
                rejected_s * 1e3,
                window_s * 1e3
            ),
            Self::Noise { cylinder, ratio } => write!(
                f,
                "cylinder {}: length noise {ratio:.1} times its nominal level",
                cylinder + 1
            ),
            Self::SpoolMismatch {
                cylinder,
                measured_m,
                expected_m,
            } => write!(
                f,
                "cylinder {}: its valve's spool at {:+.2} mm, driven to {:+.2} mm",
                cylinder + 1,
                measured_m * 1e3,
                expected_m * 1e3
            ),
            Self::LengthMismatch {
                cylinder,
                difference_m,
            } => write!(
                f,
                "cylinder {}: its two length channels disagree by {:+.1} mm",
                cylinder + 1,
                difference_m * 1e3
            ),
            Self::ControllerFailing { stage, failing_s } => {
                let what = match stage {
                    Stage::Ik => "IK",
                    Stage::Mpc => "MPC",
                };
                write!(
                    f,
                    "the {what} failed for {:.0} ms in a row",
                    failing_s * 1e3
                )
            }
            Self::RestartFailed => f.write_str("the IK rejected the measured lengths at restart"),
            Self::Operator => f.write_str("the operator's emergency stop"),
            Self::WallCrossed { wall, depth_m } => {
                write!(f, "the arm {:.1} mm past wall {wall}", depth_m * 1e3)
            }
            Self::PressureSensor {
                sensor,
                check: PressureCheck::ForceBalance,
            } => write!(
                f,
                "cylinder {}'s pressure transducers: its force does not balance the arm's load",
                sensor % 4 + 1
            ),
            Self::PressureSensor { sensor, check } => write!(
                f,
                "pressure sensor {}: {check:?}",
                PressureCheck::sensor_name(sensor)
            ),
            Self::MotionResidual {
                cylinder,
                residual_m,
                window_s,
            } => write!(
                f,
                "cylinder {}: moved {:+.1} mm unlike its valve over {:.1} s",
                cylinder + 1,
                residual_m * 1e3,
                window_s
            ),
        }
    }
}

/// The figures of one event (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum EventDetail {
    /// Nothing to add.
    None,
    /// A non-finite length sample.
    Sample {
        /// The sample \[m\].
        length_m: f64,
    },
    /// A sample outside the stroke.
    OutsideStroke {
        /// The sample \[m\].
        length_m: f64,
        /// Lowest plausible length \[m\].
        low_m: f64,
        /// Highest plausible length \[m\].
        high_m: f64,
    },
    /// A sample too far from the prediction.
    Jump {
        /// The sample \[m\].
        length_m: f64,
        /// Sample minus prediction \[m\].
        from_prediction_m: f64,
    },
    /// A sample that repeated the previous one while the cylinder moved.
    Stale {
        /// The sample \[m\].
        length_m: f64,
        /// The previous sample \[m\].
        previous_m: f64,
    },
    /// A length measurement's two channels.
    Channels {
        /// The first channel \[m\].
        first_m: f64,
        /// The second channel \[m\].
        second_m: f64,
    },
    /// A noisy sensor.
    Noise {
        /// Innovation RMS \[m\].
        innovation_rms_m: f64,
        /// Its nominal value \[m\].
        nominal_m: f64,
    },
    /// A cylinder that does not move as its valve was told.
    Consistency {
        /// Measured displacement over the window \[m\].
        measured_m: f64,
        /// Commanded displacement over the window \[m\].
        commanded_m: f64,
        /// The window \[s\].
        window_s: f64,
        /// Measured over commanded.
        ratio: f64,
    },
    /// The pump's lost margin.
    PumpMargin {
        /// Measured P_s - P_LS \[Pa\].
        margin_pa: f64,
        /// The nominal margin dP_LS \[Pa\].
        nominal_pa: f64,
        /// How long it has been lost \[s\].
        lasting_s: f64,
        /// Flow demanded \[m^3/s\].
        demand_m3_s: f64,
    },
    /// A chamber pressure step (a force on the machine).
    ForceStep {
        /// Change of the cap-side pressure over the interval \[Pa\] (NaN without its sensor).
        cap_change_pa: f64,
        /// Change of the rod-side pressure over the interval \[Pa\] (NaN without its sensor).
        rod_change_pa: f64,
        /// How long the noise check leaves the cylinder's innovations out \[s\].
        exempt_s: f64,
    },
    /// A rejected command.
    CommandRejected {
        /// The command \[m/s, m/s, rad/s\].
        command: [f64; 3],
        /// The plausibility factor.
        factor: f64,
        /// The velocity limit \[m/s, m/s, rad/s\].
        limit: [f64; 3],
    },
    /// A command scaled down to the velocity limit.
    CommandSaturated {
        /// The command \[m/s, m/s, rad/s\].
        command: [f64; 3],
        /// The velocity limit \[m/s, m/s, rad/s\].
        limit: [f64; 3],
        /// The factor applied.
        scale: f64,
    },
    /// The IK's safe reference went to the MPC.
    IkFailed,
    /// The MPC's fallback went to the valves.
    MpcFailed,
    /// Flow references after the guard \[m^3/s\].
    FlowGuard {
        /// The references sent.
        flows: [f64; 4],
    },
    /// The arm stopped.
    Stop(StopReason),
    /// The operator link's counter stood still.
    Link {
        /// The last counter received.
        sequence: u64,
        /// For how long it has stood still \[s\].
        silent_s: f64,
    },
    /// A pressure transducer's implausible reading.
    Pressure {
        /// Which (see [`PressureCheck::sensor_name`]).
        sensor: usize,
        /// The reading \[Pa\].
        reading_pa: f64,
        /// Why.
        check: PressureCheck,
    },
    /// A motion residual beyond its threshold.
    Residual {
        /// The residual: measured minus the valve's displacement \[m\].
        residual_m: f64,
        /// Over this window \[s\].
        window_s: f64,
        /// The threshold it passed \[m\].
        threshold_m: f64,
    },
    /// A cylinder's force balance that no payload explains (`supervisor::force_balance`).
    ForceBalance {
        /// The residual, low-passed \[N\].
        residual_n: f64,
        /// The threshold it passed \[N\].
        limit_n: f64,
    },
    /// A stick reading its second track disagrees with.
    Stick {
        /// The reading \[m/s, m/s, rad/s\].
        command: [f64; 3],
        /// The second track's \[m/s, m/s, rad/s\].
        redundant: [f64; 3],
    },
    /// The arm restarted.
    Resumed {
        /// How long it was stopped \[s\].
        stopped_s: f64,
    },
    /// A task coordinate at the cartesian box.
    CartesianLimit {
        /// 0: x, 1: z, 2: pitch.
        axis: usize,
        /// Which side.
        binding: Binding,
    },
    /// A cylinder at its stroke end.
    StrokeLimit {
        /// Which side.
        binding: Binding,
    },
}

/// The text of [`EventDetail::FlowGuard`]: the references in L/min, the unit a person reads
/// flows in.
fn flow_guard(f: &mut std::fmt::Formatter<'_>, flows: [f64; 4]) -> std::fmt::Result {
    let l_min = |q: f64| q * 6e4;
    write!(
        f,
        "flow references {:.2} / {:.2} / {:.2} / {:.2} L/min after the guard",
        l_min(flows[0]),
        l_min(flows[1]),
        l_min(flows[2]),
        l_min(flows[3])
    )
}

/// [`EventDetail::ForceBalance`]'s text.
fn force_balance(
    f: &mut std::fmt::Formatter<'_>,
    residual_n: f64,
    limit_n: f64,
) -> std::fmt::Result {
    write!(
        f,
        "force {:+.2} kN beyond what the arm's load and any payload explain (threshold {:.2} kN)",
        residual_n * 1e-3,
        limit_n * 1e-3
    )
}

impl std::fmt::Display for EventDetail {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::None => Ok(()),
            Self::Sample { length_m } => write!(f, "length sample {length_m}"),
            Self::OutsideStroke {
                length_m,
                low_m,
                high_m,
            } => write!(
                f,
                "length {:.1} mm outside the stroke [{:.1}, {:.1}] mm",
                length_m * 1e3,
                low_m * 1e3,
                high_m * 1e3
            ),
            Self::Jump {
                length_m,
                from_prediction_m,
            } => write!(
                f,
                "length {:.1} mm, {:+.1} mm from the prediction",
                length_m * 1e3,
                from_prediction_m * 1e3
            ),
            Self::Stale {
                length_m,
                previous_m,
            } => write!(
                f,
                "length {:.3} mm repeated exactly (previous {:.3} mm) while moving",
                length_m * 1e3,
                previous_m * 1e3
            ),
            Self::Channels { first_m, second_m } => write!(
                f,
                "channels {:.3} mm and {:.3} mm",
                first_m * 1e3,
                second_m * 1e3
            ),
            Self::Noise {
                innovation_rms_m,
                nominal_m,
            } => write!(
                f,
                "innovation RMS {:.2} mm, nominal {:.2} mm",
                innovation_rms_m * 1e3,
                nominal_m * 1e3
            ),
            Self::Consistency {
                measured_m,
                commanded_m,
                window_s,
                ratio,
            } => write!(
                f,
                "moved {:+.1} mm where its valve commanded {:+.1} mm over {:.2} s (ratio {ratio:.2})",
                measured_m * 1e3,
                commanded_m * 1e3,
                window_s
            ),
            Self::PumpMargin {
                margin_pa,
                nominal_pa,
                lasting_s,
                demand_m3_s,
            } => write!(
                f,
                "P_s - P_LS = {:.1} bar, nominal margin {:.1} bar, for {lasting_s:.2} s with {:.1} L/min demanded",
                margin_pa * 1e-5,
                nominal_pa * 1e-5,
                demand_m3_s * 6e4
            ),
            Self::ForceStep {
                cap_change_pa,
                rod_change_pa,
                exempt_s,
            } => write!(
                f,
                "chamber pressures changed by {:+.1} bar (cap) and {:+.1} bar (rod) in one interval: a force on the machine; its ringing is not counted as length noise for {:.0} ms",
                cap_change_pa * 1e-5,
                rod_change_pa * 1e-5,
                exempt_s * 1e3
            ),
            Self::CommandRejected {
                command,
                factor,
                limit,
            } => write!(
                f,
                "command {command:?} not finite or beyond {factor} x the limit {limit:?}"
            ),
            Self::CommandSaturated {
                command,
                limit,
                scale,
            } => write!(
                f,
                "command {command:?} beyond the velocity limit {limit:?}: scaled by {scale:.3}"
            ),
            Self::IkFailed => f.write_str("IK failed: its safe reference went to the MPC"),
            Self::MpcFailed => f.write_str("MPC failed: its fallback went to the valves"),
            Self::FlowGuard { flows } => flow_guard(f, flows),
            Self::Stop(reason) => reason.fmt(f),
            Self::Resumed { stopped_s } => {
                write!(f, "every sensor plausible again; stopped {stopped_s:.2} s")
            }
            Self::Link { sequence, silent_s } => write!(
                f,
                "no new telegram for {:.0} ms (last counter {sequence})",
                silent_s * 1e3
            ),
            Self::Pressure {
                sensor,
                reading_pa,
                check,
            } => write!(
                f,
                "pressure sensor {} reads {:.1} bar: {check:?}",
                PressureCheck::sensor_name(sensor),
                reading_pa * 1e-5
            ),
            Self::Residual {
                residual_m,
                window_s,
                threshold_m,
            } => write!(
                f,
                "moved {:+.1} mm unlike its valve over {:.1} s (threshold {:.1} mm)",
                residual_m * 1e3,
                window_s,
                threshold_m * 1e3
            ),
            Self::ForceBalance {
                residual_n,
                limit_n,
            } => force_balance(f, residual_n, limit_n),
            Self::Stick { command, redundant } => write!(
                f,
                "stick reading {command:?} against {redundant:?} on its second track"
            ),
            Self::CartesianLimit { axis, binding } => write!(
                f,
                "{} held at the cartesian box ({binding:?})",
                ["x", "z", "pitch"].get(axis).copied().unwrap_or("?")
            ),
            Self::StrokeLimit { binding } => write!(f, "held at its stroke end ({binding:?})"),
        }
    }
}

/// One event: the onset of a condition (one that did not hold in the interval before).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Time of the control interval \[s\].
    pub time_s: f64,
    /// What happened.
    pub kind: EventKind,
    /// The cylinder, 1 to 4, if one.
    pub cylinder: Option<usize>,
    /// The figures.
    pub detail: EventDetail,
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.2} s {:?}", self.time_s, self.kind)?;
        if let Some(c) = self.cylinder {
            write!(f, " (cylinder {c})")?;
        }
        if !matches!(self.detail, EventDetail::None) {
            write!(f, ": {}", self.detail)?;
        }
        Ok(())
    }
}

impl Serialize for Event {
    /// As `{time_s, kind, cylinder, detail}`, the detail written for people.
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct as _;
        let mut s = serializer.serialize_struct("Event", 4)?;
        s.serialize_field("time_s", &self.time_s)?;
        s.serialize_field("kind", &self.kind)?;
        s.serialize_field("cylinder", &self.cylinder)?;
        s.serialize_field("detail", &self.detail.to_string())?;
        s.end()
    }
}

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Mode {
    /// IK and MPC drive the valves.
    Normal,
    /// The supervisor holds every valve at zero flow.
    SafeStop,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn details_read_as_the_report_writes_them() {
        let d = EventDetail::Jump {
            length_m: 1.2345,
            from_prediction_m: 0.05,
        };
        assert_eq!(
            d.to_string(),
            "length 1234.5 mm, +50.0 mm from the prediction"
        );
        let d = EventDetail::Stop(StopReason::NoPlausibleSample {
            cylinder: 2,
            bridged_s: 0.12,
            last: Rejection::Stale,
        });
        assert_eq!(
            d.to_string(),
            "cylinder 3: no plausible length sample for 120 ms (last: Stale)"
        );
        let d = EventDetail::CommandRejected {
            command: [f64::NAN, 0.0, 0.0],
            factor: 2.0,
            limit: [0.5, 0.5, 0.5],
        };
        assert_eq!(
            d.to_string(),
            "command [NaN, 0.0, 0.0] not finite or beyond 2 x the limit [0.5, 0.5, 0.5]"
        );
    }

    #[test]
    fn sets_hold_every_kind() {
        let mut s = EventSet::EMPTY;
        assert!(s.is_empty());
        for k in EventKind::ALL {
            s.insert(k);
        }
        assert_eq!(s.iter().count(), EventKind::ALL.len());
        assert!(
            EventKind::ALL
                .iter()
                .enumerate()
                .all(|(i, k)| k.index() == i)
        );
    }
}
