//! Scenarios: one RON file per simulated case of the closed loop (thesis section 4.2), holding
//! every choice the thesis leaves open: the machine, the hydraulics, the control interval, the
//! operator's script, the sensors, the estimator, the IK and MPC settings, and the plant's
//! deviations from the controller's model.
//!
//! Paths inside a scenario are relative to the scenario file's folder. Unknown fields are
//! rejected by the parser; every value is checked by [`Scenario::validate`] and by the
//! constructors of the crates it configures, and the error names the file and the field.
//!
//! The controller always uses the nominal hydraulics of the `hydraulics` file; `plant_changes`
//! alter the simulated plant only (the thesis's "large model error" case sets the Table 3.1
//! maxima there while the controller keeps its model).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arm_control::estimator::EstimatorKind;
use arm_control::shaping::CommandShaping;
use arm_control::supervisor::SupervisorConfig;
use arm_control::worksite::Worksite;
use arm_control::{ControllerConfig, ControllerKind, MpcSettings, SensorSpec};
use arm_kinematics::Robot;
use hydro_model::HydraulicParameters;
use ik_qp::IkConfig;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::fault::Fault;
use crate::operator::OperatorScript;
use crate::sensors::SensorNoise;

/// The Table 3.1 parameters a scenario may change on the plant, with the thesis's names
/// (hydro-model's list). `f_ext` is not among them: gravity on the arm sets the cylinder forces.
pub use hydro_model::TABLE_3_1_PARAMETERS as PLANT_PARAMETERS;

/// How the external cylinder forces of the plant are computed each control interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ExternalForceModel {
    /// Gravity only, F_ext = xi^T g(q) at the true lengths (eq 3.51 with tau = g; the thesis).
    #[default]
    Gravity,
    /// The full cylinder-space dynamics of eq 3.55, D~ L'' + C~ L' + g~: the reflected inertia
    /// D~(L) rides on the rods as a rigid load inside the plant's ODE (hydro-model's load mass,
    /// coupled across the cylinders), and C~(L, L') L' + g~(L) is the external force, both taken
    /// at the true state at the start of each interval and held over it.
    FullDynamics,
}

/// How the simulated machine starts (the controller is told nothing of it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PlantStart {
    /// At static equilibrium, as a closed-centre valve leaves a machine at rest: the pistons
    /// still, the spools centred, each cylinder's load carried by one chamber with the other at
    /// the tank pressure (hydro-model's `Preload::LowSide`), the pump at its stand-by pressure
    /// (docs/hydraulics.md). Needs a sound piston seal to stay at rest (arm.ron's c_l = 3e-16).
    #[default]
    Equilibrium,
    /// Both chambers of a pushing load at F_ext / (A_C1 - A_C2) (hydro-model's `rest_state`):
    /// the start of the earlier runs, kept to reproduce the earlier figures and the
    /// thesis (with `hydraulics: "../hydraulics/arm_thesis.ron"`). On the boom it puts 190 bar in
    /// both chambers, which relax over the first seconds of a run.
    EqualPressures,
}

/// When a run stops early (it is then reported with `completed = false` and the reason).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopCriteria {
    /// Largest cartesian position error before the run is declared lost \[m\]. Default 0.25.
    pub max_position_error_m: f64,
    /// Consecutive failed MPC or IK steps before the run stops. Default 50 (0.5 s at 10 ms).
    pub max_failure_streak: usize,
    /// How closely a run must carry out the operator's script to count as completed \[m\]: its
    /// tool within this distance of the commanded path (the contour error), and the path the
    /// controller accepted short of the scripted one by no more than this. Default 0.03 (the
    /// safety case's 30 mm, `docs/safety.md`).
    pub path_tolerance_m: f64,
}

impl Default for StopCriteria {
    fn default() -> Self {
        Self {
            max_position_error_m: 0.25,
            max_failure_streak: 50,
            path_tolerance_m: 0.03,
        }
    }
}

