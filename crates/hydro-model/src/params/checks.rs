//! The field checks of [`super::HydraulicParameters::validate`]: each part's values in their
//! physical domain (positive areas and masses, fractions in range, openings smaller than the
//! largest) and within plausibility bounds beyond any hydraulic machine.

use super::{CylinderParameters, EntrainedAirParameters, PortValveParameters, ValveParameters};
use crate::error::{Error, Result, non_negative, positive};

/// `value` in `[min, max]` (`config_io::field::within`): a plausibility bound beyond any hydraulic machine, not a design
/// limit (a 1e12 kg piston or a 1e-12 s valve is a typing slip, and it would run as a machine).
pub(super) fn within(
    field: &str,
    value: f64,
    min: f64,
    max: f64,
    reason: &'static str,
) -> Result<()> {
    config_io::field::within(field, value, min, max, reason)?;
    Ok(())
}

/// The plausibility bounds of [`within`], with their messages.
pub(super) const PISTON_MASS: (f64, f64, &str) =
    (0.0, 1.0e4, "must be at most 1e4 kg (a physical piston)");
pub(super) const TIME_CONSTANT: (f64, f64, &str) = (
    1.0e-4,
    10.0,
    "must be within 1e-4 s and 10 s (a physical valve or pump)",
);
/// A valve's or the pump's time constant: > 0 and within [`TIME_CONSTANT`].
pub(super) fn time_constant(field: &str, value: f64) -> Result<()> {
    positive(field, value)?;
    let (lo, hi, why) = TIME_CONSTANT;
    within(field, value, lo, hi, why)
}

/// A piston's mass: > 0 and within [`PISTON_MASS`].
pub(super) fn piston_mass(field: &str, value: f64) -> Result<()> {
    positive(field, value)?;
    let (lo, hi, why) = PISTON_MASS;
    within(field, value, lo, hi, why)
}

pub(super) const SUPPLY_PRESSURE: (f64, f64, &str) = (
    f64::NEG_INFINITY,
    1.0e8,
    "must be at most 1e8 Pa, 1000 bar (a physical pump)",
);

pub(super) fn validate_cylinder(prefix: &str, c: &CylinderParameters) -> Result<()> {
    let f = |name: &str| format!("{prefix}.{name}");
    positive(&f("cap_area"), c.cap_area)?;
    positive(&f("rod_side_area"), c.rod_side_area)?;
    if c.rod_side_area >= c.cap_area {
        return Err(Error::InvalidParameter {
            field: f("rod_side_area"),
            value: c.rod_side_area,
            reason: "must be smaller than cap_area (the rod takes part of the piston)".into(),
        });
    }
    positive(&f("stroke"), c.stroke)?;
    positive(&f("dead_volume"), c.dead_volume)?;
    piston_mass(&f("piston_mass"), c.piston_mass)?;
    non_negative(&f("viscous_damping"), c.viscous_damping)?;
    non_negative(&f("coulomb_friction"), c.coulomb_friction)?;
    non_negative(&f("leakage"), c.leakage)?;
    positive(&f("friction_smoothing"), c.friction_smoothing)?;
    positive(&f("end_stop.stiffness"), c.end_stop.stiffness)?;
    non_negative(&f("end_stop.damping"), c.end_stop.damping)?;
    positive(&f("end_stop.transition"), c.end_stop.transition)?;
    if c.end_stop.transition >= 0.01 * c.stroke {
        return Err(Error::InvalidParameter {
            field: f("end_stop.transition"),
            value: c.end_stop.transition,
            reason: "must be below 1 % of the stroke".into(),
        });
    }
    Ok(())
}

pub(super) fn validate_air(air: &EntrainedAirParameters, tank_pressure: f64) -> Result<()> {
    let f = |name: &str| format!("fluid.entrained_air.{name}");
    if !(air.air_fraction.is_finite() && air.air_fraction > 0.0 && air.air_fraction < 1.0) {
        return Err(Error::InvalidParameter {
            field: f("air_fraction"),
            value: air.air_fraction,
            reason: "must be in (0, 1)".into(),
        });
    }
    if !(air.polytropic_index.is_finite() && (1.0..=1.4).contains(&air.polytropic_index)) {
        return Err(Error::InvalidParameter {
            field: f("polytropic_index"),
            value: air.polytropic_index,
            reason: "must be in [1, 1.4] (isothermal to adiabatic air)".into(),
        });
    }
    positive(&f("atmospheric_pressure"), air.atmospheric_pressure)?;
    non_negative(&f("cavitation_pressure"), air.cavitation_pressure)?;
    if air.cavitation_pressure >= air.atmospheric_pressure + tank_pressure {
        return Err(Error::InvalidParameter {
            field: f("cavitation_pressure"),
            value: air.cavitation_pressure,
            reason: "must be below the absolute tank pressure (atmospheric_pressure + pump.tank_pressure)".into(),
        });
    }
    Ok(())
}

pub(super) fn validate_port_valves(prefix: &str, v: &PortValveParameters) -> Result<()> {
    for (name, valve) in [
        ("relief", &v.relief),
        ("anti_cavitation", &v.anti_cavitation),
    ] {
        if let Some(c) = valve {
            let f = |field: &str| format!("{prefix}.{name}.{field}");
            positive(&f("cracking_pressure"), c.cracking_pressure)?;
            positive(&f("pressure_override"), c.pressure_override)?;
            positive(&f("rated_flow"), c.rated_flow)?;
        }
    }
    Ok(())
}

pub(super) fn validate_valve(prefix: &str, v: &ValveParameters) -> Result<()> {
    let f = |name: &str| format!("{prefix}.{name}");
    time_constant(&f("time_constant"), v.time_constant)?;
    positive(&f("discharge_coefficient"), v.discharge_coefficient)?;
    positive(&f("area_gradient"), v.area_gradient)?;
    positive(&f("max_opening"), v.max_opening)?;
    positive(
        &f("laminar_transition_pressure"),
        v.laminar_transition_pressure,
    )?;
    positive(
        &f("feed_forward_min_pressure_drop"),
        v.feed_forward_min_pressure_drop,
    )?;
    positive(&f("load_sense_opening"), v.load_sense_opening)?;
    if v.load_sense_opening >= v.max_opening {
        return Err(Error::InvalidParameter {
            field: f("load_sense_opening"),
            value: v.load_sense_opening,
            reason: "must be smaller than max_opening".into(),
        });
    }
    if !(v.area_fraction.is_finite() && v.area_fraction > 0.0 && v.area_fraction <= 1.0) {
        return Err(Error::InvalidParameter {
            field: f("area_fraction"),
            value: v.area_fraction,
            reason: "must be in (0, 1]".into(),
        });
    }
    if let Some(x) = v.stuck_spool
        && !(x.is_finite() && (-1.0..=1.0).contains(&x))
    {
        return Err(Error::InvalidParameter {
            field: f("stuck_spool"),
            value: x,
            reason: "must be a fraction of the largest opening in [-1, 1]".into(),
        });
    }
    if !(v.internal_leakage.is_finite() && v.internal_leakage >= 0.0) {
        return Err(Error::InvalidParameter {
            field: f("internal_leakage"),
            value: v.internal_leakage,
            reason: "must be a finite conductance >= 0".into(),
        });
    }
    Ok(())
}
