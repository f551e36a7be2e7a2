//! The nonlinear hybrid model (eqs 3.1-3.17) as an ODE `dx/dt = f(x, u)` with its analytic
//! Jacobian, for N cylinders on one shared load-sensing pump.
//!
//! State layout (SI): for cylinder `i`, five entries from `CYLINDER_STATES * i`:
//! position x_c \[m\], velocity v_c [m/s], cap-side pressure P_C1 \[Pa\], rod-side pressure P_C2
//! \[Pa\], spool position x_v \[m\]; then the pump: supply pressure P_s \[Pa\] and normalised swash
//! angle alpha_SP [-]. Inputs ([`Inputs`]), all held over a control interval: per cylinder one
//! valve command (x_v,ref \[m\] or Q_v,ref [m^3/s], by [`ValveControl`]), the external force
//! F_ext \[N\] (positive opposes extension) and the offsets of the pressure readings that the
//! flow controller's feed-forward uses \[Pa\]; and optionally the mass matrix of a rigid load on
//! the rods \[kg\] ([`crate::load`]).

use crate::error::{Error, Result};
use crate::fluid::BulkModulus;
use crate::load::{check_load_mass, check_load_shape, cholesky, cholesky_solve, total_mass};
use crate::params::{HydraulicParameters, LoadSensing, ValveControl};
use serde::{Deserialize, Serialize};

use crate::smooth::{
    check_root, friction_tanh, gate, port_ramp, signed_root, smoothstep, soft_ramp,
};

/// The standard atmosphere \[Pa\]: the absolute pressure of the model's zero when no
/// [`crate::params::EntrainedAirParameters::atmospheric_pressure`] is given.
pub const STANDARD_ATMOSPHERE: f64 = 101_325.0;

/// Number of states per cylinder (x_c, v_c, P_C1, P_C2, x_v).
pub const CYLINDER_STATES: usize = 5;
/// Number of pump states (P_s, alpha_SP).
pub const PUMP_STATES: usize = 2;
/// Offset of x_c within a cylinder's block.
pub const POSITION: usize = 0;
/// Offset of v_c within a cylinder's block.
pub const VELOCITY: usize = 1;
/// Offset of P_C1 within a cylinder's block.
pub const CAP_PRESSURE: usize = 2;
/// Offset of P_C2 within a cylinder's block.
pub const ROD_PRESSURE: usize = 3;
/// Offset of x_v within a cylinder's block.
pub const SPOOL: usize = 4;

/// Index into the partial-derivative arrays: d/dP_C1.
const D_P1: usize = 0;
/// d/dP_C2.
const D_P2: usize = 1;
/// d/dx_v.
const D_XV: usize = 2;
/// d/dP_s.
const D_PS: usize = 3;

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
    /// [`ValveControl::SpoolPosition`], flow reference Q_v,ref [m^3/s] for [`ValveControl::Flow`].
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
}

impl Inputs {
    /// All-zero inputs for `n` actuators, no load (with room for an `n x n` load matrix).
    pub fn zeros(n: usize) -> Self {
        Self {
            valve_commands: vec![0.0; n],
            external_forces: vec![0.0; n],
            pressure_offsets: vec![PressureSensorOffsets::default(); n],
            load_mass: Vec::with_capacity(n * n),
        }
    }

    /// Whether a rigid load couples the pistons (a non-empty [`Self::load_mass`]).
    pub fn has_load(&self) -> bool {
        !self.load_mass.is_empty()
    }

    /// Checks lengths and finiteness of every input and the symmetry of the load matrix;
    /// errors name the entry. Positive definiteness of `diag(m_p) + M_load` needs the piston
    /// masses: [`HydraulicModel::validate_inputs`] checks everything.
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

/// Derived constants of one actuator.
#[derive(Debug, Clone, Copy)]
struct CylinderConstants {
    cap_area: f64,
    rod_area: f64,
    stroke: f64,
    dead_volume: f64,
    volume_floor: f64,
    mass: f64,
    /// `1 / mass` (the right-hand side multiplies).
    inverse_mass: f64,
    viscous: f64,
    coulomb: f64,
    k_tanh: f64,
    leakage: f64,
    stop_stiffness: f64,
    stop_damping: f64,
    stop_transition: f64,
    control: ValveControl,
    time_constant: f64,
    /// `1 / time_constant`.
    inverse_time_constant: f64,
    /// c_d w_a f sqrt(2 / rho): flow per metre of opening per sqrt(Pa), with the fault fraction.
    orifice_gain: f64,
    /// c_d w_a sqrt(2 / rho): the gain the feed-forward believes in.
    feed_forward_gain: f64,
    area_ratio: f64,
    transition: f64,
    sqrt_transition: f64,
    max_opening: f64,
    feed_forward_epsilon: f64,
    load_sense_opening: f64,
    /// A jammed spool's position \[m\] (`None`: healthy).
    stuck_spool: Option<f64>,
    /// Laminar leakage conductance of the spool lands \[m^3/(Pa s)\] (0: healthy).
    valve_leakage: f64,
    /// Port relief valve (chamber to tank), if fitted.
    relief: Option<PortConstants>,
    /// Anti-cavitation check valve (tank to chamber), if fitted.
    anti_cavitation: Option<PortConstants>,
    /// Counterbalance valve in one work line, if fitted.
    counterbalance: Option<CounterbalanceConstants>,
}

/// Derived constants of a counterbalance valve
/// ([`crate::params::CounterbalanceParameters`]).
#[derive(Debug, Clone, Copy)]
struct CounterbalanceConstants {
    /// Whether it sits in the cap side's line (else the rod side's).
    on_cap: bool,
    setting: f64,
    ratio: f64,
    band: f64,
}

impl CounterbalanceConstants {
    /// Opening w in [0, 1] for the load chamber at `load` and the pilot line at `pilot` (tank
    /// pressure `pt`), and dw / d load, dw / d pilot.
    fn opening(&self, load: f64, pilot: f64, pt: f64) -> (f64, f64, f64) {
        let s = (load - pt) + self.ratio * (pilot - pt) - self.setting;
        let (w, dw) = smoothstep(s / self.band);
        let dw = dw / self.band;
        (w, dw, self.ratio * dw)
    }
}

/// Derived constants of a port valve's linear characteristic.
#[derive(Debug, Clone, Copy)]
struct PortConstants {
    cracking: f64,
    gradient: f64,
    /// Width of the C1 opening ramp, a tenth of the override \[Pa\].
    transition: f64,
}

impl PortConstants {
    fn new(c: &crate::params::PortValveCharacteristic) -> Self {
        Self {
            cracking: c.cracking_pressure,
            gradient: c.gradient(),
            transition: 0.1 * c.pressure_override,
        }
    }

    /// Flow through the valve for a pressure difference `dp` across it, and d flow / d dp.
    fn flow(&self, dp: f64) -> (f64, f64) {
        let (r, dr) = port_ramp(dp - self.cracking, self.transition);
        (self.gradient * r, self.gradient * dr)
    }
}

/// Flows of the port valves of one chamber at pressure `p` (tank pressure `pt`): the relief
/// flow out of the chamber and the anti-cavitation flow into it (both >= 0), and the
/// derivative of the net inflow `makeup - relief` with respect to `p`.
fn port_flows(c: &CylinderConstants, p: f64, pt: f64) -> (f64, f64, f64) {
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
struct PumpConstants {
    bulk_modulus: BulkModulus,
    full_flow: f64,
    volume: f64,
    leakage: f64,
    margin: f64,
    time_constant: f64,
    min_swash: f64,
    max_swash: f64,
    max_pressure: f64,
    tank_pressure: f64,
    rule: LoadSensing,
    swash_band: f64,
    pressure_band: f64,
}

/// Algebraic quantities of one cylinder and their partial derivatives with respect to
/// (P_C1, P_C2, x_v, P_s).
#[derive(Debug, Clone, Copy, Default)]
struct CylinderAlgebra {
    cap_flow: f64,
    d_cap_flow: [f64; 4],
    rod_flow: f64,
    d_rod_flow: [f64; 4],
    supply_flow: f64,
    d_supply_flow: [f64; 4],
    load_pressure: f64,
    d_load_pressure: [f64; 4],
    spool_reference: f64,
    d_spool_reference: [f64; 4],
    /// Opening of the counterbalance valve (1 when none is fitted).
    counterbalance_opening: f64,
}

/// Everything a caller may want to read about one cylinder at an instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CylinderOutputs {
    /// Piston position x_c \[m\].
    pub position: f64,
    /// Piston velocity v_c [m/s].
    pub velocity: f64,
    /// Cap-side pressure P_C1 \[Pa\].
    pub cap_pressure: f64,
    /// Rod-side pressure P_C2 \[Pa\].
    pub rod_pressure: f64,
    /// Spool position x_v \[m\].
    pub spool_position: f64,
    /// Spool reference x_v,ref the valve is following \[m\] (eq 3.5 or 3.10).
    pub spool_reference: f64,
    /// Flow into the cap side Q_C1 [m^3/s] (eq 3.7; its outflow scaled by the
    /// counterbalance valve's opening when one sits in the cap side's line).
    pub cap_flow: f64,
    /// Flow into the rod side Q_C2 [m^3/s] (eq 3.8; likewise for a rod-side counterbalance
    /// valve).
    pub rod_flow: f64,
    /// Signed metered supply flow, the Q_v of the first-order model: +Q_C1 when the spool
    /// connects the cap side to the pump, -Q_C2 when it connects the rod side [m^3/s].
    pub valve_flow: f64,
    /// Pressure this valve section reports to the load-sense line \[Pa\].
    pub load_pressure: f64,
    /// End-stop contact force on the piston (positive pushes towards extension) \[N\].
    pub end_stop_force: f64,
    /// Flow out of the cap side through its port relief valve to tank [m^3/s] (>= 0; 0 when
    /// none is fitted).
    pub cap_relief_flow: f64,
    /// Flow out of the rod side through its port relief valve to tank [m^3/s] (>= 0).
    pub rod_relief_flow: f64,
    /// Flow from tank into the cap side through its anti-cavitation valve [m^3/s] (>= 0).
    pub cap_anti_cavitation_flow: f64,
    /// Flow from tank into the rod side through its anti-cavitation valve [m^3/s] (>= 0).
    pub rod_anti_cavitation_flow: f64,
    /// The cap side is at the cavitation floor ([`HydraulicModel::is_cavitating`]).
    pub cap_cavitating: bool,
    /// The rod side is at the cavitation floor ([`HydraulicModel::is_cavitating`]).
    pub rod_cavitating: bool,
    /// Opening of the counterbalance valve, 0 (closed: the load chamber cannot drain) to 1
    /// (fully open), from the pressures whether or not flow passes
    /// ([`crate::params::CounterbalanceParameters`]); 1 when none is fitted.
    pub counterbalance_opening: f64,
}

impl CylinderOutputs {
    /// Whether either port relief valve passes flow.
    pub fn relieving(&self) -> bool {
        self.cap_relief_flow > 0.0 || self.rod_relief_flow > 0.0
    }

