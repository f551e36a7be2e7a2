//! The figures of merit of a run ([`Summary`], the shape of `summary.json`), computed from its
//! records.

use nalgebra::Vector4;
use serde::Serialize;

use super::record::Record;
use crate::scenario::Setup;

/// Percentiles of a timing series \[us\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timing {
    /// Median \[us\].
    pub p50: f64,
    /// 99th percentile \[us\].
    pub p99: f64,
    /// Largest \[us\].
    pub max: f64,
}

impl Timing {
    fn of(values: &mut [f64]) -> Self {
        if values.is_empty() {
            return Self {
                p50: 0.0,
                p99: 0.0,
                max: 0.0,
            };
        }
        values.sort_by(f64::total_cmp);
        let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
        Self {
            p50: at(0.5),
            p99: at(0.99),
            max: values[values.len() - 1],
        }
    }
}

/// Timing of the three parts of a step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingBreakdown {
    /// The IK step.
    pub ik: Timing,
    /// The MPC step.
    pub mpc: Timing,
    /// The plant integration over one interval.
    pub plant: Timing,
}

/// An x/z pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Xz {
    /// Along x.
    pub x: f64,
    /// Along z.
    pub z: f64,
}

/// The figures of merit of one run (the shape of `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The scenario's name.
    pub case: String,
    /// Whether the run reached the end of the operator's script.
    pub completed: bool,
    /// Why it stopped early (`None` when completed).
    pub stop_reason: Option<String>,
    /// Whether the run stopped because the plant's integration failed: a failure of the
    /// simulation, not a result of the controller (the command line exits non-zero).
    pub integration_failed: bool,
    /// Simulated time \[s\].
    pub sim_time_s: f64,
    /// Control interval h \[s\].
    pub control_interval_s: f64,
    /// Largest |reference - pose| over the run, along the axes of [`Summary::error_frame`] \[m\].
    pub max_abs_position_error_m: Xz,
    /// RMS of reference - pose, along the axes of [`Summary::error_frame`] \[m\].
    pub rms_position_error_m: Xz,
    /// Largest length of the x/z error |reference - pose| (the same in every frame) \[m\].
    pub max_position_error_xz_m: f64,
    /// RMS of the x/z error's length over the run \[m\].
    pub rms_position_error_xz_m: f64,
    /// Largest |pitch reference - pitch| \[rad\].
    pub max_abs_pitch_error_rad: f64,
    /// Largest |commanded - true task velocity|, along the axes of [`Summary::error_frame`]
    /// \[m/s\].
    pub max_abs_velocity_error_m_s: Xz,
    /// Largest sum of |flow reference| sent to the valves \[m^3/s\].
    pub max_sum_abs_flow_m3_s: f64,
    /// The pump limit the MPC enforces \[m^3/s\].
    pub pump_flow_limit_m3_s: f64,
    /// Largest excursion of a true cylinder length beyond \[L_min, L_max\] \[m\].
    pub max_cylinder_limit_violation_m: f64,
    /// Largest |L_i - L_desired,i| per cylinder \[m\].
    pub max_length_deviation_m: [f64; 4],
    /// Sum over steps and valves of |u_k - u_(k-1)| \[m^3/s\].
    pub flow_reference_total_variation_m3_s: f64,
    /// MPC steps that failed (their fallback went to the valves).
    pub solver_failures: usize,
    /// IK steps that failed (their safe reference went to the MPC).
    pub ik_failures: usize,
    /// Steps in which a cartesian limit of the IK had to give.
    pub ik_relaxations: usize,
    /// Control steps simulated.
    pub steps: usize,
    /// Wall time of each part of a step.
    pub timing_us: TimingBreakdown,
    /// Simulated time over wall time of the loop.
    pub real_time_factor: f64,
    /// The extremes of the plant's pressures and the time spent at its physical limits.
    pub pressures: PressureSummary,
    // Contour error (look-ahead and predefined paths).
    /// Largest contour error, the distance in x/z from the tool to the path the operator
    /// commanded (the geometry of the unshaped reference; [`super::contour`]) \[m\].
    pub max_contour_error_m: f64,
    /// RMS of the contour error over the run \[m\].
    pub rms_contour_error_m: f64,
    /// The delay the controller's command shaping adds to the operator's command (its group
    /// delay; zero without shaping and on a predefined path) \[s\]: what the contour error costs in
    /// responsiveness.
    pub added_delay_s: f64,
    /// What the supervisor did: safe stops, event counts, the path travelled (flattened into
    /// `summary.json`; see [`Safety`]).
    #[serde(flatten)]
    pub safety: Safety,
    /// The hydraulic energy of the run (thesis 6.2: energy as a cost): what the pump
    /// delivered, the losses over the load-sensing margin and to leakage, per metre of tool
    /// path.
    pub energy: EnergySummary,
    /// The machine's balance over the run (arm-kinematics' `Robot::balance` at the true
    /// lengths, chassis and tool of the robot file, no payload).
    pub tipping: TippingSummary,
    // Control modes (thesis section 3.5).
    /// The control mode the run was driven in (the scenario's `ik.mode`).
    pub control_mode: ik_qp::ControlMode,
    /// The frame the position and velocity errors above are expressed in, the one the operator
    /// commands in: `"base"` (all-DOF and pitch-free modes) or `"tool"` (tool-frame mode: x and
    /// z along the axes of the tool at the path's pitch). The x/z error's length, the stop rule
    /// and the contour error are the same in both.
    pub error_frame: &'static str,
    /// Smallest and largest true tool pitch over the run \[rad\].
    pub pitch_range_rad: [f64; 2],
    /// Smallest distance of each true cylinder length from its nearer end stop over the run
    /// \[m\] (negative: past it).
    pub min_stroke_margin_m: [f64; 4],
    /// The work-site figures: the tool-mass estimate and the tipping margin with the true
    /// payload (flattened into `summary.json`; see [`super::WorksiteSummary`]).
    #[serde(flatten)]
    pub worksite: super::WorksiteSummary,
}

