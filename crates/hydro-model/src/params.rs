//! Parameters of the hydraulic system: fluid, load-sensing pump, and one cylinder with its valve
//! per actuator. SI units everywhere.
//!
//! The [`Default`] values are the thesis's single-actuator case: the constants of Table 3.2 and
//! the nominal values of the Table 3.1 ranges (arithmetic mean of min and max for linearly scaled
//! parameters, geometric mean for log-scaled ones). Fields the thesis does not give (end stops,
//! regularisation, fault knobs) have documented defaults and may be left out of a RON file;
//! the physical constants must be written out.
//!
//! Every struct rejects unknown fields, and [`HydraulicParameters::validate`] runs right after
//! loading: an impossible value is an [`Error::InvalidParameter`] naming the field and value.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, finite, non_negative, positive};

mod checks;
use checks::{
    SUPPLY_PRESSURE, piston_mass, time_constant, validate_air, validate_cylinder,
    validate_port_valves, validate_valve, within,
};

/// Properties of the hydraulic fluid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidParameters {
    /// Density rho [kg/m^3]. Table 3.2: 850.
    pub density: f64,
    /// Effective bulk modulus beta \[Pa\]. Table 3.1 nominal: 1.0e9 (range 0.5e9..1.5e9). With
    /// [`Self::entrained_air`] it is the pure liquid's modulus beta_l.
    pub bulk_modulus: f64,
    /// Free air entrained in the oil: the effective bulk modulus then depends on the pressure
    /// and vanishes at the cavitation pressure, which bounds every chamber pressure below
    /// ([`crate::fluid`]). Default `None`: the thesis's constant bulk modulus, with pressures
    /// unbounded below.
    #[serde(default)]
    pub entrained_air: Option<EntrainedAirParameters>,
}

impl Default for FluidParameters {
    fn default() -> Self {
        Self {
            density: 850.0,
            bulk_modulus: 1.0e9,
            entrained_air: None,
        }
    }
}

/// Entrained (undissolved) air in the oil and the pressure at which the oil cavitates
/// ([`crate::fluid`] gives the effective bulk modulus). Not in the thesis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EntrainedAirParameters {
    /// Volume of free air per volume of liquid at atmospheric pressure, alpha [-]. Typical
    /// mobile-hydraulic oil carries 0.1-1 %; suggested 0.005.
    pub air_fraction: f64,
    /// Polytropic index n of the air [-]: 1 isothermal (slow changes) to 1.4 adiabatic (fast).
    pub polytropic_index: f64,
    /// Absolute pressure of the model's zero \[Pa\]: the model's pressures (P_t = 0 in the
    /// thesis) are gauge pressures, so this is the atmospheric pressure, 101325.
    pub atmospheric_pressure: f64,
    /// Absolute pressure at which the oil cavitates (vapour and released gas), p_cav \[Pa\]: the
    /// chamber pressures stay above `cavitation_pressure - atmospheric_pressure` (gauge).
    pub cavitation_pressure: f64,
}

/// The characteristic of a pressure-operated port valve (relief or anti-cavitation): closed up
/// to its cracking pressure, then a flow that rises linearly with the pressure beyond it, to
/// `rated_flow` at `cracking_pressure + pressure_override` (a direct-acting poppet; the
/// orifice's square root varies little over the override and is folded into the gradient).
/// The opening is smoothed over the first tenth of the override (C1, [`crate::smooth::port_ramp`]);
/// beyond that the flow is exactly linear.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortValveCharacteristic {
    /// Pressure difference across the valve at which it starts to open \[Pa\].
    pub cracking_pressure: f64,
    /// Pressure difference beyond cracking at which it passes `rated_flow` \[Pa\].
    pub pressure_override: f64,
    /// Flow at `cracking_pressure + pressure_override` [m^3/s].
    pub rated_flow: f64,
}

impl PortValveCharacteristic {
    /// The flow-pressure gradient beyond cracking [m^3/(s Pa)].
    pub fn gradient(&self) -> f64 {
        self.rated_flow / self.pressure_override
    }
}