/// One simulated case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name of the case (the output folder's name), e.g. `nominal`.
    pub name: String,
    /// What the case shows.
    #[serde(default)]
    pub description: String,
    /// The machine description (arm-kinematics RON), relative to the scenario file.
    pub robot: PathBuf,
    /// The hydraulic parameters of the four actuators (hydro-model RON), relative to the
    /// scenario file. The controller's model uses them as they are.
    pub hydraulics: PathBuf,
    /// Table 3.1 parameters changed on the plant only (names as [`PLANT_PARAMETERS`], SI values,
    /// applied to every actuator). Default: none.
    #[serde(default)]
    pub plant_changes: BTreeMap<String, f64>,
    /// Control interval h \[s\].
    pub control_interval_s: f64,
    /// Cylinder lengths at the start \[m\]. Default: the machine's home configuration.
    #[serde(default)]
    pub initial_lengths_m: Option<[f64; 4]>,
    /// The operator's task-velocity commands.
    pub operator: OperatorScript,
    /// Sensor noise. Default: none.
    #[serde(default)]
    pub sensors: SensorNoise,
    /// Length and velocity estimation. Default: finite differences (the thesis).
    #[serde(default)]
    pub estimator: EstimatorKind,
    /// The IK (ik-qp settings). Its `interval` and `horizon` must equal `control_interval_s` and
    /// `mpc.horizon`.
    #[serde(default)]
    pub ik: IkConfig,
    /// The MPC. Default: the thesis's section 4.2.
    #[serde(default)]
    pub mpc: MpcSettings,
    /// External cylinder forces of the plant. Default: gravity (the thesis).
    #[serde(default)]
    pub external_force: ExternalForceModel,
    /// Early stop. Default: [`StopCriteria::default`].
    #[serde(default)]
    pub stop: StopCriteria,
    /// How the simulated machine starts. Default: [`PlantStart::Equilibrium`].
    #[serde(default)]
    pub plant_start: PlantStart,
    /// The plant's integrator settings. Default: [`SolverSettings::closed_loop`] (hydro-model's
    /// own ROS34PW2 at the default's position accuracy, about half its cost; see
    /// docs/hydraulics.md). A section given in part, `plant_solver: (relative_tolerance: 1e-6)`,
    /// takes the rest from [`SolverSettings::default`] (TR-BDF2), as every settings struct of
    /// hydro-model does; name the `method` when you give one.
    ///
    /// [`SolverSettings::closed_loop`]: hydro_model::SolverSettings::closed_loop
    /// [`SolverSettings::default`]: hydro_model::SolverSettings::default
    #[serde(default = "hydro_model::SolverSettings::closed_loop")]
    pub plant_solver: hydro_model::SolverSettings,
    /// Faults injected into the run ([`crate::fault`]). Default: none.
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// The controller's fault detection and safe stop. Default: [`SupervisorConfig::default`].
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// Which controller runs the case: the CLIK-QP + MPC cascade (the default, every case
    /// without the field) or the unified task-space MPC with its settings
    /// (`controller: Unified((task_weight: (3000.0, 3000.0, 300.0)))`).
    #[serde(default)]
    pub controller: ControllerKind,
    // Operator look-ahead.
    /// The controller's shaping of the operator's command (a delay, moving averages;
    /// `arm_control::shaping`). Default: none.
    #[serde(default)]
    pub shaping: CommandShaping,
    /// The controller's work-site functions (the tool's mass from the pressures;
    /// `arm_control::worksite`). Default: all off.
    #[serde(default)]
    pub worksite: Worksite,
}

fn check_positive(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, value, "a finite positive number"))
    }
}

impl Scenario {
    /// Parses a scenario from RON text; `source_name` names it in errors. Validates it.
    pub fn from_ron_str(text: &str, source_name: &str) -> Result<Self> {
        let scenario: Self = config_io::from_ron_str(text, source_name)?;
        scenario.validate().map_err(|e| Error::Parse {
            source_name: source_name.to_owned(),
            message: e.to_string(),
        })?;
        Ok(scenario)
    }

