//! What goes wrong in a simulated run ([`Fault`], the scenario option `faults`), one kind per
//! failure mode of the safety case (`docs/safety.md`):
//! - length sensors: NaN, dropped samples, a stuck value, a spike or bias (a step), a drift (a
//!   rate), a gain error, excess noise;
//! - pressure sensors ([`PressureSensorId`]: either chamber of a cylinder, the valves' supply
//!   transducer, the controller's supply and load-sense transducers): stuck, bias, noise, NaN,
//!   dropped samples ([`PressureFailure`]); a chamber transducer feeds both the valve's
//!   feed-forward and the controller, so its faults reach both (a dropped sample only the
//!   controller: the bus drops it, not the transducer);
//! - valves: a fraction of the metering area, a jammed spool (open included), reversed
//!   polarity, a slow spool, worn spool lands (internal leakage); the piston seal's leakage;
//! - the pump: displacement loss, pressure collapse; a payload on the tool;
//! - the operator and the link: a command replaced by NaN or a huge value, one that reverses
//!   every interval, telegrams that stop arriving, a frozen stick reading, a stick signal stuck
//!   at a deflection;
//! - the controller: the MPC's time or iteration limit forced down (solver slowdown).
//!
//! The machine side of the faults is [`injector::FaultInjector`]; the controller side (what a
//! controller can do about them) is `arm_control::supervisor`, which never sees this module.
//! Cylinders are numbered 1 to 4 in files and messages (the thesis's numbering) and 0 to 3 in
//! code. SI units throughout.

pub mod injector;
mod validate;

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

pub use injector::{FaultInjector, PressureReadings, payload_cylinder_forces};

/// Number of cylinders of the arm.
const N: usize = 4;

/// One injected fault: what, from when, for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Start \[s\], from the beginning of the run; the fault is active from the first control
    /// interval that starts at or after it.
    pub start_s: f64,
    /// Duration \[s\]; `None` (the default): until the end of the run.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// What goes wrong.
    pub kind: FaultKind,
}

