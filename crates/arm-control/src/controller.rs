//! The plug every controller of the arm fits ([`Controller`]) and what a step reports
//! ([`StepReport`]). The cartesian controller of thesis section 3.5
//! ([`crate::CartesianController`]) runs, per control interval h, in this order (Figure 3.4,
//! with the supervisor of `docs/faults.md` around it; [`crate::supervised`] owns the steps
//! both controllers share):
//! 1. the supervisor screens the measured lengths (a rejected sample is bridged by the valve
//!    model, or the arm stops) and, after a safe stop, restarts estimator and IK at the
//!    measured state once every sensor is plausible again;
//! 2. the estimator gives lengths and velocities; the valve flows are estimated as
//!    A_c(sign) L_dot (eq 3.24);
//! 3. the operator's command, screened (NaN and implausible values rejected, excess scaled to
//!    the velocity limit), goes to the CLIK-QP ([`ik_qp::IkController`], eqs 3.27-3.32), which
//!    returns L_dot_ref and the length and flow targets over the horizon;
//! 4. the MPC (`mpc-core`, eqs 3.57-3.77) tracks those targets from the estimated state
//!    (projected onto the stroke) with the first-order model of eq 3.26 scheduled stage by
//!    stage on the flow direction; its first input, or its fallback, is the command;
//! 5. the flow guard makes the command finite and admissible (zero during a safe stop), and the
//!    supervisor closes the interval (failures, active limits, valve model, pump margin).

use crate::error::Result;
use crate::machine::N;
use crate::measurement::{Measurement, OperatorCommand, ValveCommand};
use crate::supervisor::{Event, Mode, SupervisorStatus};

/// What a controller did in one interval, for recording and display (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Time of the interval \[s\].
    pub time_s: f64,
    /// True in the interval in which the arm restarted after a safe stop (estimator and IK
    /// restarted at the measured lengths).
    pub resumed: bool,
    /// Estimated cylinder lengths \[m\].
    pub estimated_lengths: [f64; N],
    /// Estimated cylinder velocities \[m/s\].
    pub estimated_velocities: [f64; N],
    /// Estimated valve flows A_c(sign) L_dot, the MPC's x_0 before projection \[m^3/s\].
    pub estimated_flows: [f64; N],
    /// The operator's command as it arrived \[m/s, m/s, rad/s\] (may be NaN).
    pub operator_command: [f64; 3],
    /// The command the controller accepted \[m/s, m/s, rad/s\].
    pub accepted_command: [f64; 3],
    /// The cylinder-velocity reference L_dot_ref \[m/s\] (zero during a safe stop).
    pub velocity_reference: [f64; N],
    /// The flow target of the first stage \[m^3/s\] (zero during a safe stop).
    pub flow_targets: [f64; N],
    /// The valve command sent \[m^3/s\].
    pub flow_references: [f64; N],
    /// Whether the IK solved (false: its safe reference was used; true during a safe stop, when
    /// it does not run).
    pub ik_solved: bool,
    /// Whether a cartesian limit of the IK had to give.
    pub ik_relaxed: bool,
    /// Whether the MPC solved (false: its fallback went to the valves; true during a safe stop).
    pub mpc_solved: bool,
    /// Largest slack the MPC plan used (state units).
    pub mpc_slack: f64,
    /// The supervisor's view of the interval.
    pub supervisor: SupervisorStatus,
    /// Wall time of the IK step \[us\].
    pub ik_us: f64,
    /// Wall time of the MPC step and the flow guard \[us\].
    pub mpc_us: f64,
    /// The tool-mass estimator's payload at the tool point \[kg\] (NaN: estimator off).
    pub tool_mass_kg: f64,
    /// The payload's centre of mass along the tool from joint 4 \[m\] (NaN: off, or not
    /// observable).
    pub tool_mass_along_m: f64,
}