/// The port valves a mobile valve section carries at its two work ports (not in the thesis):
/// a relief (shock) valve from each chamber to tank, and an anti-cavitation (make-up) check
/// valve from tank into each chamber. The same setting serves both ports. Default: none
/// (the thesis).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortValveParameters {
    /// Port relief valve, chamber to tank; it opens when the chamber pressure exceeds the
    /// tank pressure by its cracking pressure (the setting). `None`: not fitted.
    #[serde(default)]
    pub relief: Option<PortValveCharacteristic>,
    /// Anti-cavitation check valve, tank to chamber; it opens when the chamber pressure falls
    /// below the tank pressure by its cracking pressure. `None`: not fitted.
    #[serde(default)]
    pub anti_cavitation: Option<PortValveCharacteristic>,
}

/// One chamber of a cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Chamber {
    /// The cap (piston) side, C1: carries a load that pushes the rod in (a boom's weight).
    Cap,
    /// The rod (annulus) side, C2: carries a load that pulls the rod out.
    Rod,
}

/// A counterbalance (load-holding, over-centre) valve in the work line of one chamber (not in
/// the thesis; its section 5.1.1 names it as missing). It sits between the valve section and
/// the chamber that carries the load: flow into that chamber passes its check valve freely,
/// flow out of it (lowering the load) only when the valve is opened by the load pressure and,
/// `pilot_ratio` times more effectively, by the pilot pressure of the opposite line:
///
/// ```text
/// s = (P_load - P_t) + R (P_pilot - P_t) - p_set,     opening w = smoothstep(s / band)
/// ```
///
/// Closed (w = 0) for s <= 0: the load chamber cannot empty whatever the spool does, so the
/// load is held (only the cross-piston leakage remains). Fully open (w = 1) from s = band: its
/// restriction is then negligible beside the spool's. In between, the valve's opening scales
/// the spool's metering orifice out of the load chamber (the two in series, the valve's
/// restriction folded into a factor on the spool's). A load is lowered only as fast as the
/// supply keeps the opposite chamber at the pilot pressure `(p_set - P_load) / R` that opens
/// the valve: an overrunning load cannot run away and make the opposite chamber cavitate.
/// Its relief function (the load alone opening it, s > 0 at P_pilot = 0) discharges into the
/// work line of the valve section; with the spool centred that line is closed, so nothing
/// flows in the model (set `p_set` above the highest load pressure, typically 1.3 times it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterbalanceParameters {
    /// The chamber whose line the valve sits in (the one that carries the load).
    pub chamber: Chamber,
    /// Setting p_set: the load pressure above tank that opens the valve without pilot
    /// pressure \[Pa\].
    pub setting: f64,
    /// Pilot ratio R: how many times more the opposite line's pressure acts on the poppet
    /// than the load pressure [-] (catalogue valves: 3:1 to 10:1).
    pub pilot_ratio: f64,
    /// Opening band: the valve is fully open at `s = band` \[Pa\].
    pub band: f64,
}

impl CounterbalanceParameters {
    /// The pilot pressure above tank at which the valve starts to open with the load chamber at
    /// `load_pressure` above tank: `(p_set - load_pressure) / R` \[Pa\].
    pub fn opening_pilot_pressure(&self, load_pressure: f64) -> f64 {
        (self.setting - load_pressure) / self.pilot_ratio
    }
}

/// The mechanical end stops at x_c = 0 and x_c = x_c,max (not in the thesis).
///
/// Contact force on penetration `p` with penetration rate `p_dot`:
/// `F = max(0, k r(p) + c w(p) p_dot)` with the C1 ramp `r(p) = p^2 / (2 d)` for `p < d` and
/// `p - d/2` beyond, and the smoothstep weight `w(p)` rising from 0 to 1 over `0 <= p <= d`.
/// The force is continuous and has a continuous slope in position, so BDF sees no jump at
/// contact, and the damping cannot pull at the moment of touch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndStopParameters {
    /// Contact stiffness k [N/m]. Default 2e9: the full 280 bar on the cap side (55 kN) pushes
    /// the piston 0.03 mm past the stop.
    pub stiffness: f64,
    /// Contact damping c [N s/m]. Default 5e5 (about critical for a 30 kg piston on 2e9 N/m).
    pub damping: f64,
    /// Transition depth d over which stiffness and damping build up \[m\]. Default 1e-5.
    pub transition: f64,
}

