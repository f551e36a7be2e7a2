//! The cartesian controller as an FMI 2.0 co-simulation FMU (`hydraulic_arm_controller`): the
//! controller of `arm-control` (the CLIK-QP of eqs 3.27-3.32 and the MPC of eqs 3.57-3.77 of
//! the thesis "Inverse kinematic optimization and MPC on a four-link hydraulic manipulator",
//! Billing and Djäknegren, behind the supervisor; or the unified task-space MPC, as the
//! settings select), through `arm-control-ffi`'s `EmbeddedController`. Nothing that simulates.
//!
//! # Main items
//! - [`ControllerFmu`]: the [`fmi2::Model`]: parameters `settings_file` (the scenario's
//!   controller settings, `controller.ron` as `cargo xtask fmu` writes it), `robot_file`,
//!   `hydraulics_file` (RON, relative to `resources/` or absolute) and `pressure_sensors`;
//!   inputs the measurement (lengths \[m\], chamber, supply and load-sense pressures \[Pa\]),
//!   the operator's command (x_dot, z_dot \[m/s\], pitch_dot \[rad/s\]) and `operator_stop`;
//!   outputs the four valve-flow references \[m^3/s\], `stop_latched`, `safe_stop`,
//!   `mpc_solved`.
//! - [`GUID`]: the identity `fmi2Instantiate` checks.
//!
//! A sampled controller: `fmi2DoStep(t, h)` (h must be the settings' control interval) takes
//! the inputs set at `t`, runs one control step at `t` and holds its valve command as the
//! outputs over `[t, t + h)`; a master that steps the controller before the machine
//! (Gauss-Seidel) applies it in the same interval, as the native loop does. The first step resets
//! the controller at the lengths it is given (`Controller::reset`). `operator_stop` latches the
//! emergency stop while it is true; its falling edge asks for a release, which the controller
//! grants only with a neutral command (`stop_latched` says whether it did).

use std::path::{Path, PathBuf};

use arm_control_ffi::EmbeddedController;
use arm_control_ffi::arm_control::{Measurement, OperatorCommand};
use fmi2::{ModelInfo, Role, VarType, VariableSpec};

/// The FMU's GUID (its modelDescription.xml carries it; `fmi2Instantiate` checks it).
pub const GUID: &str = "{9c3d2f7a-41b6-4c0e-8e2d-3f6a5b1c9d02}";

// String parameters.
const SETTINGS_FILE: u32 = 0;
const ROBOT_FILE: u32 = 1;
const HYDRAULICS_FILE: u32 = 2;
// Boolean parameter, input and outputs.
const PRESSURE_SENSORS: u32 = 0;
const OPERATOR_STOP: u32 = 1;
const STOP_LATCHED: u32 = 2;
const SAFE_STOP: u32 = 3;
const MPC_SOLVED: u32 = 4;
// Real inputs (first of each group) and outputs.
const LENGTH: u32 = 0;
const CAP_PRESSURE: u32 = 4;
const ROD_PRESSURE: u32 = 8;
const SUPPLY_PRESSURE: u32 = 12;
const LOAD_SENSE_PRESSURE: u32 = 13;
const COMMAND: u32 = 14;
const VALVE: u32 = 20;

const fn real(
    name: &'static str,
    vr: u32,
    role: Role,
    unit: &'static str,
    description: &'static str,
) -> VariableSpec {
    VariableSpec {
        name,
        value_reference: vr,
        var_type: VarType::Real,
        role,
        unit: Some(unit),
        description,
    }
}

const fn string(name: &'static str, vr: u32, description: &'static str) -> VariableSpec {
    VariableSpec {
        name,
        value_reference: vr,
        var_type: VarType::String,
        role: Role::FixedParameter,
        unit: None,
        description,
    }
}

const fn boolean(
    name: &'static str,
    vr: u32,
    role: Role,
    description: &'static str,
) -> VariableSpec {
    VariableSpec {
        name,
        value_reference: vr,
        var_type: VarType::Boolean,
        role,
        unit: None,
        description,
    }
}

const IN: Role = Role::Input;
const OUT: Role = Role::DiscreteOutput;

/// The controller FMU: parameters, inputs, and once initialised the controller.
pub struct ControllerFmu {
    resources: Option<PathBuf>,
    files: [String; 3],
    pressure_sensors: bool,
    /// lengths, cap pressures, rod pressures, supply, load sense, command (the Real inputs).
    inputs: [f64; 17],
    operator_stop: bool,
    /// `operator_stop` as the last step saw it (its falling edge asks for a release).
    stop_pressed: bool,
    controller: Option<EmbeddedController>,
    valves: [f64; 4],
    stop_latched: bool,
    safe_stop: bool,
    mpc_solved: bool,
}

fn resolve(resources: Option<&Path>, file: &str) -> PathBuf {
    let path = Path::new(file);
    match resources {
        Some(dir) if path.is_relative() => dir.join(path),
        _ => path.to_path_buf(),
    }
}

const FILE_NAMES: [&str; 3] = ["settings_file", "robot_file", "hydraulics_file"];