/// What goes wrong. Cylinders are numbered 1 to 4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum FaultKind {
    /// The length sensor of `cylinder` reads NaN (a broken wire, a failed conversion).
    SensorNan {
        /// Cylinder 1 to 4.
        cylinder: usize,
    },
    /// Every `every`-th sample of the length sensor is lost: the bus delivers the previous value
    /// again (a stale sample). `every = 1` loses them all (a frozen bus).
    SensorDropout {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// One sample in `every` is lost; at least 1.
        every: usize,
    },
    /// The length sensor keeps the value it read at the fault's start (a stuck sensor).
    SensorStuck {
        /// Cylinder 1 to 4.
        cylinder: usize,
    },
    /// The reading is offset by `offset_m` \[m\] (a spike while the fault lasts; the issue's
    /// +-50 mm).
    SensorSpike {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Offset added to the reading \[m\]; finite.
        offset_m: f64,
    },
    /// The sensor's noise has standard deviation `std_m` \[m\] in total (ten times the nominal
    /// 0.2 mm is 2 mm); the fault adds the independent part above the nominal noise.
    SensorNoise {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Total standard deviation \[m\]; finite, >= 0.
        std_m: f64,
    },
    /// The valve of `cylinder` opens only `fraction` of its metering area, so it delivers that
    /// fraction of the commanded flow (hydro-model's `valve.area_fraction`).
    ValveFlow {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Fraction of the nominal metering area, in (0, 1].
        fraction: f64,
    },
    /// The pump reaches only `fraction` of its full displacement, so it gives at most that
    /// fraction of its maximum flow (hydro-model's `pump.displacement_limit`).
    PumpFlow {
        /// Reachable fraction of full displacement, in (0, 1].
        fraction: f64,
    },
    /// A payload of `mass_kg` \[kg\] hangs on the tool point: its weight adds
    /// F = J_bar^T (0, m g, 0) to the cylinder forces (eq 3.51 with an external force).
    ToolLoad {
        /// Payload mass \[kg\]; finite, >= 0. Twice the 100 kg tool is 200 kg.
        mass_kg: f64,
    },
    /// The operator's command is replaced by `velocity` \[m/s, m/s, rad/s\]: any number, NaN and
    /// infinities included (write `NaN` or `inf` in RON).
    OperatorCommand {
        /// The command that reaches the controller.
        velocity: [f64; 3],
    },
    /// The operator's command is replaced by `velocity` in the fault's first interval, `-velocity`
    /// in the next, and so on: a command that reverses every control interval.
    OperatorReversal {
        /// The command's amplitude \[m/s, m/s, rad/s\]; finite.
        velocity: [f64; 3],
    },
    /// The length sensor reads `offset_m` \[m\] too much from the fault's start on (a bias: a
    /// step, the same effect as [`FaultKind::SensorSpike`], named for a lasting fault).
    SensorBias {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Offset added to the reading \[m\]; finite.
        offset_m: f64,
    },
    /// The length sensor's reading drifts away from the truth at `rate_m_s` \[m/s\] from the
    /// fault's start (its offset is `rate (t - t_start)`): a loose magnet, a temperature
    /// drift.
    SensorDrift {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Drift rate \[m/s\]; finite.
        rate_m_s: f64,
    },
    /// The length sensor's scale is off by the factor `gain`: it reads
    /// `L_min + gain (L - L_min)` (the transducer's zero at the retracted end is right).
    SensorGain {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Scale factor; finite, > 0 (1 is healthy).
        gain: f64,
    },
    /// A pressure transducer fails (see [`PressureSensorId`] for which readings it feeds).
    PressureSensor {
        /// Which transducer.
        sensor: PressureSensorId,
        /// How it fails.
        failure: PressureFailure,
    },
    /// The spool of `cylinder`'s valve is jammed (or its driver stage failed at a fixed
    /// current) at `position` times its largest opening, whatever the reference: -1 is fully
    /// open to the rod side, 0 centred, 1 fully open to the cap side (hydro-model's
    /// `valve.stuck_spool`).
    ValveStuck {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Spool position as a fraction of x_v,max, in [-1, 1].
        position: f64,
    },
    /// The valve's command wiring is reversed: the valve receives the negated flow reference.
    ValveReversed {
        /// Cylinder 1 to 4.
        cylinder: usize,
    },
    /// The valve's spool is `factor` times slower (its time constant tau_v times `factor`: a
    /// contaminated spool, a weak pilot stage).
    ValveSlow {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Factor on tau_v; finite, >= 1.
        factor: f64,
    },
    /// The valve's spool lands are worn: each work port leaks `conductance (P_s - P)` from
    /// the supply and `conductance (P - P_t)` to tank (hydro-model's `valve.internal_leakage`),
    /// so a closed valve no longer holds its load.
    ValveLeak {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Leakage conductance \[m^3/(Pa s)\]; finite, > 0.
        conductance: f64,
    },
    /// The piston seal of `cylinder` leaks `leakage (P_C1 - P_C2)` across the piston
    /// (hydro-model's `cylinder.leakage`, added to the plant's own).
    CylinderLeak {
        /// Cylinder 1 to 4.
        cylinder: usize,
        /// Added cross-piston leakage coefficient \[m^3/(Pa s)\]; finite, > 0.
        leakage: f64,
    },
    /// The pump's pressure collapses: its pressure limit P_s,max falls to `fraction` of its
    /// setting (a failed compensator, a relief valve stuck low).
    PumpPressure {
        /// Fraction of P_s,max, in (0, 1].
        fraction: f64,
    },
    /// The operator link's telegrams stop arriving: the receiver keeps delivering the last
    /// command with its counter (a radio drop, a page that went silent).
    LinkLost,
    /// The remote's stick readings freeze at their last values while its telegrams, counter
    /// and second track stay live (a hung input stage of the first track).
    CommandFrozen,
    /// The remote's stick signal is stuck at `velocity` \[m/s, m/s, rad/s\] whatever the
    /// operator does, while the telegrams, counter and second track stay live (a broken
    /// potentiometer, a shorted signal line).
    StickStuck {
        /// The stuck reading; finite.
        velocity: [f64; 3],
    },
    /// The MPC's solver limits are forced (mpc-core's `SolverSettings::time_limit` and
    /// `max_iterations`) so that solves fail; the controller is rebuilt with them at the fault's
    /// start and with its own settings at its end.
    SolverLimits {
        /// Wall-clock limit per solve \[s\]; `None`: the scenario's.
        #[serde(default)]
        time_limit_s: Option<f64>,
        /// Iteration limit per solve; `None`: the scenario's.
        #[serde(default)]
        max_iterations: Option<u32>,
        /// The limits apply to one solve in `every`, starting with the fault's first (default 1:
        /// every solve). The controller is rebuilt at each switch, so a limited solve starts
        /// cold.
        #[serde(default = "one")]
        every: usize,
    },
}