impl Default for EndStopParameters {
    fn default() -> Self {
        Self {
            stiffness: 2.0e9,
            damping: 5.0e5,
            transition: 1.0e-5,
        }
    }
}

/// One double-acting cylinder (eqs 3.1-3.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderParameters {
    /// Piston (cap-end) area A_C1 [m^2]. Table 3.2: 1.963e-3.
    pub cap_area: f64,
    /// Annulus (rod-end) area A_C2 [m^2], smaller than `cap_area`. Table 3.2: 1.348e-3.
    pub rod_side_area: f64,
    /// Maximum stroke x_c,max \[m\]. Table 3.2: 0.35.
    pub stroke: f64,
    /// Dead volume V_0 of each chamber [m^3], including the hose to the valve
    /// (Table 3.2: 7.720e-5, which already contains the 5.463e-5 cylinder hose volume).
    pub dead_volume: f64,
    /// Moving mass m_p \[kg\]. Table 3.1 nominal: 10 (range 1..100, log).
    pub piston_mass: f64,
    /// Viscous drag coefficient c_v [N s/m]. Table 3.1 nominal: sqrt(1 * 1000) = 31.62.
    pub viscous_damping: f64,
    /// Coulomb friction F_c \[N\]. Table 3.1 nominal: 31.62.
    pub coulomb_friction: f64,
    /// Cross-piston leakage coefficient c_l [m^3/(Pa s)]. Table 3.1 nominal: 1e-13.
    pub leakage: f64,
    /// Smoothing constant k_tanh of the friction model [s/m]. Default 1e3 (thesis).
    #[serde(default = "default_friction_smoothing")]
    pub friction_smoothing: f64,
    /// End stops (default [`EndStopParameters::default`]).
    #[serde(default)]
    pub end_stop: EndStopParameters,
}

fn default_friction_smoothing() -> f64 {
    1.0e3
}

impl Default for CylinderParameters {
    fn default() -> Self {
        Self {
            cap_area: 1.963e-3,
            rod_side_area: 1.348e-3,
            stroke: 0.35,
            dead_volume: 7.720e-5,
            piston_mass: 10.0,
            viscous_damping: 1000f64.sqrt(),
            coulomb_friction: 1000f64.sqrt(),
            leakage: 1.0e-13,
            friction_smoothing: default_friction_smoothing(),
            end_stop: EndStopParameters::default(),
        }
    }
}

impl CylinderParameters {
    /// The area ratio A_r = A_C2 / A_C1 of the cylinder, also used for the valve's metering
    /// area ratio as in the thesis (section 3.1.1).
    pub fn area_ratio(&self) -> f64 {
        self.rod_side_area / self.cap_area
    }
}

/// How the valve's spool reference is produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ValveControl {
    /// The command is the spool position reference x_v,ref \[m\] (open loop, eq 3.5).
    SpoolPosition,
    /// The command is a flow reference Q_v,ref [m^3/s], turned into a spool reference by the
    /// feed-forward inversion of the orifice equation (eqs 3.9-3.10). Positive = into the cap
    /// side (extend), negative = into the rod side (retract), as in the first-order model.
    Flow,
}

