//! The plant's hydraulic energy: the power the pump delivers and where it goes, integrated over
//! the integrator's own accepted steps (thesis section 6.2, "alternative costs such as energy
//! consumption"; not in its model equations).
//!
//! At a state x the pump delivers `P_pump = P_s Q_p` (eq 3.13's Q_p at the supply pressure).
//! [`PowerFlows`] splits what the model's equations do with it:
//!
//! ```text
//! P_s Q_p = P_s Q_sys + c_s P_s^2 + P_s (V_s / beta(P_s)) dP_s/dt        the supply node (eq 3.17)
//! P_s Q_sys = (P_s - P_LS) Q_sys + P_LS Q_sys                          the load-sensing margin
//! ```
//!
//! `(P_s - P_LS) Q_sys` is the loss over the load-sensing margin: the pump holds P_s a margin
//! above the highest load, and every litre that reaches the valves is throttled through it.
//! Leakage dissipates `c_s P_s^2` in the pump and `c_l (P_C1 - P_C2)^2` across each piston
//! (eqs 3.3-3.4). The pistons take `(P_C1 A_C1 - P_C2 A_C2) v` (eq 3.2's hydraulic force times
//! the rod speed; negative while a load drives the oil). [`EnergyMeter`] integrates these with
//! the trapezoidal rule over every step the integrator accepts ([`Simulator::advance_observed`]),
//! so the sums follow the plant at its own resolution, not at the control interval's. The
//! trajectory is the same as with [`Simulator::advance`]: the observer only reads states.

use crate::Result;
use crate::model::{CylinderOutputs, HydraulicModel, Inputs, PumpOutputs, Scratch};
use crate::simulator::{Observation, ObservationKind, Simulator};

/// The hydraulic powers at one state \[W\] (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PowerFlows {
    /// Delivered by the pump, `P_s Q_p` \[W\].
    pub pump: f64,
    /// Sent to the valves, `P_s Q_sys` \[W\].
    pub to_valves: f64,
    /// Lost over the load-sensing margin, `(P_s - P_LS) Q_sys` \[W\].
    pub margin_loss: f64,
    /// Lost to the pump's internal leakage, `c_s P_s^2` \[W\].
    pub pump_leakage: f64,
    /// Lost to cross-piston leakage, `sum_i c_l,i (P_C1,i - P_C2,i)^2` \[W\].
    pub cylinder_leakage: f64,
    /// Taken by the pistons, `sum_i (P_C1,i A_C1,i - P_C2,i A_C2,i) v_i` \[W\].
    pub piston: f64,
}

impl PowerFlows {
    /// The powers of `model` at state `x` with `inputs` held; `cylinders`, `pump` and
    /// `scratch` are work space ([`HydraulicModel::actuator_count`] entries).
    pub fn at(
        model: &HydraulicModel,
        x: &[f64],
        inputs: &Inputs,
        cylinders: &mut [CylinderOutputs],
        pump: &mut PumpOutputs,
        scratch: &mut Scratch,
    ) -> Self {
        model.outputs(x, inputs, cylinders, pump, scratch);
        let params = model.parameters();
        let ps = pump.supply_pressure;
        let mut cylinder_leakage = 0.0;
        let mut piston = 0.0;
        for (c, a) in cylinders.iter().zip(&params.actuators) {
            let dp = c.cap_pressure - c.rod_pressure;
            cylinder_leakage += a.cylinder.leakage * dp * dp;
            piston += (c.cap_pressure * a.cylinder.cap_area
                - c.rod_pressure * a.cylinder.rod_side_area)
                * c.velocity;
        }
        Self {
            pump: ps * pump.pump_flow,
            to_valves: ps * pump.system_flow,
            margin_loss: (ps - pump.load_sense_pressure) * pump.system_flow,
            pump_leakage: params.pump.leakage * ps * ps,
            cylinder_leakage,
            piston,
        }
    }

    fn add_scaled(&mut self, other: &Self, k: f64) {
        self.pump += k * other.pump;
        self.to_valves += k * other.to_valves;
        self.margin_loss += k * other.margin_loss;
        self.pump_leakage += k * other.pump_leakage;
        self.cylinder_leakage += k * other.cylinder_leakage;
        self.piston += k * other.piston;
    }
}

/// The integrals of [`PowerFlows`] over time \[J\], same fields.
pub type Energies = PowerFlows;

/// Integrates [`PowerFlows`] over a running plant: call [`EnergyMeter::advance`] instead of
/// [`Simulator::advance`]. Built once per plant; an interval allocates nothing unless the
/// plant's parameters changed since the last one (a fault edited them).
#[derive(Debug, Clone)]
pub struct EnergyMeter {
    model: HydraulicModel,
    inputs: Inputs,
    cylinders: Vec<CylinderOutputs>,
    pump: PumpOutputs,
    scratch: Scratch,
    total: Energies,
}

impl EnergyMeter {
    /// A meter for `plant`, all integrals zero.
    pub fn new(plant: &Simulator) -> Self {
        let n = plant.actuator_count();
        Self {
            model: plant.model().clone(),
            inputs: plant.inputs().clone(),
            cylinders: vec![CylinderOutputs::default(); n],
            pump: PumpOutputs::default(),
            scratch: Scratch::new(n),
            total: Energies::default(),
        }
    }

    /// The integrals since the meter was made \[J\].
    pub fn total(&self) -> Energies {
        self.total
    }

    /// Integrates `plant` over `duration` \[s\] with its inputs held (as
    /// [`Simulator::advance`], the same trajectory) and adds the energies of the interval to
    /// the totals; returns the energies of this interval \[J\].
    ///
    /// # Errors
    /// As [`Simulator::advance`]; the energies of the accepted steps before a failure are kept.
    pub fn advance(&mut self, plant: &mut Simulator, duration: f64) -> Result<Energies> {
        if self.model.parameters() != plant.parameters() {
            self.model = plant.model().clone();
        }
        let source = plant.inputs();
        self.inputs
            .valve_commands
            .clone_from(&source.valve_commands);
        self.inputs
            .external_forces
            .clone_from(&source.external_forces);
        self.inputs
            .pressure_offsets
            .clone_from(&source.pressure_offsets);
        self.inputs.load_mass.clone_from(&source.load_mass);
        // The power at the interval's start, with this interval's inputs.
        let start = PowerFlows::at(
            &self.model,
            plant.state(),
            &self.inputs,
            &mut self.cylinders,
            &mut self.pump,
            &mut self.scratch,
        );
        let mut last = (plant.time(), start);
        let mut interval = Energies::default();
        let Self {
            model,
            inputs,
            cylinders,
            pump,
            scratch,
            ..
        } = self;
        // A sample interval far beyond any run: the observer sees the accepted steps only.
        let result = plant.advance_observed(duration, 1.0e12, &mut |o: Observation<'_>| {
            if o.kind != ObservationKind::Step {
                return;
            }
            let power = PowerFlows::at(model, o.state, inputs, cylinders, pump, scratch);
            let dt = o.time - last.0;
            interval.add_scaled(&last.1, 0.5 * dt);
            interval.add_scaled(&power, 0.5 * dt);
            last = (o.time, power);
        });
        self.total.add_scaled(&interval, 1.0);
        result.map(|()| interval)
    }
}
