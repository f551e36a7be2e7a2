//! The simulated machine as an FMI 2.0 co-simulation FMU (`hydraulic_arm_machine`): the
//! nonlinear hydraulic plant of the thesis "Inverse kinematic optimization and MPC on a
//! four-link hydraulic manipulator" (Billing and Djäknegren; four cylinders with flow-controlled
//! valves on one load-sensing pump, eqs 3.1-3.17) loaded by gravity on the arm through its
//! linkages (eqs 2.40-2.57, 3.49-3.56), exactly sim-harness's `SimulatedMachine` as the native
//! closed loop runs it, without sensor noise or faults.
//!
//! # Main items
//! - [`Machine`]: the [`fmi2::Model`]: parameters `robot_file` and `hydraulics_file` (RON files,
//!   relative to the FMU's `resources/` or absolute); inputs the four valve-flow references
//!   \[m^3/s\] and `tool_load`, a payload on the tool point \[kg\]; outputs the cylinder lengths
//!   \[m\], velocities \[m/s\], valve flows \[m^3/s\], chamber pressures, supply and load-sense
//!   pressure \[Pa\] and the tool pose (x, z \[m\], pitch \[rad\]).
//! - [`GUID`]: the identity `fmi2Instantiate` checks.
//!
//! One `fmi2DoStep(t, h)` is what sim-harness's `closed_loop::Stepper::step` does to the
//! machine in one control interval: the valve command and the loads (gravity through the
//! linkage at the state at `t`, the tool load) held on the plant, the integration over `h`, and
//! the true state at `t + h` (`SimulatedMachine::begin_step`), which the outputs then show. The
//! machine starts at rest at the robot's home lengths in static equilibrium (the scenarios'
//! default start), built at `fmi2ExitInitializationMode`.

use std::path::{Path, PathBuf};

use fmi2::{ModelInfo, Role, VarType, VariableSpec};
use sim_harness::plant::{SimulatedMachine, Truth};
use sim_harness::scenario::{Scenario, Setup};

/// The FMU's GUID (its modelDescription.xml carries it; `fmi2Instantiate` checks it).
pub const GUID: &str = "{5b0e6c1e-8a4f-4f5e-9a51-7d1f1c0a7e01}";

/// Value references of the String parameters.
const ROBOT_FILE: u32 = 0;
const HYDRAULICS_FILE: u32 = 1;
/// Value references of the Real inputs: the valve-flow references 0-3, the tool load 4.
const FLOW_REFERENCE: u32 = 0;
const TOOL_LOAD: u32 = 4;
/// Value references of the Real outputs (first of each group of four).
const LENGTH: u32 = 10;
const VELOCITY: u32 = 14;
const VALVE_FLOW: u32 = 18;
const CAP_PRESSURE: u32 = 22;
const ROD_PRESSURE: u32 = 26;
const SUPPLY_PRESSURE: u32 = 30;
const LOAD_SENSE_PRESSURE: u32 = 31;
const TOOL_X: u32 = 32;
const TOOL_Z: u32 = 33;
const TOOL_PITCH: u32 = 34;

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

const OUT: Role = Role::ContinuousOutput;

/// The machine: the parameters, the inputs held, and once initialised the simulated machine and
/// its true state at the current communication point.
pub struct Machine {
    resources: Option<PathBuf>,
    robot_file: String,
    hydraulics_file: String,
    flows: [f64; 4],
    tool_load: f64,
    running: Option<Running>,
}

struct Running {
    machine: SimulatedMachine,
    truth: Truth,
    k: usize,
}

/// The file a parameter names: relative to the resources folder, or absolute.
fn resolve(resources: Option<&Path>, file: &str) -> PathBuf {
    let path = Path::new(file);
    match resources {
        Some(dir) if path.is_relative() => dir.join(path),
        _ => path.to_path_buf(),
    }
}

impl Machine {
    /// The machine's set-up: a scenario of the robot and hydraulics files with every other
    /// field at its default (gravity, equilibrium start at the home lengths, the default plant
    /// integrator, no noise, no faults), loaded and cross-checked by sim-harness.
    fn setup(&self) -> Result<Setup, String> {
        let robot = resolve(self.resources.as_deref(), &self.robot_file);
        let hydraulics = resolve(self.resources.as_deref(), &self.hydraulics_file);
        for (name, path) in [("robot_file", &robot), ("hydraulics_file", &hydraulics)] {
            if !path.is_file() {
                return Err(format!(
                    "{name}: {} is not a file (a path relative to the FMU's resources folder, or absolute)",
                    path.display()
                ));
            }
        }
        // The operator script and the control interval are not used by the machine (they size a
        // scripted run and time its faults; the FMU has neither).
        let text = format!(
            "(name: \"fmu\", robot: {:?}, hydraulics: {:?}, control_interval_s: 0.02, ik: (interval: 0.02), operator: Segments([(duration_s: 0.02, velocity: (0.0, 0.0, 0.0))]))",
            robot.display().to_string(),
            hydraulics.display().to_string(),
        );
        let scenario =
            Scenario::from_ron_str(&text, "the machine FMU's set-up").map_err(|e| e.to_string())?;
        Setup::from_scenario(scenario, Path::new("/"))
            .map_err(|e| format!("robot_file / hydraulics_file: {e}"))
    }
}