    /// Whether either chamber is at the cavitation floor.
    pub fn cavitating(&self) -> bool {
        self.cap_cavitating || self.rod_cavitating
    }
}

/// Pump quantities at an instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PumpOutputs {
    /// Supply pressure P_s \[Pa\].
    pub supply_pressure: f64,
    /// Normalised swash angle alpha_SP [-].
    pub swash_angle: f64,
    /// Pump flow Q_p [m^3/s] (eq 3.13).
    pub pump_flow: f64,
    /// Consumption Q_sys [m^3/s] (eq 3.15): flow from the pump into the valves.
    pub system_flow: f64,
    /// Sensed load pressure P_LS \[Pa\] (eq 3.14 or the working-port rule).
    pub load_sense_pressure: f64,
}

/// The hydraulic system as an ODE: right-hand side, analytic Jacobian, outputs, rest states.
#[derive(Debug, Clone)]
pub struct HydraulicModel {
    params: HydraulicParameters,
    cylinders: Vec<CylinderConstants>,
    pump: PumpConstants,
}

impl HydraulicModel {
    /// Validates `params` and derives the constants.
    pub fn new(params: HydraulicParameters) -> Result<Self> {
        params.validate()?;
        let (cylinders, pump) = derive(&params);
        Ok(Self {
            params,
            cylinders,
            pump,
        })
    }

    /// The parameters in use.
    pub fn parameters(&self) -> &HydraulicParameters {
        &self.params
    }

    /// Replaces the parameters (for example a fault knob between two control intervals).
    /// The new set is validated first and must keep the number of actuators.
    pub fn set_parameters(&mut self, params: HydraulicParameters) -> Result<()> {
        params.validate()?;
        if params.actuators.len() != self.cylinders.len() {
            return Err(Error::InvalidStructure(format!(
                "the number of actuators cannot change on a model ({} -> {})",
                self.cylinders.len(),
                params.actuators.len()
            )));
        }
        let (cylinders, pump) = derive(&params);
        self.params = params;
        self.cylinders = cylinders;
        self.pump = pump;
        Ok(())
    }

    /// Number of actuators N.
    pub fn actuator_count(&self) -> usize {
        self.cylinders.len()
    }

    /// Length of the state vector, `5 N + 2`.
    pub fn state_len(&self) -> usize {
        CYLINDER_STATES * self.cylinders.len() + PUMP_STATES
    }

    /// Index of P_s in the state vector (alpha_SP follows it).
    pub fn supply_pressure_index(&self) -> usize {
        CYLINDER_STATES * self.cylinders.len()
    }

    /// Typical magnitudes of the states (0.1 m, 0.1 m/s, 10 MPa, 1 mm, 10 MPa, 1), used by the
    /// integrator to work in variables of order one.
    pub fn state_scales(&self, scales: &mut [f64]) {
        for i in 0..self.cylinders.len() {
            let b = CYLINDER_STATES * i;
            scales[b + POSITION] = 0.1;
            scales[b + VELOCITY] = 0.1;
            scales[b + CAP_PRESSURE] = 1.0e7;
            scales[b + ROD_PRESSURE] = 1.0e7;
            scales[b + SPOOL] = 1.0e-3;
        }
        let p = self.supply_pressure_index();
        scales[p] = 1.0e7;
        scales[p + 1] = 1.0;
    }

    /// Checks a rigid-load mass matrix against this model's piston masses: `N * N` finite
    /// entries (or none: no load), column-major, symmetric within
    /// [`crate::load::LOAD_MASS_SYMMETRY_TOLERANCE`], and `diag(m_p) + M_load` positive
    /// definite. Errors name the entry and the value.
    pub fn validate_load_mass(&self, load_mass: &[f64]) -> Result<()> {
        let n = self.cylinders.len();
        self.check_load_mass_in(load_mass, &mut vec![0.0; n * n])
    }

    /// [`Self::validate_load_mass`] in the caller's `work` buffer (`N * N` entries).
    pub(crate) fn check_load_mass_in(&self, load_mass: &[f64], work: &mut [f64]) -> Result<()> {
        let n = self.cylinders.len();
        check_load_mass(load_mass, |i| self.cylinders[i].mass, n, work)
    }

    /// Checks every input against this model: lengths, finiteness, and the rigid load
    /// ([`Self::validate_load_mass`]). The right-hand side and the Jacobian assume inputs that
    /// pass; with a load whose total mass matrix is not positive definite they return NaN
    /// accelerations (which the integrator reports as a failure).
    pub fn validate_inputs(&self, inputs: &Inputs) -> Result<()> {
        let n = self.cylinders.len();
        validate_inputs(&inputs.valve_commands, &inputs.external_forces, n)?;
        validate_pressure_offsets(&inputs.pressure_offsets, n)?;
        self.validate_load_mass(&inputs.load_mass)
    }

    /// Factorises diag(m_p) + M_load into the scratch; false if it is not positive definite.
    fn load_factor(&self, load_mass: &[f64], scratch: &mut Scratch) -> bool {
        let n = self.cylinders.len();
        total_mass(
            load_mass,
            |i| self.cylinders[i].mass,
            n,
            &mut scratch.mass_factor,
        );
        cholesky(&mut scratch.mass_factor, n).is_ok()
    }

    /// Solves (diag(m_p) + M_load) a = F for the net forces in `scratch.forces`, in place:
    /// the accelerations (NaN if the matrix is not positive definite).
    fn load_solve(&self, load_mass: &[f64], scratch: &mut Scratch) {
        let n = self.cylinders.len();
        if self.load_factor(load_mass, scratch) {
            cholesky_solve(&scratch.mass_factor, n, &mut scratch.forces);
        } else {
            scratch.forces.iter_mut().for_each(|f| *f = f64::NAN);
        }
    }

    /// The inverse of diag(m_p) + M_load into `scratch.mass_inverse`, column-major (NaN if it
    /// is not positive definite).
    fn load_inverse(&self, load_mass: &[f64], scratch: &mut Scratch) {
        let n = self.cylinders.len();
        if self.load_factor(load_mass, scratch) {
            for j in 0..n {
                let column = &mut scratch.mass_inverse[j * n..(j + 1) * n];
                column.iter_mut().for_each(|v| *v = 0.0);
                column[j] = 1.0;
                cholesky_solve(&scratch.mass_factor, n, column);
            }
        } else {
            scratch.mass_inverse.iter_mut().for_each(|v| *v = f64::NAN);
        }
    }

    /// Valve flows, load pressure and spool reference of cylinder `i` (eqs 3.6-3.10); the
    /// feed-forward sees the pressures with the reading errors `offsets`. With `DERIVATIVES`
    /// false the partial derivatives stay zero and are not computed (the right-hand side's
    /// case: the values are the same to the bit, without the divisions of the slopes).
    #[inline(always)]
    fn algebra<const DERIVATIVES: bool>(
        &self,
        i: usize,
        x: &[f64],
        command: f64,
        offsets: &PressureSensorOffsets,
    ) -> CylinderAlgebra {
        let c = &self.cylinders[i];
        let b = CYLINDER_STATES * i;
        let p1 = x[b + CAP_PRESSURE];
        let p2 = x[b + ROD_PRESSURE];
        let xv = x[b + SPOOL];
        let ps = x[self.supply_pressure_index()];
        let pt = self.pump.tank_pressure;
        let k = c.orifice_gain;
        let ar = c.area_ratio;
        let opening = xv.abs();
        let mut a = CylinderAlgebra::default();

        // Orifice flows of the critically centred valve (eqs 3.6-3.8, sign outside the root).
        if xv >= 0.0 {
            let (psi, dpsi) = check_root(ps - p1, c.transition, c.sqrt_transition);
            let (phi, dphi) = signed_root(p2 - pt, c.transition, c.sqrt_transition);
            a.cap_flow = k * opening * psi;
            a.rod_flow = -ar * k * opening * phi;
            a.supply_flow = a.cap_flow;
            if DERIVATIVES {
                a.d_cap_flow[D_P1] = -k * opening * dpsi;
                a.d_cap_flow[D_PS] = k * opening * dpsi;
                a.d_cap_flow[D_XV] = k * psi;
                a.d_rod_flow[D_P2] = -ar * k * opening * dphi;
                a.d_rod_flow[D_XV] = -ar * k * phi;
                a.d_supply_flow = a.d_cap_flow;
            }
        } else {
            let (phi, dphi) = signed_root(p1 - pt, c.transition, c.sqrt_transition);
            let (psi, dpsi) = check_root(ps - p2, c.transition, c.sqrt_transition);
            a.cap_flow = -k * opening * phi;
            a.rod_flow = ar * k * opening * psi;
            a.supply_flow = a.rod_flow;
            if DERIVATIVES {
                a.d_cap_flow[D_P1] = -k * opening * dphi;
                a.d_cap_flow[D_XV] = k * phi;
                a.d_rod_flow[D_P2] = -ar * k * opening * dpsi;
                a.d_rod_flow[D_PS] = ar * k * opening * dpsi;
                a.d_rod_flow[D_XV] = -ar * k * psi;
                a.d_supply_flow = a.d_rod_flow;
            }
        }

        // Worn spool lands (a fault): each work port leaks from the supply and to tank,
        // whatever the spool does; upstream of a counterbalance valve, which then gates the
        // leak out of the chamber it holds as it gates the metered outflow.
        if c.valve_leakage > 0.0 {
            let g = c.valve_leakage;
            a.cap_flow += g * (ps - p1) - g * (p1 - pt);
            a.rod_flow += g * (ps - p2) - g * (p2 - pt);
            a.supply_flow += g * (ps - p1) + g * (ps - p2);
            if DERIVATIVES {
                a.d_cap_flow[D_P1] -= 2.0 * g;
                a.d_cap_flow[D_PS] += g;
                a.d_rod_flow[D_P2] -= 2.0 * g;
                a.d_rod_flow[D_PS] += g;
                a.d_supply_flow[D_P1] -= g;
                a.d_supply_flow[D_P2] -= g;
                a.d_supply_flow[D_PS] += 2.0 * g;
            }
        }

        // Counterbalance valve: its opening scales the outflow of the chamber it holds (the
        // inflow passes its check valve). The rod side drains for x_v >= 0, the cap side for
        // x_v < 0; the supply side is never gated.
        a.counterbalance_opening = 1.0;
        if let Some(cb) = &c.counterbalance {
            let (load, pilot, load_index, pilot_index) = if cb.on_cap {
                (p1, p2, D_P1, D_P2)
            } else {
                (p2, p1, D_P2, D_P1)
            };
            let (w, dw_load, dw_pilot) = cb.opening(load, pilot, pt);
            a.counterbalance_opening = w;
            let draining = if cb.on_cap { xv < 0.0 } else { xv >= 0.0 };
            let (flow, d_flow) = if cb.on_cap {
                (&mut a.cap_flow, &mut a.d_cap_flow)
            } else {
                (&mut a.rod_flow, &mut a.d_rod_flow)
            };
            if draining && *flow < 0.0 {
                let q = *flow;
                if DERIVATIVES {
                    for d in d_flow.iter_mut() {
                        *d *= w;
                    }
                    d_flow[load_index] += q * dw_load;
                    d_flow[pilot_index] += q * dw_pilot;
                }
                *flow = q * w;
            }
        }

        // Load-sense pressure of this section.
        match self.pump.rule {
            LoadSensing::MaxChamber => {
                if p1 >= p2 {
                    a.load_pressure = p1;
                    if DERIVATIVES {
                        a.d_load_pressure[D_P1] = 1.0;
                    }
                } else {
                    a.load_pressure = p2;
                    if DERIVATIVES {
                        a.d_load_pressure[D_P2] = 1.0;
                    }
                }
            }
            LoadSensing::WorkingPort => {
                let (port, port_index, direction) = if xv >= 0.0 {
                    (p1, D_P1, 1.0)
                } else {
                    (p2, D_P2, -1.0)
                };
                let (w, dw) = smoothstep(opening / c.load_sense_opening);
                a.load_pressure = pt + w * (port - pt);
                if DERIVATIVES {
                    a.d_load_pressure[port_index] = w;
                    a.d_load_pressure[D_XV] = dw / c.load_sense_opening * direction * (port - pt);
                }
            }
        }

        // Spool reference: open loop (eq 3.5) or feed-forward flow control (eqs 2.15,
        // 3.9-3.10), branch chosen by the sign of the flow reference, which is constant over an
        // interval. The drop is the measured one: true pressures plus the reading offsets
        // (zero offsets leave the true drop unchanged to the bit).
        match c.control {
            ValveControl::SpoolPosition => {
                a.spool_reference = command.clamp(-c.max_opening, c.max_opening);
            }
            ValveControl::Flow => {
                let (drop, chamber, gain) = if command >= 0.0 {
                    (
                        (ps - p1) + (offsets.supply_pressure - offsets.cap_pressure),
                        D_P1,
                        c.feed_forward_gain,
                    )
                } else {
                    (
                        (ps - p2) + (offsets.supply_pressure - offsets.rod_pressure),
                        D_P2,
                        ar * c.feed_forward_gain,
                    )
                };
                let effective = drop.max(c.feed_forward_epsilon);
                let raw = command / (gain * effective.sqrt());
                if raw.abs() >= c.max_opening {
                    a.spool_reference = raw.signum() * c.max_opening;
                } else {
                    a.spool_reference = raw;
                    if DERIVATIVES && drop > c.feed_forward_epsilon {
                        let d = -0.5 * raw / drop;
                        a.d_spool_reference[D_PS] = d;
                        a.d_spool_reference[chamber] = -d;
                    }
                }
            }
        }
        // A jammed spool goes to its position whatever the reference (a fault).
        if let Some(stuck) = c.stuck_spool {
            a.spool_reference = stuck;
            a.d_spool_reference = [0.0; 4];
        }
        a
    }

