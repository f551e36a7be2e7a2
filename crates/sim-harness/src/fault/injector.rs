//! The machine side of the faults: it corrupts the length and pressure readings, edits the
//! plant's parameters (the valves' `area_fraction`, `stuck_spool`, `time_constant` and
//! `internal_leakage`, the pistons' `leakage`, the pump's `displacement_limit` and
//! `max_supply_pressure`), reverses a valve's command, adds the payload's gravity to the
//! cylinder forces, corrupts the operator's command and its link, and forces the solver
//! limits. Only the simulated machine ([`crate::plant`]) talks to it.

use hydro_model::{HydraulicParameters, Simulator};
use nalgebra::{Matrix3x4, Vector3, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use arm_control::OperatorCommand;

use super::{Fault, FaultKind, N, PressureFailure, PressureSensorId};
use crate::error::{Error, Result};
use crate::sensors::SensorNoise;

/// The machine side of the faults: corrupts what the sensors deliver, edits the plant, adds the
/// payload, replaces the operator's command and forces the solver limits, each while its fault
/// is active. Built once per run; nothing is allocated per step.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    h: f64,
    faults: Vec<(usize, usize, FaultKind)>,
    rng: ChaCha8Rng,
    pressure_rng: ChaCha8Rng,
    nominal_length_std: f64,
    nominal_pressure_std: f64,
    stroke_min: Vector4<f64>,
    stuck: Vec<f64>,
    delivered: Vector4<f64>,
    delivered_pressures: PressureReadings,
    last_command: Option<OperatorCommand>,
    frozen: Vec<Option<[f64; 3]>>,
    nominal: [Nominal; N],
    nominal_displacement_limit: f64,
    nominal_max_pressure: f64,
}

/// The plant's fault knobs of one actuator as the scenario sets them (restored when a fault
/// ends).
#[derive(Debug, Clone, Copy)]
struct Nominal {
    area_fraction: f64,
    time_constant: f64,
    internal_leakage: f64,
    leakage: f64,
}

/// The readings of the machine's pressure transducers in one interval \[Pa\]: either chamber
/// of every cylinder, the valves' supply transducer, and the controller's supply and
/// load-sense transducers (see [`super::PressureSensorId`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureReadings {
    /// Cap-side chamber of each cylinder.
    pub cap: [f64; N],
    /// Rod-side chamber of each cylinder.
    pub rod: [f64; N],
    /// The valves' supply transducer.
    pub valve_supply: f64,
    /// The controller's supply transducer.
    pub supply: f64,
    /// The controller's load-sense transducer.
    pub load_sense: f64,
}

impl PressureReadings {
    /// Every reading NaN (nothing delivered yet).
    pub const NAN: Self = Self {
        cap: [f64::NAN; N],
        rod: [f64::NAN; N],
        valve_supply: f64::NAN,
        supply: f64::NAN,
        load_sense: f64::NAN,
    };

    fn get(&self, sensor: PressureSensorId) -> Option<f64> {
        let mut copy = *self;
        copy.get_mut(sensor).map(|p| *p)
    }

    fn get_mut(&mut self, sensor: PressureSensorId) -> Option<&mut f64> {
        match sensor {
            PressureSensorId::Cap(c) => self.cap.get_mut(c.wrapping_sub(1)),
            PressureSensorId::Rod(c) => self.rod.get_mut(c.wrapping_sub(1)),
            PressureSensorId::ValveSupply => Some(&mut self.valve_supply),
            PressureSensorId::Supply => Some(&mut self.supply),
            PressureSensorId::LoadSense => Some(&mut self.load_sense),
        }
    }
}

