//! A stand-in machine for the controller's tests: four cylinders that move as the first-order
//! model of eq 3.26 says, integrated in small steps, with the default robot and hydraulics.

#![allow(dead_code)]

use arm_control::arm_kinematics::Robot;
use arm_control::hydro_model::{FirstOrderModel, HydraulicParameters};
use arm_control::{CartesianController, Controller, ControllerConfig, Measurement, ValveCommand};

pub const H: f64 = 0.02;

pub fn hydraulics() -> HydraulicParameters {
    HydraulicParameters::from_ron_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/hydraulics/arm.ron"
    )))
    .expect("the default machine's hydraulics")
}

/// The thesis's settings with the scenarios' null-space weights and braking time.
pub fn config() -> ControllerConfig {
    let mut config = ControllerConfig::thesis(H);
    config.ik.null_space.enabled = true;
    config.ik.null_space.weights = [100.0, 100.0, 1.0, 1.0];
    config.ik.limits.braking_time = 0.125;
    config
}

/// Cylinders that follow eq 3.26: Q' = (u - Q) / tau_v, L' = Q / A(sign Q).
pub struct StandIn {
    pub models: [FirstOrderModel; 4],
    pub lengths: [f64; 4],
    pub flows: [f64; 4],
}

impl StandIn {
    pub fn at(lengths: [f64; 4]) -> Self {
        let h = hydraulics();
        Self {
            models: std::array::from_fn(|i| FirstOrderModel::from_actuator(&h.actuators[i])),
            lengths,
            flows: [0.0; 4],
        }
    }

    pub fn run(&mut self, command: &ValveCommand, h: f64) {
        let substeps = 40;
        let dt = h / f64::from(substeps);
        for _ in 0..substeps {
            for i in 0..4 {
                let m = &self.models[i];
                self.flows[i] += dt / m.valve_time_constant * (command.flows[i] - self.flows[i]);
                self.lengths[i] += dt * self.flows[i] / m.scheduled_area(self.flows[i]);
            }
        }
    }

    pub fn measure(&self) -> Measurement {
        Measurement::lengths(self.lengths)
    }
}

/// A controller and a stand-in machine at the default machine's home pose, started.
pub fn started() -> (CartesianController, StandIn, Robot) {
    started_with(config())
}

/// As [`started`], with the settings `config`.
pub fn started_with(config: ControllerConfig) -> (CartesianController, StandIn, Robot) {
    let robot = Robot::default_machine();
    let mut controller =
        CartesianController::new(config, &robot, &hydraulics()).expect("controller");
    let machine = StandIn::at(robot.home_lengths().into());
    controller.reset(&machine.measure()).expect("starts");
    (controller, machine, robot)
}

/// Whether `flows` are finite, inside each valve's limits and inside the pump limit.
pub fn admissible(controller: &CartesianController, flows: &[f64; 4]) -> bool {
    let m = controller.machine();
    let total: f64 = flows.iter().map(|u| u.abs()).sum();
    flows.iter().all(|u| u.is_finite())
        && (0..4).all(|i| flows[i] >= m.flow_lower[i] && flows[i] <= m.flow_upper[i])
        && total <= controller.config().mpc.pump_flow_limit * (1.0 + 1e-9)
}

/// Whether `flows` are finite, inside each valve's limits and inside the pump limit, for any
/// controller of `machine` and `config`.
pub fn admissible_flows(controller: &arm_control::UnifiedController, flows: &[f64; 4]) -> bool {
    let m = controller.machine();
    let total: f64 = flows.iter().map(|u| u.abs()).sum();
    flows.iter().all(|u| u.is_finite())
        && (0..4).all(|i| flows[i] >= m.flow_lower[i] && flows[i] <= m.flow_upper[i])
        && total <= controller.config().mpc.pump_flow_limit * (1.0 + 1e-9)
}