    /// Reads (a regular file of at most [`config_io::DEFAULT_MAX_BYTES`]) and validates a
    /// scenario file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = config_io::read_text(path, config_io::DEFAULT_MAX_BYTES)?;
        Self::from_ron_str(&text, &path.display().to_string())
    }

    /// Checks every value this struct owns and the consistency between its parts. The robot and
    /// hydraulics files are checked when they are loaded ([`Setup::load`]).
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() || self.name.contains(['/', '\\']) {
            return Err(Error::Invalid {
                field: "name".into(),
                value: f64::NAN,
                expected: format!(
                    "a non-empty name without path separators, got {:?}",
                    self.name
                ),
            });
        }
        check_positive("control_interval_s", self.control_interval_s)?;
        if let Some(lengths) = self.initial_lengths_m {
            for (i, l) in lengths.iter().enumerate() {
                check_positive(&format!("initial_lengths_m[{i}]"), *l)?;
            }
        }
        for (name, value) in &self.plant_changes {
            if !PLANT_PARAMETERS.contains(&name.as_str()) {
                return Err(Error::UnknownParameter {
                    name: format!("plant_changes.{name}"),
                    expected: PLANT_PARAMETERS.join(", "),
                });
            }
            check_positive(&format!("plant_changes.{name}"), *value)?;
        }
        self.operator.validate()?;
        self.sensors.validate()?;
        self.controller_config().validate()?;
        check_positive("stop.max_position_error_m", self.stop.max_position_error_m)?;
        if self.stop.max_failure_streak == 0 {
            return Err(Error::invalid("stop.max_failure_streak", 0.0, "at least 1"));
        }
        self.plant_solver.validate().map_err(|e| Error::Invalid {
            field: "plant_solver".into(),
            value: f64::NAN,
            expected: e.to_string(),
        })?;
        for (i, fault) in self.faults.iter().enumerate() {
            fault.validate(&format!("faults[{i}]"))?;
        }
        if let ControllerKind::Unified(settings) = &self.controller {
            settings.validate()?;
        }
        // The length of the script is checked where the work is sized: by the command line
        // against its `--max-steps`, and by `closed_loop::run` against [`MAX_STEPS`].
        Ok(())
    }

    /// The controller's settings: the scenario's control interval, IK, MPC, supervisor and
    /// estimator, and its sensors' nominal noise as their data sheet.
    pub fn controller_config(&self) -> ControllerConfig {
        ControllerConfig {
            control_interval_s: self.control_interval_s,
            ik: self.ik.clone(),
            mpc: self.mpc.clone(),
            supervisor: self.supervisor.clone(),
            estimator: self.estimator.clone(),
            sensors: SensorSpec {
                length_std_m: self.sensors.length_std_m,
                pressure_std_pa: self.sensors.pressure_std_pa,
            },
            shaping: self.shaping.clone(),
            path: self.operator.path().cloned(),
            worksite: self.worksite.clone(),
        }
    }

    /// The number of control steps of the operator's script, at most [`MAX_STEPS`].
    ///
    /// # Errors
    /// A script longer than [`MAX_STEPS`] control intervals (the records of a run are kept in
    /// memory), naming the interval, the duration and the limit.
    pub fn steps(&self) -> Result<usize> {
        self.operator.steps(self.control_interval_s, MAX_STEPS)
    }
}

/// Most control steps a run of the library may have, whatever the command line allows: 2 million
/// (11 hours at 20 ms; a run keeps one record of about 1 kB per step).
pub const MAX_STEPS: usize = 2_000_000;

/// A scenario with its files loaded and cross-checked: what a run needs.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The scenario.
    pub scenario: Scenario,
    /// The machine.
    pub robot: Robot,
    /// The hydraulics as the controller models them (the file as it is).
    pub nominal_hydraulics: HydraulicParameters,
    /// The hydraulics of the simulated plant (with `plant_changes`).
    pub plant_hydraulics: HydraulicParameters,
    /// Cylinder lengths at the start \[m\].
    pub initial_lengths: nalgebra::Vector4<f64>,
}