    /// End-stop force on the piston and its derivatives in (x_c, v_c); see
    /// [`crate::params::EndStopParameters`].
    #[inline(always)]
    fn end_stop(c: &CylinderConstants, x: f64, v: f64) -> (f64, f64, f64) {
        let (mut force, mut d_x, mut d_v) = (0.0, 0.0, 0.0);
        let lower = -x;
        if lower > 0.0 {
            let (r, dr) = soft_ramp(lower, c.stop_transition);
            let (w, dw) = smoothstep(lower / c.stop_transition);
            let dw = dw / c.stop_transition;
            // penetration rate is -v
            let f = c.stop_stiffness * r - c.stop_damping * w * v;
            if f > 0.0 {
                force += f;
                d_x -= c.stop_stiffness * dr - c.stop_damping * dw * v;
                d_v -= c.stop_damping * w;
            }
        }
        let upper = x - c.stroke;
        if upper > 0.0 {
            let (r, dr) = soft_ramp(upper, c.stop_transition);
            let (w, dw) = smoothstep(upper / c.stop_transition);
            let dw = dw / c.stop_transition;
            let g = c.stop_stiffness * r + c.stop_damping * w * v;
            if g > 0.0 {
                force -= g;
                d_x -= c.stop_stiffness * dr + c.stop_damping * dw * v;
                d_v -= c.stop_damping * w;
            }
        }
        (force, d_x, d_v)
    }

    /// Chamber volumes (eqs 3.3-3.4 denominators), floored at 1 % of V_0 so that wild Newton
    /// iterates far outside the stroke cannot divide by zero; returns whether each is floored.
    fn volumes(c: &CylinderConstants, x: f64) -> (f64, bool, f64, bool) {
        let v1 = c.dead_volume + c.cap_area * x;
        let v2 = c.dead_volume + c.rod_area * (c.stroke - x);
        (
            v1.max(c.volume_floor),
            v1 < c.volume_floor,
            v2.max(c.volume_floor),
            v2 < c.volume_floor,
        )
    }

    /// The sensed load pressure P_LS and the cylinder that sets it (None: the tank).
    fn load_sense(&self, algebra: &[CylinderAlgebra]) -> (f64, Option<usize>) {
        let mut best = self.load_sense_start();
        for (i, a) in algebra.iter().enumerate() {
            Self::load_sense_step(&mut best, i, a.load_pressure);
        }
        best
    }

    /// [`Self::load_sense`] before the first cylinder.
    fn load_sense_start(&self) -> (f64, Option<usize>) {
        match self.pump.rule {
            LoadSensing::WorkingPort => (self.pump.tank_pressure, None),
            LoadSensing::MaxChamber => (f64::NEG_INFINITY, None),
        }
    }

    /// [`Self::load_sense`]'s step for cylinder `i` with load pressure `p`.
    fn load_sense_step(best: &mut (f64, Option<usize>), i: usize, p: f64) {
        if p > best.0 {
            *best = (p, Some(i));
        }
    }

    /// Right-hand side `dx/dt = f(x, u)` of eqs 3.1-3.17 (with the regularisations of this
    /// crate), written into `dx`. `x` and `dx` have [`Self::state_len`] entries;
    /// `scratch` needs [`Self::actuator_count`] entries and is overwritten.
    pub fn rhs(&self, x: &[f64], inputs: &Inputs, dx: &mut [f64], scratch: &mut Scratch) {
        let coupled = inputs.has_load();
        let law = &self.pump.bulk_modulus;
        let pt = self.pump.tank_pressure;
        let mut system_flow = 0.0;
        // the cylinders' algebra is used where it is computed (kept in registers, without
        // its derivatives), the load-sensing maximum taken as it goes
        let mut load_sense = self.load_sense_start();
        for (i, c) in self.cylinders.iter().enumerate() {
            let b = CYLINDER_STATES * i;
            let a =
                &self.algebra::<false>(i, x, inputs.valve_commands[i], &inputs.pressure_offsets[i]);
            Self::load_sense_step(&mut load_sense, i, a.load_pressure);
            let (pos, vel) = (x[b + POSITION], x[b + VELOCITY]);
            let (p1, p2, xv) = (x[b + CAP_PRESSURE], x[b + ROD_PRESSURE], x[b + SPOOL]);
            let (v1, _, v2, _) = Self::volumes(c, pos);
            let (stop, _, _) = Self::end_stop(c, pos, vel);
            let leak = c.leakage * (p1 - p2);
            // eq 3.1
            dx[b + POSITION] = vel;
            // eq 3.2 plus the end stop; with a rigid load the net forces are kept for the
            // coupled solve below
            let force = p1 * c.cap_area
                - p2 * c.rod_area
                - c.coulomb * friction_tanh(c.k_tanh * vel)
                - c.viscous * vel
                - inputs.external_forces[i]
                + stop;
            dx[b + VELOCITY] = force * c.inverse_mass;
            if coupled {
                scratch.forces[i] = force;
            }
            // eqs 3.3-3.4, with the port valves' flows and the pressure-dependent modulus when
            // they are modelled
            let mut net1 = a.cap_flow - leak - c.cap_area * vel;
            let mut net2 = a.rod_flow + leak + c.rod_area * vel;
            if c.relief.is_some() || c.anti_cavitation.is_some() {
                let (relief1, makeup1, _) = port_flows(c, p1, pt);
                let (relief2, makeup2, _) = port_flows(c, p2, pt);
                net1 += makeup1 - relief1;
                net2 += makeup2 - relief2;
            }
            let (beta1, _) = law.at(p1);
            let (beta2, _) = law.at(p2);
            dx[b + CAP_PRESSURE] = beta1 / v1 * net1;
            dx[b + ROD_PRESSURE] = beta2 / v2 * net2;
            // eq 3.5
            dx[b + SPOOL] = (a.spool_reference - xv) * c.inverse_time_constant;
            system_flow += a.supply_flow;
        }
        if coupled {
            // (diag(m_p) + M_load) dv/dt = F, for all cylinders at once
            self.load_solve(&inputs.load_mass, scratch);
            for (i, acceleration) in scratch.forces.iter().enumerate() {
                dx[CYLINDER_STATES * i + VELOCITY] = *acceleration;
            }
        }
        let (ps_index, alpha_index) = (
            self.supply_pressure_index(),
            self.supply_pressure_index() + 1,
        );
        let (ps, alpha) = (x[ps_index], x[alpha_index]);
        let p = &self.pump;
        let (load, _) = load_sense;
        // eq 3.16 with a smooth saturation gate
        let raw_swash = (load + p.margin - ps) / (p.time_constant * p.margin);
        let (g_alpha, _) = if raw_swash > 0.0 {
            gate(p.max_swash - alpha, p.swash_band)
        } else {
            gate(alpha - p.min_swash, p.swash_band)
        };
        dx[alpha_index] = raw_swash * g_alpha;
        // eqs 3.13, 3.15, 3.17 with a smooth saturation gate
        let (beta_s, _) = law.at(ps);
        let raw_pressure = beta_s / p.volume * (p.full_flow * alpha - system_flow - p.leakage * ps);
        let (g_p, _) = if raw_pressure > 0.0 {
            gate(p.max_pressure - ps, p.pressure_band)
        } else {
            gate(ps - p.tank_pressure, p.pressure_band)
        };
        dx[ps_index] = raw_pressure * g_p;
    }

