//! [`EmbeddedController`]: the safe Rust core behind the C functions (and the controller FMU):
//! the controller the settings select, built from three RON texts, with what it knows of the
//! machine and a fixed-size buffer for its last error, so that no step needs to allocate.

use std::fmt::Write as _;

use arm_control::arm_kinematics::Robot;
use arm_control::hydro_model::{FirstOrderModel, HydraulicParameters};
use arm_control::supervisor::{Event, Mode};
use arm_control::{
    Controller, ControllerConfig, ControllerKind, Measurement, OperatorCommand, SelectedController,
};
use serde::{Deserialize, Serialize};

use crate::types::{HacCylinderModel, HacMachineInfo, HacReport, HacStatus};

/// Largest RON text the constructor reads \[bytes\] (config-io's bound for a configuration file).
pub const MAX_TEXT_BYTES: usize = config_io::DEFAULT_MAX_BYTES as usize;

/// Capacity of the last-error buffer \[bytes\]; longer messages are cut at a character boundary.
pub const ERROR_CAPACITY: usize = 512;

/// The scenario's controller settings as one RON text: which controller runs (`controller`, as
/// a scenario's field of that name: `Cascade`, the default, or `Unified((...))`) and the settings
/// both share (`config`, `arm_control::ControllerConfig`: the control interval, IK, MPC,
/// supervisor, estimator, sensors, shaping, path). `cargo xtask fmu --scenario FILE` writes a
/// scenario's as `controller.ron`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSettings {
    /// The cascade or the unified MPC. Default: the cascade.
    #[serde(default)]
    pub controller: ControllerKind,
    /// The settings of either controller.
    pub config: ControllerConfig,
}

impl ControllerSettings {
    /// Parses and validates the RON text; the error names the field, its path and the value.
    ///
    /// # Errors
    /// A syntax error, an unknown or missing field, or a value outside its domain, as one line.
    pub fn from_ron_str(text: &str) -> Result<Self, String> {
        let settings: Self = config_io::from_ron_str(text, "settings")
            .map_err(|e| config_io::one_line(&e.to_string()))?;
        settings
            .config
            .validate()
            .map_err(|e| format!("settings: in config: {e}"))?;
        if let ControllerKind::Unified(unified) = &settings.controller {
            unified
                .validate()
                .map_err(|e| format!("settings: in controller: {e}"))?;
        }
        Ok(settings)
    }
}

/// A message of at most [`ERROR_CAPACITY`] bytes, kept without allocating.
#[derive(Debug, Clone)]
pub struct ErrorText {
    bytes: [u8; ERROR_CAPACITY],
    len: usize,
}

impl ErrorText {
    /// An empty message.
    pub const fn new() -> Self {
        Self {
            bytes: [0; ERROR_CAPACITY],
            len: 0,
        }
    }

    /// Replaces the message with `args`, cut at [`ERROR_CAPACITY`] bytes (a character boundary).
    pub fn set(&mut self, args: std::fmt::Arguments<'_>) {
        self.len = 0;
        // Writing into the fixed buffer cannot fail: `write_str` truncates instead.
        let _ = self.write_fmt(args);
    }

    /// The message.
    pub fn as_str(&self) -> &str {
        // Only whole characters are ever copied in (`write_str`), so this never fails.
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }
}