impl StepReport {
    fn new() -> Self {
        Self {
            time_s: 0.0,
            resumed: false,
            estimated_lengths: [f64::NAN; N],
            estimated_velocities: [0.0; N],
            estimated_flows: [0.0; N],
            operator_command: [0.0; 3],
            accepted_command: [0.0; 3],
            velocity_reference: [0.0; N],
            flow_targets: [0.0; N],
            flow_references: [0.0; N],
            ik_solved: false,
            ik_relaxed: false,
            mpc_solved: false,
            mpc_slack: 0.0,
            supervisor: SupervisorStatus {
                mode: Mode::SafeStop,
                rejected: [false; N],
                controller_reference: [f64::NAN; 3],
                fallback: true,
                flow_ratio: [f64::NAN; N],
                innovation_rms: [0.0; N],
                supply_margin_pa: f64::NAN,
                residual_short_m: [0.0; N],
                residual_long_m: [0.0; N],
                commanded_long_m: [0.0; N],
                force_residual_n: [f64::NAN; N],
                spool_mismatch: [f64::NAN; N],
                held: crate::supervisor::EventSet::EMPTY,
            },
            ik_us: 0.0,
            mpc_us: 0.0,
            tool_mass_kg: f64::NAN,
            tool_mass_along_m: f64::NAN,
        }
    }

    /// The report of an interval in which the controller did not run (not started): zero flow.
    pub(crate) fn stopped(time_s: f64, operator_command: [f64; 3]) -> Self {
        Self {
            time_s,
            operator_command,
            ..Self::new()
        }
    }
}

/// A controller of the arm: what a simulation loop or a machine's control task calls once per
/// control interval. Implemented by [`crate::Supervised`] around any [`crate::Planner`] (the
/// cascade [`crate::CartesianController`] and the unified MPC [`crate::UnifiedController`]);
/// other controllers implement it too and plug into the same loop.
pub trait Controller {
    /// Starts (or restarts) at the measured state of a machine at rest: estimator, references
    /// and supervisor at the measurement, integrals at zero, the solver cold.
    ///
    /// # Errors
    /// A measurement the controller cannot start from (a length that is not finite, or a pose
    /// the IK cannot start at). The controller then stays stopped: [`Controller::step`] returns zero flow.
    fn reset(&mut self, measurement: &Measurement) -> Result<()>;

    /// One control interval starting at time `t` \[s\]: the measurement taken at `t` and the
    /// operator's command for `[t, t + h)`. Returns the valve command to hold over the
    /// interval: always finite, inside the valve limits and the pump limit, whatever the
    /// inputs. Allocates nothing.
    fn step(
        &mut self,
        t: f64,
        measurement: &Measurement,
        command: &OperatorCommand,
    ) -> &ValveCommand;

    /// What the last step did.
    fn report(&self) -> &StepReport;

    /// The supervisor's events of the last step (onsets only).
    fn events(&self) -> &[Event];

    /// The cylinder lengths the secondary (null-space) objective pulls towards \[m\].
    fn desired_lengths(&self) -> [f64; N];

    /// Forces the solver's wall-clock limit \[s\] and iteration limit (`None`: the configured
    /// ones), for fault tests and for a machine that must meet a harder deadline; the next solve
    /// starts cold.
    ///
    /// # Errors
    /// Limits the solver rejects (not positive).
    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()>;

    /// The operator's emergency stop (ISO 13850), pressed between steps: zero flow from the
    /// next step on, the supervisor's safe stop with [`crate::supervisor::StopReason::Operator`], latched until
    /// [`Controller::release_operator_stop`].
    fn operator_stop(&mut self);

    /// Releases the emergency stop, accepted only with `command` neutral; returns whether it
    /// was released. The arm then restarts as after any safe stop (sensors plausible, joystick
    /// neutral, at the measured state): a release never starts motion.
    fn release_operator_stop(&mut self, command: &OperatorCommand) -> bool;

    /// Whether the emergency stop is latched.
    fn operator_stop_latched(&self) -> bool;
}
