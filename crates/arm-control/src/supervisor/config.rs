//! The supervisor's settings ([`SupervisorConfig`]); `docs/faults.md` explains where each
//! default comes from.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// When the controller restarts the arm after a safe stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Restart {
    /// As soon as every sensor has been plausible for `recovery_s`.
    Automatic,
    /// As above, and only in an interval in which the operator's command is neutral (zero): the
    /// machine never restarts by itself under a deflected joystick. The default.
    #[default]
    AfterNeutralCommand,
}

/// Settings of the controller's fault detection and safe stop. Defaults are documented on each
/// field; `docs/faults.md` explains where they come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Whether the sensor checks, the consistency checks and the safe stop are on. The command
    /// guard and the flow-reference guard are always on. Default true.
    pub enabled: bool,
    /// Fastest a cylinder can move \[m/s\]. `None` (default): the largest flow reference of its
    /// valve over its piston area (the MPC's input box over A_C1, about 0.23 m/s on the default
    /// machine).
    pub max_cylinder_speed_m_s: Option<[f64; 4]>,
    /// Factor on the fastest speed for the jump gate (the prediction may be off by a full
    /// reversal). Default 2.
    pub speed_margin: f64,
    /// Width of the noise part of the jump gate, in standard deviations of the finite-difference
    /// innovation sqrt(6) sigma of the nominal length noise sigma. Default 6.
    pub noise_gate_sigmas: f64,
    /// Smallest jump gate \[m\]. Default 0.0005.
    pub min_gate_m: f64,
    /// A sample equal to the previous one is stale when the cylinder was expected to move more
    /// than this in the interval \[m\]. Default 1e-5 (10 um).
    pub stale_min_motion_m: f64,
    /// Longest run of rejected samples of one cylinder bridged by the estimator's prediction
    /// \[s\]; longer, and the arm stops. Default 0.1.
    pub max_prediction_s: f64,
    /// Window over which a cylinder's rejected samples are counted \[s\]: more than
    /// `max_prediction_s` worth of them within it stops the arm, consecutive or not (an
    /// intermittent fault). Default 0.2.
    pub rejection_window_s: f64,
    /// Most samples of one cylinder rejected as impossible values (a jump, outside the stroke)
    /// within `rejection_window_s` that are bridged; one more stops the arm. Default 2 (the
    /// two-sample spike of the fault cases is bridged; large noise, mostly jumps, stops the arm
    /// within a few intervals).
    pub max_jumps_in_window: usize,
    /// How far short of each stroke end the end-stop guard brings a cylinder to rest \[m\],
    /// beyond four standard deviations of the nominal length noise: a flow reference towards
    /// the end is limited so that the cylinder would stop that far from it if its valve were
    /// closed after the interval. Default 0.0005 (with the thesis's 0.2 mm noise, 1.3 mm in
    /// all: noise dithering the commands near a stroke end cannot walk the cylinder into it).
    pub end_stop_margin_m: f64,
    /// How long every sensor must be plausible before the arm restarts after a safe stop
    /// \[s\]; also the shortest stop. Default 0.5.
    pub recovery_s: f64,
    /// When the arm restarts after a safe stop. Default [`Restart::AfterNeutralCommand`].
    pub restart: Restart,
    /// Window of the valve-consistency check \[s\]. Default 0.5.
    pub consistency_window_s: f64,
    /// The consistency check applies when the valve commands at least this displacement over
    /// the window \[m\]. Default 0.01.
    pub consistency_min_motion_m: f64,
    /// Measured over commanded displacement below which a cylinder does not follow its valve
    /// (stuck sensor, jammed cylinder, dead valve): reported over the consistency window, and
    /// the bound of the motion residual's long-window stop. Default 0.2.
    pub not_following_ratio: f64,
    /// Measured over commanded displacement below which an actuator under-delivers (reported,
    /// the loop carries on), and whose inverse it must not exceed. Default 0.7.
    pub weak_actuator_ratio: f64,
    /// Time constant of the innovation level of each length sensor \[s\]. Default 0.25.
    pub noise_window_s: f64,
    /// Innovation RMS over its nominal value above which a sensor is reported noisy. Default 3.
    pub noise_alarm_factor: f64,
    /// Floor of the nominal innovation RMS (the motion's own second difference, beyond what
    /// the valve model's acceleration explains) \[m\]. Default 2e-4 (with 1e-4, perfect sensors
    /// raised a noise alarm at 0.3 m/s).
    pub noise_floor_m: f64,
    /// A change of a cylinder's cap- or rod-side pressure by more than this within one interval
    /// is a force on the machine (a load landing on the tool, a collision), reported as
    /// [`ForceStep`](super::EventKind::ForceStep) \[Pa\]. Default 3e6 (30 bar): driving
    /// changes a chamber pressure of the default machine by at most 20 bar per 20 ms interval
    /// (`full_dynamics`, `no_rate_penalty`), a 200 kg payload landing on the tool by 95 bar; the
    /// thesis's 0.5 bar pressure noise changes one by 0.7 bar (one standard deviation).
    pub force_step_pa: f64,
    /// For how long after a force step the noise check leaves that cylinder's innovations out
    /// \[s\]: the linkage rings on the oil's stiffness near half the sampling rate, which no
    /// statistic over a few samples tells from white sensor noise, but a length sensor's fault
    /// cannot step the chamber pressures. A new exemption starts no sooner than this time after
    /// the last one ended, so that a noisy pressure sensor cannot blind the noise check for
    /// more than half of the time. 0 turns the exemption off. Default 0.2 (the payload's ring
    /// decays to the noise level within 0.12 s).
    pub force_step_s: f64,
    /// Fraction of the nominal load-sensing margin dP_LS below which the measured P_s - P_LS
    /// counts as lost. Default 0.5.
    pub pump_margin_fraction: f64,
    /// How long the margin must stay lost, with flow demanded, before the pump is reported
    /// saturated \[s\]. Default 0.2.
    pub pump_alarm_s: f64,
    /// A command component beyond this factor times the IK's cartesian velocity limit is
    /// implausible (a corrupted message): the command is replaced by zero. Between the limit
    /// and this factor, the command is scaled down to the limit. Default 2.
    pub command_plausible_factor: f64,
    /// Whether the end-stop guard takes the valve's meter-out gain into account (the measured
    /// pressures, a starved supply; `docs/faults.md`, "End stops"). Off, it trusts the
    /// first-order valve model alone. Default true.
    pub end_stop_meter_out: bool,
    /// Longest time the operator link's telegram counter may stand still before the link
    /// counts as lost or frozen \[s\]: the arm is then held (neutral) until the counter moves
    /// again with every stick neutral (ISO 15817's stop on a lost link; MoveIt Servo's
    /// `incoming_command_timeout`). Only where the command carries a counter. Default 0.2 (ten
    /// intervals of 20 ms; the operator station's page sends at 20 Hz or more while a stick
    /// is held).
    pub link_timeout_s: f64,
    /// Two tracks of a dual-channel joystick that disagree by more than this fraction of the
    /// cartesian velocity limit are a stuck, frozen or broken stick signal: the arm is held
    /// until they agree again. Only where the remote has the second track. Default 0.05 (the
    /// two tracks of a joystick agree within a few per cent of its travel).
    pub stick_mismatch_fraction: f64,
    /// The short window of the motion residual \[s\] (`docs/safety.md`). Default 0.1.
    pub residual_short_s: f64,
    /// The long window of the motion residual \[s\]. Default 2.
    pub residual_long_s: f64,
    /// Within this distance of a stroke end a cylinder's motion residual is not counted (the
    /// stop blocks what its valve was told) \[m\]. Default 0.005.
    pub residual_stop_zone_m: f64,
    /// The motion residual over the short window beyond which the arm stops \[m\]. Default
    /// 0.006 (`docs/safety.md`: the fault-free matrix and squares reach 3.7 mm).
    pub residual_fast_m: f64,
    /// The motion residual over the long window beyond which the arm stops, on top of
    /// `residual_slow_fraction` of the valve's path over it, where the cylinder does not
    /// follow its valve (its measured over its commanded displacement outside
    /// [`not_following_ratio`, 1 / `not_following_ratio`]) \[m\]. Default 0.007
    /// (`docs/safety.md`: 5.5 mm at rest, the noise-driven dither of a held arm).
    pub residual_slow_m: f64,
    /// The fraction of the valve's path over the long window the residual may reach on top of
    /// `residual_slow_m` (the valve's error while it moves the cylinder). Default 0.2.
    pub residual_slow_fraction: f64,
    /// After a motion-residual stop, the arm restarts only once the residual of every cylinder
    /// over the last `recovery_s` stays below this \[m\] (with the valves closed, what a
    /// cylinder still does is a sensor's drift or a load the valve does not hold). Default
    /// 0.001.
    pub residual_restart_m: f64,
    /// A second motion-residual stop within this time \[s\] of the restart that ended the
    /// first latches the stop: the arm stays stopped until the operator's reset
    /// ([`crate::supervisor::Supervisor::release_operator_stop`]). A valve that drives its
    /// cylinder against or without its command (jammed, reversed) is still there after a
    /// restart; a benign trip is not repeated. Default 10.
    pub residual_latch_s: f64,
    /// Every motion-residual stop latches until the operator's reset, the first one included.
    /// The setting for a machine whose safe stop closes lock valves in the work lines
    /// ([`crate::ValveCommand::lock_work_lines`]): the closed valves hold a cylinder that a
    /// jammed or reversed valve would drive, so the restart check above (what a cylinder
    /// still does with its valve closed) cannot see that valve, and an automatic restart
    /// would hand the cylinder back to it. Default false.
    pub residual_stop_latches: bool,
    /// Where the valves report their spool positions ([`crate::Measurement::spool_positions`]),
    /// a spool further than this fraction of its largest opening from where its reference
    /// drives it (the valve replica of the motion residual) in two intervals in a row stops
    /// the arm, latched until the operator's reset. Default 0.15: the replica follows a
    /// healthy spool within a few per cent (the feedback's 0.5 % noise, the pressures that
    /// change within an interval); a jammed or reversed spool leaves it within one or two
    /// intervals of its valve's lag.
    pub spool_mismatch_fraction: f64,
    /// Where the machine measures each length on two channels
    /// ([`crate::Measurement::redundant_lengths`]), a disagreement beyond this \[m\] in two
    /// intervals in a row stops the arm, until the channels agree again. Default 0.0015: the
    /// difference of two channels with the thesis's 0.2 mm noise each has 0.28 mm of standard
    /// deviation (1.5 mm is 5.3 of them: a false trip in two intervals in a row has a
    /// probability near 1e-14 per interval), and a sampling skew of 1 ms between them at the
    /// fastest 0.23 m/s adds 0.23 mm; a one-interval spike on one channel is the jump gate's.
    pub length_mismatch_m: f64,
    /// A pressure reading repeated exactly this many intervals in a row is stale (stuck, or
    /// its samples lost). Default 3 (a transducer with the thesis's 0.5 bar noise never
    /// repeats a reading).
    pub pressure_stale_intervals: usize,
    /// A chamber transducer whose second-difference level (the RMS of p_k - 2 p_k-1 +
    /// p_k-2, time constant `noise_window_s`) exceeds this is noisy \[Pa\]. Default 15e5
    /// (`docs/safety.md`: the fault-free runs reach 8 bar; the thesis's 0.5 bar noise
    /// alone gives 1.2 bar).
    pub pressure_noise_alarm_pa: f64,
    /// How long after a force step every chamber transducer is left out of the pressure noise
    /// check \[s\]: a payload landing on the tool rings the chambers for about 0.35 s (second
    /// differences of up to 170 bar). Default 0.4.
    pub pressure_ring_s: f64,
    /// Most sign changes of one operator command component (beyond a tenth of its velocity
    /// limit) within `rejection_window_s` that a hand makes; more are a broken remote or a
    /// corrupted link, and the command is rejected. Default 3 (a fast operator reverses a stick
    /// every 0.3-0.5 s: one in the 0.2 s window).
    pub max_command_reversals: usize,
    /// Where the controller has the arm's model for it (`supervisor::force_balance`), a
    /// cylinder whose force balance, after the best-fitting payload is taken out, stays beyond
    /// this \[N\] (low-passed over `force_balance_window_s`) in two intervals in a row has a
    /// chamber transducer that reads wrong, and the arm stops until the balance holds again.
    /// Default 1e12 (`docs/safety.md` gives the noise floor and the benign transients).
    pub force_balance_n: f64,
    /// The time constant of the force balance's low-pass filter \[s\] (0: none). Default 0.
    pub force_balance_window_s: f64,
    /// For `pressure_ring_s` after a force step, `force_balance_n` is raised by this fraction
    /// of the step (the largest change of a cylinder's measured force in the step's interval):
    /// the linkage rings on the oil, a ring no statics explain. Default 0.25.
    pub force_balance_ring_fraction: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_cylinder_speed_m_s: None,
            speed_margin: 2.0,
            noise_gate_sigmas: 6.0,
            min_gate_m: 5e-4,
            stale_min_motion_m: 1e-5,
            max_prediction_s: 0.1,
            rejection_window_s: 0.2,
            max_jumps_in_window: 2,
            end_stop_margin_m: 5e-4,
            recovery_s: 0.5,
            restart: Restart::AfterNeutralCommand,
            consistency_window_s: 0.5,
            consistency_min_motion_m: 0.01,
            not_following_ratio: 0.2,
            weak_actuator_ratio: 0.7,
            noise_window_s: 0.25,
            noise_alarm_factor: 3.0,
            noise_floor_m: 2e-4,
            force_step_pa: 3e6,
            force_step_s: 0.2,
            pump_margin_fraction: 0.5,
            pump_alarm_s: 0.2,
            command_plausible_factor: 2.0,
            end_stop_meter_out: true,
            link_timeout_s: 0.2,
            stick_mismatch_fraction: 0.05,
            residual_short_s: 0.1,
            residual_long_s: 2.0,
            residual_stop_zone_m: 0.005,
            residual_fast_m: 0.006,
            residual_slow_m: 0.007,
            residual_slow_fraction: 0.2,
            residual_restart_m: 0.001,
            residual_latch_s: 10.0,
            residual_stop_latches: false,
            spool_mismatch_fraction: 0.15,
            length_mismatch_m: 0.0015,
            pressure_stale_intervals: 3,
            pressure_noise_alarm_pa: 15e5,
            pressure_ring_s: 0.4,
            max_command_reversals: 3,
            force_balance_n: 2000.0,
            force_balance_window_s: 0.06,
            force_balance_ring_fraction: 0.5,
        }
    }
}