/// A pressure transducer of the machine. The chamber transducers sit on the valve sections:
/// the valve's feed-forward (eq 3.9) reads them, and so does the controller (through the
/// `Measurement`); the valves' supply transducer feeds their feed-forward only; the supply and
/// load-sense transducers are the machine controller's own. Cylinders are numbered 1 to 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PressureSensorId {
    /// The cap-side chamber of a cylinder.
    Cap(usize),
    /// The rod-side chamber of a cylinder.
    Rod(usize),
    /// The valves' shared supply transducer (their feed-forward's P_s).
    ValveSupply,
    /// The controller's supply-pressure transducer (P_s in the `Measurement`).
    Supply,
    /// The controller's load-sense transducer (P_LS in the `Measurement`).
    LoadSense,
}

impl PressureSensorId {
    /// A short name, e.g. `cap 2`, `supply`.
    pub fn name(&self) -> String {
        match self {
            Self::Cap(c) => format!("cap {c}"),
            Self::Rod(c) => format!("rod {c}"),
            Self::ValveSupply => "valve supply".into(),
            Self::Supply => "supply".into(),
            Self::LoadSense => "load sense".into(),
        }
    }

    /// The cylinder (1 to 4) of a chamber transducer.
    pub fn cylinder(&self) -> Option<usize> {
        match self {
            Self::Cap(c) | Self::Rod(c) => Some(*c),
            _ => None,
        }
    }
}

/// How a pressure transducer fails.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum PressureFailure {
    /// It keeps the value it read at the fault's start.
    Stuck,
    /// It reads `offset_pa` \[Pa\] too much.
    Bias {
        /// Offset \[Pa\]; finite.
        offset_pa: f64,
    },
    /// Its noise has standard deviation `std_pa` \[Pa\] in total (the fault adds the part above
    /// the nominal noise).
    Noise {
        /// Total standard deviation \[Pa\]; finite, >= 0.
        std_pa: f64,
    },
    /// It reads NaN (a broken wire). A valve's feed-forward reads a failed transducer as the
    /// bottom of its range, 0 Pa.
    NonFinite,
    /// The bus loses one sample in `every`: the controller gets the previous value again (the
    /// valve's own reading is not on the bus).
    Dropout {
        /// One sample in `every` is lost; at least 1.
        every: usize,
    },
}

fn one() -> usize {
    1
}

