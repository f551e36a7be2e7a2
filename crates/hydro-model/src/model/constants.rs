//! The constants the right-hand side and the Jacobian use, derived once from the parameters:
//! per actuator the cylinder, its valve (orifice gains, feed-forward, spool), its port relief and
//! anti-cavitation valves and its counterbalance valve; the pump's.

use crate::fluid::BulkModulus;
use crate::params::{HydraulicParameters, LoadSensing, ValveControl};
use crate::smooth::{port_ramp, smoothstep};

/// Derived constants of one actuator.
#[derive(Debug, Clone, Copy)]
pub(super) struct CylinderConstants {
    pub(super) cap_area: f64,
    pub(super) rod_area: f64,
    pub(super) stroke: f64,
    pub(super) dead_volume: f64,
    pub(super) volume_floor: f64,
    pub(super) mass: f64,
    /// `1 / mass` (the right-hand side multiplies).
    pub(super) inverse_mass: f64,
    pub(super) viscous: f64,
    pub(super) coulomb: f64,
    pub(super) k_tanh: f64,
    pub(super) leakage: f64,
    pub(super) stop_stiffness: f64,
    pub(super) stop_damping: f64,
    pub(super) stop_transition: f64,
    pub(super) control: ValveControl,
    pub(super) time_constant: f64,
    /// `1 / time_constant`.
    pub(super) inverse_time_constant: f64,
    /// c_d w_a f sqrt(2 / rho): flow per metre of opening per sqrt(Pa), with the fault fraction.
    pub(super) orifice_gain: f64,
    /// c_d w_a sqrt(2 / rho): the gain the feed-forward believes in.
    pub(super) feed_forward_gain: f64,
    pub(super) area_ratio: f64,
    pub(super) transition: f64,
    pub(super) sqrt_transition: f64,
    pub(super) max_opening: f64,
    pub(super) feed_forward_epsilon: f64,
    pub(super) load_sense_opening: f64,
    /// A jammed spool's position \[m\] (`None`: healthy).
    pub(super) stuck_spool: Option<f64>,
    /// Laminar leakage conductance of the spool lands \[m^3/(Pa s)\] (0: healthy).
    pub(super) valve_leakage: f64,
    /// Port relief valve (chamber to tank), if fitted.
    pub(super) relief: Option<PortConstants>,
    /// Anti-cavitation check valve (tank to chamber), if fitted.
    pub(super) anti_cavitation: Option<PortConstants>,
    /// Counterbalance valve in one work line, if fitted.
    pub(super) counterbalance: Option<CounterbalanceConstants>,
    /// Whether lock valves sit in its work lines.
    pub(super) lock_valves: bool,
}

/// Derived constants of a counterbalance valve
/// ([`crate::params::CounterbalanceParameters`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct CounterbalanceConstants {
    /// Whether it sits in the cap side's line (else the rod side's).
    pub(super) on_cap: bool,
    pub(super) setting: f64,
    pub(super) ratio: f64,
    pub(super) band: f64,
}

impl CounterbalanceConstants {
    /// Opening w in [0, 1] for the load chamber at `load` and the pilot line at `pilot` (tank
    /// pressure `pt`), and dw / d load, dw / d pilot.
    pub(super) fn opening(&self, load: f64, pilot: f64, pt: f64) -> (f64, f64, f64) {
        let s = (load - pt) + self.ratio * (pilot - pt) - self.setting;
        let (w, dw) = smoothstep(s / self.band);
        let dw = dw / self.band;
        (w, dw, self.ratio * dw)
    }
}

/// Derived constants of a port valve's linear characteristic.
#[derive(Debug, Clone, Copy)]
pub(super) struct PortConstants {
    pub(super) cracking: f64,
    pub(super) gradient: f64,
    /// Width of the C1 opening ramp, a tenth of the override \[Pa\].
    pub(super) transition: f64,
}

impl PortConstants {
    pub(super) fn new(c: &crate::params::PortValveCharacteristic) -> Self {
        Self {
            cracking: c.cracking_pressure,
            gradient: c.gradient(),
            transition: 0.1 * c.pressure_override,
        }
    }

    /// Flow through the valve for a pressure difference `dp` across it, and d flow / d dp.
    pub(super) fn flow(&self, dp: f64) -> (f64, f64) {
        let (r, dr) = port_ramp(dp - self.cracking, self.transition);
        (self.gradient * r, self.gradient * dr)
    }
}

