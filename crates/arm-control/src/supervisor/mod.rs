//! The controller's fault detection, safe stop and guards: what a controller on a machine can do
//! about faults with what it measures, and nothing else.
//!
//! Per control interval, in this order:
//! 1. [`Supervisor::screen`] checks every length sample: finite, inside the stroke, no jump that
//!    no cylinder can make in one interval, not a repeated sample while the cylinder moves. A
//!    rejected sample is replaced by a prediction (the last length plus what the valve was told
//!    to deliver, eq 3.26's first-order valve) for at most `max_prediction_s`; after that the
//!    arm stops. It also watches each sensor's innovation level (noise), checks each cylinder
//!    against what its valve was told to deliver (a stuck sensor, a jammed cylinder, a weak or
//!    dead valve), and restarts a stopped arm once every sensor has been plausible for
//!    `recovery_s` (by default only with the joystick released).
//! 2. [`Supervisor::accept_command`]: the operator's command, zero if not finite or
//!    implausibly large, scaled down to the velocity limit if it exceeds it.
//! 3. [`Supervisor::guard_flows`]: the last line of defence before the valves (finite, valve
//!    limits, pump limit; zero during a safe stop).
//! 4. [`Supervisor::finish_step`]: the controller's outcome (failed IK or MPC for too long
//!    stops the arm), the active limits, the valve model advanced with the applied flows, and
//!    the pump's load-sensing margin from the pressure sensors, where fitted.
//!
//! It sees only the measurement, the operator's command and its own controller's outputs:
//! nothing of a simulator or of injected faults can reach it (this crate depends on nothing that
//! simulates). A step allocates nothing: events go into a buffer reserved for the most a step
//! can produce. `docs/faults.md` argues each check and threshold.

mod config;
pub mod events;
mod force_balance;
mod plausibility;
mod residual;

pub use config::{Restart, SupervisorConfig};
pub use events::{
    Event, EventDetail, EventKind, EventSet, Mode, PressureCheck, Rejection, Stage, StopReason,
};
pub use force_balance::{BalanceResiduals, ForceBalance};

use hydro_model::FirstOrderModel;
use ik_qp::{Binding, ConstraintReport, LimitKind};
use nalgebra::{Vector3, Vector4};

use crate::error::{Error, Result};
use crate::estimator::Estimate;
use crate::measurement::SensorSpec;

/// Number of cylinders of the arm.
const N: usize = 4;

/// The lowest plausible pressure reading \[Pa\] (gauge): below the cavitation floor of the
/// oil (-0.9 bar) by a transducer's tolerance.
pub const PRESSURE_FLOOR_PA: f64 = -2e5;

/// Most events one interval can produce: every kind on every cylinder and on none.
pub const MAX_EVENTS_PER_STEP: usize = EventKind::ALL.len() * (N + 1);

/// Longest consistency window, in control intervals (its history is kept sample by sample).
pub const MAX_WINDOW_INTERVALS: usize = 100_000;

/// The chamber pressures measured in one interval, where sensors are fitted \[Pa\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamberPressures {
    /// Cap-side pressure of each cylinder.
    pub cap: [Option<f64>; N],
    /// Rod-side pressure of each cylinder.
    pub rod: [Option<f64>; N],
    /// Supply pressure P_s (the end-stop guard's meter-in drop; `None`: not fitted).
    pub supply: Option<f64>,
    /// Load-sense pressure P_LS (`None`: not fitted).
    pub load_sense: Option<f64>,
}

impl ChamberPressures {
    /// The chamber pressures `measurement` carries (`None` where no sensor is fitted).
    pub fn of(measurement: &crate::Measurement) -> Self {
        Self {
            cap: measurement.cap_pressures,
            rod: measurement.rod_pressures,
            supply: measurement.supply_pressure,
            load_sense: measurement.load_sense_pressure,
        }
    }

    /// No pressure sensors.
    pub const NONE: Self = Self {
        cap: [None; N],
        rod: [None; N],
        supply: None,
        load_sense: None,
    };

    /// The ten transducers' readings in the order of [`PressureCheck::sensor_name`] (`None`
    /// where not fitted).
    pub fn readings(&self) -> [Option<f64>; 10] {
        let mut out = [None; 10];
        out[..N].copy_from_slice(&self.cap);
        out[N..2 * N].copy_from_slice(&self.rod);
        out[8] = self.supply;
        out[9] = self.load_sense;
        out
    }
}

/// What the controller knows about the machine, for the supervisor (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct MachineLimits {
    /// L_min per cylinder \[m\].
    pub cylinder_min: Vector4<f64>,
    /// L_max per cylinder \[m\].
    pub cylinder_max: Vector4<f64>,
    /// How far outside the stroke a plausible measurement may lie \[m\] (the IK's tolerance).
    pub stroke_tolerance: f64,
    /// The nominal first-order model of each cylinder (areas, valve time constant; eq 3.26).
    pub models: [FirstOrderModel; N],
    /// Lower flow reference of each valve \[m^3/s\].
    pub flow_lower: [f64; N],
    /// Upper flow reference of each valve \[m^3/s\].
    pub flow_upper: [f64; N],
    /// Limit on the sum of |flow references| \[m^3/s\].
    pub pump_flow_limit: f64,
    /// The IK's cartesian velocity limit \[m/s, m/s, rad/s\].
    pub cartesian_velocity_max: [f64; 3],
    /// Nominal load-sensing margin dP_LS \[Pa\].
    pub margin_pressure: f64,
    /// The length and pressure sensors' nominal noise (their data sheet).
    pub sensors: SensorSpec,
    /// Each valve's orifice gain c_d w_a sqrt(2 / rho) (see
    /// [`crate::MachineModel::valve_gains`]); zero where unknown (the motion residual then
    /// keeps to the first-order valve of eq 3.26).
    pub valve_gains: [f64; N],
    /// Each valve's largest spool opening x_v,max \[m\].
    pub max_openings: [f64; N],
    /// The highest pressure the machine can hold (its reliefs) \[Pa\]: a reading above it,
    /// with margin, is a failed transducer.
    pub pressure_max: f64,
}

/// What [`Supervisor::screen`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Screened {
    /// The lengths for the estimator \[m\]: the measurement, or the prediction where it was
    /// rejected.
    pub lengths: Vector4<f64>,
    /// True in the step in which the arm restarts after a safe stop: the caller restarts the
    /// estimator and the IK at the measured lengths before using them.
    pub resumed: bool,
}

/// What the controller tells the supervisor after it ran (see [`Supervisor::finish_step`]).
#[derive(Debug, Clone, Copy)]
pub struct StepOutcome<'a> {
    /// Time of the interval \[s\].
    pub time: f64,
    /// The IK's reference this step \[m, m, rad\] (ignored during a safe stop).
    pub ik_reference: Vector3<f64>,
    /// Whether the IK solved (true during a safe stop: it did not run).
    pub ik_solved: bool,
    /// Whether the MPC solved (true during a safe stop: it did not run).
    pub mpc_solved: bool,
    /// The IK's constraint report (None during a safe stop).
    pub report: Option<&'a ConstraintReport>,
    /// Measured supply pressure P_s \[Pa\], if a sensor is fitted.
    pub supply_pressure: Option<f64>,
    /// Measured load-sense pressure P_LS \[Pa\], if a sensor is fitted.
    pub load_sense_pressure: Option<f64>,
}