    /// Analytic Jacobian `df/dx` written into `jac`, column-major with leading dimension
    /// [`Self::state_len`] (the layout of a nalgebra `DMatrix`). Every entry is overwritten.
    pub fn jacobian(&self, x: &[f64], inputs: &Inputs, jac: &mut [f64], scratch: &mut Scratch) {
        let n_states = self.state_len();
        jac.iter_mut().for_each(|v| *v = 0.0);
        let mut set = |row: usize, col: usize, value: f64| jac[col * n_states + row] += value;
        let n = self.cylinders.len();
        for i in 0..n {
            scratch.algebra[i] =
                self.algebra::<true>(i, x, inputs.valve_commands[i], &inputs.pressure_offsets[i]);
        }
        let coupled = inputs.has_load();
        let law = &self.pump.bulk_modulus;
        let pt = self.pump.tank_pressure;
        let ps_index = self.supply_pressure_index();
        let alpha_index = ps_index + 1;
        let p = &self.pump;
        let mut system_flow = 0.0;
        let mut d_system_flow_d_ps = 0.0;
        for (i, c) in self.cylinders.iter().enumerate() {
            let b = CYLINDER_STATES * i;
            let a = scratch.algebra[i];
            let (pos, vel) = (x[b + POSITION], x[b + VELOCITY]);
            let (p1, p2) = (x[b + CAP_PRESSURE], x[b + ROD_PRESSURE]);
            let (v1, floored1, v2, floored2) = Self::volumes(c, pos);
            let (_, stop_dx, stop_dv) = Self::end_stop(c, pos, vel);
            let leak = c.leakage * (p1 - p2);
            // velocity row
            set(b, b + VELOCITY, 1.0);
            let sech2 = 1.0 - friction_tanh(c.k_tanh * vel).powi(2);
            let d_force_d_velocity = -c.coulomb * c.k_tanh * sech2 - c.viscous + stop_dv;
            if coupled {
                // dF_i / d(x_c, v_c, P_C1, P_C2); the rows follow from the mass matrix below
                scratch.force_partials[i] = [stop_dx, d_force_d_velocity, c.cap_area, -c.rod_area];
            } else {
                set(b + VELOCITY, b + POSITION, stop_dx / c.mass);
                set(b + VELOCITY, b + VELOCITY, d_force_d_velocity / c.mass);
                set(b + VELOCITY, b + CAP_PRESSURE, c.cap_area / c.mass);
                set(b + VELOCITY, b + ROD_PRESSURE, -c.rod_area / c.mass);
            }
            // port valves (net inflow and its slope in the chamber's own pressure)
            let mut net1 = a.cap_flow - leak - c.cap_area * vel;
            let mut net2 = a.rod_flow + leak + c.rod_area * vel;
            let (mut d_port1, mut d_port2) = (0.0, 0.0);
            if c.relief.is_some() || c.anti_cavitation.is_some() {
                let (relief1, makeup1, d1) = port_flows(c, p1, pt);
                let (relief2, makeup2, d2) = port_flows(c, p2, pt);
                net1 += makeup1 - relief1;
                net2 += makeup2 - relief2;
                d_port1 = d1;
                d_port2 = d2;
            }
            let (beta1, d_beta1) = law.at(p1);
            let (beta2, d_beta2) = law.at(p2);
            // cap pressure row
            if !floored1 {
                set(
                    b + CAP_PRESSURE,
                    b + POSITION,
                    -beta1 * net1 * c.cap_area / (v1 * v1),
                );
            }
            set(b + CAP_PRESSURE, b + VELOCITY, -beta1 * c.cap_area / v1);
            set(
                b + CAP_PRESSURE,
                b + CAP_PRESSURE,
                beta1 / v1 * (a.d_cap_flow[D_P1] - c.leakage),
            );
            if d_beta1 != 0.0 || d_port1 != 0.0 {
                set(
                    b + CAP_PRESSURE,
                    b + CAP_PRESSURE,
                    d_beta1 / v1 * net1 + beta1 / v1 * d_port1,
                );
            }
            set(
                b + CAP_PRESSURE,
                b + ROD_PRESSURE,
                beta1 / v1 * (a.d_cap_flow[D_P2] + c.leakage),
            );
            set(b + CAP_PRESSURE, b + SPOOL, beta1 / v1 * a.d_cap_flow[D_XV]);
            set(b + CAP_PRESSURE, ps_index, beta1 / v1 * a.d_cap_flow[D_PS]);
            // rod pressure row
            if !floored2 {
                set(
                    b + ROD_PRESSURE,
                    b + POSITION,
                    beta2 * net2 * c.rod_area / (v2 * v2),
                );
            }
            set(b + ROD_PRESSURE, b + VELOCITY, beta2 * c.rod_area / v2);
            set(
                b + ROD_PRESSURE,
                b + CAP_PRESSURE,
                beta2 / v2 * (a.d_rod_flow[D_P1] + c.leakage),
            );
            set(
                b + ROD_PRESSURE,
                b + ROD_PRESSURE,
                beta2 / v2 * (a.d_rod_flow[D_P2] - c.leakage),
            );
            if d_beta2 != 0.0 || d_port2 != 0.0 {
                set(
                    b + ROD_PRESSURE,
                    b + ROD_PRESSURE,
                    d_beta2 / v2 * net2 + beta2 / v2 * d_port2,
                );
            }
            set(b + ROD_PRESSURE, b + SPOOL, beta2 / v2 * a.d_rod_flow[D_XV]);
            set(b + ROD_PRESSURE, ps_index, beta2 / v2 * a.d_rod_flow[D_PS]);
            // spool row
            let inv_tau = 1.0 / c.time_constant;
            set(
                b + SPOOL,
                b + CAP_PRESSURE,
                a.d_spool_reference[D_P1] * inv_tau,
            );
            set(
                b + SPOOL,
                b + ROD_PRESSURE,
                a.d_spool_reference[D_P2] * inv_tau,
            );
            set(b + SPOOL, b + SPOOL, -inv_tau);
            set(b + SPOOL, ps_index, a.d_spool_reference[D_PS] * inv_tau);
            system_flow += a.supply_flow;
            d_system_flow_d_ps += a.d_supply_flow[D_PS];
        }

        if coupled {
            // dv_i/dt = sum_j [(diag(m_p) + M_load)^-1]_ij F_j, and F_j depends on cylinder j's
            // states only
            self.load_inverse(&inputs.load_mass, scratch);
            for i in 0..n {
                for j in 0..n {
                    let w = scratch.mass_inverse[j * n + i];
                    let partials = scratch.force_partials[j];
                    let (row, col) = (CYLINDER_STATES * i + VELOCITY, CYLINDER_STATES * j);
                    set(row, col + POSITION, w * partials[0]);
                    set(row, col + VELOCITY, w * partials[1]);
                    set(row, col + CAP_PRESSURE, w * partials[2]);
                    set(row, col + ROD_PRESSURE, w * partials[3]);
                }
            }
        }
        let (ps, alpha) = (x[ps_index], x[alpha_index]);
        let (load, leader) = self.load_sense(&scratch.algebra[..n]);
        // swash row (eq 3.16)
        let raw_swash = (load + p.margin - ps) / (p.time_constant * p.margin);
        let (g_alpha, d_g_alpha) = if raw_swash > 0.0 {
            let (g, dg) = gate(p.max_swash - alpha, p.swash_band);
            (g, -dg)
        } else {
            gate(alpha - p.min_swash, p.swash_band)
        };
        let k_swash = g_alpha / (p.time_constant * p.margin);
        set(alpha_index, alpha_index, raw_swash * d_g_alpha);
        set(alpha_index, ps_index, -k_swash);
        if let Some(l) = leader {
            let b = CYLINDER_STATES * l;
            let d = scratch.algebra[l].d_load_pressure;
            set(alpha_index, b + CAP_PRESSURE, k_swash * d[D_P1]);
            set(alpha_index, b + ROD_PRESSURE, k_swash * d[D_P2]);
            set(alpha_index, b + SPOOL, k_swash * d[D_XV]);
        }
        // supply pressure row (eq 3.17)
        let (beta_s, d_beta_s) = law.at(ps);
        let net_s = p.full_flow * alpha - system_flow - p.leakage * ps;
        let raw_pressure = beta_s / p.volume * net_s;
        let (g_p, d_g_p) = if raw_pressure > 0.0 {
            let (g, dg) = gate(p.max_pressure - ps, p.pressure_band);
            (g, -dg)
        } else {
            gate(ps - p.tank_pressure, p.pressure_band)
        };
        let k_p = beta_s / p.volume * g_p;
        set(
            ps_index,
            ps_index,
            k_p * (-d_system_flow_d_ps - p.leakage) + raw_pressure * d_g_p,
        );
        if d_beta_s != 0.0 {
            set(ps_index, ps_index, d_beta_s / p.volume * net_s * g_p);
        }
        set(ps_index, alpha_index, k_p * p.full_flow);
        for i in 0..n {
            let b = CYLINDER_STATES * i;
            let d = scratch.algebra[i].d_supply_flow;
            set(ps_index, b + CAP_PRESSURE, -k_p * d[D_P1]);
            set(ps_index, b + ROD_PRESSURE, -k_p * d[D_P2]);
            set(ps_index, b + SPOOL, -k_p * d[D_XV]);
        }
    }

    /// Fills the per-cylinder and pump outputs (flows, forces, sensed pressure) at state `x`.
    /// `cylinders` needs [`Self::actuator_count`] entries.
    pub fn outputs(
        &self,
        x: &[f64],
        inputs: &Inputs,
        cylinders: &mut [CylinderOutputs],
        pump: &mut PumpOutputs,
        scratch: &mut Scratch,
    ) {
        let n = self.cylinders.len();
        let mut system_flow = 0.0;
        for (i, c) in self.cylinders.iter().enumerate() {
            let a =
                self.algebra::<true>(i, x, inputs.valve_commands[i], &inputs.pressure_offsets[i]);
            scratch.algebra[i] = a;
            let b = CYLINDER_STATES * i;
            let (stop, _, _) = Self::end_stop(c, x[b + POSITION], x[b + VELOCITY]);
            let xv = x[b + SPOOL];
            let pt = self.pump.tank_pressure;
            let (p1, p2) = (x[b + CAP_PRESSURE], x[b + ROD_PRESSURE]);
            let (cap_relief_flow, cap_anti_cavitation_flow, _) = port_flows(c, p1, pt);
            let (rod_relief_flow, rod_anti_cavitation_flow, _) = port_flows(c, p2, pt);
            cylinders[i] = CylinderOutputs {
                position: x[b + POSITION],
                velocity: x[b + VELOCITY],
                cap_pressure: x[b + CAP_PRESSURE],
                rod_pressure: x[b + ROD_PRESSURE],
                spool_position: xv,
                spool_reference: a.spool_reference,
                cap_flow: a.cap_flow,
                rod_flow: a.rod_flow,
                valve_flow: if xv >= 0.0 {
                    a.supply_flow
                } else {
                    -a.supply_flow
                },
                load_pressure: a.load_pressure,
                end_stop_force: stop,
                cap_relief_flow,
                rod_relief_flow,
                cap_anti_cavitation_flow,
                rod_anti_cavitation_flow,
                cap_cavitating: self.is_cavitating(p1),
                rod_cavitating: self.is_cavitating(p2),
                counterbalance_opening: a.counterbalance_opening,
            };
            system_flow += a.supply_flow;
        }
        let ps_index = self.supply_pressure_index();
        let (load, _) = self.load_sense(&scratch.algebra[..n]);
        *pump = PumpOutputs {
            supply_pressure: x[ps_index],
            swash_angle: x[ps_index + 1],
            pump_flow: self.pump.full_flow * x[ps_index + 1],
            system_flow,
            load_sense_pressure: load,
        };
    }

