//! The machine side of the faults: it corrupts the measurements, edits the plant's parameters
//! (`valve.area_fraction`, `pump.displacement_limit`), adds the payload's gravity to the
//! cylinder forces, replaces the operator's command and forces the solver limits. Only the
//! simulated machine ([`crate::plant`]) talks to it.

use hydro_model::{HydraulicParameters, Simulator};
use nalgebra::{Matrix3x4, Vector3, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::{Fault, FaultKind, N};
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
    nominal_length_std: f64,
    stuck: Vec<f64>,
    delivered: Vector4<f64>,
    nominal_area_fraction: [f64; N],
    nominal_displacement_limit: f64,
}

impl FaultInjector {
    /// An injector for `faults` at control interval `h` \[s\], with the scenario's sensor noise
    /// (the excess-noise fault adds to it, from its own seeded stream) and the plant's nominal
    /// parameters (restored when a plant fault ends).
    pub fn new(
        faults: &[Fault],
        noise: &SensorNoise,
        h: f64,
        plant: &HydraulicParameters,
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
            nominal_length_std: noise.length_std_m,
            stuck: vec![f64::NAN; faults.len()],
            delivered: Vector4::repeat(f64::NAN),
            nominal_area_fraction: std::array::from_fn(|i| plant.actuators[i].valve.area_fraction),
            nominal_displacement_limit: plant.pump.displacement_limit,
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
    /// nominal value; the plant is only touched when a value changes.
    ///
    /// # Errors
    /// The plant's rejection of the edited parameters.
    pub fn apply_plant(&self, k: usize, plant: &mut Simulator) -> Result<()> {
        let mut area = self.nominal_area_fraction;
        let mut displacement = self.nominal_displacement_limit;
        for (_, kind) in self.active(k) {
            match kind {
                FaultKind::ValveFlow { cylinder, fraction } => area[cylinder - 1] *= fraction,
                FaultKind::PumpFlow { fraction } => displacement *= fraction,
                _ => {}
            }
        }
        let current = plant.parameters();
        let changed = current.pump.displacement_limit != displacement
            || (0..N).any(|i| current.actuators[i].valve.area_fraction != area[i]);
        if changed {
            plant.update_parameters(|p| {
                p.pump.displacement_limit = displacement;
                // Keep alpha_min below the limit (the pump's validation requires it).
                p.pump.min_swash_angle = p.pump.min_swash_angle.min(0.5 * displacement);
                for i in 0..N {
                    p.actuators[i].valve.area_fraction = area[i];
                }
            })?;
        }
        Ok(())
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
            match *kind {
                FaultKind::SensorNan { cylinder } => measured[cylinder - 1] = f64::NAN,
                FaultKind::SensorDropout { cylinder, every }
                    if (k - first) % every == every - 1
                        && self.delivered[cylinder - 1].is_finite() =>
                {
                    measured[cylinder - 1] = self.delivered[cylinder - 1];
                }
                FaultKind::SensorStuck { cylinder } => {
                    if k == *first || !self.stuck[index].is_finite() {
                        self.stuck[index] = measured[cylinder - 1];
                    }
                    measured[cylinder - 1] = self.stuck[index];
                }
                FaultKind::SensorSpike { cylinder, offset_m } => {
                    measured[cylinder - 1] += offset_m;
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

    /// The command that reaches the controller at step `k`: the operator's, or the fault's.
    pub fn operator_command(&self, k: usize, command: Vector3<f64>) -> Vector3<f64> {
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
        out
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
