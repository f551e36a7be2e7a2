//! The safety matrix's file format ([`SafetyMatrix`], `scenarios/safety/matrix.ron`): the
//! controllers to run, the operating points, and the failure-mode table (the FMEA of
//! `docs/safety.md`): per component and failure mode, the magnitudes to inject and what the
//! table says of it (the effect, the detection mechanism and its threshold, the reaction and
//! its time budget). [`FailureMode::fault`] turns one entry, instance and magnitude into the
//! scenario's [`FaultKind`].

use std::path::Path;

use serde::{Deserialize, Serialize};
use sim_harness::fault::{Fault, FaultKind, PressureFailure, PressureSensorId};
use sim_harness::operator::OperatorScript;

use crate::error::{Error, Result};

/// Largest matrix file read \[bytes\].
const MAX_FILE_BYTES: u64 = 4 << 20;

/// Most rows a matrix may expand to (checked before anything runs).
pub const MAX_ROWS: usize = 200_000;

/// The safety matrix (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyMatrix {
    /// The controllers, each by a base scenario (the machine, its sensors and the controller's
    /// settings; its operator script and faults are replaced by each row's).
    pub controllers: Vec<ControllerCase>,
    /// Where the machine is when the fault strikes.
    pub operating_points: Vec<OperatingPoint>,
    /// The failure-mode table.
    pub failure_modes: Vec<FailureMode>,
    /// What the matrix requires of a row.
    #[serde(default)]
    pub limits: Limits,
}

/// One controller of the matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerCase {
    /// Its name in the rows (`cascade`, `unified`).
    pub name: String,
    /// Its base scenario, relative to the matrix file.
    pub scenario: String,
}

/// An operating point: the operator's script, where the machine starts, and when the fault
/// strikes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatingPoint {
    /// Its name in the rows (`rest`, `slow`, ...).
    pub name: String,
    /// What it is, for the report.
    #[serde(default)]
    pub description: String,
    /// The operator's script.
    pub operator: OperatorScript,
    /// When the fault starts \[s\].
    pub fault_start_s: f64,
    /// How long it lasts \[s\] (`None`: to the end of the run).
    #[serde(default)]
    pub fault_duration_s: Option<f64>,
    /// The start lengths \[m\] (`None`: the base scenario's).
    #[serde(default)]
    pub initial_lengths_m: Option<[f64; 4]>,
    /// Another robot file, relative to the base scenarios (`None`: theirs).
    #[serde(default)]
    pub robot: Option<String>,
    /// Events that belong to the operating point and are no fault (a payload landing on the
    /// tool), in every one of its rows.
    #[serde(default)]
    pub events: Vec<Fault>,
    /// A benign transient: only its fault-free rows run (the false-stop check).
    #[serde(default)]
    pub fault_free_only: bool,
}

/// What the matrix requires of a row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest distance of the tool from the commanded path \[m\]; a run without supervision
    /// that leaves it is dangerous. Default 0.03.
    pub deviation_m: f64,
    /// Largest motion with the operator's sticks neutral \[m\]; beyond it, dangerous. Default
    /// 0.01.
    pub neutral_motion_m: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            deviation_m: 0.03,
            neutral_motion_m: 0.01,
        }
    }
}

/// A component class of the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Component {
    /// A cylinder's length sensor (instances: cylinders 1 to 4).
    LengthSensor,
    /// A pressure transducer (instances: cap 1-4, rod 1-4, the valves' supply, the
    /// controller's supply and load sense).
    PressureSensor,
    /// A cylinder's valve (instances: 1 to 4).
    Valve,
    /// A cylinder (instances: 1 to 4).
    Cylinder,
    /// The pump.
    Pump,
    /// The operator's remote and its link (instances of a stuck stick: the x, z and pitch
    /// sticks).
    OperatorLink,
    /// The controller's computer.
    Controller,
}