/// The supervisor's view of the interval just finished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorStatus {
    /// The controller's mode over the interval.
    pub mode: Mode,
    /// Length samples rejected (replaced by the prediction).
    pub rejected: [bool; N],
    /// The task reference the controller tracked \[m, m, rad\]: the IK's, or where the arm was to
    /// stand during a safe stop.
    pub controller_reference: [f64; 3],
    /// Whether the valves got a fallback (safe stop, failed IK or MPC) instead of a solved
    /// command.
    pub fallback: bool,
    /// Measured over commanded displacement of each cylinder over the consistency window (NaN
    /// when not evaluated).
    pub flow_ratio: [f64; N],
    /// Innovation RMS of each length sensor \[m\].
    pub innovation_rms: [f64; N],
    /// Measured supply pressure minus load-sense pressure \[Pa\] (NaN without the sensors).
    pub supply_margin_pa: f64,
    /// The motion residual of each cylinder over the short window \[m\]: the measured change
    /// of its length minus the displacement its valve was told to deliver (eq 3.26's
    /// first-order valve, fed with the flows sent).
    pub residual_short_m: [f64; N],
    /// The same over the long window \[m\].
    pub residual_long_m: [f64; N],
    /// The commanded path of each cylinder over the long window, the sum of the valve
    /// model's displacements' magnitudes \[m\].
    pub commanded_long_m: [f64; N],
    /// The force balance of each cylinder's chamber transducers, low-passed \[N\] (NaN where
    /// not judged; `supervisor::force_balance`).
    pub force_residual_n: [f64; N],
    /// The kinds that held in the interval.
    pub held: EventSet,
}

/// The controller's fault detection, safe stop and guards. One [`Supervisor::screen`],
/// [`Supervisor::accept_command`], [`Supervisor::guard_flows`] and [`Supervisor::finish_step`]
/// per control interval; nothing is allocated per step.
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SupervisorConfig,
    limits: MachineLimits,
    h: f64,
    max_speed: [f64; N],
    valve_decay: [f64; N],
    nominal_innovation: f64,
    window: usize,
    recovery_samples: usize,
    mode: Mode,
    stop_since: f64,
    resumed: bool,
    held_reference: Vector3<f64>,
    last_reference: Vector3<f64>,
    last_raw: [f64; N],
    rejected: [bool; N],
    rejected_run: [usize; N],
    failure_run: usize,
    since_gap: [usize; N],
    model_length: [f64; N],
    last_displacement: [f64; N],
    displacement_change: [f64; N],
    guard_lengths: [f64; N],
    guard_pressures: ChamberPressures,
    last_supply: f64,
    rejection_history: Vec<[u8; N]>,
    rejections_in_window: [usize; N],
    jumps_in_window: [usize; N],
    consistency_run: [(u8, usize); N],
    plausible_run: [usize; N],
    needs_liveness: [bool; N],
    innovation_ms: [f64; N],
    last_pressures: [[f64; N]; 2],
    force_exempt_until: [f64; N],
    valve_flow: [f64; N],
    screened_history: Vec<[f64; N]>,
    displacement_history: Vec<[f64; N]>,
    steps_since_reset: usize,
    step: usize,
    flow_ratio: [f64; N],
    low_margin_time: f64,
    supply_margin: f64,
    /// The operator's emergency stop is latched: no restart until it is released.
    operator_latched: bool,
    /// Pressed since the last step (entered at the next screen).
    operator_pending: bool,
    /// The motion residual's history, one entry per interval (the long window), and the valve
    /// model's displacement magnitudes over it; the screened lengths of the last interval.
    residual_ring: Vec<[f64; N]>,
    commanded_ring: Vec<[f64; N]>,
    residual_count: usize,
    residual_short_intervals: usize,
    previous_screened: [f64; N],
    residual_short: [f64; N],
    residual_long: [f64; N],
    commanded_long: [f64; N],
    /// The valve replica of the motion residual: each spool's position \[m\] and the
    /// displacement it gave over the last interval \[m\] (NaN: no replica, the pressures not
    /// measured).
    replica_spool: [f64; N],
    replica_displacement: [f64; N],
    /// The pressures measured this interval (cap, rod, supply) for the replica \[Pa\].
    replica_pressures: ([f64; N], [f64; N], f64),
    /// The motion residual over the last `recovery_s` \[m\], and whether the current stop is
    /// the residual's.
    residual_recent: [f64; N],
    residual_stopped: bool,
    /// When the arm last restarted after a motion-residual stop \[s\].
    residual_restarted_at: f64,
    /// A repeated motion-residual stop latched the stop until the operator's reset.
    residual_latched: bool,
    /// Intervals in a row each cylinder's two length channels disagreed.
    mismatch_run: [usize; N],
    /// Intervals in a row each valve's spool feedback left the replica's spool.
    spool_mismatch_run: [usize; N],
    /// The force balance's low-passed residual per cylinder \[N\] (NaN: not judged).
    force_residual: [f64; N],
    /// Intervals in a row the force balance failed, per cylinder.
    force_balance_run: [usize; N],
    /// The second-largest change of a cylinder's measured force over this interval \[N\]
    /// (`force_steps`): a payload's step, which loads at least both booms.
    step_force: f64,
    /// The force step the force balance allows for while the linkage rings \[N\], and until
    /// when \[s\].
    ring_force: (f64, f64),
    /// Intervals in a row every cylinder's channels agreed (`usize::MAX` with one channel).
    channels_agree_run: usize,
    /// The valve's signed displacement over the long window \[m\].
    commanded_signed_long: [f64; N],
    /// The operator command's last sign per component and its reversals over the rejection
    /// window (one entry per interval).
    command_sign: [f64; 3],
    /// Until when the chamber transducers are left out of the pressure noise check (a force
    /// step rang the linkage) \[s\].
    pressure_ring_until: f64,
    reversal_history: Vec<[bool; 3]>,
    command_steps: usize,
    /// The pressure transducers' checks: the last two readings, how many times in a row the
    /// reading repeated exactly, the chambers' second-difference level (mean square), how long
    /// each has been plausible, in the order of [`PressureCheck::sensor_name`].
    pressure_last: [[f64; 10]; 2],
    pressure_repeats: [usize; 10],
    pressure_ms: [f64; 10],
    pressure_plausible: [usize; 10],
    /// The operator link: the last telegram counter, how long it has stood still \[s\],
    /// whether the link is held as lost, and whether a stick reading is held as implausible.
    link_sequence: Option<u64>,
    link_silent_s: f64,
    link_lost: bool,
    stick_fault: bool,
    active: [[bool; N + 1]; EventKind::ALL.len()],
    held_now: [[bool; N + 1]; EventKind::ALL.len()],
    events: Vec<Event>,
    status: SupervisorStatus,
}