/// The error `base` (x, z in the base frame) in the frame the operator commands in `mode`, at
/// the path's pitch `pitch` \[rad\]: itself in all-DOF and pitch-free modes, its components along
/// the tool's axes `x_tool = (cos p, -sin p)` and `z_tool = (sin p, cos p)` in tool-frame mode.
pub fn in_commanded_frame(mode: ik_qp::ControlMode, base: [f64; 2], pitch: f64) -> [f64; 2] {
    match mode {
        ik_qp::ControlMode::ToolFrame => {
            let (sin, cos) = pitch.sin_cos();
            [cos * base[0] - sin * base[1], sin * base[0] + cos * base[1]]
        }
        ik_qp::ControlMode::AllTaskDof | ik_qp::ControlMode::LinearPitchFree => base,
    }
}

/// The position error (x, z, pitch) of `r` in the frame the operator commands in `mode`, and
/// its velocity error (x, z): the commanded task velocity (the mode's command turned into the
/// base frame at the path's pitch) less the true one, in the same frame. In all-DOF mode
/// exactly `reference - pose` and `command - task_velocity`.
pub fn commanded_frame_errors(mode: ik_qp::ControlMode, r: &Record) -> ([f64; 3], [f64; 2]) {
    let pitch = r.reference[2];
    let position = in_commanded_frame(
        mode,
        [r.reference[0] - r.pose[0], r.reference[1] - r.pose[1]],
        pitch,
    );
    let command = match mode {
        ik_qp::ControlMode::AllTaskDof => r.command,
        _ => mode
            .command_to_base(&nalgebra::Vector3::from(r.command), pitch)
            .into(),
    };
    let velocity = in_commanded_frame(
        mode,
        [
            command[0] - r.task_velocity[0],
            command[1] - r.task_velocity[1],
        ],
        pitch,
    );
    (
        [position[0], position[1], r.reference[2] - r.pose[2]],
        velocity,
    )
}

/// The tipping margin over a run (part of [`Summary`]): the distance of the ground projection
/// of the whole machine's centre of mass from the nearest edge of its support polygon,
/// positive inside, sampled at every control interval \[m\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct TippingSummary {
    /// Smallest margin \[m\] (`None` when a configuration left the linkage domain).
    pub min_margin_m: Option<f64>,
    /// Mean margin \[m\] (`None` as above).
    pub mean_margin_m: Option<f64>,
}