/// A failure mode. Which apply to which [`Component`], and what the magnitude means, is in
/// [`FailureMode::fault`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Mode {
    /// A sensor reads NaN.
    Nan,
    /// A sensor's samples are lost (magnitude: one in `every`).
    Dropout,
    /// A sensor is stuck at its value.
    Stuck,
    /// A sensor's reading is offset (magnitude: m or Pa).
    Bias,
    /// A length sensor drifts (magnitude: m/s).
    Drift,
    /// A length sensor's scale is off (magnitude: the factor).
    Gain,
    /// A sensor is noisy (magnitude: the total standard deviation, m or Pa).
    Noise,
    /// A valve's spool is jammed (magnitude: the position, a fraction of the largest opening).
    Jammed,
    /// A valve's polarity is reversed.
    Reversed,
    /// A valve's spool is slow (magnitude: the factor on its time constant).
    Slow,
    /// A valve's spool lands leak (magnitude: the conductance, m^3/(Pa s)).
    Leak,
    /// A piston seal leaks (magnitude: the added leakage, m^3/(Pa s)).
    SealLeak,
    /// The pump loses displacement (magnitude: the fraction left).
    DisplacementLoss,
    /// The pump's pressure collapses (magnitude: the fraction of its setting left).
    PressureCollapse,
    /// The link's telegrams stop arriving.
    LinkLost,
    /// The remote's stick readings freeze.
    Frozen,
    /// A stick signal is stuck (magnitude: its reading, m/s or rad/s).
    StickStuck,
    /// The controller's solver is slower than its deadline allows (magnitude: the iterations
    /// it gets per step).
    SolverSlowdown,
}

/// One entry of the failure-mode table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailureMode {
    /// The component class.
    pub component: Component,
    /// The failure mode.
    pub mode: Mode,
    /// The magnitudes to inject, from the smallest dangerous one upwards (none for a mode
    /// without one).
    #[serde(default)]
    pub magnitudes: Vec<f64>,
    /// Which instances of the component (0-based positions in [`Component::instances`]);
    /// `None`: all.
    #[serde(default)]
    pub instances: Option<Vec<usize>>,
    /// The effect without supervision (the matrix measures it).
    pub effect: String,
    /// The detection mechanism.
    pub detection: String,
    /// The threshold and its argument (the noise floor, the worst benign transient).
    pub threshold: String,
    /// The reaction (bridge, hold, limit, or which stop).
    pub reaction: String,
    /// The time budget from the fault to the reaction \[s\].
    pub budget_s: f64,
}

impl Component {
    /// The instances of the component, by name.
    pub fn instances(self, mode: Mode) -> Vec<String> {
        match self {
            Self::LengthSensor | Self::Valve | Self::Cylinder => {
                (1..=4).map(|c| format!("cylinder {c}")).collect()
            }
            Self::PressureSensor => pressure_sensors().iter().map(|s| s.name()).collect(),
            Self::OperatorLink if mode == Mode::StickStuck => ["x stick", "z stick", "pitch stick"]
                .map(String::from)
                .to_vec(),
            Self::Pump | Self::OperatorLink | Self::Controller => vec![String::new()],
        }
    }

    /// A name for people.
    pub fn name(self) -> &'static str {
        match self {
            Self::LengthSensor => "length sensor",
            Self::PressureSensor => "pressure sensor",
            Self::Valve => "valve",
            Self::Cylinder => "cylinder",
            Self::Pump => "pump",
            Self::OperatorLink => "operator link",
            Self::Controller => "controller",
        }
    }
}

/// The pressure transducers, in the order of [`Component::instances`].
pub fn pressure_sensors() -> Vec<PressureSensorId> {
    let mut out: Vec<PressureSensorId> = (1..=4).map(PressureSensorId::Cap).collect();
    out.extend((1..=4).map(PressureSensorId::Rod));
    out.extend([
        PressureSensorId::ValveSupply,
        PressureSensorId::Supply,
        PressureSensorId::LoadSense,
    ]);
    out
}