/// The number of control intervals of `h` \[s\] in a window of `seconds` (at least one),
/// refused by `field` above [`MAX_WINDOW_INTERVALS`], before anything is allocated for it.
fn window_intervals(field: &str, seconds: f64, h: f64) -> Result<usize> {
    let intervals = (seconds / h).round();
    if intervals > MAX_WINDOW_INTERVALS as f64 {
        return Err(Error::invalid(
            field,
            seconds,
            format!("at most {MAX_WINDOW_INTERVALS} control intervals of {h} s"),
        ));
    }
    Ok((intervals as usize).max(1))
}

impl Supervisor {
    /// A supervisor with `config` for a machine with `limits`, control interval `h` \[s\].
    ///
    /// # Errors
    /// An invalid configuration, naming the field.
    pub fn new(config: &SupervisorConfig, limits: MachineLimits, h: f64) -> Result<Self> {
        config.validate()?;
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::invalid(
                "control_interval_s",
                h,
                "a finite positive number",
            ));
        }
        let max_speed = match config.max_cylinder_speed_m_s {
            Some(v) => v,
            None => std::array::from_fn(|i| {
                let m = &limits.models[i];
                (limits.flow_upper[i] / m.cap_area)
                    .max(-limits.flow_lower[i] / (m.cap_area * m.area_ratio))
            }),
        };
        let sigma = limits.sensors.length_std_m;
        // Both windows are kept sample by sample: bound them before allocating.
        let window = window_intervals(
            "supervisor.consistency_window_s",
            config.consistency_window_s,
            h,
        )?;
        let rejection_window = window_intervals(
            "supervisor.rejection_window_s",
            config.rejection_window_s,
            h,
        )?;
        let residual_window =
            window_intervals("supervisor.residual_long_s", config.residual_long_s, h)?;
        let residual_short_intervals =
            window_intervals("supervisor.residual_short_s", config.residual_short_s, h)?
                .min(residual_window);
        Ok(Self {
            config: config.clone(),
            h,
            max_speed,
            valve_decay: std::array::from_fn(|i| {
                1.0 - (-h / limits.models[i].valve_time_constant).exp()
            }),
            nominal_innovation: (6.0 * sigma * sigma + config.noise_floor_m.powi(2)).sqrt(),
            window,
            recovery_samples: ((config.recovery_s / h).round() as usize).max(1),
            limits,
            mode: Mode::Normal,
            stop_since: 0.0,
            resumed: false,
            held_reference: Vector3::zeros(),
            last_reference: Vector3::repeat(f64::NAN),
            last_raw: [f64::NAN; N],
            rejected: [false; N],
            rejected_run: [0; N],
            failure_run: 0,
            since_gap: [usize::MAX; N],
            model_length: [f64::NAN; N],
            last_displacement: [0.0; N],
            displacement_change: [0.0; N],
            guard_lengths: [f64::NAN; N],
            guard_pressures: ChamberPressures::NONE,
            last_supply: f64::NAN,
            rejection_history: vec![[0; N]; rejection_window],
            rejections_in_window: [0; N],
            jumps_in_window: [0; N],
            consistency_run: [(0, 0); N],
            plausible_run: [0; N],
            needs_liveness: [false; N],
            innovation_ms: [0.0; N],
            last_pressures: [[f64::NAN; N]; 2],
            force_exempt_until: [f64::NEG_INFINITY; N],
            valve_flow: [0.0; N],
            screened_history: vec![[f64::NAN; N]; window + 1],
            displacement_history: vec![[0.0; N]; window],
            steps_since_reset: 0,
            step: 0,
            flow_ratio: [f64::NAN; N],
            operator_latched: false,
            operator_pending: false,
            residual_ring: vec![[0.0; N]; residual_window],
            commanded_ring: vec![[0.0; N]; residual_window],
            residual_count: 0,
            residual_short_intervals,
            previous_screened: [f64::NAN; N],
            residual_short: [0.0; N],
            residual_long: [0.0; N],
            commanded_long: [0.0; N],
            replica_spool: [0.0; N],
            replica_displacement: [f64::NAN; N],
            replica_pressures: ([f64::NAN; N], [f64::NAN; N], f64::NAN),
            residual_recent: [0.0; N],
            residual_stopped: false,
            residual_restarted_at: f64::NEG_INFINITY,
            residual_latched: false,
            mismatch_run: [0; N],
            spool_mismatch_run: [0; N],
            force_residual: [f64::NAN; N],
            force_balance_run: [0; N],
            step_force: 0.0,
            ring_force: (0.0, f64::NEG_INFINITY),
            channels_agree_run: usize::MAX,
            commanded_signed_long: [0.0; N],
            command_sign: [0.0; 3],
            pressure_ring_until: f64::NEG_INFINITY,
            reversal_history: vec![[false; 3]; rejection_window],
            command_steps: 0,
            pressure_last: [[f64::NAN; 10]; 2],
            pressure_repeats: [0; 10],
            pressure_ms: [0.0; 10],
            pressure_plausible: [usize::MAX; 10],
            link_sequence: None,
            link_silent_s: 0.0,
            link_lost: false,
            stick_fault: false,
            low_margin_time: 0.0,
            supply_margin: f64::NAN,
            active: [[false; N + 1]; EventKind::ALL.len()],
            held_now: [[false; N + 1]; EventKind::ALL.len()],
            events: Vec::with_capacity(MAX_EVENTS_PER_STEP),
            status: SupervisorStatus {
                mode: Mode::Normal,
                rejected: [false; N],
                controller_reference: [f64::NAN; 3],
                fallback: false,
                flow_ratio: [f64::NAN; N],
                innovation_rms: [0.0; N],
                supply_margin_pa: f64::NAN,
                residual_short_m: [0.0; N],
                residual_long_m: [0.0; N],
                commanded_long_m: [0.0; N],
                force_residual_n: [f64::NAN; N],
                held: EventSet::EMPTY,
            },
        })
    }

    /// The settings.
    pub fn config(&self) -> &SupervisorConfig {
        &self.config
    }

    /// What the supervisor knows of the machine.
    pub fn limits(&self) -> &MachineLimits {
        &self.limits
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Whether the supervisor holds the arm (every valve at zero flow).
    pub fn is_stopped(&self) -> bool {
        self.mode == Mode::SafeStop
    }

    /// The onsets of the current interval, in the order they happened.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The supervisor's view of the last finished interval ([`Supervisor::finish_step`]).
    pub fn status(&self) -> &SupervisorStatus {
        &self.status
    }

    /// Marks `kind` (of `cylinder`, 0-based, or none) as holding in this interval; an onset
    /// becomes an [`Event`] with `detail`.
    fn hold(
        &mut self,
        time: f64,
        kind: EventKind,
        cylinder: Option<usize>,
        detail: impl FnOnce() -> EventDetail,
    ) {
        let slot = cylinder.unwrap_or(N);
        let k = kind.index();
        if !self.held_now[k][slot] {
            self.held_now[k][slot] = true;
            if !self.active[k][slot] && self.events.len() < MAX_EVENTS_PER_STEP {
                self.events.push(Event {
                    time_s: time,
                    kind,
                    cylinder: cylinder.map(|c| c + 1),
                    detail: detail(),
                });
            }
        }
    }

    /// Stops the arm (zero flow to every valve) for `reason`, unless it is stopped already.
    pub fn enter_stop(&mut self, time: f64, reason: StopReason) {
        if self.mode == Mode::SafeStop {
            return;
        }
        self.mode = Mode::SafeStop;
        self.stop_since = time;
        self.held_reference = self.last_reference;
        self.plausible_run = [0; N];
        self.hold(time, EventKind::SafeStop, None, || {
            EventDetail::Stop(reason)
        });
    }

    /// The operator's emergency stop (ISO 13850), pressed between control steps: from the next
    /// [`Supervisor::screen`] on, a safe stop (zero flow to every valve, [`StopReason::Operator`],
    /// an [`EventKind::EmergencyStop`] event) that stays latched, whatever the sensors say,
    /// until [`Supervisor::release_operator_stop`]. Pressed while the arm is stopped for another
    /// reason, it latches that stop. Works with the checks switched off too.
    pub fn operator_stop(&mut self) {
        if !self.operator_latched {
            self.operator_pending = true;
        }
        self.operator_latched = true;
    }

    /// Enters the emergency stop pressed since the last step.
    fn take_operator_stop(&mut self, t: f64) {
        if self.operator_pending {
            self.operator_pending = false;
            self.hold(t, EventKind::EmergencyStop, None, || {
                EventDetail::Stop(StopReason::Operator)
            });
            self.enter_stop(t, StopReason::Operator);
        }
    }

    /// Releases the operator's emergency stop, only with the operator's `command` neutral
    /// (every component exactly zero): returns whether it was released. A release never starts
    /// motion: the arm restarts as after any safe stop, once the sensors have been plausible
    /// for `recovery_s` (and, with the checks off, at once), at the measured state and with the
    /// joystick neutral.
    pub fn release_operator_stop(&mut self, command: &Vector3<f64>) -> bool {
        if !(self.operator_latched || self.residual_latched) || command.iter().any(|v| *v != 0.0) {
            return false;
        }
        self.operator_latched = false;
        self.residual_latched = false;
        self.residual_restarted_at = f64::NEG_INFINITY;
        self.operator_pending = false;
        true
    }

    /// Whether the operator's emergency stop is latched.
    pub fn operator_stop_latched(&self) -> bool {
        self.operator_latched
    }

    /// Whether a repeated motion-residual stop is latched (see
    /// [`SupervisorConfig::residual_latch_s`]): the arm stays stopped until
    /// [`Supervisor::release_operator_stop`], the operator's reset.
    pub fn fault_stop_latched(&self) -> bool {
        self.residual_latched
    }

    fn gate(&self, i: usize, predicted_intervals: usize) -> f64 {
        self.config.speed_margin * self.max_speed[i] * self.h * (1 + predicted_intervals) as f64
            + self.config.noise_gate_sigmas * 6f64.sqrt() * self.limits.sensors.length_std_m
            + self.config.min_gate_m
    }

    fn area(&self, i: usize, flow: f64) -> f64 {
        self.limits.models[i].scheduled_area(flow)
    }

    /// Checks the lengths delivered at time `t` \[s\] against the estimate of the previous
    /// interval `previous` (lengths and velocities at t - h), and returns what the estimator may
    /// use. A sample is rejected when it is not finite, lies outside the stroke by more than the
    /// tolerance, lies further from the prediction `L + h L_dot` than a cylinder can move
    /// (`speed_margin` times its fastest speed, per interval since the last accepted sample, plus
    /// `noise_gate_sigmas` standard deviations of the innovation), or repeats the previous sample
    /// exactly while the cylinder was expected to move. Too long a run of rejections, or a
    /// cylinder that does not follow its valve, stops the arm; during a stop, the arm restarts
    /// (`resumed`) once every sensor has been plausible for `recovery_s`.
    ///
    /// Without chamber pressure sensors: [`Supervisor::screen_with_pressures`] with none.
    pub fn screen(
        &mut self,
        t: f64,
        measured: &Vector4<f64>,
        previous: &Estimate,
        command: &Vector3<f64>,
    ) -> Screened {
        self.screen_with_pressures(t, measured, &ChamberPressures::NONE, previous, command)
    }

    /// [`Supervisor::screen`] with the chamber pressures measured at `t`, where fitted: a cap-
    /// or rod-side pressure that changed by more than `force_step_pa` since the last interval
    /// is a force on the machine ([`EventKind::ForceStep`]), and the noise check leaves that
    /// cylinder's innovations out for `force_step_s` (its ringing is motion, not sensor noise).
    pub fn screen_with_pressures(
        &mut self,
        t: f64,
        measured: &Vector4<f64>,
        pressures: &ChamberPressures,
        previous: &Estimate,
        command: &Vector3<f64>,
    ) -> Screened {
        for row in &mut self.held_now {
            *row = [false; N + 1];
        }
        self.events.clear();
        self.resumed = false;
        self.guard_lengths = [measured[0], measured[1], measured[2], measured[3]];
        self.guard_pressures = *pressures;
        // The supply the guard counts on: a falling supply extrapolated over one interval (a
        // saturated load-sensing pump swings it by tens of bar per interval); no sample this
        // interval: unknown, and the guard falls back to its valve model.
        let supply = pressures.supply.filter(|p| p.is_finite());
        let last = self.last_supply;
        self.guard_pressures.supply = supply.map(|now| {
            if last.is_finite() {
                (2.0 * now - last).min(now)
            } else {
                now
            }
        });
        self.last_supply = supply.unwrap_or(f64::NAN);
        let read = |p: Option<f64>| p.filter(|v| v.is_finite()).unwrap_or(f64::NAN);
        self.replica_pressures = (
            pressures.cap.map(read),
            pressures.rod.map(read),
            read(pressures.supply),
        );
        self.take_operator_stop(t);
        if !self.config.enabled {
            // Only the operator's emergency stop stops an unsupervised arm: released, it
            // restarts at once (with a neutral joystick, as any restart).
            let resume = self.mode == Mode::SafeStop
                && !self.operator_latched
                && command.iter().all(|v| *v == 0.0);
            if resume {
                self.mode = Mode::Normal;
                self.resumed = true;
                let stopped = t - self.stop_since;
                self.hold(t, EventKind::Resumed, None, || EventDetail::Resumed {
                    stopped_s: stopped,
                });
            }
            self.step += 1;
            return Screened {
                lengths: *measured,
                resumed: self.resumed,
            };
        }
        self.force_steps(t, pressures);
        self.check_pressures(t, pressures);
        let h = self.h;
        let mut screened = *measured;
        let mut accepted = [false; N];
        let slot = self.step % self.rejection_history.len();
        for i in 0..N {
            let y = measured[i];
            let (low, high) = (
                self.limits.cylinder_min[i] - self.limits.stroke_tolerance,
                self.limits.cylinder_max[i] + self.limits.stroke_tolerance,
            );
            let predicted = previous.lengths[i] + previous.velocities[i] * h;
            let expected_motion = previous.velocities[i]
                .abs()
                .max((self.valve_flow[i] / self.area(i, self.valve_flow[i])).abs())
                * h;
            let rejection = if !y.is_finite() {
                Some(Rejection::NonFinite)
            } else if y < low || y > high {
                Some(Rejection::OutsideStroke)
            } else if (y - predicted).abs() > self.gate(i, self.rejected_run[i]) {
                Some(Rejection::Jump)
            } else if y == self.last_raw[i] && expected_motion > self.config.stale_min_motion_m {
                Some(Rejection::Stale)
            } else {
                None
            };
            // Plausibility for a restart: finite, in the stroke, close to the previous sample,
            // and alive (changing) if the fault was a frozen value.
            let rest_gate = self.gate(i, 0);
            let plausible = y.is_finite()
                && (low..=high).contains(&y)
                && self.last_raw[i].is_finite()
                && (y - self.last_raw[i]).abs() <= rest_gate
                && !(self.needs_liveness[i] && y == self.last_raw[i]);
            self.plausible_run[i] = if plausible {
                self.plausible_run[i] + 1
            } else {
                0
            };
            // 0: accepted, 1: rejected, 2: rejected as a value no cylinder can produce (a jump
            // or outside the stroke).
            let class = match rejection {
                None => 0u8,
                Some(Rejection::Jump | Rejection::OutsideStroke) => 2,
                Some(_) => 1,
            };
            let old = self.rejection_history[slot][i];
            self.rejections_in_window[i] -= usize::from(old > 0);
            self.jumps_in_window[i] -= usize::from(old == 2);
            self.rejection_history[slot][i] = class;
            self.rejections_in_window[i] += usize::from(class > 0);
            self.jumps_in_window[i] += usize::from(class == 2);
            match rejection {
                Some(r) => {
                    // Carry on with the model: the last length plus what the valve was told to
                    // deliver over the interval (eq 3.26's first-order valve).
                    if !self.model_length[i].is_finite() {
                        self.model_length[i] = previous.lengths[i];
                    }
                    self.model_length[i] += self.last_displacement[i];
                    screened[i] = self.model_length[i];
                    self.rejected[i] = true;
                    self.rejected_run[i] += 1;
                    // One bridged sample leaves the prediction as good as a measured one (one
                    // interval of the valve model); from two on, the next two innovations carry
                    // the model's error rather than the sensor's noise.
                    if self.rejected_run[i] >= 2 {
                        self.since_gap[i] = 0;
                    }
                    if r == Rejection::Stale {
                        self.needs_liveness[i] = true;
                    }
                    let last = self.last_raw[i];
                    self.hold(t, r.kind(), Some(i), || match r {
                        Rejection::NonFinite => EventDetail::Sample { length_m: y },
                        Rejection::OutsideStroke => EventDetail::OutsideStroke {
                            length_m: y,
                            low_m: low,
                            high_m: high,
                        },
                        Rejection::Jump => EventDetail::Jump {
                            length_m: y,
                            from_prediction_m: y - predicted,
                        },
                        Rejection::Stale => EventDetail::Stale {
                            length_m: y,
                            previous_m: last,
                        },
                    });
                    let bridged = self.rejected_run[i] as f64 * h;
                    // Rejections need not be consecutive to leave the estimator on the model:
                    // an intermittent fault (large noise) alternates rejected and accepted
                    // samples. More than the bridging budget rejected within the rejection
                    // window stops the arm too.
                    // Impossible values are the stronger sign: more than `max_jumps_in_window`
                    // of them within the window is a broken sensor, not a glitch.
                    let in_window = self.rejections_in_window[i] as f64 * h;
                    if self.mode == Mode::Normal
                        && (in_window > self.config.max_prediction_s + 1e-9
                            || self.jumps_in_window[i] > self.config.max_jumps_in_window)
                        && bridged <= self.config.max_prediction_s + 1e-9
                    {
                        self.enter_stop(
                            t,
                            StopReason::IntermittentSamples {
                                cylinder: i,
                                rejected_s: in_window,
                                window_s: self.config.rejection_window_s,
                                last: r,
                            },
                        );
                    }
                    if bridged > self.config.max_prediction_s + 1e-9 {
                        self.enter_stop(
                            t,
                            StopReason::NoPlausibleSample {
                                cylinder: i,
                                bridged_s: bridged,
                                last: r,
                            },
                        );
                    }
                }
                None => {
                    accepted[i] = true;
                    self.rejected[i] = false;
                    self.rejected_run[i] = 0;
                    self.model_length[i] = y;
                    if self.step == 0 {
                        self.innovation_ms[i] = self.nominal_innovation.powi(2);
                    }
                    // The first two samples after a gap carry the prediction's error, not the
                    // sensor's noise.
                    if self.since_gap[i] >= 2 && t >= self.force_exempt_until[i] - 1e-9 {
                        // The prediction L + h L_dot assumes constant velocity; the valve model
                        // knows how the commanded flow changed over the interval (eq 3.26), so
                        // its change of displacement is the acceleration's part, which fast
                        // motion would otherwise report as noise.
                        let innovation = y - predicted - self.displacement_change[i];
                        let alpha = (h / self.config.noise_window_s).min(1.0);
                        self.innovation_ms[i] +=
                            alpha * (innovation * innovation - self.innovation_ms[i]);
                    }
                    self.since_gap[i] = self.since_gap[i].saturating_add(1);
                }
            }
            self.last_raw[i] = y;
            let rms = self.innovation_ms[i].sqrt();
            if rms > self.config.noise_alarm_factor * self.nominal_innovation {
                let nominal = self.nominal_innovation;
                self.hold(t, EventKind::SensorNoisy, Some(i), || EventDetail::Noise {
                    innovation_rms_m: rms,
                    nominal_m: nominal,
                });
                self.enter_stop(
                    t,
                    StopReason::Noise {
                        cylinder: i,
                        ratio: rms / nominal,
                    },
                );
            }
        }
        self.consistency(t, &screened, &accepted);
        self.motion_residual(t, &screened);
        self.guard_lengths = [screened[0], screened[1], screened[2], screened[3]];

        self.restart_when_plausible(t, measured, command);
        self.step += 1;
        Screened {
            lengths: screened,
            resumed: self.resumed,
        }
    }

    /// Restarts a stopped arm at `t` \[s\] once every check allows it: every length and
    /// pressure sensor plausible for `recovery_s`, no motion unlike the closed valves after a
    /// motion-residual stop, the length channels in agreement, no latch (the emergency stop, a
    /// repeated fault stop), and, unless `restart` is automatic, the joystick neutral.
    fn restart_when_plausible(&mut self, t: f64, measured: &Vector4<f64>, command: &Vector3<f64>) {
        let sensors_clear = [
            EventKind::SensorNoisy,
            EventKind::SensorNonFinite,
            EventKind::SensorOutsideStroke,
            EventKind::SensorJump,
            EventKind::SensorStale,
        ]
        .iter()
        .all(|k| !self.held_now[k.index()].iter().any(|b| *b));
        // After a motion-residual stop, nothing may still move unlike its (closed) valve.
        let residual_clear = !self.residual_stopped
            || self
                .residual_recent
                .iter()
                .all(|r| r.abs() < self.config.residual_restart_m);
        if self.mode == Mode::SafeStop
            && !self.operator_latched
            && !self.residual_latched
            && self.channels_agree_run >= self.recovery_samples
            && t - self.stop_since >= self.config.recovery_s - 1e-9
            && sensors_clear
            && residual_clear
            && self
                .pressure_plausible
                .iter()
                .all(|&n| n >= self.recovery_samples)
            && self
                .plausible_run
                .iter()
                .all(|&n| n >= self.recovery_samples)
            && (self.config.restart == Restart::Automatic || command.iter().all(|v| *v == 0.0))
        {
            self.mode = Mode::Normal;
            self.resumed = true;
            self.rejected_run = [0; N];
            self.rejection_history.iter_mut().for_each(|r| *r = [0; N]);
            self.rejections_in_window = [0; N];
            self.jumps_in_window = [0; N];
            self.failure_run = 0;
            self.needs_liveness = [false; N];
            self.steps_since_reset = 0;
            self.low_margin_time = 0.0;
            self.model_length = [measured[0], measured[1], measured[2], measured[3]];
            self.since_gap = [0; N];
            self.reset_residual();
            if self.residual_stopped {
                self.residual_restarted_at = t;
            }
            self.residual_stopped = false;
            let stopped = t - self.stop_since;
            self.hold(t, EventKind::Resumed, None, || EventDetail::Resumed {
                stopped_s: stopped,
            });
        }
    }

    /// The valve-consistency check at the new sample: measured over commanded displacement of
    /// each cylinder over the last `consistency_window_s`, evaluated when the valve commanded at
    /// least `consistency_min_motion_m` in one direction throughout (a reversing valve is not
    /// compared: the valve's response to it is not linear) and both ends of the window are
    /// accepted samples. A condition is reported when it held for a tenth of the window.
    fn consistency(&mut self, t: f64, screened: &Vector4<f64>, accepted: &[bool; N]) {
        let slots = self.window + 1;
        let now = self.steps_since_reset % slots;
        self.screened_history[now] =
            std::array::from_fn(|i| if accepted[i] { screened[i] } else { f64::NAN });
        self.flow_ratio = [f64::NAN; N];
        if self.mode == Mode::SafeStop || self.steps_since_reset < self.window {
            self.consistency_run = [(0, 0); N];
            return;
        }
        let then = (self.steps_since_reset - self.window) % slots;
        let persist = (self.window / 10).max(1);
        for i in 0..N {
            let expected: f64 = self.displacement_history.iter().map(|d| d[i]).sum();
            let one_way = self
                .displacement_history
                .iter()
                .all(|d| d[i] * expected > 0.0);
            let measured = self.screened_history[now][i] - self.screened_history[then][i];
            if !measured.is_finite()
                || !one_way
                || expected.abs() < self.config.consistency_min_motion_m
            {
                self.consistency_run[i] = (0, 0);
                continue;
            }
            let ratio = measured / expected;
            self.flow_ratio[i] = ratio;
            // 1: not following, 2: weak, 3: fast, 0: consistent.
            let class = if ratio < self.config.not_following_ratio {
                1
            } else if ratio < self.config.weak_actuator_ratio {
                2
            } else if ratio > 1.0 / self.config.weak_actuator_ratio {
                3
            } else {
                0
            };
            let run = &mut self.consistency_run[i];
            *run = if class == run.0 {
                (class, run.1 + 1)
            } else {
                (class, 1)
            };
            if class == 0 || run.1 < persist {
                continue;
            }
            let window = self.config.consistency_window_s;
            let kind = match class {
                1 => EventKind::NotFollowingValve,
                2 => EventKind::ActuatorWeak,
                _ => EventKind::ActuatorFast,
            };
            self.hold(t, kind, Some(i), || EventDetail::Consistency {
                measured_m: measured,
                commanded_m: expected,
                window_s: window,
                ratio,
            });
        }
    }

    /// The operator link's checks at time `t` \[s\], where the command carries their channels
    /// (see [`crate::OperatorCommand`]): returns the stick reading the controller may use,
    /// zero while the link is lost or frozen (its telegram counter stood still for more than
    /// `link_timeout_s`) or the two tracks of a stick disagree. A lost link is restored once
    /// the counter moves again with every stick reading neutral; an implausible stick once its
    /// tracks agree again. Call it once per
    /// step, after [`Supervisor::screen`]. Off with the supervisor's checks (`enabled`).
    pub fn screen_link(&mut self, t: f64, command: &crate::OperatorCommand) -> Vector3<f64> {
        let reading = Vector3::from(command.velocity);
        if !self.config.enabled {
            return reading;
        }
        let neutral = reading.iter().all(|v| *v == 0.0);
        match command.sequence {
            Some(sequence) => {
                if self.link_sequence == Some(sequence) {
                    self.link_silent_s += self.h;
                } else {
                    self.link_silent_s = 0.0;
                    self.link_sequence = Some(sequence);
                }
                if self.link_silent_s > self.config.link_timeout_s + 1e-9 {
                    self.link_lost = true;
                } else if self.link_lost && self.link_silent_s == 0.0 && neutral {
                    self.link_lost = false;
                }
            }
            None => {
                self.link_sequence = None;
                self.link_silent_s = 0.0;
                self.link_lost = false;
            }
        }
        if self.link_lost {
            let (sequence, silent) = (self.link_sequence.unwrap_or(0), self.link_silent_s);
            self.hold(t, EventKind::LinkLost, None, || EventDetail::Link {
                sequence,
                silent_s: silent,
            });
        }
        let limit = self.limits.cartesian_velocity_max;
        let fraction = self.config.stick_mismatch_fraction;
        // A NaN reading is the command check's (rejected there), not a stick fault.
        self.stick_fault = command
            .redundant
            .is_some_and(|r| (0..3).any(|j| (reading[j] - r[j]).abs() > fraction * limit[j]));
        if self.stick_fault {
            let raw = command.velocity;
            let redundant = command.redundant.unwrap_or([f64::NAN; 3]);
            self.hold(t, EventKind::StickImplausible, None, || {
                EventDetail::Stick {
                    command: raw,
                    redundant,
                }
            });
        }
        if self.link_lost || self.stick_fault {
            Vector3::zeros()
        } else {
            reading
        }
    }

    /// The operator command the controller accepts at time `t` \[s\]: zero during a safe stop;
    /// zero if a component is not finite or beyond `command_plausible_factor` times the
    /// cartesian velocity limit (a corrupted message must not move the arm); scaled down, keeping
    /// its direction, if it exceeds the limit.
    pub fn accept_command(&mut self, t: f64, command: &Vector3<f64>) -> Vector3<f64> {
        let limit = self.limits.cartesian_velocity_max;
        if self.mode == Mode::SafeStop {
            return Vector3::zeros();
        }
        let factor = self.config.command_plausible_factor;
        let reversing = self.command_reversals(command);
        let implausible = reversing
            || (0..3).any(|j| !command[j].is_finite() || command[j].abs() > factor * limit[j]);
        let raw = [command[0], command[1], command[2]];
        if implausible {
            self.hold(t, EventKind::CommandRejected, None, || {
                EventDetail::CommandRejected {
                    command: raw,
                    factor,
                    limit,
                }
            });
            return Vector3::zeros();
        }
        let scale = (0..3)
            .map(|j| {
                if command[j].abs() > limit[j] {
                    limit[j] / command[j].abs()
                } else {
                    1.0
                }
            })
            .fold(1.0, f64::min);
        if scale < 1.0 {
            self.hold(t, EventKind::CommandSaturated, None, || {
                EventDetail::CommandSaturated {
                    command: raw,
                    limit,
                    scale,
                }
            });
            return command * scale;
        }
        *command
    }

    /// Whether the operator's `command` reverses implausibly often: more than
    /// `max_command_reversals` sign changes of one component (beyond a tenth of its velocity
    /// limit) within `rejection_window_s`, which no hand on a stick makes (a fast operator
    /// reverses a stick every few tenths of a second; a broken remote or a corrupted link every
    /// interval). Held until the window holds no more reversals than that.
    fn command_reversals(&mut self, command: &Vector3<f64>) -> bool {
        let limit = self.limits.cartesian_velocity_max;
        let len = self.reversal_history.len();
        let slot = self.command_steps % len;
        let mut reversed = [false; 3];
        for j in 0..3 {
            let v = command[j];
            if v.is_finite() && v.abs() > 0.1 * limit[j] {
                let sign = v.signum();
                reversed[j] = self.command_sign[j] == -sign;
                self.command_sign[j] = sign;
            }
        }
        self.reversal_history[slot] = reversed;
        self.command_steps += 1;
        (0..3).any(|j| {
            self.reversal_history.iter().filter(|r| r[j]).count()
                > self.config.max_command_reversals
        })
    }

    /// The last line of defence before the valves, at time `t` \[s\]: a non-finite reference
    /// becomes zero, each reference is clamped to its valve's limits and the set is scaled down
    /// to the pump limit (by more than a relative 1e-9; the MPC's own projection leaves less).
    /// During a safe stop every reference is zero. Returns whether anything was changed.
    pub fn guard_flows(&mut self, t: f64, flows: &mut [f64; N]) -> bool {
        if self.mode == Mode::SafeStop {
            flows.iter_mut().for_each(|u| *u = 0.0);
            return false;
        }
        let mut changed = false;
        for (i, u) in flows.iter_mut().enumerate() {
            if !u.is_finite() {
                *u = 0.0;
                changed = true;
            }
            let clamped = u.clamp(self.limits.flow_lower[i], self.limits.flow_upper[i]);
            if clamped != *u {
                changed = true;
                *u = clamped;
            }
        }
        let total: f64 = flows.iter().map(|u| u.abs()).sum();
        if total > self.limits.pump_flow_limit * (1.0 + 1e-9) {
            let scale = self.limits.pump_flow_limit / total;
            flows.iter_mut().for_each(|u| *u *= scale);
            changed = true;
        }
        changed |= self.guard_end_stops(flows);
        if changed {
            let sent = *flows;
            self.hold(t, EventKind::FlowReferenceGuarded, None, || {
                EventDetail::FlowGuard { flows: sent }
            });
        }
        changed
    }

    /// The end-stop guard: limits each flow reference towards a stroke end so that the
    /// cylinder, commanded `u` over this interval and zero flow after it, comes to rest at least
    /// `end_stop_margin_m` plus four standard deviations of the length noise short of the end.
    /// With the first-order valve of eq 3.26 from its current flow q0 (the model's, fed with the
    /// references sent), the flow after the interval is q1 = q0 + (1 - e^(-h / tau_v)) (u - q0);
    /// the cylinder moves (q0 + q1) h / 2 / A over the interval and q1 tau_v / A while the valve
    /// closes. Where the pressures are measured, that travel is taken [`Self::meter_out_gain`]
    /// times longer: the valve's feed-forward (eq 3.9) sizes the spool for the meter-in drop,
    /// and a starved supply lets the meter-out side pass many times the reference. The limit
    /// never reverses the command (at worst it becomes zero) and needs a finite length (the
    /// screened sample or its prediction). Returns whether a reference was changed.
    fn guard_end_stops(&mut self, flows: &mut [f64; N]) -> bool {
        // The length used is a noisy sample: the margin covers four of its standard deviations.
        let margin = self.config.end_stop_margin_m + 4.0 * self.limits.sensors.length_std_m;
        let h = self.h;
        let mut changed = false;
        for (i, u) in flows.iter_mut().enumerate() {
            let l = self.guard_lengths[i];
            if !l.is_finite() || *u == 0.0 {
                continue;
            }
            let m = &self.limits.models[i];
            let tau = m.valve_time_constant;
            let a = self.valve_decay[i];
            let q0 = self.valve_flow[i];
            let lever = 0.5 * h + tau;
            let extending = *u > 0.0;
            let (room, area, capacity) = if extending {
                (
                    self.limits.cylinder_max[i] - margin - l,
                    m.cap_area,
                    self.limits.flow_upper[i],
                )
            } else {
                (
                    l - self.limits.cylinder_min[i] - margin,
                    m.cap_area * m.area_ratio,
                    -self.limits.flow_lower[i],
                )
            };
            // The valve passes up to `gain` times its reference towards the end (and its
            // current flow, where that is towards the end too); starved, nothing goes that way.
            let gain = self.meter_out_gain(i, extending, room * area, capacity, h + tau);
            if gain.is_infinite() {
                *u = 0.0;
                changed = true;
                continue;
            }
            let towards = if extending { q0 > 0.0 } else { q0 < 0.0 };
            let q0 = if towards { gain * q0 } else { q0 };
            if extending {
                let q1_max = (room * area - 0.5 * h * q0) / lever;
                let u_max = ((q1_max - (1.0 - a) * q0) / a / gain).max(0.0);
                if *u > u_max {
                    *u = u_max;
                    changed = true;
                }
            } else {
                let q1_min = -(room * area + 0.5 * h * q0) / lever;
                let u_min = ((q1_min - (1.0 - a) * q0) / a / gain).min(0.0);
                if *u < u_min {
                    *u = u_min;
                    changed = true;
                }
            }
        }
        changed
    }

    /// How many times faster than its valve model cylinder `i` may move towards a stroke end
    /// (`extending` or not) under the measured pressures: the valve's feed-forward (eq 3.9)
    /// opens the spool for the reference over the square root of the meter-in drop (P_s - P_C1
    /// extending, P_s - P_C2 retracting), but when a load or the compressed oil of the meter-in
    /// chamber drives the piston, the meter-out orifice sets the speed, sqrt(P_out / drop) times
    /// the reference (tank at gauge zero). A starved supply (drop at or below zero) makes the
    /// feed-forward open the spool fully for any reference of that sign. Both pressures are
    /// taken four noise deviations on the unsafe side, the supply extrapolated over the
    /// interval where it falls, less the pump-margin alarm's fraction of dP_LS (a supply that
    /// does not hold that margin over the inlet can fall below it within the interval). Returns
    /// 1 when `end_stop_meter_out` is off or without the pressure sensors,
    /// and 1 where even the wide-open valve (`capacity` \[m^3/s\], its flow limit at dP_LS,
    /// scaled to the meter-out drop) could not use up `room_volume` \[m^3\] over `window`
    /// \[s\] (h + tau_v): far from the ends the references are not touched; infinity when
    /// starved near an end (the reference towards it becomes zero).
    fn meter_out_gain(
        &self,
        i: usize,
        extending: bool,
        room_volume: f64,
        capacity: f64,
        window: f64,
    ) -> f64 {
        if !self.config.end_stop_meter_out {
            return 1.0;
        }
        let p = &self.guard_pressures;
        let (Some(supply), Some(cap), Some(rod)) = (p.supply, p.cap[i], p.rod[i]) else {
            return 1.0;
        };
        if !(supply.is_finite() && cap.is_finite() && rod.is_finite()) {
            return 1.0;
        }
        let noise = 4.0 * self.limits.sensors.pressure_std_pa;
        // A supply that does not hold the pump's margin over the inlet (the pump-margin
        // alarm's fraction of dP_LS) can fall below it within the interval: starved.
        let starving = self.config.pump_margin_fraction * self.limits.margin_pressure;
        let (inlet, outlet) = if extending { (cap, rod) } else { (rod, cap) };
        let drop = supply - inlet - noise - starving;
        let outlet = (outlet + noise).max(0.0);
        let dp = self.limits.margin_pressure;
        let wide_open = capacity * (outlet.max(dp) / dp).sqrt();
        if room_volume >= wide_open * window {
            return 1.0;
        }
        if drop <= 0.0 {
            return f64::INFINITY;
        }
        (outlet / drop).sqrt().max(1.0)
    }

    /// Closes the interval: records the controller's outcome, advances the valve model with
    /// the applied flow references `applied` \[m^3/s\] (eq 3.26's first-order valve), checks the
    /// pump's margin from the measured pressures, and sets the interval's
    /// [`Supervisor::status`].
    pub fn finish_step(&mut self, outcome: &StepOutcome<'_>, applied: &[f64; N]) {
        let t = outcome.time;
        if !outcome.ik_solved {
            self.hold(t, EventKind::IkFailed, None, || EventDetail::IkFailed);
        }
        if !outcome.mpc_solved {
            self.hold(t, EventKind::MpcFailed, None, || EventDetail::MpcFailed);
        }
        // A controller that keeps failing is treated like a sensor that keeps failing: after
        // `max_prediction_s` of fallbacks the arm stops and restarts as after any stop.
        if outcome.ik_solved && outcome.mpc_solved {
            self.failure_run = 0;
        } else {
            self.failure_run += 1;
            let failing = self.failure_run as f64 * self.h;
            if self.config.enabled && failing > self.config.max_prediction_s + 1e-9 {
                let stage = if outcome.mpc_solved {
                    Stage::Ik
                } else {
                    Stage::Mpc
                };
                self.enter_stop(
                    t,
                    StopReason::ControllerFailing {
                        stage,
                        failing_s: failing,
                    },
                );
            }
        }
        if let Some(report) = outcome.report {
            for (j, b) in report.task.iter().enumerate() {
                if matches!(
                    b,
                    Binding::Upper(LimitKind::Position) | Binding::Lower(LimitKind::Position)
                ) {
                    let binding = *b;
                    self.hold(t, EventKind::CartesianLimit, None, || {
                        EventDetail::CartesianLimit { axis: j, binding }
                    });
                }
            }
            for (i, b) in report.cylinders.iter().enumerate() {
                if matches!(
                    b,
                    Binding::Upper(LimitKind::Position) | Binding::Lower(LimitKind::Position)
                ) {
                    let binding = *b;
                    self.hold(t, EventKind::StrokeLimit, Some(i), || {
                        EventDetail::StrokeLimit { binding }
                    });
                }
            }
        }
        // The valve replica of the motion residual over the interval.
        self.advance_replica(applied);
        // The first-order valve of eq 3.26 over the interval, and the displacement it commands.
        let slot = self.steps_since_reset % self.window;
        for i in 0..N {
            let u = applied[i];
            let before = self.valve_flow[i];
            let after = before + self.valve_decay[i] * (u - before);
            let mean = 0.5 * (before + after);
            let displacement = mean * self.h / self.area(i, mean);
            self.displacement_history[slot][i] = displacement;
            self.displacement_change[i] = displacement - self.last_displacement[i];
            self.last_displacement[i] = displacement;
            self.valve_flow[i] = after;
        }
        self.steps_since_reset += 1;

        // The pump's load-sensing margin, from the pressure sensors (where fitted).
        self.supply_margin = match (outcome.supply_pressure, outcome.load_sense_pressure) {
            (Some(supply), Some(load_sense)) => supply - load_sense,
            _ => f64::NAN,
        };
        let demand: f64 = applied.iter().map(|u| u.abs()).sum();
        if self.config.enabled
            && self.mode == Mode::Normal
            && demand > 0.1 * self.limits.pump_flow_limit
            && self.supply_margin < self.config.pump_margin_fraction * self.limits.margin_pressure
        {
            self.low_margin_time += self.h;
        } else {
            self.low_margin_time = 0.0;
        }
        if self.low_margin_time >= self.config.pump_alarm_s - 1e-9 {
            let margin = self.supply_margin;
            let nominal = self.limits.margin_pressure;
            let lasting = self.low_margin_time;
            self.hold(t, EventKind::PumpSaturated, None, || {
                EventDetail::PumpMargin {
                    margin_pa: margin,
                    nominal_pa: nominal,
                    lasting_s: lasting,
                    demand_m3_s: demand,
                }
            });
        }

        let stopped = self.mode == Mode::SafeStop;
        let reference = if stopped {
            self.held_reference
        } else {
            outcome.ik_reference
        };
        if !stopped {
            self.last_reference = outcome.ik_reference;
        }
        if stopped {
            self.hold(t, EventKind::SafeStop, None, || EventDetail::None);
        }
        let mut held = EventSet::EMPTY;
        for (k, row) in self.held_now.iter().enumerate() {
            if row.iter().any(|b| *b) {
                held.insert(EventKind::ALL[k]);
            }
        }
        self.status = SupervisorStatus {
            mode: self.mode,
            rejected: self.rejected,
            controller_reference: [reference[0], reference[1], reference[2]],
            fallback: stopped || !outcome.ik_solved || !outcome.mpc_solved,
            flow_ratio: self.flow_ratio,
            innovation_rms: std::array::from_fn(|i| self.innovation_ms[i].sqrt()),
            supply_margin_pa: self.supply_margin,
            residual_short_m: self.residual_short,
            residual_long_m: self.residual_long,
            commanded_long_m: self.commanded_long,
            force_residual_n: self.force_residual,
            held,
        };
        self.active = self.held_now;
    }
}

#[cfg(test)]
mod tests;