impl TippingSummary {
    /// The margins of `records` on `robot` (`None` without records, or where the kinematics
    /// fails).
    pub fn of(robot: &arm_kinematics::Robot, records: &[Record]) -> Self {
        let mut min = f64::INFINITY;
        let mut sum = 0.0;
        for r in records {
            match robot.balance(&Vector4::from(r.lengths), 0.0) {
                Ok(b) => {
                    min = min.min(b.margin);
                    sum += b.margin;
                }
                Err(_) => return Self::default(),
            }
        }
        if records.is_empty() {
            return Self::default();
        }
        Self {
            min_margin_m: Some(min),
            mean_margin_m: Some(sum / records.len() as f64),
        }
    }
}

/// The hydraulic energy of a run (part of [`Summary`]), integrated by the plant over its own
/// steps (hydro-model's `EnergyMeter`) and summed over the control intervals (SI: J, m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct EnergySummary {
    /// Delivered by the pump, `int P_s Q_p dt` \[J\].
    pub pump_energy_j: f64,
    /// Lost over the load-sensing margin, `int (P_s - P_LS) Q_sys dt` \[J\].
    pub margin_loss_j: f64,
    /// Lost to leakage (the pump's `c_s P_s^2` and the pistons' `c_l dP^2`) \[J\].
    pub leakage_loss_j: f64,
    /// Done by the oil on the pistons, `int sum (P_C1 A_C1 - P_C2 A_C2) v dt` \[J\] (net:
    /// lowering a load gives some back).
    pub piston_work_j: f64,
    /// Length of the tool's true path in the x/z plane (sampled at the control interval) \[m\].
    pub tool_path_m: f64,
    /// `pump_energy_j / tool_path_m` \[J/m\]; `None` when the tool moved less than 1 mm.
    pub pump_energy_per_metre_j_m: Option<f64>,
}

impl EnergySummary {
    /// The energy figures of `records`.
    pub fn of(records: &[Record]) -> Self {
        let mut s = Self::default();
        for r in records {
            s.pump_energy_j += r.pump_energy_j;
            s.margin_loss_j += r.margin_loss_j;
            s.leakage_loss_j += r.leakage_loss_j;
            s.piston_work_j += r.piston_work_j;
        }
        s.tool_path_m = records
            .windows(2)
            .map(|w| (w[1].pose[0] - w[0].pose[0]).hypot(w[1].pose[1] - w[0].pose[1]))
            .sum();
        s.pump_energy_per_metre_j_m =
            (s.tool_path_m >= 1e-3).then(|| s.pump_energy_j / s.tool_path_m);
        s
    }
}

/// One safe stop of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SafeStopRecord {
    /// When the arm stopped \[s\].
    pub time_s: f64,
    /// Why (the supervisor's [`arm_control::supervisor::StopReason`], for people).
    pub reason: String,
    /// When it restarted \[s\] (`None`: it stood until the end of the run).
    pub resumed_s: Option<f64>,
}