/// Flows of the port valves of one chamber at pressure `p` (tank pressure `pt`): the relief
/// flow out of the chamber and the anti-cavitation flow into it (both >= 0), and the
/// derivative of the net inflow `makeup - relief` with respect to `p`.
pub(super) fn port_flows(c: &CylinderConstants, p: f64, pt: f64) -> (f64, f64, f64) {
    let (mut relief, mut makeup, mut d_net) = (0.0, 0.0, 0.0);
    if let Some(r) = &c.relief {
        let (q, dq) = r.flow(p - pt);
        relief = q;
        d_net -= dq;
    }
    if let Some(a) = &c.anti_cavitation {
        let (q, dq) = a.flow(pt - p);
        makeup = q;
        d_net -= dq;
    }
    (relief, makeup, d_net)
}

/// Derived constants of the pump.
#[derive(Debug, Clone, Copy)]
pub(super) struct PumpConstants {
    pub(super) bulk_modulus: BulkModulus,
    pub(super) full_flow: f64,
    pub(super) volume: f64,
    pub(super) leakage: f64,
    pub(super) margin: f64,
    pub(super) time_constant: f64,
    pub(super) min_swash: f64,
    pub(super) max_swash: f64,
    pub(super) max_pressure: f64,
    pub(super) tank_pressure: f64,
    pub(super) rule: LoadSensing,
    pub(super) swash_band: f64,
    pub(super) pressure_band: f64,
}

pub(super) fn derive(params: &HydraulicParameters) -> (Vec<CylinderConstants>, PumpConstants) {
    let root = (2.0 / params.fluid.density).sqrt();
    let cylinders = params
        .actuators
        .iter()
        .map(|a| {
            let c = &a.cylinder;
            let v = &a.valve;
            CylinderConstants {
                cap_area: c.cap_area,
                rod_area: c.rod_side_area,
                stroke: c.stroke,
                dead_volume: c.dead_volume,
                volume_floor: 0.01 * c.dead_volume,
                mass: c.piston_mass,
                inverse_mass: 1.0 / c.piston_mass,
                viscous: c.viscous_damping,
                coulomb: c.coulomb_friction,
                k_tanh: c.friction_smoothing,
                leakage: c.leakage,
                stop_stiffness: c.end_stop.stiffness,
                stop_damping: c.end_stop.damping,
                stop_transition: c.end_stop.transition,
                control: v.control,
                time_constant: v.time_constant,
                inverse_time_constant: 1.0 / v.time_constant,
                orifice_gain: v.discharge_coefficient * v.area_gradient * v.area_fraction * root,
                feed_forward_gain: v.discharge_coefficient * v.area_gradient * root,
                area_ratio: c.area_ratio(),
                transition: v.laminar_transition_pressure,
                sqrt_transition: v.laminar_transition_pressure.sqrt(),
                max_opening: v.max_opening,
                feed_forward_epsilon: v.feed_forward_min_pressure_drop,
                load_sense_opening: v.load_sense_opening,
                stuck_spool: v.stuck_spool.map(|f| f * v.max_opening),
                valve_leakage: v.internal_leakage,
                relief: a.port_valves.relief.as_ref().map(PortConstants::new),
                anti_cavitation: a
                    .port_valves
                    .anti_cavitation
                    .as_ref()
                    .map(PortConstants::new),
                lock_valves: a.lock_valves,
                counterbalance: a.counterbalance.map(|cb| CounterbalanceConstants {
                    on_cap: cb.chamber == crate::params::Chamber::Cap,
                    setting: cb.setting,
                    ratio: cb.pilot_ratio,
                    band: cb.band,
                }),
            }
        })
        .collect();
    let p = &params.pump;
    let pump = PumpConstants {
        bulk_modulus: BulkModulus::new(&params.fluid),
        full_flow: p.full_displacement_flow(),
        volume: p.volume,
        leakage: p.leakage,
        margin: p.margin_pressure,
        time_constant: p.swash_time_constant,
        min_swash: p.min_swash_angle,
        max_swash: p.displacement_limit,
        max_pressure: p.max_supply_pressure,
        tank_pressure: p.tank_pressure,
        rule: p.load_sensing,
        swash_band: p.swash_saturation_band,
        pressure_band: p.pressure_saturation_band,
    };
    (cylinders, pump)
}