impl FaultInjector {
    /// An injector for `faults` at control interval `h` \[s\], with the scenario's sensor noise
    /// (the excess-noise faults add to it, from seeded streams of their own), the plant's
    /// nominal parameters (restored when a plant fault ends) and the cylinders' retracted
    /// lengths `stroke_min` \[m\] (a length sensor's zero, for its gain error).
    pub fn new(
        faults: &[Fault],
        noise: &SensorNoise,
        h: f64,
        plant: &HydraulicParameters,
        stroke_min: Vector4<f64>,
    ) -> Result<Self> {
        for (i, f) in faults.iter().enumerate() {
            f.validate(&format!("faults[{i}]"))?;
        }
        if plant.actuators.len() != N {
            return Err(Error::invalid(
                "actuators",
                plant.actuators.len() as f64,
                "4 actuators",
            ));
        }
        Ok(Self {
            h,
            faults: faults
                .iter()
                .map(|f| {
                    let (first, end) = f.steps(h);
                    (first, end, f.kind.clone())
                })
                .collect(),
            // A stream of its own, so that the nominal noise is the same with and without faults.
            rng: ChaCha8Rng::seed_from_u64(noise.seed ^ 0xFA17_FA17_FA17_FA17),
            pressure_rng: ChaCha8Rng::seed_from_u64(noise.seed ^ 0xBA5E_BA5E_BA5E_BA5E),
            nominal_length_std: noise.length_std_m,
            nominal_pressure_std: noise.pressure_std_pa,
            stroke_min,
            stuck: vec![f64::NAN; faults.len()],
            delivered: Vector4::repeat(f64::NAN),
            delivered_pressures: PressureReadings::NAN,
            last_command: None,
            frozen: vec![None; faults.len()],
            nominal: std::array::from_fn(|i| {
                let a = &plant.actuators[i];
                Nominal {
                    area_fraction: a.valve.area_fraction,
                    time_constant: a.valve.time_constant,
                    internal_leakage: a.valve.internal_leakage,
                    leakage: a.cylinder.leakage,
                }
            }),
            nominal_displacement_limit: plant.pump.displacement_limit,
            nominal_max_pressure: plant.pump.max_supply_pressure,
        })
    }

    /// Appends `fault` to the injected faults, as if it were listed after them (a live
    /// session's fault button; the recorded scenario lists it there, so it replays the same).
    ///
    /// # Errors
    /// A fault whose values are invalid (the field named).
    pub fn push(&mut self, fault: &Fault) -> Result<()> {
        fault.validate(&format!("faults[{}]", self.faults.len()))?;
        let (first, end) = fault.steps(self.h);
        self.faults.push((first, end, fault.kind.clone()));
        self.stuck.push(f64::NAN);
        self.frozen.push(None);
        Ok(())
    }