/// A critically centred 4-way proportional valve with first-order spool (eqs 3.5-3.10).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveParameters {
    /// Spool reference mode.
    pub control: ValveControl,
    /// Spool time constant tau_v \[s\]. Table 3.1 nominal: 0.125 (range 0.05..0.20).
    pub time_constant: f64,
    /// Discharge coefficient c_d [-]. Table 3.2: 0.67.
    pub discharge_coefficient: f64,
    /// Area gradient w_a of the rectangular metering edge \[m\]. Table 3.2: 2.5e-3.
    pub area_gradient: f64,
    /// Maximum spool opening x_v,max \[m\]. Table 3.2: 0.004.
    pub max_opening: f64,
    /// Pressure drop below which the orifice flow is regularised (laminar-like, C1 join) \[Pa\].
    /// Default 2e4 (0.2 bar); above it the flow is exactly the turbulent orifice equation.
    #[serde(default = "default_transition_pressure")]
    pub laminar_transition_pressure: f64,
    /// The epsilon of eq 3.9 that keeps the feed-forward's pressure drop positive \[Pa\].
    /// Default 1e-6 (thesis).
    #[serde(default = "default_feed_forward_epsilon")]
    pub feed_forward_min_pressure_drop: f64,
    /// Spool travel over which the valve's load-sense port opens \[m\] (working-port load
    /// sensing only). Default 5e-5 (0.05 mm, 1.25 % of x_v,max).
    #[serde(default = "default_load_sense_opening")]
    pub load_sense_opening: f64,
    /// Fault knob: the fraction of the metering area that actually opens (a clogged or worn
    /// valve), 0 < f <= 1. The feed-forward does not know it, so a flow-controlled valve
    /// delivers this fraction of its commanded flow. Default 1 (healthy).
    #[serde(default = "one")]
    pub area_fraction: f64,
    /// Fault knob: the spool is jammed, or its driver stage has failed at a fixed current, at
    /// this fraction of x_v,max (-1 fully open to the rod side, 0 centred, 1 fully open to the
    /// cap side): the spool goes there at its time constant and stays, whatever the
    /// reference. Default `None` (healthy).
    #[serde(default)]
    pub stuck_spool: Option<f64>,
    /// Fault knob: laminar leakage conductance of the worn spool lands \[m^3/(Pa s)\]: each
    /// work port gains `c (P_s - P)` from the supply and loses `c (P - P_t)` to tank, with the
    /// spool centred or not (a closed-centre valve that no longer holds its load). Default 0
    /// (healthy; the thesis's critically centred valve has no leakage).
    #[serde(default)]
    pub internal_leakage: f64,
}

fn default_transition_pressure() -> f64 {
    2.0e4
}
fn default_feed_forward_epsilon() -> f64 {
    1.0e-6
}
fn default_load_sense_opening() -> f64 {
    5.0e-5
}
fn one() -> f64 {
    1.0
}

impl Default for ValveParameters {
    fn default() -> Self {
        Self {
            control: ValveControl::Flow,
            time_constant: 0.125,
            discharge_coefficient: 0.67,
            area_gradient: 2.5e-3,
            max_opening: 0.004,
            laminar_transition_pressure: default_transition_pressure(),
            feed_forward_min_pressure_drop: default_feed_forward_epsilon(),
            load_sense_opening: default_load_sense_opening(),
            area_fraction: 1.0,
            stuck_spool: None,
            internal_leakage: 0.0,
        }
    }
}

/// Which pressure the pump's load-sense line sees (eqs 3.12/3.14).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LoadSensing {
    /// The thesis: the larger chamber pressure of every cylinder, whatever the spool does.
    MaxChamber,
    /// A real LS valve section: the working port that the spool connects to the pump (cap side
    /// while extending, rod side while retracting), vented to tank when the spool is centred;
    /// the port opens smoothly over [`ValveParameters::load_sense_opening`]. The highest of all
    /// sections (and the tank pressure) is sensed, as through a chain of shuttle valves.
    WorkingPort,
}

/// The load-sensing variable-displacement pump (eqs 3.11-3.17).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PumpParameters {
    /// Displacement V_d per revolution [m^3/rev]. Table 3.2: 22e-6 (the table's "per rad" is a
    /// typo: Q_p = V_d omega_s / (2 pi) alpha_SP).
    pub displacement: f64,
    /// Shaft speed omega_s [rad/s]. Table 3.2: 157.08 (1500 rpm).
    pub shaft_speed: f64,
    /// Volume V_s between pump and valves [m^3]. Table 3.2: 6.321e-5 (equal to the pump hose
    /// dead volume, so the hose is this volume).
    pub volume: f64,
    /// Internal leakage coefficient c_s [m^3/(Pa s)]. Table 3.1 nominal: 1e-13.
    pub leakage: f64,
    /// Load-sense margin Delta P_LS \[Pa\]. Table 3.1 nominal: 20e5 (range 10..30 bar).
    pub margin_pressure: f64,
    /// Swash-plate time constant tau_LS \[s\]. Table 3.1 nominal: 0.325 (range 0.05..0.60).
    pub swash_time_constant: f64,
    /// Minimum normalised swash angle alpha_min [-] of eq 3.16. Default choice 0: with any
    /// alpha_min > 0 the tiny leakage cannot absorb the minimum flow and an idle pump climbs
    /// to P_s,max (see docs/hydraulics.md).
    pub min_swash_angle: f64,
    /// Maximum pump pressure P_s,max \[Pa\]. Table 3.2: 280e5.
    pub max_supply_pressure: f64,
    /// Tank pressure P_t \[Pa\]. Table 3.2: 0.
    pub tank_pressure: f64,
    /// Load-sense rule (default choice [`LoadSensing::WorkingPort`]).
    pub load_sensing: LoadSensing,
    /// Fault knob: the largest reachable swash angle, 0 < f <= 1 (a pump that can give only
    /// this fraction of its maximum flow). Default 1 (healthy).
    #[serde(default = "one")]
    pub displacement_limit: f64,
    /// Width of the smooth saturation band of the swash angle at its limits [-]. Default 1e-4.
    #[serde(default = "default_swash_band")]
    pub swash_saturation_band: f64,
    /// Width of the smooth saturation band of the supply pressure at P_t and P_s,max \[Pa\].
    /// Default 1e4 (0.1 bar).
    #[serde(default = "default_pressure_band")]
    pub pressure_saturation_band: f64,
}