impl Default for ErrorText {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Write for ErrorText {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let room = ERROR_CAPACITY - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.bytes[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

/// The controller a machine embeds through the C API: built once from the RON texts, reset at
/// the measured state, then stepped once per control interval without allocating.
#[derive(Debug)]
pub struct EmbeddedController {
    controller: SelectedController,
    info: HacMachineInfo,
    started: bool,
    last_error: ErrorText,
}

impl EmbeddedController {
    /// Builds the controller from the settings, robot and hydraulics RON texts (not started).
    ///
    /// # Errors
    /// One line that names the text (`settings`, `robot`, `hydraulics`) and the field.
    pub fn new(settings: &str, robot: &str, hydraulics: &str) -> Result<Self, String> {
        let settings = ControllerSettings::from_ron_str(settings)?;
        let robot = Robot::from_ron_str(robot)
            .map_err(|e| format!("robot: {}", config_io::one_line(&e.to_string())))?;
        let hydraulics = HydraulicParameters::from_ron_str(hydraulics, "hydraulics")
            .map_err(|e| config_io::one_line(&e.to_string()))?;
        if hydraulics.actuators.len() != 4 {
            return Err(format!(
                "hydraulics: actuators: the arm has 4 cylinders, the text describes {}",
                hydraulics.actuators.len()
            ));
        }
        let h = settings.config.control_interval_s;
        let controller =
            SelectedController::new(settings.config, &settings.controller, &robot, &hydraulics)
                .map_err(|e| format!("settings: {}", config_io::one_line(&e.to_string())))?;
        let cylinder = |i: usize| {
            let m = FirstOrderModel::from_actuator(&hydraulics.actuators[i]);
            HacCylinderModel {
                cap_area: m.cap_area,
                area_ratio: m.area_ratio,
                valve_time_constant: m.valve_time_constant,
            }
        };
        let info = HacMachineInfo {
            home_lengths: robot.home_lengths().into(),
            min_lengths: robot.cylinder_min().into(),
            max_lengths: robot.cylinder_max().into(),
            cylinders: std::array::from_fn(cylinder),
            control_interval_s: h,
            unified: u8::from(matches!(controller, SelectedController::Unified(_))),
        };
        Ok(Self {
            controller,
            info,
            started: false,
            last_error: ErrorText::new(),
        })
    }

    /// What the controller knows of the machine.
    pub fn machine(&self) -> &HacMachineInfo {
        &self.info
    }

    /// The controller (the cascade or the unified MPC).
    pub fn controller(&self) -> &SelectedController {
        &self.controller
    }

    /// Whether a reset succeeded since the controller was built.
    pub fn started(&self) -> bool {
        self.started
    }

    /// The last error's message (empty if none).
    pub fn last_error(&self) -> &str {
        self.last_error.as_str()
    }

    /// Records an error's message (without allocating) and returns `status`.
    pub fn fail(&mut self, status: HacStatus, args: std::fmt::Arguments<'_>) -> HacStatus {
        self.last_error.set(args);
        status
    }

    /// Starts at `measurement` (`Controller::reset`): the estimator and the IK at its lengths.
    ///
    /// # Errors
    /// `HacResetFailed` when a length is not finite (the message, from
    /// [`Self::last_error`], names it).
    pub fn reset(&mut self, measurement: &Measurement) -> Result<(), HacStatus> {
        match self.controller.reset(measurement) {
            Ok(()) => {
                self.started = true;
                Ok(())
            }
            Err(e) => {
                self.started = false;
                Err(self.fail(HacStatus::HacResetFailed, format_args!("{e}")))
            }
        }
    }

    /// One control interval at time `t` \[s\]: the valve-flow references \[m^3/s\], always finite
    /// and admissible. Allocates nothing.
    ///
    /// # Errors
    /// `HacNotStarted` before a successful [`Self::reset`].
    pub fn step(
        &mut self,
        t: f64,
        measurement: &Measurement,
        command: &OperatorCommand,
    ) -> Result<[f64; 4], HacStatus> {
        if !self.started {
            return Err(self.fail(
                HacStatus::HacNotStarted,
                format_args!("step: the controller has not been reset at a measured state"),
            ));
        }
        Ok(self.controller.step(t, measurement, command).flows)
    }

    /// What the last step did.
    pub fn report(&self) -> HacReport {
        let r = self.controller.report();
        HacReport {
            time_s: r.time_s,
            estimated_lengths: r.estimated_lengths,
            estimated_velocities: r.estimated_velocities,
            operator_command: r.operator_command,
            accepted_command: r.accepted_command,
            velocity_reference: r.velocity_reference,
            flow_references: r.flow_references,
            mpc_slack: r.mpc_slack,
            ik_us: r.ik_us,
            mpc_us: r.mpc_us,
            event_count: u32::try_from(self.controller.events().len()).unwrap_or(u32::MAX),
            resumed: u8::from(r.resumed),
            ik_solved: u8::from(r.ik_solved),
            mpc_solved: u8::from(r.mpc_solved),
            safe_stop: u8::from(r.supervisor.mode == Mode::SafeStop),
            operator_stop_latched: u8::from(self.controller.operator_stop_latched()),
            fallback: u8::from(r.supervisor.fallback),
        }
    }

    /// The supervisor's events of the last step.
    pub fn events(&self) -> &[Event] {
        self.controller.events()
    }

    /// Latches the operator's emergency stop (`Controller::operator_stop`): zero flow from the
    /// next step on until [`Self::release_operator_stop`].
    pub fn operator_stop(&mut self) {
        self.controller.operator_stop();
    }

    /// Releases the emergency stop, accepted only with a neutral `command`; returns whether it
    /// was released (a release starts nothing: the arm restarts as after any safe stop).
    pub fn release_operator_stop(&mut self, command: &OperatorCommand) -> bool {
        self.controller.release_operator_stop(command)
    }

    /// Whether the emergency stop is latched.
    pub fn operator_stop_latched(&self) -> bool {
        self.controller.operator_stop_latched()
    }
}

/// Writes `text` into `out` without allocating, cut at a character boundary so that it and a
/// terminating NUL fit; returns the number of bytes written before the NUL.
pub fn write_c_text(text: &str, out: &mut [u8]) -> usize {
    let Some(room) = out.len().checked_sub(1) else {
        return 0;
    };
    let mut n = text.len().min(room);
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    out[..n].copy_from_slice(&text.as_bytes()[..n]);
    out[n] = 0;
    n
}

/// Formats `event` into `out` as [`write_c_text`] does, without allocating.
pub fn write_event(event: &Event, out: &mut [u8]) -> usize {
    let mut text = ErrorText::new();
    text.set(format_args!("{event}"));
    write_c_text(text.as_str(), out)
}