/// What the supervisor did in a run (part of [`Summary`], flattened into `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Safety {
    /// Whether the loop reached the end of the operator's script (without an early stop),
    /// whatever the supervisor did: the meaning `completed` had before safe stops were counted.
    pub script_ended: bool,
    /// Number of safe stops.
    pub safe_stops: usize,
    /// Each safe stop: time, reason, restart.
    pub safe_stop_events: Vec<SafeStopRecord>,
    /// Whether the arm stood in a safe stop at the end of the run.
    pub stopped_at_end: bool,
    /// Onsets of each supervisor event kind that occurred (by kind name).
    pub supervisor_events: std::collections::BTreeMap<String, usize>,
    /// Length of the path the controller accepted from the operator (the integral of the
    /// accepted x/z command; zero while stopped) over the length of the operator's scripted
    /// path, both in the x/z plane (1 when the script has no motion).
    pub path_fraction: f64,
    /// Length of the operator's scripted path in the x/z plane \[m\].
    pub script_path_m: f64,
    /// How much shorter the accepted path is than the scripted one \[m\] (x/z; zero when the
    /// controller accepted all of it).
    pub path_shortfall_m: f64,
    /// The largest distance of the tool from the path the operator intended \[m\] (x/z): the
    /// distance to the integral of the scripted command itself (not of what the controller
    /// accepted), restarted where the arm stands after a safe stop, its whole past counted. A
    /// held, stopped or lagging arm stands on that path, so a stop counts only where the tool
    /// leaves the path: a coast along the commanded line is on it, a lurch, a sag or a drift
    /// off it is not.
    pub path_deviation_m: f64,
    /// Whether the script's path was travelled: the tool stayed within
    /// `stop.path_tolerance_m` of the intended path, and the path the controller accepted
    /// fell short of the scripted one by no more than that. `completed` requires it.
    pub path_travelled: bool,
    /// The largest motion of the tool while the operator's sticks were neutral \[m\] (x/z): in
    /// each stretch of the script with a zero command, the tool's largest distance from the
    /// segment between where it stood when the sticks were released and where the commanded
    /// path then stood (settling onto the commanded point is not motion; a lurch, an overshoot
    /// or a drift is). The run's start counts as such a stretch.
    pub neutral_motion_m: f64,
    /// The deepest a cylinder's true length went past one of its stroke ends \[m\] (zero: no
    /// end-stop entry). A cylinder that starts resting on a stop is not counted there until it
    /// has once left it by 0.5 mm.
    pub end_stop_entry_m: f64,
}

/// The largest motion of the tool while the scripted command `script` (one per record) was
/// zero, against the operator's `intended` path (x/z, one point per record; see
/// [`Safety::neutral_motion_m`]).
pub fn neutral_motion(records: &[Record], script: &[[f64; 3]], intended: &[[f64; 2]]) -> f64 {
    let mut worst = 0.0f64;
    let mut anchor: Option<([f64; 2], [f64; 2])> = None;
    for ((r, command), target) in records.iter().zip(script).zip(intended) {
        if command.iter().any(|v| *v != 0.0) {
            anchor = None;
            continue;
        }
        let tool = [r.pose[0], r.pose[1]];
        let (from, to) = *anchor.get_or_insert((tool, *target));
        worst = worst.max(super::contour::point_segment_distance(tool, from, to));
    }
    worst
}

/// The deepest end-stop entry of `records` for strokes `[l_min, l_max]` \[m\] (see
/// [`Safety::end_stop_entry_m`]).
pub fn end_stop_entry(records: &[Record], l_min: &Vector4<f64>, l_max: &Vector4<f64>) -> f64 {
    const LEFT: f64 = 5e-4;
    let Some(first) = records.first() else {
        return 0.0;
    };
    let mut parked: [bool; 4] = std::array::from_fn(|i| {
        first.lengths[i] - l_min[i] < LEFT || l_max[i] - first.lengths[i] < LEFT
    });
    let mut worst = 0.0f64;
    for r in records {
        for i in 0..4 {
            let l = r.lengths[i];
            if parked[i] {
                if l - l_min[i] >= LEFT && l_max[i] - l >= LEFT {
                    parked[i] = false;
                }
                continue;
            }
            worst = worst.max(l_min[i] - l).max(l - l_max[i]);
        }
    }
    worst
}

/// The largest distance of the tool (`records`' poses) from the operator's `intended` path
/// (x/z, one point per record; see [`Safety::path_deviation_m`]): at each step, the distance
/// to the nearest segment of the path from its start to [`super::contour::CONTOUR_WINDOW_S`]
/// ahead. The whole past path counts, so a tool that lags behind along the path (a held arm,
/// a slow pump) or stands where it stopped is on the path; a tool off the line the operator
/// drew is not.
pub fn path_deviation(records: &[Record], intended: &[[f64; 2]], h: f64) -> f64 {
    let n = records.len().min(intended.len());
    let ahead = (super::contour::CONTOUR_WINDOW_S / h).ceil() as usize;
    let mut worst = 0.0f64;
    for (k, r) in records.iter().enumerate().take(n) {
        let tool = [r.pose[0], r.pose[1]];
        let last = (k + ahead).min(n.saturating_sub(2));
        let d = if n == 1 {
            super::contour::point_segment_distance(tool, intended[0], intended[0])
        } else {
            (0..=last)
                .map(|i| {
                    super::contour::point_segment_distance(
                        tool,
                        intended[i],
                        intended[(i + 1).min(n - 1)],
                    )
                })
                .fold(f64::INFINITY, f64::min)
        };
        worst = worst.max(d);
    }
    worst
}