    /// The effective bulk modulus of the oil at the (gauge) pressure `p` \[Pa\] and its
    /// derivative in `p` ([`crate::fluid`]; constant without entrained air).
    pub fn bulk_modulus(&self, p: f64) -> (f64, f64) {
        self.pump.bulk_modulus.at(p)
    }

    /// The lowest pressure a chamber can reach, the cavitation pressure as a gauge pressure
    /// \[Pa\]; `None` for the thesis's constant bulk modulus, which bounds nothing.
    pub fn cavitation_floor(&self) -> Option<f64> {
        self.pump.bulk_modulus.cavitation_floor()
    }

    /// Whether a chamber at the (gauge) pressure `p` is at the cavitation floor: with entrained
    /// air, when its free air is at less than a tenth of its atmospheric partial pressure
    /// (`p < floor + 0.1 (p_atm - p_cav)`: the bubbles have grown at least fivefold, the
    /// chamber is filling with vapour and air); with the constant modulus, when `p` is below
    /// the vapour pressure of a standard atmosphere, -101325 Pa (an absolute pressure below
    /// zero, which oil cannot have).
    pub fn is_cavitating(&self, p: f64) -> bool {
        match self.cavitation_floor() {
            Some(floor) => p < 0.9 * floor,
            None => p < -STANDARD_ATMOSPHERE,
        }
    }

    /// A rest state: every piston at `positions[i]` and still, spools centred, chamber
    /// pressures in equilibrium with `forces[i]`, pump at its idle equilibrium. Written into
    /// `x` ([`Self::state_len`] entries).
    ///
    /// With cross-piston leakage the only leak-free rest has equal chamber pressures,
    /// P_C1 = P_C2 = F_ext / (A_C1 - A_C2). For a pulling load (that pressure below P_t) the cap
    /// side is set to P_t and the rod side carries the load, P_C2 = (P_t A_C1 - F_ext) / A_C2;
    /// leakage then lets the piston creep slowly. The pump rests where eq 3.16 is still:
    /// P_s = P_LS + Delta P_LS with alpha_SP = c_s P_s / Q_full, unless a swash limit binds
    /// (see [`pump_rest`]).
    pub fn rest_state(&self, positions: &[f64], forces: &[f64], x: &mut [f64]) -> Result<()> {
        let n = self.cylinders.len();
        for (name, values) in [("positions", positions), ("forces", forces)] {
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
        let pt = self.pump.tank_pressure;
        let mut load = match self.pump.rule {
            LoadSensing::WorkingPort => pt,
            LoadSensing::MaxChamber => f64::NEG_INFINITY,
        };
        for (i, c) in self.cylinders.iter().enumerate() {
            let position = positions[i];
            if !(0.0..=c.stroke).contains(&position) {
                return Err(Error::InvalidInput {
                    field: format!("positions[{i}]"),
                    value: position,
                    reason: "must lie within the stroke [0, x_c,max]",
                });
            }
            let equal = forces[i] / (c.cap_area - c.rod_area);
            let (p1, p2) = if equal >= pt {
                (equal, equal)
            } else {
                (pt, (pt * c.cap_area - forces[i]) / c.rod_area)
            };
            let b = CYLINDER_STATES * i;
            x[b + POSITION] = position;
            x[b + VELOCITY] = 0.0;
            x[b + CAP_PRESSURE] = p1;
            x[b + ROD_PRESSURE] = p2;
            x[b + SPOOL] = 0.0;
            if self.pump.rule == LoadSensing::MaxChamber {
                load = load.max(p1).max(p2);
            }
        }
        let (ps, alpha) = pump_rest(&self.params.pump, load);
        let index = self.supply_pressure_index();
        x[index] = ps;
        x[index + 1] = alpha;
        Ok(())
    }

    /// The state of the machine at rest with its valves closed (static equilibrium): every
    /// piston at `positions[i]` \[m\] and still, every spool centred, the chamber pressures
    /// balancing the external forces `forces[i]` \[N\] (gravity through the linkage, tool,
    /// payload) as `preload` says, and the pump at its stand-by equilibrium for the sensed
    /// pressure ([`pump_rest`]: P_t + Delta P_LS with working-port load sensing and closed
    /// spools; the highest chamber pressure + Delta P_LS with the thesis's rule). Written into
    /// `x` ([`Self::state_len`] entries).
    ///
    /// The force balance `P_C1 A_C1 - P_C2 A_C2 = F_ext` holds to rounding; with
    /// [`Preload::EqualPressures`] this is [`Self::rest_state`] for pushing loads. Errors, naming
    /// the entry: lengths or non-finite values; a position outside `[0, x_c,max]`; a preload
    /// below the cavitation floor ([`Self::cavitation_floor`]) or opening an anti-cavitation
    /// valve; a load whose holding pressure would open the port relief valve (the machine
    /// cannot hold it at rest) or lies below the cavitation floor.
    pub fn equilibrium_state(
        &self,
        positions: &[f64],
        forces: &[f64],
        preload: Preload,
        x: &mut [f64],
    ) -> Result<()> {
        let low = match preload {
            Preload::EqualPressures => None,
            Preload::LowSide { pressure } => {
                if !pressure.is_finite() {
                    return Err(Error::InvalidInput {
                        field: "preload.pressure".into(),
                        value: pressure,
                        reason: "must be finite",
                    });
                }
                Some(pressure)
            }
        };
        self.rest_state(positions, forces, x)?;
        let pt = self.pump.tank_pressure;
        let mut load = match self.pump.rule {
            LoadSensing::WorkingPort => pt,
            LoadSensing::MaxChamber => f64::NEG_INFINITY,
        };
        for (i, c) in self.cylinders.iter().enumerate() {
            let b = CYLINDER_STATES * i;
            if let Some(pressure) = low {
                let (p1, p2) = if forces[i] >= pressure * (c.cap_area - c.rod_area) {
                    ((forces[i] + pressure * c.rod_area) / c.cap_area, pressure)
                } else {
                    (pressure, (pressure * c.cap_area - forces[i]) / c.rod_area)
                };
                x[b + CAP_PRESSURE] = p1;
                x[b + ROD_PRESSURE] = p2;
            }
            for (chamber, index) in [("cap", CAP_PRESSURE), ("rod", ROD_PRESSURE)] {
                let p = x[b + index];
                let (relief, makeup, _) = port_flows(c, p, pt);
                let floor = self.cavitation_floor().unwrap_or(f64::NEG_INFINITY);
                let reason = if relief > 0.0 {
                    Some(
                        "the holding pressure opens the port relief valve: the machine cannot hold this load at rest",
                    )
                } else if makeup > 0.0 {
                    Some(
                        "a chamber pressure this far below tank opens the anti-cavitation valve: not a rest state",
                    )
                } else if p <= floor {
                    Some("a chamber pressure at or below the cavitation floor: not a rest state")
                } else {
                    None
                };
                if let Some(reason) = reason {
                    return Err(Error::InvalidInput {
                        field: format!("forces[{i}] ({chamber} side at {p} Pa)"),
                        value: forces[i],
                        reason,
                    });
                }
            }
            if self.pump.rule == LoadSensing::MaxChamber {
                load = load.max(x[b + CAP_PRESSURE]).max(x[b + ROD_PRESSURE]);
            }
        }
        let (ps, alpha) = pump_rest(&self.params.pump, load);
        let index = self.supply_pressure_index();
        x[index] = ps;
        x[index + 1] = alpha;
        Ok(())
    }
}

/// How the chamber pressures of a machine at rest share a load
/// ([`HydraulicModel::equilibrium_state`]). A closed valve traps both chambers, so the rest
/// state is one equation (the force balance `P_C1 A_C1 - P_C2 A_C2 = F_ext`) in two pressures:
/// the preload is the second equation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Preload {
    /// Both chambers at `F_ext / (A_C1 - A_C2)`: the one split that cross-piston leakage leaves
    /// still (the rest state of [`HydraulicModel::rest_state`]), but it puts both chambers of a
    /// heavily loaded cylinder at several times the load pressure (190 bar on the arm's boom).
    EqualPressures,
    /// The chamber that does not carry the load is at `pressure` \[Pa\], the other balances the
    /// load: what a closed-centre valve leaves when it centres after a motion (the return side
    /// was connected to tank, the load side holds the load). A pushing load
    /// (`F_ext >= pressure (A_C1 - A_C2)`) is carried by the cap side,
    /// `P_C1 = (F_ext + pressure A_C2) / A_C1`; a pulling one by the rod side,
    /// `P_C2 = (pressure A_C1 - F_ext) / A_C2`. docs/hydraulics.md argues the choice of the tank
    /// pressure.
    LowSide {
        /// Pressure of the chamber that does not carry the load \[Pa\].
        pressure: f64,
    },
}

/// Idle equilibrium (P_s, alpha_SP) of the pump for a sensed load pressure with no valve
/// flow: P_s = P_LS + Delta P_LS held by alpha_SP = c_s P_s / Q_full, if that angle lies in
/// [alpha_min, limit]. If the leakage cannot absorb alpha_min's flow, the pressure climbs to
/// P_s,max (eq 3.17's upper saturation) with alpha_SP = alpha_min; if the pump cannot feed its
/// leakage at the target, it settles at alpha_SP = limit with P_s = limit Q_full / c_s.
pub fn pump_rest(pump: &crate::params::PumpParameters, load_pressure: f64) -> (f64, f64) {
    let full = pump.full_displacement_flow();
    let target = (load_pressure + pump.margin_pressure).min(pump.max_supply_pressure);
    let needed = pump.leakage * target / full;
    if needed < pump.min_swash_angle {
        (pump.max_supply_pressure, pump.min_swash_angle)
    } else if needed > pump.displacement_limit {
        (
            pump.displacement_limit * full / pump.leakage,
            pump.displacement_limit,
        )
    } else if load_pressure + pump.margin_pressure > pump.max_supply_pressure {
        // eq 3.16 still pushes alpha up: it sits at its limit while P_s is held at P_s,max
        (pump.max_supply_pressure, pump.displacement_limit)
    } else {
        (target, needed)
    }
}