fn default_swash_band() -> f64 {
    1.0e-4
}
fn default_pressure_band() -> f64 {
    1.0e4
}

impl Default for PumpParameters {
    fn default() -> Self {
        Self {
            displacement: 22.0e-6,
            shaft_speed: 157.08,
            volume: 6.321e-5,
            leakage: 1.0e-13,
            margin_pressure: 20.0e5,
            swash_time_constant: 0.325,
            min_swash_angle: 0.0,
            max_supply_pressure: 280.0e5,
            tank_pressure: 0.0,
            load_sensing: LoadSensing::WorkingPort,
            displacement_limit: 1.0,
            swash_saturation_band: default_swash_band(),
            pressure_saturation_band: default_pressure_band(),
        }
    }
}

impl PumpParameters {
    /// Pump flow at full swash, V_d omega_s / (2 pi) [m^3/s] (eq 3.13 with alpha_SP = 1).
    pub fn full_displacement_flow(&self) -> f64 {
        self.displacement * self.shaft_speed / std::f64::consts::TAU
    }

    /// The largest flow the pump can deliver now, with [`Self::displacement_limit`] [m^3/s].
    pub fn max_flow(&self) -> f64 {
        self.full_displacement_flow() * self.displacement_limit
    }
}

/// One actuator: a cylinder and the valve section that meters it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParameters {
    /// The cylinder.
    pub cylinder: CylinderParameters,
    /// Its valve.
    pub valve: ValveParameters,
    /// The port relief and anti-cavitation valves of its valve section (default: none, as in
    /// the thesis).
    #[serde(default)]
    pub port_valves: PortValveParameters,
    /// A counterbalance (load-holding) valve in one of its work lines (default: none, as in
    /// the thesis).
    #[serde(default)]
    pub counterbalance: Option<CounterbalanceParameters>,
    /// Lock valves in both work lines (not in the thesis; default: none): a pair of normally
    /// closed, electrically opened poppet valves between the valve section and the cylinder,
    /// as a safety-rated machine's safe stop closes them. While [`crate::Inputs::work_lines_locked`]
    /// is set they seal both chambers from the valve section, whatever its spool does (a jammed
    /// or reversed spool, worn lands): no flow passes between the section and the chambers;
    /// the port reliefs and anti-cavitation valves on the chambers and the leakage across the
    /// piston still act.
    #[serde(default)]
    pub lock_valves: bool,
}

/// A hydraulic system: N actuators on one shared load-sensing pump.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HydraulicParameters {
    /// The fluid.
    pub fluid: FluidParameters,
    /// The pump.
    pub pump: PumpParameters,
    /// The actuators, at least one (the arm has four; the sensitivity study uses one).
    pub actuators: Vec<ActuatorParameters>,
}

impl Default for HydraulicParameters {
    /// The thesis's single-actuator system (Table 3.2 constants, Table 3.1 nominal values).
    fn default() -> Self {
        Self::single(ActuatorParameters::default())
    }
}

impl HydraulicParameters {
    /// A system of one actuator with default fluid and pump.
    pub fn single(actuator: ActuatorParameters) -> Self {
        Self {
            fluid: FluidParameters::default(),
            pump: PumpParameters::default(),
            actuators: vec![actuator],
        }
    }