impl FaultKind {
    /// A short name of the kind, e.g. `SensorNan`.
    pub fn label(&self) -> &'static str {
        match self {
            Self::SensorNan { .. } => "SensorNan",
            Self::SensorDropout { .. } => "SensorDropout",
            Self::SensorStuck { .. } => "SensorStuck",
            Self::SensorSpike { .. } => "SensorSpike",
            Self::SensorNoise { .. } => "SensorNoise",
            Self::ValveFlow { .. } => "ValveFlow",
            Self::PumpFlow { .. } => "PumpFlow",
            Self::ToolLoad { .. } => "ToolLoad",
            Self::OperatorCommand { .. } => "OperatorCommand",
            Self::OperatorReversal { .. } => "OperatorReversal",
            Self::SolverLimits { .. } => "SolverLimits",
            Self::SensorBias { .. } => "SensorBias",
            Self::SensorDrift { .. } => "SensorDrift",
            Self::SensorGain { .. } => "SensorGain",
            Self::PressureSensor { .. } => "PressureSensor",
            Self::ValveStuck { .. } => "ValveStuck",
            Self::ValveReversed { .. } => "ValveReversed",
            Self::ValveSlow { .. } => "ValveSlow",
            Self::ValveLeak { .. } => "ValveLeak",
            Self::CylinderLeak { .. } => "CylinderLeak",
            Self::PumpPressure { .. } => "PumpPressure",
            Self::LinkLost => "LinkLost",
            Self::CommandFrozen => "CommandFrozen",
            Self::StickStuck { .. } => "StickStuck",
        }
    }

    /// The cylinder (0-based) the fault acts on, if it acts on one.
    pub fn cylinder(&self) -> Option<usize> {
        match self {
            Self::SensorNan { cylinder }
            | Self::SensorDropout { cylinder, .. }
            | Self::SensorStuck { cylinder }
            | Self::SensorSpike { cylinder, .. }
            | Self::SensorNoise { cylinder, .. }
            | Self::SensorBias { cylinder, .. }
            | Self::SensorDrift { cylinder, .. }
            | Self::SensorGain { cylinder, .. }
            | Self::ValveStuck { cylinder, .. }
            | Self::ValveReversed { cylinder }
            | Self::ValveSlow { cylinder, .. }
            | Self::ValveLeak { cylinder, .. }
            | Self::CylinderLeak { cylinder, .. }
            | Self::ValveFlow { cylinder, .. } => Some(cylinder.saturating_sub(1)),
            Self::PressureSensor { sensor, .. } => sensor.cylinder().map(|c| c.saturating_sub(1)),
            _ => None,
        }
    }

    /// One line describing the fault, units for people (mm, kg, us).
    pub fn describe(&self) -> String {
        match self {
            Self::SensorNan { cylinder } => format!("length sensor {cylinder} reads NaN"),
            Self::SensorDropout { cylinder, every } => {
                format!("length sensor {cylinder} loses one sample in {every} (stale value)")
            }
            Self::SensorStuck { cylinder } => format!("length sensor {cylinder} stuck"),
            Self::SensorSpike { cylinder, offset_m } => {
                format!(
                    "length sensor {cylinder} offset by {} mm",
                    quantity(offset_m * 1e3, 0, true)
                )
            }
            Self::SensorNoise { cylinder, std_m } => {
                format!(
                    "length sensor {cylinder} noise {} mm std",
                    quantity(std_m * 1e3, 1, false)
                )
            }
            Self::ValveFlow { cylinder, fraction } => {
                format!(
                    "valve {cylinder} delivers {} % of its flow",
                    quantity(fraction * 1e2, 0, false)
                )
            }
            Self::PumpFlow { fraction } => {
                format!(
                    "pump limited to {} % of its maximum flow",
                    quantity(fraction * 1e2, 0, false)
                )
            }
            Self::ToolLoad { mass_kg } => {
                format!("{} kg payload on the tool", quantity(*mass_kg, 0, false))
            }
            Self::OperatorCommand { velocity } => {
                format!("operator command replaced by {velocity:?}")
            }
            Self::OperatorReversal { velocity } => {
                format!("operator command +-{velocity:?}, reversing every interval")
            }
            Self::SolverLimits {
                time_limit_s,
                max_iterations,
                every,
            } => {
                let mut text = String::from("MPC solver limited to");
                if let Some(t) = time_limit_s {
                    if *t < 1e-6 {
                        let _ = write!(text, " {} ns", quantity(t * 1e9, 0, false));
                    } else {
                        let _ = write!(text, " {} us", quantity(t * 1e6, 0, false));
                    }
                }
                if let Some(i) = max_iterations {
                    let _ = write!(text, " {i} iterations");
                }
                if *every > 1 {
                    let _ = write!(text, " on one solve in {every}");
                }
                text
            }
            Self::SensorBias { cylinder, offset_m } => format!(
                "length sensor {cylinder} biased by {} mm",
                quantity(offset_m * 1e3, 1, true)
            ),
            Self::SensorDrift { cylinder, rate_m_s } => format!(
                "length sensor {cylinder} drifting {} mm/s",
                quantity(rate_m_s * 1e3, 1, true)
            ),
            Self::SensorGain { cylinder, gain } => format!(
                "length sensor {cylinder} gain {}",
                quantity(*gain, 3, false)
            ),
            Self::PressureSensor { sensor, failure } => {
                let what = match failure {
                    PressureFailure::Stuck => "stuck".to_string(),
                    PressureFailure::Bias { offset_pa } => {
                        format!("biased by {} bar", quantity(offset_pa * 1e-5, 1, true))
                    }
                    PressureFailure::Noise { std_pa } => {
                        format!("noise {} bar std", quantity(std_pa * 1e-5, 1, false))
                    }
                    PressureFailure::NonFinite => "reads NaN".to_string(),
                    PressureFailure::Dropout { every } => {
                        format!("loses one sample in {every}")
                    }
                };
                format!("pressure sensor {} {what}", sensor.name())
            }
            Self::ValveStuck { cylinder, position } => format!(
                "valve {cylinder} spool stuck at {} % of its opening",
                quantity(position * 1e2, 0, true)
            ),
            Self::ValveReversed { cylinder } => format!("valve {cylinder} polarity reversed"),
            Self::ValveSlow { cylinder, factor } => format!(
                "valve {cylinder} spool {} times slower",
                quantity(*factor, 1, false)
            ),
            Self::ValveLeak {
                cylinder,
                conductance,
            } => format!("valve {cylinder} leaks ({conductance:e} m^3/(Pa s))"),
            Self::CylinderLeak { cylinder, leakage } => {
                format!("cylinder {cylinder} piston seal leaks ({leakage:e} m^3/(Pa s))")
            }
            Self::PumpPressure { fraction } => format!(
                "pump pressure limited to {} % of its setting",
                quantity(fraction * 1e2, 0, false)
            ),
            Self::LinkLost => "operator link lost (last telegram held)".to_string(),
            Self::CommandFrozen => "stick readings frozen".to_string(),
            Self::StickStuck { velocity } => format!("stick signal stuck at {velocity:?}"),
        }
    }
}