/// Fills in [`Summary::safety`] from the supervisor's log, the operator's scripted commands
/// `script` (one per record), the path they intend `intended` (x/z, one point per record) and
/// its length `script_path_m` \[m\], and makes `completed` mean that the script was carried
/// out: the loop reached its end, the arm was not left standing in a safe stop, and the path
/// was travelled within the scenario's `stop.path_tolerance_m`.
pub(super) fn add_safety(
    setup: &Setup,
    summary: &mut Summary,
    records: &[Record],
    supervision: &super::SupervisionLog,
    script: &[[f64; 3]],
    intended: &[[f64; 2]],
    script_path_m: f64,
) {
    use arm_control::supervisor::{EventDetail, EventKind};
    let h = summary.control_interval_s;
    let mut stops: Vec<SafeStopRecord> = Vec::new();
    let mut events = std::collections::BTreeMap::new();
    for e in &supervision.events {
        *events.entry(format!("{:?}", e.kind)).or_insert(0usize) += 1;
        match (e.kind, &e.detail) {
            (EventKind::SafeStop, EventDetail::Stop(reason)) => stops.push(SafeStopRecord {
                time_s: e.time_s,
                reason: reason.to_string(),
                resumed_s: None,
            }),
            (EventKind::Resumed, _) => {
                if let Some(last) = stops.last_mut().filter(|s| s.resumed_s.is_none()) {
                    last.resumed_s = Some(e.time_s);
                }
            }
            _ => {}
        }
    }
    let accepted: f64 = records
        .iter()
        .map(|r| r.command[0].hypot(r.command[1]) * h)
        .sum();
    let stopped_at_end = stops.last().is_some_and(|s| s.resumed_s.is_none());
    let script_ended = summary.completed;
    if script_ended && stopped_at_end {
        let last = &stops[stops.len() - 1];
        summary.stop_reason = Some(format!(
            "safe stop at t = {:.3} s, not resumed: {}",
            last.time_s, last.reason
        ));
    }
    let tolerance = setup.scenario.stop.path_tolerance_m;
    let path_shortfall_m = (script_path_m - accepted).max(0.0);
    let path_deviation_m = path_deviation(records, intended, h);
    let path_travelled = path_shortfall_m <= tolerance + 1e-9 && path_deviation_m <= tolerance;
    if script_ended && !stopped_at_end && !path_travelled {
        summary.stop_reason = Some(format!(
            "the script's path was not travelled within {} mm (the tool {:.1} mm from it, {:.1} mm of it not accepted)",
            tolerance * 1e3,
            path_deviation_m * 1e3,
            path_shortfall_m * 1e3
        ));
    }
    summary.completed = script_ended && !stopped_at_end && path_travelled;
    let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    summary.safety = Safety {
        script_ended,
        safe_stops: stops.len(),
        safe_stop_events: stops,
        stopped_at_end,
        supervisor_events: events,
        path_fraction: if script_path_m > 0.0 {
            (accepted / script_path_m).min(1.0)
        } else {
            1.0
        },
        script_path_m,
        path_shortfall_m,
        path_deviation_m,
        path_travelled,
        neutral_motion_m: neutral_motion(records, script, intended),
        end_stop_entry_m: end_stop_entry(records, &l_min, &l_max),
    };
}

/// The extremes of the true pressures of a run and the time spent at the port relief setting
/// or the cavitation floor, sampled at the start of every control interval (SI units: Pa, s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PressureSummary {
    /// Lowest chamber pressure (cap or rod side, any cylinder) \[Pa\].
    pub min_chamber_pa: f64,
    /// Highest chamber pressure \[Pa\].
    pub max_chamber_pa: f64,
    /// Lowest supply pressure P_s \[Pa\].
    pub min_supply_pa: f64,
    /// Highest supply pressure P_s \[Pa\].
    pub max_supply_pa: f64,
    /// Time in which a port relief valve passed flow (intervals that start relieving, times h)
    /// \[s\].
    pub time_at_relief_s: f64,
    /// Time in which a chamber sat at the cavitation floor (intervals that start there, times
    /// h) \[s\].
    pub time_at_cavitation_floor_s: f64,
}