    /// Parses RON text and validates it; `source_name` names the file in errors.
    pub fn from_ron_str(text: &str, source_name: &str) -> Result<Self> {
        let params: Self = config_io::from_ron_str(text, source_name)?;
        params.validate().map_err(|e| match e {
            Error::InvalidParameter {
                field,
                value,
                reason,
            } => Error::Parse {
                source_name: source_name.to_owned(),
                message: format!("invalid `{field}` = {value}: {reason}"),
            },
            other => Error::Parse {
                source_name: source_name.to_owned(),
                message: other.to_string(),
            },
        })?;
        Ok(params)
    }

    /// Reads (a regular file of at most [`config_io::DEFAULT_MAX_BYTES`]), parses and validates
    /// a RON file.
    pub fn from_ron_file(path: &Path) -> Result<Self> {
        let text = config_io::read_text(path, config_io::DEFAULT_MAX_BYTES)?;
        Self::from_ron_str(&text, &path.display().to_string())
    }

    /// Checks every field; the first impossible value is returned as an error naming it.
    pub fn validate(&self) -> Result<()> {
        positive("fluid.density", self.fluid.density)?;
        positive("fluid.bulk_modulus", self.fluid.bulk_modulus)?;
        if let Some(air) = &self.fluid.entrained_air {
            validate_air(air, self.pump.tank_pressure)?;
        }
        self.validate_pump()?;
        if self.actuators.is_empty() {
            return Err(Error::InvalidStructure(
                "`actuators` is empty: at least one actuator is needed".into(),
            ));
        }
        for (i, actuator) in self.actuators.iter().enumerate() {
            validate_cylinder(&format!("actuators[{i}].cylinder"), &actuator.cylinder)?;
            validate_valve(&format!("actuators[{i}].valve"), &actuator.valve)?;
            validate_port_valves(
                &format!("actuators[{i}].port_valves"),
                &actuator.port_valves,
            )?;
            if let Some(cb) = &actuator.counterbalance {
                let f = |name: &str| format!("actuators[{i}].counterbalance.{name}");
                positive(&f("setting"), cb.setting)?;
                positive(&f("pilot_ratio"), cb.pilot_ratio)?;
                positive(&f("band"), cb.band)?;
            }
        }
        Ok(())
    }

    fn validate_pump(&self) -> Result<()> {
        let p = &self.pump;
        positive("pump.displacement", p.displacement)?;
        positive("pump.shaft_speed", p.shaft_speed)?;
        positive("pump.volume", p.volume)?;
        non_negative("pump.leakage", p.leakage)?;
        positive("pump.margin_pressure", p.margin_pressure)?;
        time_constant("pump.swash_time_constant", p.swash_time_constant)?;
        finite("pump.tank_pressure", p.tank_pressure)?;
        finite("pump.max_supply_pressure", p.max_supply_pressure)?;
        let (lo, hi, why) = SUPPLY_PRESSURE;
        within(
            "pump.max_supply_pressure",
            p.max_supply_pressure,
            lo,
            hi,
            why,
        )?;
        if p.max_supply_pressure <= p.tank_pressure + p.margin_pressure {
            return Err(Error::InvalidParameter {
                field: "pump.max_supply_pressure".into(),
                value: p.max_supply_pressure,
                reason: "must exceed tank_pressure + margin_pressure".into(),
            });
        }
        if !(p.displacement_limit.is_finite()
            && p.displacement_limit > 0.0
            && p.displacement_limit <= 1.0)
        {
            return Err(Error::InvalidParameter {
                field: "pump.displacement_limit".into(),
                value: p.displacement_limit,
                reason: "must be in (0, 1]".into(),
            });
        }
        if !(p.min_swash_angle.is_finite()
            && p.min_swash_angle >= 0.0
            && p.min_swash_angle < p.displacement_limit)
        {
            return Err(Error::InvalidParameter {
                field: "pump.min_swash_angle".into(),
                value: p.min_swash_angle,
                reason: "must be in [0, displacement_limit)".into(),
            });
        }
        positive("pump.swash_saturation_band", p.swash_saturation_band)?;
        positive("pump.pressure_saturation_band", p.pressure_saturation_band)?;
        Ok(())
    }
}