    fn active(&self, k: usize) -> impl Iterator<Item = (usize, &FaultKind)> + '_ {
        self.faults
            .iter()
            .enumerate()
            .filter(move |(_, (first, end, _))| (*first..*end).contains(&k))
            .map(|(i, (_, _, kind))| (i, kind))
    }

    /// Whether any fault is active at step `k` (for the records; the controller never sees it).
    pub fn any_active(&self, k: usize) -> bool {
        self.active(k).next().is_some()
    }

    /// Sets the plant's fault knobs for step `k`: the product of the active fractions times the
    /// nominal value (area, displacement and pressure limits), the nominal time constant times
    /// the active slow-spool factors, the nominal leakages plus the active leaks, and the last
    /// active jammed spool; the plant is only touched when a value changes.
    ///
    /// # Errors
    /// The plant's rejection of the edited parameters.
    pub fn apply_plant(&self, k: usize, plant: &mut Simulator) -> Result<()> {
        let mut area: [f64; N] = std::array::from_fn(|i| self.nominal[i].area_fraction);
        let mut tau: [f64; N] = std::array::from_fn(|i| self.nominal[i].time_constant);
        let mut valve_leak: [f64; N] = std::array::from_fn(|i| self.nominal[i].internal_leakage);
        let mut piston_leak: [f64; N] = std::array::from_fn(|i| self.nominal[i].leakage);
        let mut stuck: [Option<f64>; N] = [None; N];
        let mut displacement = self.nominal_displacement_limit;
        let mut max_pressure = self.nominal_max_pressure;
        for (_, kind) in self.active(k) {
            match *kind {
                FaultKind::ValveFlow { cylinder, fraction } => area[cylinder - 1] *= fraction,
                FaultKind::PumpFlow { fraction } => displacement *= fraction,
                FaultKind::PumpPressure { fraction } => max_pressure *= fraction,
                FaultKind::ValveSlow { cylinder, factor } => tau[cylinder - 1] *= factor,
                FaultKind::ValveLeak {
                    cylinder,
                    conductance,
                } => valve_leak[cylinder - 1] += conductance,
                FaultKind::CylinderLeak { cylinder, leakage } => {
                    piston_leak[cylinder - 1] += leakage;
                }
                FaultKind::ValveStuck { cylinder, position } => {
                    stuck[cylinder - 1] = Some(position);
                }
                _ => {}
            }
        }
        let current = plant.parameters();
        let changed = current.pump.displacement_limit != displacement
            || current.pump.max_supply_pressure != max_pressure
            || (0..N).any(|i| {
                let a = &current.actuators[i];
                a.valve.area_fraction != area[i]
                    || a.valve.time_constant != tau[i]
                    || a.valve.internal_leakage != valve_leak[i]
                    || a.valve.stuck_spool != stuck[i]
                    || a.cylinder.leakage != piston_leak[i]
            });
        if changed {
            plant.update_parameters(|p| {
                p.pump.displacement_limit = displacement;
                p.pump.max_supply_pressure = max_pressure;
                // Keep alpha_min below the limit (the pump's validation requires it).
                p.pump.min_swash_angle = p.pump.min_swash_angle.min(0.5 * displacement);
                for i in 0..N {
                    let a = &mut p.actuators[i];
                    a.valve.area_fraction = area[i];
                    a.valve.time_constant = tau[i];
                    a.valve.internal_leakage = valve_leak[i];
                    a.valve.stuck_spool = stuck[i];
                    a.cylinder.leakage = piston_leak[i];
                }
            })?;
        }
        Ok(())
    }

    /// The flow references the valves receive at step `k` \[m^3/s\]: the controller's
    /// `flows`, negated for a valve whose polarity is reversed.
    pub fn valve_commands(&self, k: usize, flows: &[f64; N]) -> [f64; N] {
        let mut out = *flows;
        for (_, kind) in self.active(k) {
            if let FaultKind::ValveReversed { cylinder } = *kind {
                out[cylinder - 1] = -flows[cylinder - 1];
            }
        }
        out
    }

    /// Whether any fault of the run touches a pressure transducer (the valves' readings must
    /// then be set every interval, even without pressure noise).
    pub fn has_pressure_faults(&self) -> bool {
        self.faults
            .iter()
            .any(|(_, _, kind)| matches!(kind, FaultKind::PressureSensor { .. }))
    }

    /// The solver limits forced at step `k` (`time_limit_s`, `max_iterations`), or `None` when
    /// no solver fault applies to this step.
    pub fn solver_limits(&self, k: usize) -> Option<(Option<f64>, Option<u32>)> {
        self.faults
            .iter()
            .find_map(|(first, end, kind)| match kind {
                FaultKind::SolverLimits {
                    time_limit_s,
                    max_iterations,
                    every,
                } if (*first..*end).contains(&k) && (k - first).is_multiple_of(*every) => {
                    Some((*time_limit_s, *max_iterations))
                }
                _ => None,
            })
    }

    /// Corrupts the lengths the sensors deliver at step `k` \[m\].
    pub fn corrupt_lengths(&mut self, k: usize, measured: &mut Vector4<f64>) {
        for index in 0..self.faults.len() {
            let (first, end, kind) = &self.faults[index];
            if !(*first..*end).contains(&k) {
                continue;
            }
            let first = *first;
            match *kind {
                FaultKind::SensorNan { cylinder } => measured[cylinder - 1] = f64::NAN,
                FaultKind::SensorDropout { cylinder, every }
                    if (k - first) % every == every - 1
                        && self.delivered[cylinder - 1].is_finite() =>
                {
                    measured[cylinder - 1] = self.delivered[cylinder - 1];
                }
                FaultKind::SensorStuck { cylinder } => {
                    if k == first || !self.stuck[index].is_finite() {
                        self.stuck[index] = measured[cylinder - 1];
                    }
                    measured[cylinder - 1] = self.stuck[index];
                }
                FaultKind::SensorSpike { cylinder, offset_m }
                | FaultKind::SensorBias { cylinder, offset_m } => {
                    measured[cylinder - 1] += offset_m;
                }
                FaultKind::SensorDrift { cylinder, rate_m_s } => {
                    measured[cylinder - 1] += rate_m_s * (k - first) as f64 * self.h;
                }
                FaultKind::SensorGain { cylinder, gain } => {
                    let zero = self.stroke_min[cylinder - 1];
                    measured[cylinder - 1] = zero + gain * (measured[cylinder - 1] - zero);
                }
                FaultKind::SensorNoise { cylinder, std_m } => {
                    let extra = (std_m * std_m - self.nominal_length_std.powi(2))
                        .max(0.0)
                        .sqrt();
                    if let Ok(normal) = Normal::new(0.0, extra) {
                        measured[cylinder - 1] += normal.sample(&mut self.rng);
                    }
                }
                _ => {}
            }
        }
        self.delivered = *measured;
    }

    /// Corrupts the pressure transducers' readings of step `k` \[Pa\] (`transducers`: what
    /// each transducer reads, noise included) and returns what the valves' feed-forward reads
    /// (the chamber and valve-supply transducers; a failed reading, NaN, counts as 0 Pa, the
    /// bottom of the transducer's range) and what the controller receives over its bus (the
    /// chamber, supply and load-sense transducers; a dropped sample repeats the last one
    /// delivered).
    pub fn corrupt_pressures(
        &mut self,
        k: usize,
        transducers: &PressureReadings,
    ) -> (PressureReadings, PressureReadings) {
        let mut read = *transducers;
        let mut dropped: Vec<PressureSensorId> = Vec::new();
        for index in 0..self.faults.len() {
            let (first, end, kind) = &self.faults[index];
            if !(*first..*end).contains(&k) {
                continue;
            }
            let (first, kind) = (*first, kind.clone());
            let FaultKind::PressureSensor { sensor, failure } = kind else {
                continue;
            };
            let Some(value) = read.get_mut(sensor) else {
                continue;
            };
            match failure {
                PressureFailure::Stuck => {
                    if k == first || !self.stuck[index].is_finite() {
                        self.stuck[index] = *value;
                    }
                    *value = self.stuck[index];
                }
                PressureFailure::Bias { offset_pa } => *value += offset_pa,
                PressureFailure::Noise { std_pa } => {
                    let extra = (std_pa * std_pa - self.nominal_pressure_std.powi(2))
                        .max(0.0)
                        .sqrt();
                    if let Ok(normal) = Normal::new(0.0, extra) {
                        *value += normal.sample(&mut self.pressure_rng);
                    }
                }
                PressureFailure::NonFinite => *value = f64::NAN,
                PressureFailure::Dropout { every } => {
                    if (k - first) % every == every - 1 {
                        dropped.push(sensor);
                    }
                }
            }
        }
        let bottom = |p: f64| if p.is_finite() { p } else { 0.0 };
        let valve = PressureReadings {
            cap: read.cap.map(bottom),
            rod: read.rod.map(bottom),
            valve_supply: bottom(read.valve_supply),
            ..read
        };
        let mut controller = read;
        for sensor in dropped {
            if let (Some(value), Some(previous)) = (
                controller.get_mut(sensor),
                self.delivered_pressures.get(sensor),
            ) && previous.is_finite()
            {
                *value = previous;
            }
        }
        self.delivered_pressures = controller;
        (valve, controller)
    }

    /// The command that reaches the controller at step `k` from the operator's `command`
    /// \[m/s, m/s, rad/s\], read by both tracks of the remote's dual-channel sticks and sent as
    /// telegram `sequence`: a corrupted value or a reversing one replaces the telegram's
    /// content (both tracks); a lost link delivers the last telegram again (its counter too); a
    /// frozen or stuck stick signal replaces the first track's reading while the second track
    /// and the counter stay live.
    pub fn operator_command(
        &mut self,
        k: usize,
        command: Vector3<f64>,
        sequence: u64,
    ) -> OperatorCommand {
        let mut out = command;
        for (first, end, kind) in &self.faults {
            if !(*first..*end).contains(&k) {
                continue;
            }
            match kind {
                FaultKind::OperatorCommand { velocity } => out = Vector3::from(*velocity),
                FaultKind::OperatorReversal { velocity } => {
                    let sign = if (k - first).is_multiple_of(2) {
                        1.0
                    } else {
                        -1.0
                    };
                    out = Vector3::from(*velocity) * sign;
                }
                _ => {}
            }
        }
        let mut delivered = OperatorCommand::with_link(out.into(), sequence, out.into());
        let last = self.last_command;
        for index in 0..self.faults.len() {
            let (first, end, kind) = &self.faults[index];
            if !(*first..*end).contains(&k) {
                self.frozen[index] = None;
                continue;
            }
            match kind {
                FaultKind::LinkLost => {
                    if let Some(last) = last {
                        delivered = last;
                    }
                }
                FaultKind::CommandFrozen => {
                    let frozen = *self.frozen[index]
                        .get_or_insert(last.map_or(delivered.velocity, |c| c.velocity));
                    delivered.velocity = frozen;
                }
                FaultKind::StickStuck { velocity } => delivered.velocity = *velocity,
                _ => {}
            }
        }
        self.last_command = Some(delivered);
        delivered
    }

    /// The cylinder forces of the active payloads at step `k` \[N\]: the potential energy of a
    /// mass m at the tool point is m g z(L), so the force on the cylinders is its gradient,
    /// m g dz/dL = J_bar^T (0, m g, 0) with `cylinder_jacobian` = J_bar = d(x, z, pitch)/dL
    /// (eq 3.48) at the true lengths and `gravity` g \[m/s^2\]. The sign is that of
    /// F_ext = xi^T g(q) (eq 3.51): positive resists extension.
    pub fn extra_forces(
        &self,
        k: usize,
        cylinder_jacobian: &Matrix3x4<f64>,
        gravity: f64,
    ) -> Vector4<f64> {
        let mass: f64 = self
            .active(k)
            .map(|(_, kind)| match kind {
                FaultKind::ToolLoad { mass_kg } => *mass_kg,
                _ => 0.0,
            })
            .sum();
        payload_cylinder_forces(cylinder_jacobian, mass, gravity)
    }
}

