//! The checks of a fault ([`Fault::validate`]): its timing, then the fields of its kind, each
//! refusal naming the field's path in the scenario and what would have been accepted.

use super::{Fault, FaultKind, N, PressureFailure, PressureSensorId};
use crate::error::{Error, Result};

impl Fault {
    /// Checks the fault; `field` is its path in the scenario (e.g. `faults[2]`).
    pub fn validate(&self, field: &str) -> Result<()> {
        if !(self.start_s.is_finite() && self.start_s >= 0.0) {
            return Err(Error::invalid(
                format!("{field}.start_s"),
                self.start_s,
                "a finite time >= 0 s",
            ));
        }
        if let Some(d) = self.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return Err(Error::invalid(
                format!("{field}.duration_s"),
                d,
                "a finite duration > 0 s, or None for the rest of the run",
            ));
        }
        self.kind
            .check_fields(&format!("{field}.kind.{}", self.kind.label()))
    }
}

impl FaultKind {
    /// Checks the kind's own fields; `kind` is its path (`faults[2].kind.SensorNan`).
    fn check_fields(&self, kind: &str) -> Result<()> {
        match self {
            Self::SensorNan { cylinder: c }
            | Self::SensorStuck { cylinder: c }
            | Self::ValveReversed { cylinder: c } => cylinder(kind, *c),
            Self::SensorDropout { cylinder: c, every } => {
                cylinder(kind, *c)?;
                at_least_one(kind, "every", *every, "one sample in `every` is lost")
            }
            Self::SensorSpike {
                cylinder: c,
                offset_m,
            } => {
                cylinder(kind, *c)?;
                require(
                    offset_m.is_finite(),
                    kind,
                    "offset_m",
                    *offset_m,
                    "a finite offset in m",
                )
            }
            Self::SensorNoise { cylinder: c, std_m } => {
                cylinder(kind, *c)?;
                let ok = std_m.is_finite() && *std_m >= 0.0;
                require(
                    ok,
                    kind,
                    "std_m",
                    *std_m,
                    "a finite standard deviation >= 0 m",
                )
            }
            Self::ValveFlow {
                cylinder: c,
                fraction: f,
            } => {
                cylinder(kind, *c)?;
                fraction(kind, *f)
            }
            Self::PumpFlow { fraction: f } | Self::PumpPressure { fraction: f } => {
                fraction(kind, *f)
            }
            Self::ToolLoad { mass_kg } => {
                let ok = mass_kg.is_finite() && *mass_kg >= 0.0;
                require(ok, kind, "mass_kg", *mass_kg, "a finite mass >= 0 kg")
            }
            Self::OperatorCommand { .. } | Self::LinkLost | Self::CommandFrozen => Ok(()),
            Self::OperatorReversal { velocity } => finite_entries(
                kind,
                velocity,
                "a finite amplitude (use OperatorCommand for NaN or inf)",
            ),
            Self::StickStuck { velocity } => finite_entries(
                kind,
                velocity,
                "a finite reading (use OperatorCommand for NaN or inf)",
            ),
            Self::SensorBias {
                cylinder: c,
                offset_m: v,
            } => {
                cylinder(kind, *c)?;
                finite(kind, "offset_m", *v)
            }
            Self::SensorDrift {
                cylinder: c,
                rate_m_s: v,
            } => {
                cylinder(kind, *c)?;
                finite(kind, "rate_m_s", *v)
            }
            Self::SensorGain { cylinder: c, gain } => {
                cylinder(kind, *c)?;
                let ok = gain.is_finite() && *gain > 0.0;
                require(ok, kind, "gain", *gain, "a finite number > 0")
            }
            Self::PressureSensor { sensor, failure } => pressure_sensor(kind, *sensor, failure),
            Self::ValveStuck {
                cylinder: c,
                position,
            } => {
                cylinder(kind, *c)?;
                let ok = position.is_finite() && (-1.0..=1.0).contains(position);
                let expected = "a fraction of the largest opening in [-1, 1]";
                require(ok, kind, "position", *position, expected)
            }
            Self::ValveSlow {
                cylinder: c,
                factor,
            } => {
                cylinder(kind, *c)?;
                let ok = factor.is_finite() && *factor >= 1.0 && *factor <= 1e6;
                let expected = "a factor on the spool's time constant in [1, 1e6]";
                require(ok, kind, "factor", *factor, expected)
            }
            Self::ValveLeak {
                cylinder: c,
                conductance: v,
            } => leak(kind, *c, "conductance", *v),
            Self::CylinderLeak {
                cylinder: c,
                leakage: v,
            } => leak(kind, *c, "leakage", *v),
            Self::SolverLimits {
                time_limit_s,
                max_iterations,
                every,
            } => solver_limits(kind, *time_limit_s, *max_iterations, *every),
        }
    }
}