impl ControllerFmu {
    fn read(&self, i: usize) -> Result<String, String> {
        let path = resolve(self.resources.as_deref(), &self.files[i]);
        config_io::read_text(&path, config_io::DEFAULT_MAX_BYTES)
            .map_err(|e| format!("{}: {}", FILE_NAMES[i], config_io::one_line(&e.to_string())))
    }

    fn measurement(&self) -> Measurement {
        let v = &self.inputs;
        let p = |x: f64| self.pressure_sensors.then_some(x);
        Measurement {
            lengths: [v[0], v[1], v[2], v[3]],
            cap_pressures: std::array::from_fn(|i| p(v[CAP_PRESSURE as usize + i])),
            rod_pressures: std::array::from_fn(|i| p(v[ROD_PRESSURE as usize + i])),
            supply_pressure: p(v[SUPPLY_PRESSURE as usize]),
            load_sense_pressure: p(v[LOAD_SENSE_PRESSURE as usize]),
            // The FMU's measurement carries one length channel (docs/integration.md).
            redundant_lengths: None,
            spool_positions: None,
        }
    }

    fn command(&self) -> OperatorCommand {
        let c = COMMAND as usize;
        OperatorCommand::new([self.inputs[c], self.inputs[c + 1], self.inputs[c + 2]])
    }
}

impl fmi2::Model for ControllerFmu {
    const INFO: ModelInfo = ModelInfo {
        identifier: "hydraulic_arm_controller",
        guid: GUID,
        description: "The cartesian controller of a four-cylinder hydraulic manipulator: supervisor, CLIK-QP and MPC (or the unified MPC), from the measured lengths and pressures and the operator's command to four valve-flow references (SI units)",
    };