/// A number for a description: `decimals` after the point (with a sign if `signed`), or in
/// scientific notation when it is too large for that to be readable (from 1e9 on: a spike of
/// 1e300 m is `+1e303 mm`, not a 304-digit number in `report.json` and `report.md`).
fn quantity(value: f64, decimals: usize, signed: bool) -> String {
    if value.is_finite() && value.abs() < 1e9 {
        if signed {
            format!("{value:+.decimals$}")
        } else {
            format!("{value:.decimals$}")
        }
    } else if signed && value >= 0.0 {
        format!("+{value:e}")
    } else {
        format!("{value:e}")
    }
}

impl Fault {
    /// The control steps `[first, end)` in which the fault is active at interval `h` \[s\].
    pub fn steps(&self, h: f64) -> (usize, usize) {
        let first = (self.start_s / h - 1e-9).ceil().max(0.0) as usize;
        let end = match self.duration_s {
            Some(d) => ((self.start_s + d) / h - 1e-9).ceil().max(0.0) as usize,
            None => usize::MAX,
        };
        (first, end.max(first))
    }
}

#[cfg(test)]
mod tests {
    /// Every description stays one short line, however large the fault's figures (a spike of
    /// 1e300 m printed every digit into the fault report before).
    #[test]
    fn descriptions_of_huge_figures_are_short() {
        use super::FaultKind;
        let huge = 1e300;
        for kind in [
            FaultKind::SensorSpike {
                cylinder: 1,
                offset_m: huge,
            },
            FaultKind::SensorSpike {
                cylinder: 1,
                offset_m: -huge,
            },
            FaultKind::SensorNoise {
                cylinder: 2,
                std_m: huge,
            },
            FaultKind::ValveFlow {
                cylinder: 3,
                fraction: huge,
            },
            FaultKind::PumpFlow { fraction: huge },
            FaultKind::ToolLoad { mass_kg: huge },
            FaultKind::SolverLimits {
                time_limit_s: Some(huge),
                max_iterations: None,
                every: 1,
            },
        ] {
            let text = kind.describe();
            assert!(text.len() < 60, "{text}");
            assert!(text.contains("e30"), "{text}");
        }
        let spike = FaultKind::SensorSpike {
            cylinder: 3,
            offset_m: 0.05,
        };
        assert_eq!(spike.describe(), "length sensor 3 offset by +50 mm");
        let spike = FaultKind::SensorSpike {
            cylinder: 3,
            offset_m: huge,
        };
        assert_eq!(spike.describe(), "length sensor 3 offset by +1e303 mm");
    }

