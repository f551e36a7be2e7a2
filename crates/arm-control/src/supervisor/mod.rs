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
mod guards;
mod operator;
mod plausibility;
mod residual;
mod screen;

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
    /// Each valve's spool position against where its replica drives it, as a fraction of its
    /// largest opening (NaN where not judged: no spool feedback, no replica).
    pub spool_mismatch: [f64; N],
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
    /// The spool feedback's last mismatch per valve, a fraction of x_v,max (NaN: not judged).
    spool_mismatch: [f64; N],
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
            spool_mismatch: [f64::NAN; N],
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
                spool_mismatch: [f64::NAN; N],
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

    fn gate(&self, i: usize, predicted_intervals: usize) -> f64 {
        self.config.speed_margin * self.max_speed[i] * self.h * (1 + predicted_intervals) as f64
            + self.config.noise_gate_sigmas * 6f64.sqrt() * self.limits.sensors.length_std_m
            + self.config.min_gate_m
    }

    fn area(&self, i: usize, flow: f64) -> f64 {
        self.limits.models[i].scheduled_area(flow)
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
            spool_mismatch: self.spool_mismatch,
            held,
        };
        self.active = self.held_now;
    }
}

#[cfg(test)]
mod tests;