/// The plant's Table 3.1 parameters by their study names, in the thesis's order, as
/// [`HydraulicParameters::set_table_3_1`] and [`HydraulicParameters::get_table_3_1`] take them
/// (SI units):
///
/// | name | field | unit |
/// |---|---|---|
/// | `tau_v` | every `actuators[i].valve.time_constant` (tau_v) | s |
/// | `tau_ls` | `pump.swash_time_constant` (tau_LS) | s |
/// | `c_v` | every `actuators[i].cylinder.viscous_damping` (c_v) | N s/m |
/// | `f_c` | every `actuators[i].cylinder.coulomb_friction` (F_c) | N |
/// | `c_s` | `pump.leakage` (c_s) | m^3/(Pa s) |
/// | `c_l` | every `actuators[i].cylinder.leakage` (c_l) | m^3/(Pa s) |
/// | `dp_ls` | `pump.margin_pressure` (Delta P_LS) | Pa |
/// | `m_p` | every `actuators[i].cylinder.piston_mass` (m_p) | kg |
/// | `beta` | `fluid.bulk_modulus` (beta) | Pa |
///
/// The table's tenth parameter, F_ext, is an input of the plant
/// ([`crate::Inputs::external_forces`]), not a parameter.
pub const TABLE_3_1_PARAMETERS: [&str; 9] = [
    "tau_v", "tau_ls", "c_v", "f_c", "c_s", "c_l", "dp_ls", "m_p", "beta",
];

/// Where a Table 3.1 parameter lives and which values it accepts.
struct Table31Entry {
    /// The field path, for errors (`[*]`: every actuator).
    field: &'static str,
    /// The domain check of [`HydraulicParameters::validate`] for this field.
    check: fn(&str, f64) -> Result<()>,
    /// Where it is stored.
    slot: Table31Slot,
}

/// A system-wide field, or one field of every actuator.
enum Table31Slot {
    System {
        get: fn(&HydraulicParameters) -> f64,
        set: fn(&mut HydraulicParameters, f64),
    },
    Actuator {
        get: fn(&ActuatorParameters) -> f64,
        set: fn(&mut ActuatorParameters, f64),
    },
}

/// A [`Table31Slot`] reading and writing the field at `$path` of `$kind`.
macro_rules! slot {
    (System, $($path:ident).+) => {
        Table31Slot::System {
            get: |p| p.$($path).+,
            set: |p, v| p.$($path).+ = v,
        }
    };
    (Actuator, $($path:ident).+) => {
        Table31Slot::Actuator {
            get: |a| a.$($path).+,
            set: |a, v| a.$($path).+ = v,
        }
    };
}

fn table_3_1_entry(name: &str) -> Option<Table31Entry> {
    let (field, check, slot): (_, fn(&str, f64) -> Result<()>, _) = match name {
        "tau_v" => (
            "actuators[*].valve.time_constant",
            time_constant,
            slot!(Actuator, valve.time_constant),
        ),
        "tau_ls" => (
            "pump.swash_time_constant",
            time_constant,
            slot!(System, pump.swash_time_constant),
        ),
        "c_v" => (
            "actuators[*].cylinder.viscous_damping",
            non_negative,
            slot!(Actuator, cylinder.viscous_damping),
        ),
        "f_c" => (
            "actuators[*].cylinder.coulomb_friction",
            non_negative,
            slot!(Actuator, cylinder.coulomb_friction),
        ),
        "c_s" => ("pump.leakage", non_negative, slot!(System, pump.leakage)),
        "c_l" => (
            "actuators[*].cylinder.leakage",
            non_negative,
            slot!(Actuator, cylinder.leakage),
        ),
        "dp_ls" => (
            "pump.margin_pressure",
            positive,
            slot!(System, pump.margin_pressure),
        ),
        "m_p" => (
            "actuators[*].cylinder.piston_mass",
            piston_mass,
            slot!(Actuator, cylinder.piston_mass),
        ),
        "beta" => (
            "fluid.bulk_modulus",
            positive,
            slot!(System, fluid.bulk_modulus),
        ),
        _ => return None,
    };
    Some(Table31Entry { field, check, slot })
}