    use super::*;

    #[test]
    fn fault_windows_cover_whole_intervals() {
        let f = |start_s: f64, duration_s: Option<f64>| Fault {
            start_s,
            duration_s,
            kind: FaultKind::SensorNan { cylinder: 1 },
        };
        assert_eq!(f(1.2, Some(0.5)).steps(0.02), (60, 85));
        assert_eq!(f(1.2, Some(0.02)).steps(0.02), (60, 61));
        assert_eq!(f(0.0, None).steps(0.02), (0, usize::MAX));
        assert_eq!(f(0.011, Some(0.001)).steps(0.02), (1, 1));
    }

    #[test]
    fn bad_faults_are_named() {
        let message = |text: &str| {
            let fault: Fault = ron::from_str(text).expect("parses");
            fault
                .validate("faults[0]")
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(
            message("(start_s: 1.0, kind: SensorNan(cylinder: 5))")
                .contains("faults[0].kind.SensorNan.cylinder")
        );
        assert!(
            message("(start_s: -1.0, kind: PumpFlow(fraction: 0.5))").contains("faults[0].start_s")
        );
        assert!(message("(start_s: 1.0, kind: PumpFlow(fraction: 1.5))").contains("fraction"));
        assert!(
            message("(start_s: 1.0, duration_s: Some(0.0), kind: ToolLoad(mass_kg: 1.0))")
                .contains("duration_s")
        );
        assert!(message("(start_s: 1.0, kind: SolverLimits(every: 0))").contains("every"));
        assert!(
            ron::from_str::<Fault>("(start_s: 1.0, kind: SensorNan(cylinder: 1, offset: 2.0))")
                .is_err()
        );
        // NaN and infinities are valid operator commands (the fault is the point).
        let nan: Fault =
            ron::from_str("(start_s: 1.0, kind: OperatorCommand(velocity: (NaN, inf, 0.0)))")
                .expect("parses");
        assert_eq!(
            message("(start_s: 1.0, kind: OperatorCommand(velocity: (NaN, inf, 0.0)))"),
            ""
        );
        assert!(
            matches!(nan.kind, FaultKind::OperatorCommand { velocity } if velocity[0].is_nan())
        );
    }
}