/// `Ok` where `ok`, else the refusal of `{kind}.{name}` = `value`, `expected` accepted.
fn require(ok: bool, kind: &str, name: &str, value: f64, expected: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(format!("{kind}.{name}"), value, expected))
    }
}

/// A cylinder number 1 to 4.
fn cylinder(kind: &str, c: usize) -> Result<()> {
    let ok = (1..=N).contains(&c);
    require(ok, kind, "cylinder", c as f64, "a cylinder number 1 to 4")
}

/// A finite number.
fn finite(kind: &str, name: &str, v: f64) -> Result<()> {
    require(v.is_finite(), kind, name, v, "a finite number")
}

/// A fraction in (0, 1].
fn fraction(kind: &str, v: f64) -> Result<()> {
    let ok = v.is_finite() && v > 0.0 && v <= 1.0;
    require(ok, kind, "fraction", v, "a fraction in (0, 1]")
}

/// A count of at least 1; `meaning` says what it counts.
fn at_least_one(kind: &str, name: &str, count: usize, meaning: &str) -> Result<()> {
    require(
        count != 0,
        kind,
        name,
        0.0,
        &format!("at least 1 ({meaning})"),
    )
}

/// Every entry of a command finite (`{kind}.velocity[j]` names the first that is not).
fn finite_entries(kind: &str, velocity: &[f64; 3], expected: &str) -> Result<()> {
    for (j, v) in velocity.iter().enumerate() {
        require(v.is_finite(), kind, &format!("velocity[{j}]"), *v, expected)?;
    }
    Ok(())
}

/// A leakage coefficient in (0, 1e-9] m^3/(Pa s) on a cylinder.
fn leak(kind: &str, c: usize, name: &str, v: f64) -> Result<()> {
    cylinder(kind, c)?;
    let ok = v.is_finite() && v > 0.0 && v <= 1e-9;
    let expected =
        "a leakage coefficient in (0, 1e-9] m^3/(Pa s) (1e-9 passes 10 L/min at 1.7 bar)";
    require(ok, kind, name, v, expected)
}

/// A pressure transducer that exists and its failure's figures.
fn pressure_sensor(kind: &str, sensor: PressureSensorId, failure: &PressureFailure) -> Result<()> {
    if let Some(c) = sensor.cylinder() {
        let ok = (1..=N).contains(&c);
        require(ok, kind, "sensor", c as f64, "a cylinder number 1 to 4")?;
    }
    match failure {
        PressureFailure::Bias { offset_pa } => finite(kind, "failure.offset_pa", *offset_pa),
        PressureFailure::Noise { std_pa } => {
            let ok = std_pa.is_finite() && *std_pa >= 0.0;
            let expected = "a finite standard deviation >= 0 Pa";
            require(ok, kind, "failure.std_pa", *std_pa, expected)
        }
        PressureFailure::Dropout { every } => at_least_one(
            kind,
            "failure.every",
            *every,
            "one sample in `every` is lost",
        ),
        _ => Ok(()),
    }
}

/// The solver limits of one solve in `every`: a time limit > 0 s, at least one iteration.
fn solver_limits(
    kind: &str,
    time_limit_s: Option<f64>,
    max_iterations: Option<u32>,
    every: usize,
) -> Result<()> {
    at_least_one(
        kind,
        "every",
        every,
        "the limits apply to one solve in `every`",
    )?;
    if let Some(t) = time_limit_s {
        require(
            t.is_finite() && t > 0.0,
            kind,
            "time_limit_s",
            t,
            "a finite time limit > 0 s",
        )?;
    }
    let ok = max_iterations != Some(0);
    require(ok, kind, "max_iterations", 0.0, "at least 1 iteration")
}