/// Per-evaluation scratch space, allocated once per model size.
#[derive(Debug, Clone)]
pub struct Scratch {
    algebra: Vec<CylinderAlgebra>,
    /// Net piston forces, then the coupled accelerations (rigid load only).
    forces: Vec<f64>,
    /// Cholesky factor of diag(m_p) + M_load (rigid load only).
    mass_factor: Vec<f64>,
    /// Inverse of diag(m_p) + M_load (rigid load, Jacobian only).
    mass_inverse: Vec<f64>,
    /// dF_i / d(x_c, v_c, P_C1, P_C2) (rigid load, Jacobian only).
    force_partials: Vec<[f64; 4]>,
}

impl Scratch {
    /// Scratch space for a model with `actuators` actuators.
    pub fn new(actuators: usize) -> Self {
        Self {
            algebra: vec![CylinderAlgebra::default(); actuators],
            forces: vec![0.0; actuators],
            mass_factor: vec![0.0; actuators * actuators],
            mass_inverse: vec![0.0; actuators * actuators],
            force_partials: vec![[0.0; 4]; actuators],
        }
    }
}

fn derive(params: &HydraulicParameters) -> (Vec<CylinderConstants>, PumpConstants) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ActuatorParameters;
    use proptest::prelude::*;

    /// Central finite differences of `rhs`, with a step relative to each state's scale.
    fn fd_jacobian(model: &HydraulicModel, x: &[f64], u: &Inputs) -> Vec<f64> {
        let n = model.state_len();
        let mut scales = vec![0.0; n];
        model.state_scales(&mut scales);
        let mut scratch = Scratch::new(model.actuator_count());
        let mut jac = vec![0.0; n * n];
        let (mut plus, mut minus) = (vec![0.0; n], vec![0.0; n]);
        for col in 0..n {
            let h = 1e-7 * scales[col];
            let mut xp = x.to_vec();
            xp[col] += h;
            model.rhs(&xp, u, &mut plus, &mut scratch);
            xp[col] -= 2.0 * h;
            model.rhs(&xp, u, &mut minus, &mut scratch);
            for row in 0..n {
                jac[col * n + row] = (plus[row] - minus[row]) / (2.0 * h);
            }
        }
        jac
    }

    /// Compares analytic and FD Jacobians entry by entry, scaled to order one.
    fn assert_jacobian_matches(
        model: &HydraulicModel,
        x: &[f64],
        u: &Inputs,
    ) -> std::result::Result<(), TestCaseError> {
        let n = model.state_len();
        let mut scales = vec![0.0; n];
        model.state_scales(&mut scales);
        let mut analytic = vec![0.0; n * n];
        model.jacobian(
            x,
            u,
            &mut analytic,
            &mut Scratch::new(model.actuator_count()),
        );
        let numeric = fd_jacobian(model, x, u);
        // The right-hand side's algebra (no slopes) gives the Jacobian's values to the bit.
        for i in 0..model.actuator_count() {
            let (command, offsets) = (u.valve_commands[i], &u.pressure_offsets[i]);
            let values = model.algebra::<false>(i, x, command, offsets);
            let full = model.algebra::<true>(i, x, command, offsets);
            for (name, v, f) in [
                ("cap flow", values.cap_flow, full.cap_flow),
                ("rod flow", values.rod_flow, full.rod_flow),
                ("supply flow", values.supply_flow, full.supply_flow),
                ("load pressure", values.load_pressure, full.load_pressure),
                (
                    "spool reference",
                    values.spool_reference,
                    full.spool_reference,
                ),
                (
                    "counterbalance",
                    values.counterbalance_opening,
                    full.counterbalance_opening,
                ),
            ] {
                prop_assert_eq!(v.to_bits(), f.to_bits(), "cylinder {}: {}", i, name);
            }
        }
        // Largest scaled entry per row sets the tolerance of that row.
        for row in 0..n {
            let row_max = (0..n)
                .map(|c| (numeric[c * n + row] * scales[c] / scales[row]).abs())
                .fold(0.0f64, f64::max)
                .max(1e-9);
            for col in 0..n {
                let a = analytic[col * n + row] * scales[col] / scales[row];
                let f = numeric[col * n + row] * scales[col] / scales[row];
                prop_assert!(
                    (a - f).abs() <= 1e-5 * row_max + 1e-6 * a.abs(),
                    "d f[{row}] / d x[{col}]: analytic {a:e}, finite difference {f:e} (row max {row_max:e})"
                );
            }
        }
        Ok(())
    }

    /// The relief and anti-cavitation settings of the physics tests.
    const RELIEF: crate::params::PortValveCharacteristic = crate::params::PortValveCharacteristic {
        cracking_pressure: 2.0e7,
        pressure_override: 2.0e6,
        rated_flow: 1.0e-3,
    };
    const MAKEUP: crate::params::PortValveCharacteristic = crate::params::PortValveCharacteristic {
        cracking_pressure: 3.0e4,
        pressure_override: 1.0e5,
        rated_flow: 1.0e-3,
    };

    /// [`system`] with entrained air and port valves on every actuator.
    fn physical_system(n: usize, control: ValveControl, rule: LoadSensing) -> HydraulicModel {
        let mut params = system(n, control, rule).parameters().clone();
        params.fluid.entrained_air = Some(crate::params::EntrainedAirParameters {
            air_fraction: 0.005,
            polytropic_index: 1.4,
            atmospheric_pressure: 101_325.0,
            cavitation_pressure: 1.0e4,
        });
        for (i, a) in params.actuators.iter_mut().enumerate() {
            a.port_valves.relief = Some(RELIEF);
            a.port_valves.anti_cavitation = Some(MAKEUP);
            a.counterbalance = Some(counterbalance(if i % 2 == 0 {
                crate::params::Chamber::Cap
            } else {
                crate::params::Chamber::Rod
            }));
        }
        HydraulicModel::new(params).expect("valid")
    }

    /// A counterbalance valve: 150 bar setting, pilot ratio 4, fully open 10 bar beyond.
    fn counterbalance(chamber: crate::params::Chamber) -> crate::params::CounterbalanceParameters {
        crate::params::CounterbalanceParameters {
            chamber,
            setting: 150.0e5,
            pilot_ratio: 4.0,
            band: 10.0e5,
        }
    }

    fn system(n: usize, control: ValveControl, rule: LoadSensing) -> HydraulicModel {
        let mut params = HydraulicParameters::default();
        params.pump.load_sensing = rule;
        params.actuators = (0..n)
            .map(|i| {
                let mut a = ActuatorParameters::default();
                a.valve.control = control;
                a.cylinder.stroke = 0.3 + 0.05 * i as f64;
                a
            })
            .collect();
        HydraulicModel::new(params).expect("valid")
    }

    /// A symmetric positive semidefinite `n x n` load `10^decades B B^T` [kg] from the entries
    /// of a 3 x 3 `B` (its leading block), column-major.
    fn random_load(n: usize, b: &[f64], decades: f64) -> Vec<f64> {
        let scale = 10f64.powf(decades);
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                m[j * n + i] = scale * (0..n).map(|k| b[i * 3 + k] * b[j * 3 + k]).sum::<f64>();
            }
        }
        m
    }

    /// Distance of `v` from the kinks of the piecewise definitions, relative to `width`.
    fn away(v: f64, kink: f64, width: f64) -> bool {
        (v - kink).abs() > 1e-4 * width
    }

    prop_compose! {
        fn cylinder_state()(x in -2e-5f64..0.35002, v in -0.3f64..0.3, p1 in -5e5f64..2.6e7, p2 in -5e5f64..2.6e7,
                            xv in -4e-3f64..4e-3) -> [f64; 5] {
            [x, v, p1, p2, xv]
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn jacobian_matches_finite_differences(
            cylinders in prop::collection::vec(cylinder_state(), 1..4),
            ps in 1e5f64..2.79e7,
            alpha in 0.0f64..1.0,
            commands in prop::collection::vec(-3e-4f64..3e-4, 3),
            forces in prop::collection::vec(-2e4f64..2e4, 3),
            flow_control in any::<bool>(),
            working_port in any::<bool>(),
            load in prop::option::of((prop::collection::vec(-1.0f64..1.0, 9), 0.0f64..3.5)),
            offsets in prop::collection::vec((-5e5f64..5e5, -5e5f64..5e5, -5e5f64..5e5), 3),
            physics in any::<bool>(),
        ) {
            let n = cylinders.len();
            let control = if flow_control { ValveControl::Flow } else { ValveControl::SpoolPosition };
            let rule = if working_port { LoadSensing::WorkingPort } else { LoadSensing::MaxChamber };
            let model = if physics { physical_system(n, control, rule) } else { system(n, control, rule) };
            if physics {
                // entrained air, relief and anti-cavitation valves: stay off their kinks and
                // above the cavitation floor's soft region (where the modulus falls steeply)
                let floor = model.cavitation_floor().expect("air");
                for c in &cylinders {
                    for p in [c[2], c[3]] {
                        prop_assume!(p > floor + 3e4);
                        for kink in [RELIEF.cracking_pressure, RELIEF.cracking_pressure + 0.1 * RELIEF.pressure_override,
                                     -MAKEUP.cracking_pressure, -MAKEUP.cracking_pressure - 0.1 * MAKEUP.pressure_override] {
                            prop_assume!(away(p, kink, 1e5));
                        }
                    }
                }
                // the counterbalance valves' opening band edges (cap side on even cylinders)
                for (i, c) in cylinders.iter().enumerate() {
                    let cb = counterbalance(crate::params::Chamber::Cap);
                    let (load, pilot) = if i % 2 == 0 { (c[2], c[3]) } else { (c[3], c[2]) };
                    let s = load + cb.pilot_ratio * pilot - cb.setting;
                    prop_assume!(away(s, 0.0, 1e6) && away(s, cb.band, 1e6));
                }
            }
            let mut x: Vec<f64> = cylinders.iter().flatten().copied().collect();
            x.push(ps);
            x.push(alpha);
            let scale = if flow_control { 1.0 } else { 4e-3 / 3e-4 };
            let pressure_offsets: Vec<_> = offsets[..n]
                .iter()
                .map(|&(s, c, r)| PressureSensorOffsets { supply_pressure: s, cap_pressure: c, rod_pressure: r })
                .collect();
            let u = Inputs {
                valve_commands: commands[..n].iter().map(|c| c * scale).collect(),
                external_forces: forces[..n].to_vec(),
                load_mass: load.map(|(b, decades)| random_load(n, &b, decades)).unwrap_or_default(),
                pressure_offsets,
            };
            model.validate_inputs(&u).expect("valid inputs");
            // Stay off the kinks (the Jacobian is one-sided there): spool sign, orifice
            // transitions, end-stop edges, saturation bands, max() switches.
            let pt = 2e4;
            for (i, c) in cylinders.iter().enumerate() {
                let stroke = 0.3 + 0.05 * i as f64;
                prop_assume!(away(c[4], 0.0, 4e-3) && away(c[4].abs(), 5e-5, 5e-5));
                for dp in [ps - c[2], ps - c[3], c[2], c[3]] {
                    prop_assume!(away(dp.abs(), pt, pt) && away(dp, 0.0, pt));
                }
                // the feed-forward's measured drops (its epsilon clamp)
                let o = u.pressure_offsets[i];
                for dp in [ps - c[2] + o.supply_pressure - o.cap_pressure, ps - c[3] + o.supply_pressure - o.rod_pressure] {
                    prop_assume!(away(dp, 0.0, pt));
                }
                prop_assume!(away(c[0], 0.0, 1e-5) && away(c[0], -1e-5, 1e-5));
                prop_assume!(away(c[0], stroke, 1e-5) && away(c[0], stroke + 1e-5, 1e-5));
                prop_assume!(away(c[2], c[3], 1e5));
                prop_assume!(away(c[1], 0.0, 1e-2));
            }
            prop_assume!(away(alpha, 1.0, 1e-4) && away(alpha, 1.0 - 1e-4, 1e-4) && away(alpha, 1e-4, 1e-4));
            // spool-reference saturation, and the max over the load-sense pressures
            let mut scratch = Scratch::new(n);
            let mut loads = Vec::new();
            for i in 0..n {
                let a = model.algebra::<false>(i, &x, u.valve_commands[i], &u.pressure_offsets[i]);
                prop_assume!(away(a.spool_reference.abs(), 4e-3, 4e-3));
                loads.push(a.load_pressure);
            }
            loads.push(0.0);
            loads.sort_by(f64::total_cmp);
            if loads.len() > 1 {
                prop_assume!(away(loads[loads.len() - 1], loads[loads.len() - 2], 1e5));
            }
            let mut dx = vec![0.0; model.state_len()];
            model.rhs(&x, &u, &mut dx, &mut scratch);
            // the signs of the saturated rates decide the gate branch: keep them clear of zero
            let ps_i = model.supply_pressure_index();
            prop_assume!(dx[ps_i].abs() > 1e3 || (ps > 1e4 && ps < 2.799e7));
            assert_jacobian_matches(&model, &x, &u)?;
        }
    }

    #[test]
    fn jacobian_matches_with_relieving_and_cavitating_chambers() {
        // a chamber through its relief valve, one sucking through its anti-cavitation valve at
        // low absolute pressure, with entrained air
        let model = physical_system(1, ValveControl::Flow, LoadSensing::WorkingPort);
        let u = Inputs {
            valve_commands: vec![1.0e-4],
            external_forces: vec![-3.0e4],
            ..Inputs::zeros(1)
        };
        for x in [
            [0.12, -0.05, -0.6e5, 2.1e7, 1.0e-3, 34.0e5, 0.42],
            [0.12, 0.05, 2.05e7, -0.5e5, -1.0e-3, 25.0e5, 0.3],
            [0.2, 0.01, 0.5e5, 1.0e5, 2.0e-3, 25.0e5, 0.3],
        ] {
            assert_jacobian_matches(&model, &x, &u).expect("matches");
        }
    }

    #[test]
    fn jacobian_matches_with_a_modulating_counterbalance_valve() {
        // the load chamber draining through a partly open counterbalance valve (s inside its
        // 10 bar band), cap-side valve lowering (x_v < 0) and rod-side valve (x_v > 0), both
        // valve controls
        for control in [ValveControl::Flow, ValveControl::SpoolPosition] {
            let model = physical_system(2, control, LoadSensing::WorkingPort);
            let command = if control == ValveControl::Flow {
                1.0e-4
            } else {
                2.0e-3
            };
            let u = Inputs {
                valve_commands: vec![-command, command],
                external_forces: vec![2.0e4, -1.2e4],
                ..Inputs::zeros(2)
            };
            // cylinder 0: p1 = 110 bar, p2 = 11.5 bar: s = 110 + 46 - 150 = 6 bar;
            // cylinder 1: p2 = 120 bar, p1 = 8.5 bar: s = 120 + 34 - 150 = 4 bar
            let x = [
                0.12, -0.02, 110.0e5, 11.5e5, -1.5e-3, 0.2, 0.01, 8.5e5, 120.0e5, 1.2e-3, 40.0e5,
                0.5,
            ];
            let mut cylinders = vec![CylinderOutputs::default(); 2];
            let mut pump = PumpOutputs::default();
            model.outputs(&x, &u, &mut cylinders, &mut pump, &mut Scratch::new(2));
            assert!((cylinders[0].counterbalance_opening - smoothstep(0.6).0).abs() < 1e-12);
            assert!((cylinders[1].counterbalance_opening - smoothstep(0.4).0).abs() < 1e-12);
            assert_jacobian_matches(&model, &x, &u).expect("matches");
        }
    }

    #[test]
    fn jacobian_matches_at_the_nominal_operating_point() {
        // extending with the flow-controlled valve, mid-stroke: no kink nearby
        let model = system(1, ValveControl::Flow, LoadSensing::WorkingPort);
        let x = [0.12, 0.11, 14.0e5, 20.0e5, 2.0e-3, 34.0e5, 0.42];
        let u = Inputs {
            valve_commands: vec![2.3e-4],
            external_forces: vec![100.0],
            ..Inputs::zeros(1)
        };
        assert_jacobian_matches(&model, &x, &u).expect("matches");
        // the same against an end stop and with the pump saturated
        let x = [0.35 + 3e-5, -0.01, 2.7e7, 1.0e5, 3.9e-3, 2.8e7 - 3e3, 0.9];
        assert_jacobian_matches(&model, &x, &u).expect("matches");
    }

    #[test]
    fn jacobian_matches_with_a_leaking_and_a_jammed_valve() {
        // the fault knobs: worn spool lands on both cylinders, the second spool jammed open
        let base = system(2, ValveControl::Flow, LoadSensing::WorkingPort);
        let mut params = base.parameters().clone();
        for a in &mut params.actuators {
            a.valve.internal_leakage = 2e-12;
        }
        params.actuators[1].valve.stuck_spool = Some(0.6);
        let model = HydraulicModel::new(params).expect("model");
        let u = Inputs {
            valve_commands: vec![1.5e-4, -1.0e-4],
            external_forces: vec![800.0, -500.0],
            ..Inputs::zeros(2)
        };
        for x in [
            [
                0.12, 0.05, 60.0e5, 20.0e5, 1.5e-3, 0.2, -0.02, 30.0e5, 90.0e5, 1.0e-3, 110.0e5,
                0.5,
            ],
            [
                0.15, -0.01, 80.0e5, 35.0e5, -1.2e-3, 0.1, 0.03, 70.0e5, 15.0e5, 2.2e-3, 120.0e5,
                0.6,
            ],
        ] {
            assert_jacobian_matches(&model, &x, &u).expect("matches");
            // the jammed spool follows its own position, not the reference
            let mut cylinders = vec![CylinderOutputs::default(); 2];
            let mut pump = PumpOutputs::default();
            model.outputs(&x, &u, &mut cylinders, &mut pump, &mut Scratch::new(2));
            assert_eq!(cylinders[1].spool_reference, 0.6 * 4e-3);
        }
    }

    #[test]
    fn worn_spool_lands_leak_from_the_supply_into_each_port_and_from_each_port_to_tank() {
        // Closed form: with the spool centred no orifice passes flow, so each port's net flow
        // is the leakage alone, c (P_s - P) - c (P - P_t), and the supply gives c (P_s - P) to
        // each; a healthy valve passes nothing.
        let healthy = system(1, ValveControl::SpoolPosition, LoadSensing::WorkingPort);
        let mut params = healthy.parameters().clone();
        let c = 3e-12;
        params.actuators[0].valve.internal_leakage = c;
        let worn = HydraulicModel::new(params).expect("model");
        let (p1, p2, ps) = (90.0e5, 20.0e5, 120.0e5);
        let x = [0.1, 0.0, p1, p2, 0.0, ps, 0.3];
        let pt = worn.parameters().pump.tank_pressure;
        let u = Inputs::zeros(1);
        let a = healthy.algebra::<false>(0, &x, 0.0, &u.pressure_offsets[0]);
        assert_eq!((a.cap_flow, a.rod_flow, a.supply_flow), (0.0, 0.0, 0.0));
        let a = worn.algebra::<false>(0, &x, 0.0, &u.pressure_offsets[0]);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-15 * y.abs().max(1e-9);
        assert!(
            close(a.cap_flow, c * (ps - p1) - c * (p1 - pt)),
            "{}",
            a.cap_flow
        );
        assert!(
            close(a.rod_flow, c * (ps - p2) - c * (p2 - pt)),
            "{}",
            a.rod_flow
        );
        assert!(close(a.supply_flow, c * (ps - p1) + c * (ps - p2)));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100))]
        /// With a rigid load the accelerations satisfy (diag(m_p) + M_load) a = F, with F the
        /// net forces of the uncoupled model (m_p a_uncoupled), checked as a residual with
        /// nalgebra; every other state derivative is the uncoupled one, to the bit.
        #[test]
        fn coupled_accelerations_solve_the_mass_matrix_equation(
            cylinders in prop::collection::vec(cylinder_state(), 1..4),
            ps in 1e5f64..2.79e7,
            commands in prop::collection::vec(-3e-4f64..3e-4, 3),
            forces in prop::collection::vec(-2e4f64..2e4, 3),
            b in prop::collection::vec(-1.0f64..1.0, 9),
            decades in 0.0f64..3.5,
        ) {
            let n = cylinders.len();
            let model = system(n, ValveControl::Flow, LoadSensing::WorkingPort);
            let mut x: Vec<f64> = cylinders.iter().flatten().copied().collect();
            x.extend([ps, 0.4]);
            let mut u = Inputs::zeros(n);
            u.valve_commands.copy_from_slice(&commands[..n]);
            u.external_forces.copy_from_slice(&forces[..n]);
            let (mut free, mut coupled) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            model.rhs(&x, &u, &mut free, &mut Scratch::new(n));
            u.load_mass = random_load(n, &b, decades);
            model.rhs(&x, &u, &mut coupled, &mut Scratch::new(n));
            let mass = |i: usize| model.parameters().actuators[i].cylinder.piston_mass;
            let total = nalgebra::DMatrix::from_column_slice(n, n, &u.load_mass)
                + nalgebra::DMatrix::from_fn(n, n, |i, j| if i == j { mass(i) } else { 0.0 });
            let a = nalgebra::DVector::from_fn(n, |i, _| coupled[CYLINDER_STATES * i + VELOCITY]);
            let f = nalgebra::DVector::from_fn(n, |i, _| mass(i) * free[CYLINDER_STATES * i + VELOCITY]);
            let residual = (&total * &a - &f).amax();
            let scale = f.amax() + (&total * &a).amax();
            prop_assert!(residual <= 1e-11 * scale.max(1e-300), "residual {residual:e} of {scale:e}");
            for k in 0..x.len() {
                if k % CYLINDER_STATES != VELOCITY || k >= CYLINDER_STATES * n {
                    prop_assert_eq!(free[k].to_bits(), coupled[k].to_bits(), "state {}", k);
                }
            }
        }
    }

    #[test]
    fn feed_forward_uses_the_measured_drop() {
        // eq 3.10 with the measured drop: x_v,ref = Q / (c_d w_a sqrt(2 dP_meas / rho)) while
        // extending (cap sensor), Q / (A_r c_d w_a sqrt(2 dP_meas / rho)) while retracting
        // (rod sensor); the flows and every other derivative are unchanged
        let model = system(1, ValveControl::Flow, LoadSensing::WorkingPort);
        let x = [0.12, 0.05, 14.0e5, 18.0e5, 1.0e-3, 34.0e5, 0.42];
        let v = model.parameters().actuators[0].valve;
        let gain = v.discharge_coefficient * v.area_gradient * (2.0 / 850.0f64).sqrt();
        let ratio = model.parameters().actuators[0].cylinder.area_ratio();
        let offsets = PressureSensorOffsets {
            supply_pressure: 1.5e5,
            cap_pressure: -0.5e5,
            rod_pressure: 3.0e5,
        };
        for (q, expected) in [
            (
                1.0e-4,
                1.0e-4 / (gain * (34.0e5f64 - 14.0e5 + 1.5e5 + 0.5e5).sqrt()),
            ),
            (
                -1.0e-4,
                -1.0e-4 / (ratio * gain * (34.0e5f64 - 18.0e5 + 1.5e5 - 3.0e5).sqrt()),
            ),
        ] {
            let mut u = Inputs::zeros(1);
            u.valve_commands[0] = q;
            let mut clean = vec![0.0; 7];
            model.rhs(&x, &u, &mut clean, &mut Scratch::new(1));
            u.pressure_offsets[0] = offsets;
            let mut measured = vec![0.0; 7];
            model.rhs(&x, &u, &mut measured, &mut Scratch::new(1));
            let reference = measured[SPOOL] * v.time_constant + x[SPOOL];
            assert!(
                (reference - expected).abs() < 1e-12 * expected.abs(),
                "Q = {q}: x_v,ref {reference} vs {expected}"
            );
            for k in (0..7).filter(|k| *k != SPOOL) {
                assert_eq!(clean[k].to_bits(), measured[k].to_bits(), "state {k}");
            }
        }
    }

    #[test]
    fn inputs_are_checked_against_the_model() {
        let model = system(2, ValveControl::Flow, LoadSensing::WorkingPort);
        let mut u = Inputs::zeros(2);
        model.validate_inputs(&u).expect("zeros");
        u.pressure_offsets[1].rod_pressure = f64::INFINITY;
        let e = model.validate_inputs(&u).expect_err("infinite");
        assert!(
            e.to_string().contains("pressure_offsets[1].rod_pressure"),
            "{e}"
        );
        let mut u = Inputs::zeros(2);
        u.pressure_offsets.pop();
        assert!(
            u.validate(2)
                .expect_err("short")
                .to_string()
                .contains("pressure_offsets")
        );
        let mut u = Inputs::zeros(2);
        u.load_mass = vec![100.0, 30.0, 31.0, 100.0];
        let e = u.validate(2).expect_err("asymmetric");
        assert!(e.to_string().contains("load_mass[(0, 1)]"), "{e}");
        u.load_mass = vec![100.0, 300.0, 300.0, 100.0];
        u.validate(2)
            .expect("symmetric: Inputs alone cannot see the piston masses");
        let e = model.validate_inputs(&u).expect_err("indefinite");
        assert!(e.to_string().contains("positive definite"), "{e}");
        // an indefinite load makes the right-hand side NaN, which the integrator rejects
        let mut x = vec![0.0; model.state_len()];
        model
            .rest_state(&[0.1, 0.1], &[100.0, 100.0], &mut x)
            .expect("rest");
        let mut dx = vec![0.0; model.state_len()];
        model.rhs(&x, &u, &mut dx, &mut Scratch::new(2));
        assert!(dx[VELOCITY].is_nan());
    }

    #[test]
    fn equilibrium_balances_each_load_by_hand() {
        // hand calculation with A_C1 = 1.963e-3, A_C2 = 1.348e-3 m^2 and the low side at 2 bar:
        // F = 20 kN pushing: P_C1 = (20e3 + 2e5 1.348e-3) / 1.963e-3 = 103.26 bar, P_C2 = 2 bar;
        // F = -8 kN pulling: P_C2 = (2e5 1.963e-3 + 8e3) / 1.348e-3 = 62.260 bar, P_C1 = 2 bar
        for rule in [LoadSensing::WorkingPort, LoadSensing::MaxChamber] {
            for model in [
                system(3, ValveControl::Flow, rule),
                physical_system(3, ValveControl::Flow, rule),
            ] {
                let forces = [20.0e3, -8.0e3, 0.0];
                let mut x = vec![0.0; model.state_len()];
                model
                    .equilibrium_state(
                        &[0.1, 0.2, 0.05],
                        &forces,
                        Preload::LowSide { pressure: 2.0e5 },
                        &mut x,
                    )
                    .expect("rest");
                let expected = [
                    (103.2582e5, 2.0e5),
                    (2.0e5, 62.25964e5),
                    // no load: 2 bar on both sides would push with 2e5 (A_C1 - A_C2) = 123 N,
                    // so the rod side holds it: (2e5 1.963e-3) / 1.348e-3 = 2.912 bar
                    (2.0e5, 2.912463e5),
                ];
                for (i, (p1, p2)) in expected.iter().enumerate() {
                    let b = CYLINDER_STATES * i;
                    assert!(
                        (x[b + CAP_PRESSURE] - p1).abs() < 1e2,
                        "{i}: {}",
                        x[b + CAP_PRESSURE]
                    );
                    assert!(
                        (x[b + ROD_PRESSURE] - p2).abs() < 1e2,
                        "{i}: {}",
                        x[b + ROD_PRESSURE]
                    );
                    // the force balance to rounding, spool and piston still
                    let balance = x[b + CAP_PRESSURE] * 1.963e-3 - x[b + ROD_PRESSURE] * 1.348e-3;
                    assert!((balance - forces[i]).abs() < 1e-9 * 2e4, "{balance}");
                    assert_eq!((x[b + VELOCITY], x[b + SPOOL]), (0.0, 0.0));
                }
                let ps = x[model.supply_pressure_index()];
                let standby = match rule {
                    LoadSensing::WorkingPort => 20.0e5,
                    LoadSensing::MaxChamber => 103.2582e5 + 20.0e5,
                };
                assert!((ps - standby).abs() < 1e2, "{ps}");
                // every derivative vanishes except the leakage creep
                let u = Inputs {
                    external_forces: forces.to_vec(),
                    ..Inputs::zeros(3)
                };
                let mut dx = vec![0.0; model.state_len()];
                model.rhs(&x, &u, &mut dx, &mut Scratch::new(3));
                for i in 0..3 {
                    let b = CYLINDER_STATES * i;
                    assert!(
                        dx[b + VELOCITY].abs() < 1e-9 && dx[b + SPOOL] == 0.0,
                        "{dx:?}"
                    );
                }
                assert!(
                    dx[model.supply_pressure_index() + 1].abs() < 1e-12,
                    "{dx:?}"
                );
            }
        }
    }

    #[test]
    fn equilibrium_rejects_what_a_machine_cannot_hold() {
        let model = physical_system(2, ValveControl::Flow, LoadSensing::WorkingPort);
        let mut x = vec![0.0; model.state_len()];
        let low = Preload::LowSide { pressure: 0.0 };
        // 41 kN on the cap side is 209 bar: above the 200 bar relief of the test valves
        let e = model
            .equilibrium_state(&[0.1, 0.1], &[1.0e3, 41.0e3], low, &mut x)
            .expect_err("relief opens");
        assert!(
            e.to_string().contains("forces[1] (cap side") && e.to_string().contains("relief"),
            "{e}"
        );
        // a preload that opens the anti-cavitation valve, or lies below the cavitation floor
        let e = model
            .equilibrium_state(
                &[0.1, 0.1],
                &[1.0e3, 1.0e3],
                Preload::LowSide { pressure: -0.5e5 },
                &mut x,
            )
            .expect_err("make-up opens");
        assert!(e.to_string().contains("anti-cavitation"), "{e}");
        let e = model
            .equilibrium_state(
                &[0.1, 0.1],
                &[0.0, 0.0],
                Preload::LowSide { pressure: f64::NAN },
                &mut x,
            )
            .expect_err("nan");
        assert!(e.to_string().contains("preload.pressure"), "{e}");
        let plain = system(1, ValveControl::Flow, LoadSensing::WorkingPort);
        let mut air = plain.parameters().clone();
        air.fluid.entrained_air = physical_system(1, ValveControl::Flow, LoadSensing::WorkingPort)
            .parameters()
            .fluid
            .entrained_air;
        let air = HydraulicModel::new(air).expect("valid");
        let mut x = vec![0.0; air.state_len()];
        let e = air
            .equilibrium_state(
                &[0.1],
                &[0.0],
                Preload::LowSide { pressure: -1.0e5 },
                &mut x,
            )
            .expect_err("below the floor");
        assert!(e.to_string().contains("cavitation floor"), "{e}");
        // the thesis's model takes any pressure; equal pressures is the old rest state
        let mut y = vec![0.0; plain.state_len()];
        plain.rest_state(&[0.1], &[5.0e3], &mut y).expect("rest");
        let mut z = vec![0.0; plain.state_len()];
        plain
            .equilibrium_state(&[0.1], &[5.0e3], Preload::EqualPressures, &mut z)
            .expect("rest");
        assert_eq!(y, z);
    }

    #[test]
    fn rest_state_is_an_equilibrium() {
        for rule in [LoadSensing::WorkingPort, LoadSensing::MaxChamber] {
            for force in [1.0, 100.0, 1.0e4, -500.0] {
                let model = system(1, ValveControl::Flow, rule);
                let mut x = vec![0.0; model.state_len()];
                model.rest_state(&[0.1], &[force], &mut x).expect("rest");
                let mut dx = vec![0.0; model.state_len()];
                let u = Inputs {
                    valve_commands: vec![0.0],
                    external_forces: vec![force],
                    ..Inputs::zeros(1)
                };
                model.rhs(&x, &u, &mut dx, &mut Scratch::new(1));
                assert!(dx[1].abs() < 1e-9, "acceleration {} for F = {force}", dx[1]);
                assert!(
                    dx[4] == 0.0 && dx[5].abs() < 1e-3 && dx[6].abs() < 1e-12,
                    "{dx:?}"
                );
                if force >= 0.0 {
                    // equal pressures: no leakage, pressures still
                    assert!(dx[2].abs() < 1e-6 && dx[3].abs() < 1e-6, "{dx:?}");
                }
                if rule == LoadSensing::WorkingPort {
                    assert!(
                        (x[5] - 20e5).abs() < 1e-6,
                        "idle pump at the margin: {}",
                        x[5]
                    );
                }
            }
        }
    }
}