    const VARIABLES: &'static [VariableSpec] = &[
        string(
            "settings_file",
            SETTINGS_FILE,
            "the scenario's controller settings (RON: controller, config), relative to resources/ or absolute",
        ),
        string("robot_file", ROBOT_FILE, "the robot description (RON)"),
        string(
            "hydraulics_file",
            HYDRAULICS_FILE,
            "the nominal hydraulic parameters (RON)",
        ),
        boolean(
            "pressure_sensors",
            PRESSURE_SENSORS,
            Role::FixedParameter,
            "whether the chamber, supply and load-sense pressure inputs are measured (false: lengths only)",
        ),
        real(
            "length_1",
            LENGTH,
            IN,
            "m",
            "measured length of cylinder 1 (NaN: a lost sample)",
        ),
        real(
            "length_2",
            LENGTH + 1,
            IN,
            "m",
            "measured length of cylinder 2",
        ),
        real(
            "length_3",
            LENGTH + 2,
            IN,
            "m",
            "measured length of cylinder 3",
        ),
        real(
            "length_4",
            LENGTH + 3,
            IN,
            "m",
            "measured length of cylinder 4",
        ),
        real(
            "cap_pressure_1",
            CAP_PRESSURE,
            IN,
            "Pa",
            "measured cap-side pressure of cylinder 1",
        ),
        real(
            "cap_pressure_2",
            CAP_PRESSURE + 1,
            IN,
            "Pa",
            "measured cap-side pressure of cylinder 2",
        ),
        real(
            "cap_pressure_3",
            CAP_PRESSURE + 2,
            IN,
            "Pa",
            "measured cap-side pressure of cylinder 3",
        ),
        real(
            "cap_pressure_4",
            CAP_PRESSURE + 3,
            IN,
            "Pa",
            "measured cap-side pressure of cylinder 4",
        ),
        real(
            "rod_pressure_1",
            ROD_PRESSURE,
            IN,
            "Pa",
            "measured rod-side pressure of cylinder 1",
        ),
        real(
            "rod_pressure_2",
            ROD_PRESSURE + 1,
            IN,
            "Pa",
            "measured rod-side pressure of cylinder 2",
        ),
        real(
            "rod_pressure_3",
            ROD_PRESSURE + 2,
            IN,
            "Pa",
            "measured rod-side pressure of cylinder 3",
        ),
        real(
            "rod_pressure_4",
            ROD_PRESSURE + 3,
            IN,
            "Pa",
            "measured rod-side pressure of cylinder 4",
        ),
        real(
            "supply_pressure",
            SUPPLY_PRESSURE,
            IN,
            "Pa",
            "measured pump supply pressure",
        ),
        real(
            "load_sense_pressure",
            LOAD_SENSE_PRESSURE,
            IN,
            "Pa",
            "measured load-sense pressure",
        ),
        real(
            "command_x",
            COMMAND,
            IN,
            "m/s",
            "operator's command: tool velocity along x",
        ),
        real(
            "command_z",
            COMMAND + 1,
            IN,
            "m/s",
            "operator's command: tool velocity along z",
        ),
        real(
            "command_pitch",
            COMMAND + 2,
            IN,
            "rad/s",
            "operator's command: tool pitch rate",
        ),
        boolean(
            "operator_stop",
            OPERATOR_STOP,
            IN,
            "the emergency stop button: latches a safe stop while true; its release asks to unlatch (granted with a neutral command)",
        ),
        real(
            "valve_flow_reference_1",
            VALVE,
            OUT,
            "m3/s",
            "valve-flow reference of cylinder 1 over the step",
        ),
        real(
            "valve_flow_reference_2",
            VALVE + 1,
            OUT,
            "m3/s",
            "valve-flow reference of cylinder 2 over the step",
        ),
        real(
            "valve_flow_reference_3",
            VALVE + 2,
            OUT,
            "m3/s",
            "valve-flow reference of cylinder 3 over the step",
        ),
        real(
            "valve_flow_reference_4",
            VALVE + 3,
            OUT,
            "m3/s",
            "valve-flow reference of cylinder 4 over the step",
        ),
        boolean(
            "stop_latched",
            STOP_LATCHED,
            OUT,
            "the emergency stop is latched",
        ),
        boolean(
            "safe_stop",
            SAFE_STOP,
            OUT,
            "the supervisor holds the valves at zero flow",
        ),
        boolean(
            "mpc_solved",
            MPC_SOLVED,
            OUT,
            "the last step's MPC solved (false: its fallback went to the valves)",
        ),
    ];

    fn instantiate(resources: Option<PathBuf>) -> Result<Self, String> {
        let mut fmu = Self {
            resources,
            files: [
                "controller.ron".into(),
                "robot.ron".into(),
                "hydraulics.ron".into(),
            ],
            pressure_sensors: true,
            inputs: [0.0; 17],
            operator_stop: false,
            stop_pressed: false,
            controller: None,
            valves: [0.0; 4],
            stop_latched: false,
            safe_stop: false,
            mpc_solved: true,
        };
        // The length inputs start at the robot's home lengths (the machine FMU's start), when the
        // default files are there; the controller itself is built at the end of initialisation.
        if let (Ok(settings), Ok(robot), Ok(hydraulics)) = (fmu.read(0), fmu.read(1), fmu.read(2))
            && let Ok(c) = EmbeddedController::new(&settings, &robot, &hydraulics)
        {
            fmu.inputs[..4].copy_from_slice(&c.machine().home_lengths);
        }
        Ok(fmu)
    }

    fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        // Any number: a NaN length is a lost sample and a bad command is refused by the
        // supervisor, as on a machine.
        self.inputs[vr as usize] = value;
        Ok(())
    }

    fn get_real(&self, vr: u32) -> f64 {
        match vr {
            VALVE.. => self.valves[(vr - VALVE) as usize],
            _ => self.inputs[vr as usize],
        }
    }

    fn set_boolean(&mut self, vr: u32, value: bool) -> Result<(), String> {
        match vr {
            PRESSURE_SENSORS => self.pressure_sensors = value,
            _ => self.operator_stop = value,
        }
        Ok(())
    }

    fn get_boolean(&self, vr: u32) -> bool {
        match vr {
            PRESSURE_SENSORS => self.pressure_sensors,
            OPERATOR_STOP => self.operator_stop,
            STOP_LATCHED => self.stop_latched,
            SAFE_STOP => self.safe_stop,
            _ => self.mpc_solved,
        }
    }

    fn set_string(&mut self, vr: u32, value: &str) -> Result<(), String> {
        let i = vr as usize;
        if value.trim().is_empty() {
            return Err(format!("{}: an empty file name", FILE_NAMES[i]));
        }
        self.files[i] = value.to_owned();
        Ok(())
    }

    fn get_string(&self, vr: u32) -> &str {
        &self.files[vr as usize]
    }

    fn exit_initialization(&mut self, _t: f64) -> Result<(), String> {
        let (settings, robot, hydraulics) = (self.read(0)?, self.read(1)?, self.read(2)?);
        let controller = EmbeddedController::new(&settings, &robot, &hydraulics)?;
        self.controller = Some(controller);
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        let measurement = self.measurement();
        let command = self.command();
        let stop = self.operator_stop;
        let Some(c) = &mut self.controller else {
            return Err("fmi2DoStep before the controller was initialised".to_owned());
        };
        let interval = c.machine().control_interval_s;
        if (h - interval).abs() > 1e-9 * interval {
            return Err(format!(
                "communicationStepSize: {h} s, but the controller runs at its control interval {interval} s (settings_file: config.control_interval_s)"
            ));
        }
        if !c.started() {
            // A machine's controller starts from the lengths it measures.
            c.reset(&Measurement::lengths(measurement.lengths))
                .map_err(|_| format!("the first step at t = {t} s: {}", c.last_error()))?;
        }
        if stop && !c.operator_stop_latched() {
            c.operator_stop();
        } else if !stop && self.stop_pressed {
            // The button's release: one request, granted with a neutral command only.
            c.release_operator_stop(&command);
        }
        self.stop_pressed = stop;
        self.valves = c
            .step(t, &measurement, &command)
            .map_err(|_| format!("the step at t = {t} s: {}", c.last_error()))?;
        let report = c.report();
        self.stop_latched = c.operator_stop_latched();
        self.safe_stop = report.safe_stop != 0;
        self.mpc_solved = report.mpc_solved != 0;
        Ok(())
    }
}

fmi2::export_fmi2!(crate::ControllerFmu);