impl Mode {
    /// A name for people.
    pub fn name(self) -> &'static str {
        match self {
            Self::Nan => "NaN",
            Self::Dropout => "dropout",
            Self::Stuck => "stuck",
            Self::Bias => "bias",
            Self::Drift => "drift",
            Self::Gain => "gain error",
            Self::Noise => "noise",
            Self::Jammed => "jammed spool",
            Self::Reversed => "reversed polarity",
            Self::Slow => "slow spool",
            Self::Leak => "internal leak",
            Self::SealLeak => "piston seal leak",
            Self::DisplacementLoss => "displacement loss",
            Self::PressureCollapse => "pressure collapse",
            Self::LinkLost => "telegrams stop",
            Self::Frozen => "frozen readings",
            Self::StickStuck => "stick signal stuck",
            Self::SolverSlowdown => "solver slowdown",
        }
    }

    /// Whether the mode takes a magnitude.
    pub fn has_magnitude(self) -> bool {
        !matches!(
            self,
            Self::Nan | Self::Stuck | Self::Reversed | Self::LinkLost | Self::Frozen
        )
    }
}

impl FailureMode {
    /// The unit of the magnitude of this entry, for reports.
    pub fn unit(&self) -> &'static str {
        match (self.component, self.mode) {
            (Component::LengthSensor, Mode::Bias | Mode::Noise) => "m",
            (Component::LengthSensor, Mode::Drift) => "m/s",
            (Component::PressureSensor, Mode::Bias | Mode::Noise) => "Pa",
            (_, Mode::Dropout) => "1 in n",
            (_, Mode::Gain | Mode::Slow) => "factor",
            (_, Mode::Jammed | Mode::DisplacementLoss | Mode::PressureCollapse) => "fraction",
            (_, Mode::Leak | Mode::SealLeak) => "m^3/(Pa s)",
            (_, Mode::StickStuck) => "m/s or rad/s",
            (_, Mode::SolverSlowdown) => "iterations",
            _ => "",
        }
    }

    /// The scenario's fault for instance `instance` (a position in
    /// [`Component::instances`]) at `magnitude` (ignored by a mode without one).
    ///
    /// # Errors
    /// A mode that does not apply to the component, or an instance out of range (the entry
    /// named as `failure_modes[index]`).
    pub fn fault(&self, index: usize, instance: usize, magnitude: f64) -> Result<FaultKind> {
        let field = format!("failure_modes[{index}]");
        let instances = self.component.instances(self.mode).len();
        if instance >= instances {
            return Err(Error::Invalid {
                field: format!("{field}.instances"),
                value: instance as f64,
                expected: format!("an instance 0 to {}", instances - 1),
            });
        }
        let cylinder = instance + 1;
        let m = magnitude;
        let kind = match (self.component, self.mode) {
            (Component::LengthSensor, Mode::Nan) => FaultKind::SensorNan { cylinder },
            (Component::LengthSensor, Mode::Dropout) => FaultKind::SensorDropout {
                cylinder,
                every: count(&field, m)?,
            },
            (Component::LengthSensor, Mode::Stuck) => FaultKind::SensorStuck { cylinder },
            (Component::LengthSensor, Mode::Bias) => FaultKind::SensorBias {
                cylinder,
                offset_m: m,
            },
            (Component::LengthSensor, Mode::Drift) => FaultKind::SensorDrift {
                cylinder,
                rate_m_s: m,
            },
            (Component::LengthSensor, Mode::Gain) => FaultKind::SensorGain { cylinder, gain: m },
            (Component::LengthSensor, Mode::Noise) => FaultKind::SensorNoise { cylinder, std_m: m },
            (Component::PressureSensor, mode) => FaultKind::PressureSensor {
                sensor: pressure_sensors()[instance],
                failure: match mode {
                    Mode::Stuck => PressureFailure::Stuck,
                    Mode::Bias => PressureFailure::Bias { offset_pa: m },
                    Mode::Noise => PressureFailure::Noise { std_pa: m },
                    Mode::Nan => PressureFailure::NonFinite,
                    Mode::Dropout => PressureFailure::Dropout {
                        every: count(&field, m)?,
                    },
                    _ => return Err(not_applicable(&field, self)),
                },
            },
            (Component::Valve, Mode::Jammed) => FaultKind::ValveStuck {
                cylinder,
                position: m,
            },
            (Component::Valve, Mode::Reversed) => FaultKind::ValveReversed { cylinder },
            (Component::Valve, Mode::Slow) => FaultKind::ValveSlow {
                cylinder,
                factor: m,
            },
            (Component::Valve, Mode::Leak) => FaultKind::ValveLeak {
                cylinder,
                conductance: m,
            },
            (Component::Cylinder, Mode::SealLeak) => FaultKind::CylinderLeak {
                cylinder,
                leakage: m,
            },
            (Component::Pump, Mode::DisplacementLoss) => FaultKind::PumpFlow { fraction: m },
            (Component::Pump, Mode::PressureCollapse) => FaultKind::PumpPressure { fraction: m },
            (Component::OperatorLink, Mode::LinkLost) => FaultKind::LinkLost,
            (Component::OperatorLink, Mode::Frozen) => FaultKind::CommandFrozen,
            (Component::OperatorLink, Mode::StickStuck) => {
                let mut velocity = [0.0; 3];
                velocity[instance] = m;
                FaultKind::StickStuck { velocity }
            }
            (Component::Controller, Mode::SolverSlowdown) => FaultKind::SolverLimits {
                time_limit_s: None,
                max_iterations: Some(count(&field, m)? as u32),
                every: 1,
            },
            _ => return Err(not_applicable(&field, self)),
        };
        Ok(kind)
    }
}

