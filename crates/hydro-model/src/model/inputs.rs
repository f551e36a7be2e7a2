//! The model's inputs over a control interval ([`Inputs`]) and their checks.

use crate::error::{Error, Result};
use crate::load::check_load_shape;

/// Offsets of the pressure readings that one flow-controlled valve's feed-forward uses
/// (eqs 2.15, 3.9-3.10): the valve computes its spool reference from the *measured* drop
/// `(P_s + supply_pressure) - (P_C1 + cap_pressure)` while extending and
/// `(P_s + supply_pressure) - (P_C2 + rod_pressure)` while retracting. The offsets enter
/// nothing else: the orifice flows, the load sensing and every output pressure are the true
/// ones. Sensor noise drawn once per control interval is such an offset. Default zero.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PressureSensorOffsets {
    /// Error of the supply pressure reading, measured minus true \[Pa\].
    pub supply_pressure: f64,
    /// Error of the cap-side (P_C1) reading, measured minus true \[Pa\].
    pub cap_pressure: f64,
    /// Error of the rod-side (P_C2) reading, measured minus true \[Pa\].
    pub rod_pressure: f64,
}

/// The plant's inputs, held constant over a control interval (zero-order hold).
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    /// One command per valve: spool reference x_v,ref \[m\] for
    /// [`crate::params::ValveControl::SpoolPosition`], flow reference Q_v,ref [m^3/s] for [`crate::params::ValveControl::Flow`].
    pub valve_commands: Vec<f64>,
    /// External force F_ext on each piston rod \[N\]; positive opposes extension (eq 3.2).
    pub external_forces: Vec<f64>,
    /// Offsets of the pressure readings of each valve's feed-forward \[Pa\] (flow-controlled
    /// valves only; a spool-position-controlled valve measures nothing). Default zero.
    pub pressure_offsets: Vec<PressureSensorOffsets>,
    /// Mass matrix M_load of a rigid load on the rods \[kg\], column-major N x N, symmetric, with
    /// `diag(m_p) + M_load` positive definite ([`crate::load`]). Empty (the default) means no
    /// load: each piston obeys eq 3.2 alone.
    pub load_mass: Vec<f64>,
    /// Whether the lock valves of the actuators that have them
    /// ([`crate::params::ActuatorParameters::lock_valves`]) are closed, sealing their chambers
    /// from their valve sections (a safe stop's second channel). Default false (open).
    pub work_lines_locked: bool,
}

impl Inputs {
    /// All-zero inputs for `n` actuators, no load (with room for an `n x n` load matrix).
    pub fn zeros(n: usize) -> Self {
        Self {
            valve_commands: vec![0.0; n],
            external_forces: vec![0.0; n],
            pressure_offsets: vec![PressureSensorOffsets::default(); n],
            load_mass: Vec::with_capacity(n * n),
            work_lines_locked: false,
        }
    }

    /// Whether a rigid load couples the pistons (a non-empty [`Self::load_mass`]).
    pub fn has_load(&self) -> bool {
        !self.load_mass.is_empty()
    }

    /// Checks lengths and finiteness of every input and the symmetry of the load matrix;
    /// errors name the entry. Positive definiteness of `diag(m_p) + M_load` needs the piston
    /// masses: [`super::HydraulicModel::validate_inputs`] checks everything.
    pub fn validate(&self, n: usize) -> Result<()> {
        validate_inputs(&self.valve_commands, &self.external_forces, n)?;
        validate_pressure_offsets(&self.pressure_offsets, n)?;
        let scale = if self.load_mass.len() == n * n {
            (0..n)
                .map(|i| self.load_mass[i * n + i].abs())
                .fold(0.0f64, f64::max)
        } else {
            0.0
        };
        check_load_shape(&self.load_mass, n, scale)
    }
}

/// Checks that both input slices have `n` finite entries, without allocating; errors name the
/// entry.
pub fn validate_inputs(valve_commands: &[f64], external_forces: &[f64], n: usize) -> Result<()> {
    for (name, values) in [
        ("valve_commands", valve_commands),
        ("external_forces", external_forces),
    ] {
        if values.len() != n {
            return Err(Error::InvalidInput {
                field: name.to_owned(),
                value: values.len() as f64,
                reason: "length must equal the number of actuators",
            });
        }
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::InvalidInput {
                field: format!("{name}[{i}]"),
                value: *v,
                reason: "must be finite",
            });
        }
    }
    Ok(())
}

/// Checks that `offsets` has `n` entries, all finite, without allocating; errors name the
/// entry, for example `pressure_offsets[2].rod_pressure`.
pub fn validate_pressure_offsets(offsets: &[PressureSensorOffsets], n: usize) -> Result<()> {
    if offsets.len() != n {
        return Err(Error::InvalidInput {
            field: "pressure_offsets".into(),
            value: offsets.len() as f64,
            reason: "length must equal the number of actuators",
        });
    }
    for (i, o) in offsets.iter().enumerate() {
        for (name, value) in [
            ("supply_pressure", o.supply_pressure),
            ("cap_pressure", o.cap_pressure),
            ("rod_pressure", o.rod_pressure),
        ] {
            if !value.is_finite() {
                return Err(Error::InvalidInput {
                    field: format!("pressure_offsets[{i}].{name}"),
                    value,
                    reason: "must be finite",
                });
            }
        }
    }
    Ok(())
}