impl fmi2::Model for Machine {
    const INFO: ModelInfo = ModelInfo {
        identifier: "hydraulic_arm_machine",
        guid: GUID,
        description: "The simulated four-cylinder hydraulic manipulator: nonlinear valves, cylinders and load-sensing pump under gravity on the arm (SI units)",
    };

    const VARIABLES: &'static [VariableSpec] = &[
        VariableSpec {
            name: "robot_file",
            value_reference: ROBOT_FILE,
            var_type: VarType::String,
            role: Role::FixedParameter,
            unit: None,
            description: "the robot description (RON), relative to resources/ or absolute",
        },
        VariableSpec {
            name: "hydraulics_file",
            value_reference: HYDRAULICS_FILE,
            var_type: VarType::String,
            role: Role::FixedParameter,
            unit: None,
            description: "the hydraulic parameters (RON), relative to resources/ or absolute",
        },
        real(
            "valve_flow_reference_1",
            FLOW_REFERENCE,
            Role::Input,
            "m3/s",
            "valve-flow reference of cylinder 1 (boom)",
        ),
        real(
            "valve_flow_reference_2",
            FLOW_REFERENCE + 1,
            Role::Input,
            "m3/s",
            "valve-flow reference of cylinder 2",
        ),
        real(
            "valve_flow_reference_3",
            FLOW_REFERENCE + 2,
            Role::Input,
            "m3/s",
            "valve-flow reference of cylinder 3",
        ),
        real(
            "valve_flow_reference_4",
            FLOW_REFERENCE + 3,
            Role::Input,
            "m3/s",
            "valve-flow reference of cylinder 4 (tool)",
        ),
        real(
            "tool_load",
            TOOL_LOAD,
            Role::Input,
            "kg",
            "a payload hanging on the tool point",
        ),
        real("length_1", LENGTH, OUT, "m", "cylinder 1 length"),
        real("length_2", LENGTH + 1, OUT, "m", "cylinder 2 length"),
        real("length_3", LENGTH + 2, OUT, "m", "cylinder 3 length"),
        real("length_4", LENGTH + 3, OUT, "m", "cylinder 4 length"),
        real("velocity_1", VELOCITY, OUT, "m/s", "cylinder 1 velocity"),
        real(
            "velocity_2",
            VELOCITY + 1,
            OUT,
            "m/s",
            "cylinder 2 velocity",
        ),
        real(
            "velocity_3",
            VELOCITY + 2,
            OUT,
            "m/s",
            "cylinder 3 velocity",
        ),
        real(
            "velocity_4",
            VELOCITY + 3,
            OUT,
            "m/s",
            "cylinder 4 velocity",
        ),
        real(
            "valve_flow_1",
            VALVE_FLOW,
            OUT,
            "m3/s",
            "cylinder 1 valve flow",
        ),
        real(
            "valve_flow_2",
            VALVE_FLOW + 1,
            OUT,
            "m3/s",
            "cylinder 2 valve flow",
        ),
        real(
            "valve_flow_3",
            VALVE_FLOW + 2,
            OUT,
            "m3/s",
            "cylinder 3 valve flow",
        ),
        real(
            "valve_flow_4",
            VALVE_FLOW + 3,
            OUT,
            "m3/s",
            "cylinder 4 valve flow",
        ),
        real(
            "cap_pressure_1",
            CAP_PRESSURE,
            OUT,
            "Pa",
            "cylinder 1 cap-side pressure",
        ),
        real(
            "cap_pressure_2",
            CAP_PRESSURE + 1,
            OUT,
            "Pa",
            "cylinder 2 cap-side pressure",
        ),
        real(
            "cap_pressure_3",
            CAP_PRESSURE + 2,
            OUT,
            "Pa",
            "cylinder 3 cap-side pressure",
        ),
        real(
            "cap_pressure_4",
            CAP_PRESSURE + 3,
            OUT,
            "Pa",
            "cylinder 4 cap-side pressure",
        ),
        real(
            "rod_pressure_1",
            ROD_PRESSURE,
            OUT,
            "Pa",
            "cylinder 1 rod-side pressure",
        ),
        real(
            "rod_pressure_2",
            ROD_PRESSURE + 1,
            OUT,
            "Pa",
            "cylinder 2 rod-side pressure",
        ),
        real(
            "rod_pressure_3",
            ROD_PRESSURE + 2,
            OUT,
            "Pa",
            "cylinder 3 rod-side pressure",
        ),
        real(
            "rod_pressure_4",
            ROD_PRESSURE + 3,
            OUT,
            "Pa",
            "cylinder 4 rod-side pressure",
        ),
        real(
            "supply_pressure",
            SUPPLY_PRESSURE,
            OUT,
            "Pa",
            "pump supply pressure",
        ),
        real(
            "load_sense_pressure",
            LOAD_SENSE_PRESSURE,
            OUT,
            "Pa",
            "load-sense pressure",
        ),
        real("tool_x", TOOL_X, OUT, "m", "tool point x in the base frame"),
        real("tool_z", TOOL_Z, OUT, "m", "tool point z in the base frame"),
        real("tool_pitch", TOOL_PITCH, OUT, "rad", "tool pitch"),
    ];

    fn instantiate(resources: Option<PathBuf>) -> Result<Self, String> {
        Ok(Self {
            resources,
            robot_file: "robot.ron".to_owned(),
            hydraulics_file: "hydraulics.ron".to_owned(),
            flows: [0.0; 4],
            tool_load: 0.0,
            running: None,
        })
    }

    fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        match vr {
            TOOL_LOAD => {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(format!(
                        "tool_load: {value} kg, expected a finite mass >= 0"
                    ));
                }
                self.tool_load = value;
            }
            _ => {
                let i = (vr - FLOW_REFERENCE) as usize;
                // Any number: a non-finite reference is the plant's to refuse, as on a machine
                // the valve's electronics would (the controller never sends one).
                self.flows[i] = value;
            }
        }
        Ok(())
    }

    fn get_real(&self, vr: u32) -> f64 {
        match vr {
            TOOL_LOAD => return self.tool_load,
            FLOW_REFERENCE..TOOL_LOAD => return self.flows[(vr - FLOW_REFERENCE) as usize],
            _ => {}
        }
        let Some(run) = &self.running else {
            // Before initialisation the state is not known yet.
            return f64::NAN;
        };
        let t = &run.truth;
        let i = |first: u32| (vr - first) as usize;
        match vr {
            LENGTH..VELOCITY => t.lengths[i(LENGTH)],
            VELOCITY..VALVE_FLOW => t.velocities[i(VELOCITY)],
            VALVE_FLOW..CAP_PRESSURE => t.valve_flows[i(VALVE_FLOW)],
            CAP_PRESSURE..ROD_PRESSURE => t.cap_pressures[i(CAP_PRESSURE)],
            ROD_PRESSURE..SUPPLY_PRESSURE => t.rod_pressures[i(ROD_PRESSURE)],
            SUPPLY_PRESSURE => t.supply_pressure,
            LOAD_SENSE_PRESSURE => t.load_sense_pressure,
            TOOL_X => t.pose[0],
            TOOL_Z => t.pose[1],
            TOOL_PITCH => t.pose[2],
            _ => f64::NAN,
        }
    }

    fn set_boolean(&mut self, vr: u32, _value: bool) -> Result<(), String> {
        Err(format!("no Boolean variable {vr}"))
    }

    fn get_boolean(&self, _vr: u32) -> bool {
        false
    }

    fn set_string(&mut self, vr: u32, value: &str) -> Result<(), String> {
        if value.trim().is_empty() {
            let name = if vr == ROBOT_FILE {
                "robot_file"
            } else {
                "hydraulics_file"
            };
            return Err(format!("{name}: an empty file name"));
        }
        if vr == ROBOT_FILE {
            self.robot_file = value.to_owned();
        } else {
            self.hydraulics_file = value.to_owned();
        }
        Ok(())
    }

    fn get_string(&self, vr: u32) -> &str {
        if vr == ROBOT_FILE {
            &self.robot_file
        } else {
            &self.hydraulics_file
        }
    }

    fn exit_initialization(&mut self, _t: f64) -> Result<(), String> {
        let setup = self.setup()?;
        let mut machine = SimulatedMachine::new(&setup).map_err(|e| e.to_string())?;
        machine
            .set_tool_load(self.tool_load)
            .map_err(|e| e.to_string())?;
        let truth = machine.begin_step(0).map_err(|e| e.to_string())?;
        self.running = Some(Running {
            machine,
            truth,
            k: 0,
        });
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        let Some(run) = &mut self.running else {
            return Err("fmi2DoStep before the machine was initialised".to_owned());
        };
        let fail = |what: &str, e: &dyn std::fmt::Display| {
            format!("the machine's step from t = {t} s over {h} s: {what}: {e}")
        };
        run.machine
            .set_tool_load(self.tool_load)
            .map_err(|e| fail("tool_load", &e))?;
        run.machine
            .apply(run.k, &run.truth, &self.flows)
            .map_err(|e| fail("inputs", &e))?;
        run.machine
            .advance(h)
            .map_err(|e| fail("integration", &e))?;
        run.k += 1;
        run.truth = run
            .machine
            .begin_step(run.k)
            .map_err(|e| fail("state", &e))?;
        Ok(())
    }
}

fmi2::export_fmi2!(crate::Machine);