fn not_applicable(field: &str, mode: &FailureMode) -> Error {
    Error::Invalid {
        field: format!("{field}.mode"),
        value: f64::NAN,
        expected: format!(
            "a failure mode of a {} (`{}` does not apply)",
            mode.component.name(),
            mode.mode.name()
        ),
    }
}

fn count(field: &str, m: f64) -> Result<usize> {
    if m.is_finite() && (1.0..=1e6).contains(&m) && m.fract() == 0.0 {
        Ok(m as usize)
    } else {
        Err(Error::Invalid {
            field: format!("{field}.magnitudes"),
            value: m,
            expected: "a whole number 1 to 1e6".into(),
        })
    }
}

impl SafetyMatrix {
    /// Loads and checks the matrix at `path`.
    ///
    /// # Errors
    /// A file that cannot be read or parsed, or a field outside its domain (named).
    pub fn load(path: &Path) -> Result<Self> {
        let text = config_io::read_text(path, MAX_FILE_BYTES)?;
        let matrix: Self = config_io::from_ron_str(&text, &path.display().to_string())?;
        matrix.validate().map_err(|e| Error::Parse {
            source_name: path.display().to_string(),
            message: e.to_string(),
        })?;
        Ok(matrix)
    }

    /// Checks every entry: names unique, times finite, every failure mode applicable with
    /// valid magnitudes and instances, and the number of rows bounded.
    ///
    /// # Errors
    /// The first field outside its domain (named).
    pub fn validate(&self) -> Result<()> {
        if self.controllers.is_empty() {
            return Err(Error::Invalid {
                field: "controllers".into(),
                value: 0.0,
                expected: "at least one controller".into(),
            });
        }
        unique(
            "controllers",
            self.controllers.iter().map(|c| c.name.as_str()),
        )?;
        unique(
            "operating_points",
            self.operating_points.iter().map(|p| p.name.as_str()),
        )?;
        for (i, p) in self.operating_points.iter().enumerate() {
            let field = format!("operating_points[{i}]");
            if !(p.fault_start_s.is_finite() && p.fault_start_s >= 0.0) {
                return Err(Error::Invalid {
                    field: format!("{field}.fault_start_s"),
                    value: p.fault_start_s,
                    expected: "a finite time >= 0 s".into(),
                });
            }
            if let Some(d) = p.fault_duration_s
                && !(d.is_finite() && d > 0.0)
            {
                return Err(Error::Invalid {
                    field: format!("{field}.fault_duration_s"),
                    value: d,
                    expected: "a finite duration > 0 s".into(),
                });
            }
        }
        for (name, v) in [
            ("limits.deviation_m", self.limits.deviation_m),
            ("limits.neutral_motion_m", self.limits.neutral_motion_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Invalid {
                    field: name.into(),
                    value: v,
                    expected: "a finite distance > 0 m".into(),
                });
            }
        }
        for (index, mode) in self.failure_modes.iter().enumerate() {
            let field = format!("failure_modes[{index}]");
            if mode.mode.has_magnitude() == mode.magnitudes.is_empty() {
                return Err(Error::Invalid {
                    field: format!("{field}.magnitudes"),
                    value: mode.magnitudes.len() as f64,
                    expected: if mode.mode.has_magnitude() {
                        format!("at least one magnitude for `{}`", mode.mode.name())
                    } else {
                        format!("none: `{}` takes no magnitude", mode.mode.name())
                    },
                });
            }
            if !(mode.budget_s.is_finite() && mode.budget_s >= 0.0) {
                return Err(Error::Invalid {
                    field: format!("{field}.budget_s"),
                    value: mode.budget_s,
                    expected: "a finite time >= 0 s".into(),
                });
            }
            for instance in self.instances(mode) {
                for magnitude in magnitudes(mode) {
                    let kind = mode.fault(index, instance, magnitude)?;
                    Fault {
                        start_s: 0.0,
                        duration_s: None,
                        kind,
                    }
                    .validate(&format!("{field}, magnitude {magnitude}"))?;
                }
            }
        }
        let rows = self.row_count();
        if rows > MAX_ROWS {
            return Err(Error::Invalid {
                field: "failure_modes".into(),
                value: rows as f64,
                expected: format!("a matrix of at most {MAX_ROWS} rows"),
            });
        }
        Ok(())
    }

    /// The instances a failure mode runs on (positions in [`Component::instances`]).
    pub fn instances(&self, mode: &FailureMode) -> Vec<usize> {
        let all = mode.component.instances(mode.mode).len();
        match &mode.instances {
            Some(list) => list.clone(),
            None => (0..all).collect(),
        }
    }

    /// The number of rows the matrix expands to: every failure mode on every instance, at
    /// every magnitude, at every operating point that takes faults, for every controller;
    /// and a fault-free row per operating point and controller.
    pub fn row_count(&self) -> usize {
        let faulted = self
            .operating_points
            .iter()
            .filter(|p| !p.fault_free_only)
            .count();
        let per_point: usize = self
            .failure_modes
            .iter()
            .map(|m| self.instances(m).len() * magnitudes(m).len())
            .sum();
        self.controllers.len() * (faulted * per_point + self.operating_points.len())
    }
}

/// The magnitudes a failure mode runs at: its list, or one placeholder for a mode without one.
pub fn magnitudes(mode: &FailureMode) -> Vec<f64> {
    if mode.magnitudes.is_empty() {
        vec![f64::NAN]
    } else {
        mode.magnitudes.clone()
    }
}

fn unique<'a>(field: &str, names: impl Iterator<Item = &'a str>) -> Result<()> {
    let mut seen = std::collections::BTreeSet::new();
    for (i, name) in names.enumerate() {
        if name.is_empty() || !seen.insert(name) {
            return Err(Error::Invalid {
                field: format!("{field}[{i}].name"),
                value: f64::NAN,
                expected: format!("a unique, non-empty name (`{name}`)"),
            });
        }
    }
    Ok(())
}
