//! The `#[repr(C)]` types of the C API (`include/arm_control.h`): status codes, the measurement,
//! the step report and what the controller knows of the machine. SI units throughout: m, m/s,
//! m^3/s, Pa, s.

/// The outcome of every call. `HAC_OK` is zero; any other code comes with a one-line message (in
/// the caller's error buffer for `hac_controller_new`, else from `hac_controller_last_error`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HacStatus {
    /// Done.
    HacOk = 0,
    /// A pointer argument was null (the message names it).
    HacNullPointer = 1,
    /// A size or length argument was wrong, or a text not UTF-8 (the message names it).
    HacInvalidArgument = 2,
    /// A settings, robot or hydraulics text was refused (the message names the field and value).
    HacInvalidConfig = 3,
    /// `hac_controller_step` before a successful `hac_controller_reset`.
    HacNotStarted = 4,
    /// The controller refused the start state (a non-finite length: the message names it).
    HacResetFailed = 5,
    /// A panic inside the library was caught at the boundary; the handle is unusable from then
    /// on (every later call but `hac_controller_free` returns this again).
    HacPanic = 6,
}

/// Bits of [`HacMeasurement::fitted`]: which pressure transducers the machine has. A sensor that
/// is not fitted is ignored; one that is fitted but delivers NaN is a lost sample, which the
/// supervisor bridges.
pub const HAC_FITTED_CAP_PRESSURES: u32 = 1;
/// The rod-side chamber pressures are fitted (see [`HAC_FITTED_CAP_PRESSURES`]).
pub const HAC_FITTED_ROD_PRESSURES: u32 = 2;
/// The supply pressure is fitted.
pub const HAC_FITTED_SUPPLY_PRESSURE: u32 = 4;
/// The load-sense pressure is fitted.
pub const HAC_FITTED_LOAD_SENSE_PRESSURE: u32 = 8;
/// Every pressure transducer is fitted.
pub const HAC_FITTED_ALL_PRESSURES: u32 = 15;

/// The number of cylinders.
pub const HAC_CYLINDERS: usize = 4;
/// The length of an operator command: x_dot \[m/s\], z_dot \[m/s\], pitch_dot \[rad/s\].
pub const HAC_COMMAND_LEN: usize = 3;

/// What the machine's sensors deliver in one control interval (`arm_control::Measurement`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HacMeasurement {
    /// Cylinder lengths \[m\]; NaN is a lost sample.
    pub lengths: [f64; 4],
    /// Cap-side chamber pressures \[Pa\] (read when `fitted` has `HAC_FITTED_CAP_PRESSURES`).
    pub cap_pressures: [f64; 4],
    /// Rod-side chamber pressures \[Pa\] (read when `fitted` has `HAC_FITTED_ROD_PRESSURES`).
    pub rod_pressures: [f64; 4],
    /// Pump supply pressure \[Pa\] (read when `fitted` has `HAC_FITTED_SUPPLY_PRESSURE`).
    pub supply_pressure: f64,
    /// Load-sense pressure \[Pa\] (read when `fitted` has `HAC_FITTED_LOAD_SENSE_PRESSURE`).
    pub load_sense_pressure: f64,
    /// `HAC_FITTED_*` bits: which pressures the machine measures.
    pub fitted: u32,
}

impl HacMeasurement {
    /// The controller's measurement: the pressures whose bit is set, the others `None`.
    pub fn to_measurement(&self) -> arm_control::Measurement {
        let has = |bit: u32| self.fitted & bit != 0;
        let cap = has(HAC_FITTED_CAP_PRESSURES);
        let rod = has(HAC_FITTED_ROD_PRESSURES);
        arm_control::Measurement {
            lengths: self.lengths,
            cap_pressures: std::array::from_fn(|i| cap.then_some(self.cap_pressures[i])),
            rod_pressures: std::array::from_fn(|i| rod.then_some(self.rod_pressures[i])),
            supply_pressure: has(HAC_FITTED_SUPPLY_PRESSURE).then_some(self.supply_pressure),
            load_sense_pressure: has(HAC_FITTED_LOAD_SENSE_PRESSURE)
                .then_some(self.load_sense_pressure),
            // The C measurement carries one length channel (docs/integration.md).
            redundant_lengths: None,
            spool_positions: None,
        }
    }
}

/// What the last step did (`arm_control::StepReport` and the supervisor's state).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HacReport {
    /// Time of the interval \[s\].
    pub time_s: f64,
    /// Estimated cylinder lengths \[m\].
    pub estimated_lengths: [f64; 4],
    /// Estimated cylinder velocities \[m/s\].
    pub estimated_velocities: [f64; 4],
    /// The operator's command as it arrived \[m/s, m/s, rad/s\] (may be NaN).
    pub operator_command: [f64; 3],
    /// The command the controller accepted \[m/s, m/s, rad/s\].
    pub accepted_command: [f64; 3],
    /// The cylinder-velocity reference \[m/s\] (zero during a safe stop).
    pub velocity_reference: [f64; 4],
    /// The valve command sent \[m^3/s\].
    pub flow_references: [f64; 4],
    /// Largest slack the MPC plan used (state units).
    pub mpc_slack: f64,
    /// Wall time of the IK step \[us\].
    pub ik_us: f64,
    /// Wall time of the MPC step and the flow guard \[us\].
    pub mpc_us: f64,
    /// The number of supervisor events of the step (`hac_controller_event` reads them).
    pub event_count: u32,
    /// 1 in the interval in which the arm restarted after a safe stop.
    pub resumed: u8,
    /// 1 if the IK solved (0: its safe reference was used).
    pub ik_solved: u8,
    /// 1 if the MPC solved (0: its fallback went to the valves).
    pub mpc_solved: u8,
    /// 1 while the supervisor holds every valve at zero flow (a safe stop).
    pub safe_stop: u8,
    /// 1 while the operator's emergency stop is latched.
    pub operator_stop_latched: u8,
    /// 1 if this step's valve command came from a fallback (solver failure or safe output).
    pub fallback: u8,
}

/// The first-order model of one cylinder (eq 3.26) as the controller takes it from the
/// hydraulics: enough for a stand-in plant (`examples/embed.c`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HacCylinderModel {
    /// Cap-side area A_C1 \[m^2\].
    pub cap_area: f64,
    /// Area ratio A_r = A_C2 / A_C1; the retracting area is `cap_area * area_ratio`.
    pub area_ratio: f64,
    /// Valve time constant tau_v \[s\].
    pub valve_time_constant: f64,
}

/// What the controller knows of the machine it was built for.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HacMachineInfo {
    /// The robot's home cylinder lengths \[m\].
    pub home_lengths: [f64; 4],
    /// Shortest cylinder lengths \[m\].
    pub min_lengths: [f64; 4],
    /// Longest cylinder lengths \[m\].
    pub max_lengths: [f64; 4],
    /// The first-order model of each cylinder.
    pub cylinders: [HacCylinderModel; 4],
    /// The control interval h the controller is built for \[s\].
    pub control_interval_s: f64,
    /// 0 for the CLIK-QP + MPC cascade, 1 for the unified task-space MPC.
    pub unified: u8,
}
