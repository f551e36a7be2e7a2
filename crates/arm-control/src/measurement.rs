//! What crosses the controller's boundary each control interval: the machine's
//! [`Measurement`], the operator's [`OperatorCommand`], and the [`ValveCommand`] that goes back.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// What a machine measures at the start of a control interval, in SI units. A length is NaN when
/// its sample failed (a broken wire, a lost message): the supervisor bridges it or stops the
/// arm. A pressure is `None` where no sensor is fitted (or NaN where its reading failed); the
/// controller works without any pressure sensor, and then skips the pump-margin check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Cylinder lengths L_i \[m\] (NaN: sample failed).
    pub lengths: [f64; 4],
    /// Cap-side chamber pressures P_C1 \[Pa\], where fitted.
    pub cap_pressures: [Option<f64>; 4],
    /// Rod-side chamber pressures P_C2 \[Pa\], where fitted.
    pub rod_pressures: [Option<f64>; 4],
    /// Pump supply pressure P_s \[Pa\], where fitted.
    pub supply_pressure: Option<f64>,
    /// Load-sense line pressure P_LS \[Pa\], where fitted.
    pub load_sense_pressure: Option<f64>,
    /// The second channel of each length measurement (a dual-channel transducer or a second
    /// sensor on the same cylinder) \[m\], where fitted: the supervisor stops the arm where the
    /// two channels disagree (a drifting, biased, scaled or stuck channel). `None`: single
    /// channel, the check is off.
    pub redundant_lengths: Option<[f64; 4]>,
    /// Each valve's spool position x_v from its position feedback (the LVDT of an
    /// electro-hydraulic actuator; positive towards the cap side) \[m\], where fitted: the
    /// supervisor stops the arm where a spool leaves the position its reference drives it to
    /// (a jammed, reversed or failed valve). `None`: not fitted, the check is off.
    pub spool_positions: Option<[f64; 4]>,
}

impl Measurement {
    /// Cylinder lengths only (no pressure sensor).
    pub fn lengths(lengths: [f64; 4]) -> Self {
        Self {
            lengths,
            cap_pressures: [None; 4],
            rod_pressures: [None; 4],
            supply_pressure: None,
            load_sense_pressure: None,
            redundant_lengths: None,
            spool_positions: None,
        }
    }
}

/// The operator's joystick command for the coming interval: the tool's task velocity
/// (x, z, pitch rates) in the frame of the control mode (thesis section 3.5: the base frame
/// for "all DOF" and "pitch free", the tool frame in "tool frame" mode) \[m/s, m/s, rad/s\].
/// Zero is neutral: the controller holds the arm. Anything may arrive (NaN, huge values): the
/// supervisor rejects what is not plausible.
///
/// Where the operator's remote provides them, two more channels let the supervisor check the
/// link itself (ISO 15817's stop on a lost link): the telegram counter `sequence` (a command
/// whose counter has not advanced for `supervisor.link_timeout_s` is a lost or frozen link, and
/// the arm is held), and the sticks' second reading `redundant` (the other track of a
/// dual-channel joystick: a reading the two tracks disagree on is a stuck, frozen or broken
/// stick signal, and the arm is held). `None` where not fitted: those checks are off.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OperatorCommand {
    /// Task velocity \[m/s, m/s, rad/s\].
    pub velocity: [f64; 3],
    /// The counter of the telegram this command came in: it advances with every telegram the
    /// remote sends (`None`: no counter, no link check).
    pub sequence: Option<u64>,
    /// The same sticks read by the second, independent track of a dual-channel joystick
    /// \[m/s, m/s, rad/s\] (`None`: not fitted).
    pub redundant: Option<[f64; 3]>,
}

impl OperatorCommand {
    /// Neutral: every stick released (no link channels).
    pub const NEUTRAL: Self = Self::new([0.0; 3]);

    /// The command `velocity` \[m/s, m/s, rad/s\] without the link channels.
    pub const fn new(velocity: [f64; 3]) -> Self {
        Self {
            velocity,
            sequence: None,
            redundant: None,
        }
    }

    /// The command `velocity` of telegram `sequence`, whose second track read `redundant`.
    pub const fn with_link(velocity: [f64; 3], sequence: u64, redundant: [f64; 3]) -> Self {
        Self {
            velocity,
            sequence: Some(sequence),
            redundant: Some(redundant),
        }
    }
}

/// The valve-flow references for the coming interval \[m^3/s\], positive into the cap side
/// (extending). Always finite, inside each valve's limits, and with the sum of magnitudes
/// inside the pump's limit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValveCommand {
    /// Flow reference Q_v,ref of each valve \[m^3/s\].
    pub flows: [f64; 4],
    /// Whether the machine's work-line lock valves, where it has them, are to be closed: true
    /// while the controller holds the arm in a safe stop (and before it has started). It is the
    /// stop's second channel beside the zero flow: a valve that passes flow whatever its
    /// command (a jammed or reversed spool, worn lands) cannot move a locked cylinder.
    pub lock_work_lines: bool,
}

/// The sensors' nominal noise, from their data sheets: what the supervisor expects of a healthy
/// sensor (its noise gates and alarm levels) and what a Kalman estimator may assume.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Standard deviation of each cylinder length measurement \[m\]. Thesis: 0.0002.
    pub length_std_m: f64,
    /// Standard deviation of each pressure measurement \[Pa\]. Thesis: 0.5 bar = 0.5e5 Pa.
    pub pressure_std_pa: f64,
}

impl SensorSpec {
    /// The thesis's sensors: 0.2 mm on lengths, 0.5 bar on pressures.
    pub fn thesis() -> Self {
        Self {
            length_std_m: 2e-4,
            pressure_std_pa: 0.5e5,
        }
    }

    /// Checks the standard deviations (finite, non-negative); the error names the field.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("sensors.length_std_m", self.length_std_m),
            ("sensors.pressure_std_pa", self.pressure_std_pa),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(field, v, "a finite standard deviation >= 0"));
            }
        }
        Ok(())
    }
}