/// The cylinder forces \[N\] of a point mass `mass` \[kg\] on the tool point under `gravity`
/// \[m/s^2\]: F = J_bar^T (0, m g, 0), the gradient of m g z(L) (see
/// [`FaultInjector::extra_forces`]).
pub fn payload_cylinder_forces(
    cylinder_jacobian: &Matrix3x4<f64>,
    mass: f64,
    gravity: f64,
) -> Vector4<f64> {
    if mass == 0.0 {
        return Vector4::zeros();
    }
    cylinder_jacobian.transpose() * Vector3::new(0.0, mass * gravity, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arm_dynamics::Dynamics;
    use arm_kinematics::Robot;

    #[test]
    fn payload_force_is_the_gravity_force_of_a_heavier_tool() {
        // Independent truth: arm-dynamics' gravity forces of a robot whose tool carries the
        // payload at the tool point (mass added, centre of mass moved), minus the robot's own.
        let robot = Robot::default_machine();
        let payload = 200.0;
        let mut heavier = robot.description().clone();
        let link4 = heavier.links[3].length;
        let tool = &mut heavier.tool;
        let total = tool.mass + payload;
        tool.center_of_mass.along =
            (tool.mass * tool.center_of_mass.along + payload * link4) / total;
        tool.center_of_mass.across *= tool.mass / total;
        tool.mass = total;
        let heavier = Robot::from_description(heavier).expect("heavier robot");
        for lengths in [
            robot.home_lengths(),
            Vector4::new(0.9, 1.6, 0.9, 0.8),
            Vector4::new(1.2, 1.5, 1.0, 0.7),
        ] {
            let state = robot.evaluate(&lengths).expect("kinematics");
            let ours = payload_cylinder_forces(&state.cylinder_jacobian, payload, robot.gravity());
            let truth = Dynamics::new(&heavier)
                .gravity_cylinder_forces(&lengths)
                .expect("dynamics")
                - Dynamics::new(&robot)
                    .gravity_cylinder_forces(&lengths)
                    .expect("dynamics");
            assert!(
                (ours - truth).norm() < 1e-6 * truth.norm().max(1.0),
                "{ours} vs {truth}"
            );
        }
    }
}