impl PressureSummary {
    /// The pressure figures of `records` (control interval `h` \[s\]); all zero without
    /// records.
    pub fn of(records: &[Record], h: f64) -> Self {
        if records.is_empty() {
            return Self {
                min_chamber_pa: 0.0,
                max_chamber_pa: 0.0,
                min_supply_pa: 0.0,
                max_supply_pa: 0.0,
                time_at_relief_s: 0.0,
                time_at_cavitation_floor_s: 0.0,
            };
        }
        let mut s = Self {
            min_chamber_pa: f64::INFINITY,
            max_chamber_pa: f64::NEG_INFINITY,
            min_supply_pa: f64::INFINITY,
            max_supply_pa: f64::NEG_INFINITY,
            time_at_relief_s: 0.0,
            time_at_cavitation_floor_s: 0.0,
        };
        let (mut relieving, mut cavitating) = (0usize, 0usize);
        for r in records {
            for p in r.cap_pressures.iter().chain(&r.rod_pressures) {
                s.min_chamber_pa = s.min_chamber_pa.min(*p);
                s.max_chamber_pa = s.max_chamber_pa.max(*p);
            }
            s.min_supply_pa = s.min_supply_pa.min(r.supply_pressure);
            s.max_supply_pa = s.max_supply_pa.max(r.supply_pressure);
            relieving += usize::from(r.relieving);
            cavitating += usize::from(r.cavitating);
        }
        s.time_at_relief_s = relieving as f64 * h;
        s.time_at_cavitation_floor_s = cavitating as f64 * h;
        s
    }
}

/// The delay the scenario's command shaping adds to the operator's command \[s\] (none on a
/// predefined path, which the controller follows unshaped).
fn added_delay_s(setup: &Setup) -> f64 {
    let scenario = &setup.scenario;
    if scenario.operator.path().is_some() {
        0.0
    } else {
        scenario.shaping.added_delay_s(scenario.control_interval_s)
    }
}