impl SupervisorConfig {
    /// Checks every field; the error names it (`supervisor.<field>`).
    pub fn validate(&self) -> Result<()> {
        let field = |name: &str| format!("supervisor.{name}");
        if let Some(speeds) = self.max_cylinder_speed_m_s {
            for (i, v) in speeds.iter().enumerate() {
                if !(v.is_finite() && *v > 0.0) {
                    return Err(Error::invalid(
                        format!("supervisor.max_cylinder_speed_m_s[{i}]"),
                        *v,
                        "a finite speed > 0 m/s",
                    ));
                }
            }
        }
        for (name, v) in [
            ("speed_margin", self.speed_margin),
            ("recovery_s", self.recovery_s),
            ("rejection_window_s", self.rejection_window_s),
            ("consistency_window_s", self.consistency_window_s),
            ("consistency_min_motion_m", self.consistency_min_motion_m),
            ("noise_window_s", self.noise_window_s),
            ("noise_alarm_factor", self.noise_alarm_factor),
            ("force_step_pa", self.force_step_pa),
            ("command_plausible_factor", self.command_plausible_factor),
            ("link_timeout_s", self.link_timeout_s),
            ("residual_short_s", self.residual_short_s),
            ("residual_long_s", self.residual_long_s),
            ("residual_fast_m", self.residual_fast_m),
            ("residual_slow_m", self.residual_slow_m),
            ("residual_restart_m", self.residual_restart_m),
            ("residual_latch_s", self.residual_latch_s),
            ("spool_mismatch_fraction", self.spool_mismatch_fraction),
            ("length_mismatch_m", self.length_mismatch_m),
            ("pressure_noise_alarm_pa", self.pressure_noise_alarm_pa),
            ("force_balance_n", self.force_balance_n),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(field(name), v, "a finite number > 0"));
            }
        }
        for (name, v) in [
            ("noise_gate_sigmas", self.noise_gate_sigmas),
            ("min_gate_m", self.min_gate_m),
            ("stale_min_motion_m", self.stale_min_motion_m),
            ("max_prediction_s", self.max_prediction_s),
            ("end_stop_margin_m", self.end_stop_margin_m),
            ("noise_floor_m", self.noise_floor_m),
            ("pump_alarm_s", self.pump_alarm_s),
            ("force_step_s", self.force_step_s),
            ("residual_stop_zone_m", self.residual_stop_zone_m),
            ("residual_slow_fraction", self.residual_slow_fraction),
            ("pressure_ring_s", self.pressure_ring_s),
            ("force_balance_window_s", self.force_balance_window_s),
            (
                "force_balance_ring_fraction",
                self.force_balance_ring_fraction,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(field(name), v, "a finite number >= 0"));
            }
        }
        for (name, v) in [
            ("not_following_ratio", self.not_following_ratio),
            ("weak_actuator_ratio", self.weak_actuator_ratio),
            ("pump_margin_fraction", self.pump_margin_fraction),
            ("stick_mismatch_fraction", self.stick_mismatch_fraction),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return Err(Error::invalid(field(name), v, "a fraction in (0, 1)"));
            }
        }
        if self.not_following_ratio >= self.weak_actuator_ratio {
            return Err(Error::invalid(
                field("not_following_ratio"),
                self.not_following_ratio,
                format!(
                    "less than supervisor.weak_actuator_ratio = {}",
                    self.weak_actuator_ratio
                ),
            ));
        }
        if self.pressure_stale_intervals == 0 {
            return Err(Error::invalid(
                field("pressure_stale_intervals"),
                0.0,
                "at least 1 interval",
            ));
        }
        if self.command_plausible_factor < 1.0 {
            return Err(Error::invalid(
                field("command_plausible_factor"),
                self.command_plausible_factor,
                "at least 1 (the limit itself is plausible)",
            ));
        }
        Ok(())
    }
}