impl Setup {
    /// Loads the scenario at `path` and the files it names.
    /// An error about the scenario's own values (the initial lengths, the plant changes) names
    /// the scenario file; errors in the robot or hydraulics file name that file.
    pub fn load(path: &Path) -> Result<Self> {
        let scenario = Scenario::load(path)?;
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        Self::from_scenario(scenario, base).map_err(|e| match e {
            Error::Parse { .. }
            | Error::File(_)
            | Error::Hydraulics(hydro_model::Error::Parse { .. } | hydro_model::Error::File(_)) => {
                e
            }
            other => Error::Parse {
                source_name: path.display().to_string(),
                message: other.to_string(),
            },
        })
    }

    /// Loads the files named by `scenario`, relative to `base`, and checks that they fit
    /// together: four actuators whose strokes equal the robot's L_max - L_min, and initial
    /// lengths inside the strokes.
    pub fn from_scenario(scenario: Scenario, base: &Path) -> Result<Self> {
        scenario.validate()?;
        let robot_path = base.join(&scenario.robot);
        let robot = Robot::load(&robot_path).map_err(|e| match e {
            arm_kinematics::Error::File(e) => Error::File(e),
            // The file's name once: `InFile` carries it already.
            arm_kinematics::Error::InFile { error, .. } => Error::Parse {
                source_name: robot_path.display().to_string(),
                message: error.to_string(),
            },
            other => Error::Parse {
                source_name: robot_path.display().to_string(),
                message: other.to_string(),
            },
        })?;
        let hydraulics_path = base.join(&scenario.hydraulics);
        let nominal_hydraulics = HydraulicParameters::from_ron_file(&hydraulics_path)?;
        let source = hydraulics_path.display().to_string();
        if nominal_hydraulics.actuators.len() != 4 {
            return Err(Error::Parse {
                source_name: source,
                message: format!(
                    "actuators: the arm has 4 cylinders, the file describes {}",
                    nominal_hydraulics.actuators.len()
                ),
            });
        }
        let (l_min, l_max) = (robot.cylinder_min(), robot.cylinder_max());
        for (i, a) in nominal_hydraulics.actuators.iter().enumerate() {
            let stroke = l_max[i] - l_min[i];
            if (a.cylinder.stroke - stroke).abs() > 1e-9 {
                return Err(Error::Parse {
                    source_name: source,
                    message: format!(
                        "actuators[{i}].cylinder.stroke = {} m, but the robot's cylinder {} has L_max - L_min = {stroke} m",
                        a.cylinder.stroke,
                        i + 1
                    ),
                });
            }
        }
        let mut plant_hydraulics = nominal_hydraulics.clone();
        for (name, value) in &scenario.plant_changes {
            plant_hydraulics.set_table_3_1(name, *value)?;
        }
        plant_hydraulics.validate().map_err(|e| Error::Invalid {
            field: "plant_changes".into(),
            value: f64::NAN,
            expected: e.to_string(),
        })?;
        let initial_lengths = match scenario.initial_lengths_m {
            Some(l) => nalgebra::Vector4::from(l),
            None => robot.home_lengths(),
        };
        for i in 0..4 {
            if !(initial_lengths[i] >= l_min[i] && initial_lengths[i] <= l_max[i]) {
                return Err(Error::invalid(
                    format!("initial_lengths_m[{i}]"),
                    initial_lengths[i],
                    format!(
                        "a length inside cylinder {}'s stroke [{}, {}] m",
                        i + 1,
                        l_min[i],
                        l_max[i]
                    ),
                ));
            }
        }
        let setup = Self {
            scenario,
            robot,
            nominal_hydraulics,
            plant_hydraulics,
            initial_lengths,
        };
        crate::capacity::check(
            &setup.robot,
            setup.initial_lengths,
            &setup.plant_hydraulics,
            &setup.scenario.hydraulics,
            &setup.scenario.faults,
        )?;
        Ok(setup)
    }
}