pub(super) fn summarise(
    setup: &Setup,
    records: &[Record],
    desired: &Vector4<f64>,
    wall: f64,
    stop_reason: Option<String>,
    planned_steps: usize,
) -> Summary {
    let scenario = &setup.scenario;
    let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    let h = scenario.control_interval_s;
    let mut max_err = [0.0f64; 3];
    let mut sum_sq = [0.0f64; 2];
    let (mut max_xz, mut sum_sq_xz) = (0.0f64, 0.0f64);
    let mut max_vel = [0.0f64; 2];
    let mut max_flow = 0.0f64;
    let mut violation = 0.0f64;
    let mut deviation = [0.0f64; 4];
    let mut total_variation = 0.0;
    let mut previous = [0.0f64; 4];
    let (mut mpc_failures, mut ik_failures, mut relaxations) = (0, 0, 0);
    let mode = scenario.ik.mode;
    let mut pitch_range = [f64::INFINITY, f64::NEG_INFINITY];
    let mut stroke_margin = [f64::INFINITY; 4];
    for r in records {
        let (error, velocity_error) = commanded_frame_errors(mode, r);
        let xz_error = (r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]);
        max_xz = max_xz.max(xz_error);
        sum_sq_xz += xz_error * xz_error;
        for j in 0..3 {
            max_err[j] = max_err[j].max(error[j].abs());
        }
        for j in 0..2 {
            sum_sq[j] += error[j].powi(2);
            max_vel[j] = max_vel[j].max(velocity_error[j].abs());
        }
        pitch_range = [pitch_range[0].min(r.pose[2]), pitch_range[1].max(r.pose[2])];
        for i in 0..4 {
            stroke_margin[i] = stroke_margin[i]
                .min(r.lengths[i] - l_min[i])
                .min(l_max[i] - r.lengths[i]);
        }
        max_flow = max_flow.max(r.flow_references.iter().map(|u| u.abs()).sum());
        for i in 0..4 {
            violation = violation
                .max(l_min[i] - r.lengths[i])
                .max(r.lengths[i] - l_max[i]);
            deviation[i] = deviation[i].max((r.lengths[i] - desired[i]).abs());
            total_variation += (r.flow_references[i] - previous[i]).abs();
            previous[i] = r.flow_references[i];
        }
        mpc_failures += usize::from(!r.mpc_solved);
        ik_failures += usize::from(!r.ik_solved);
        relaxations += usize::from(r.ik_relaxed);
    }
    let n = records.len().max(1) as f64;
    let mut ik_t: Vec<f64> = records.iter().map(|r| r.ik_us).collect();
    let mut mpc_t: Vec<f64> = records.iter().map(|r| r.mpc_us).collect();
    let mut plant_t: Vec<f64> = records.iter().map(|r| r.plant_us).collect();
    let sim_time = records.len() as f64 * h;
    let added_delay = added_delay_s(setup);
    let xz = |p: &[f64; 3]| [p[0], p[1]];
    let path: Vec<[f64; 2]> = records.iter().map(|r| xz(&r.reference)).collect();
    let tool: Vec<[f64; 2]> = records.iter().map(|r| xz(&r.pose)).collect();
    let window = |seconds: f64| (seconds / h).ceil() as usize;
    let (contour_max, contour_rms) = super::contour::max_and_rms(&super::contour::contour_errors(
        &path,
        &tool,
        window(super::contour::CONTOUR_WINDOW_S + added_delay),
        window(super::contour::CONTOUR_WINDOW_S),
    ));
    Summary {
        case: scenario.name.clone(),
        completed: stop_reason.is_none() && records.len() == planned_steps,
        stop_reason,
        integration_failed: false,
        sim_time_s: sim_time,
        control_interval_s: h,
        max_abs_position_error_m: Xz {
            x: max_err[0],
            z: max_err[1],
        },
        rms_position_error_m: Xz {
            x: (sum_sq[0] / n).sqrt(),
            z: (sum_sq[1] / n).sqrt(),
        },
        max_position_error_xz_m: max_xz,
        rms_position_error_xz_m: (sum_sq_xz / n).sqrt(),
        max_abs_pitch_error_rad: max_err[2],
        max_abs_velocity_error_m_s: Xz {
            x: max_vel[0],
            z: max_vel[1],
        },
        max_sum_abs_flow_m3_s: max_flow,
        pump_flow_limit_m3_s: scenario.mpc.pump_flow_limit,
        max_cylinder_limit_violation_m: violation.max(0.0),
        max_length_deviation_m: deviation,
        flow_reference_total_variation_m3_s: total_variation,
        solver_failures: mpc_failures,
        ik_failures,
        ik_relaxations: relaxations,
        steps: records.len(),
        timing_us: TimingBreakdown {
            ik: Timing::of(&mut ik_t),
            mpc: Timing::of(&mut mpc_t),
            plant: Timing::of(&mut plant_t),
        },
        real_time_factor: if wall > 0.0 {
            sim_time / wall
        } else {
            f64::INFINITY
        },
        pressures: PressureSummary::of(records, h),
        max_contour_error_m: contour_max,
        rms_contour_error_m: contour_rms,
        added_delay_s: added_delay,
        safety: Safety::default(),
        energy: EnergySummary::of(records),
        tipping: TippingSummary::of(&setup.robot, records),
        worksite: super::WorksiteSummary::of(&setup.robot, &scenario.worksite.walls, records, h),
        control_mode: mode,
        error_frame: match mode {
            ik_qp::ControlMode::ToolFrame => "tool",
            ik_qp::ControlMode::AllTaskDof | ik_qp::ControlMode::LinearPitchFree => "base",
        },
        pitch_range_rad: if records.is_empty() {
            [0.0; 2]
        } else {
            pitch_range
        },
        min_stroke_margin_m: if records.is_empty() {
            [0.0; 4]
        } else {
            stroke_margin
        },
    }
}