impl HydraulicParameters {
    /// Sets one of the nine Table 3.1 plant parameters by its study name
    /// ([`TABLE_3_1_PARAMETERS`], SI units: `dp_ls` in Pa, `beta` in Pa, ...). A per-actuator
    /// parameter (`tau_v`, `c_v`, `f_c`, `c_l`, `m_p`) is set on every actuator.
    ///
    /// The value is checked as [`Self::validate`] would check that field (and `dp_ls` against
    /// `max_supply_pressure - tank_pressure`); a rejected value leaves the parameters
    /// unchanged and the error names the study name, the field and the value. An unknown name
    /// is [`Error::UnknownParameter`], listing the accepted ones.
    pub fn set_table_3_1(&mut self, name: &str, value: f64) -> Result<()> {
        let entry = table_3_1_entry(name).ok_or_else(|| unknown_table_3_1(name))?;
        let field = || format!("{name} ({})", entry.field);
        (entry.check)(&field(), value)?;
        if name == "dp_ls" && self.pump.max_supply_pressure <= self.pump.tank_pressure + value {
            return Err(Error::InvalidParameter {
                field: field(),
                value,
                reason: "must be below pump.max_supply_pressure - pump.tank_pressure".into(),
            });
        }
        match entry.slot {
            Table31Slot::System { set, .. } => set(self, value),
            Table31Slot::Actuator { set, .. } => {
                for actuator in &mut self.actuators {
                    set(actuator, value);
                }
            }
        }
        Ok(())
    }

    /// Sets a per-actuator Table 3.1 parameter (`tau_v`, `c_v`, `f_c`, `c_l`, `m_p`) on
    /// actuator `index` (0-based) only, as the whole-machine robustness study varies each
    /// cylinder on its own. The value is checked as [`Self::set_table_3_1`] checks it; a
    /// system-wide name (`tau_ls`, `c_s`, `dp_ls`, `beta`) or an index past the last actuator
    /// is [`Error::InvalidStructure`], an unknown name [`Error::UnknownParameter`].
    pub fn set_table_3_1_actuator(&mut self, index: usize, name: &str, value: f64) -> Result<()> {
        let entry = table_3_1_entry(name).ok_or_else(|| unknown_table_3_1(name))?;
        let Table31Slot::Actuator { set, .. } = entry.slot else {
            return Err(Error::InvalidStructure(format!(
                "`{name}` ({}) is one value for the whole system, not per actuator",
                entry.field
            )));
        };
        let count = self.actuators.len();
        let actuator = self.actuators.get_mut(index).ok_or_else(|| {
            Error::InvalidStructure(format!(
                "actuator {index} of `{name}`: the system has {count} actuators (0-based)"
            ))
        })?;
        (entry.check)(
            &format!("{name} ({})", entry.field.replace('*', &index.to_string())),
            value,
        )?;
        set(actuator, value);
        Ok(())
    }

    /// Reads one of the nine Table 3.1 plant parameters by its study name
    /// ([`TABLE_3_1_PARAMETERS`], SI units). A per-actuator parameter is returned if every
    /// actuator has the same value; if they differ it is [`Error::ParameterDiffers`] (naming
    /// the first actuator that differs), since no single number describes the system then.
    /// An unknown name is [`Error::UnknownParameter`]; a per-actuator name on a system without
    /// actuators is [`Error::InvalidStructure`].
    pub fn get_table_3_1(&self, name: &str) -> Result<f64> {
        let entry = table_3_1_entry(name).ok_or_else(|| unknown_table_3_1(name))?;
        match entry.slot {
            Table31Slot::System { get, .. } => Ok(get(self)),
            Table31Slot::Actuator { get, .. } => {
                let mut values = self.actuators.iter().map(get);
                let first = values.next().ok_or_else(|| {
                    Error::InvalidStructure(
                        "`actuators` is empty: at least one actuator is needed".into(),
                    )
                })?;
                let same = |v: f64| v == first || (v.is_nan() && first.is_nan());
                match values.enumerate().find(|(_, v)| !same(*v)) {
                    None => Ok(first),
                    Some((k, value)) => Err(Error::ParameterDiffers {
                        name: name.to_owned(),
                        first,
                        index: k + 1,
                        value,
                    }),
                }
            }
        }
    }
}

fn unknown_table_3_1(name: &str) -> Error {
    Error::UnknownParameter {
        name: name.to_owned(),
        expected: TABLE_3_1_PARAMETERS.join(", "),
    }
}

#[cfg(test)]
mod tests;
