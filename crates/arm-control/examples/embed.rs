//! The controller as a machine integrator embeds it: build it once from its settings, the robot
//! and the hydraulics; start it at the measured state; then, every control interval, read the
//! sensors, call `step`, send the valve command, and look at the events.
//!
//! The "machine" here is a stand-in: four cylinders that move as the first-order model of
//! eq 3.26 says (the valve flow follows its reference with time constant tau_v, the piston moves
//! at flow over area), integrated in 1 ms steps. On a real arm it is the I/O of the machine's
//! controller: the same three calls, nothing else.
//!
//! Run it with `cargo run -p arm-control --example embed`.

use arm_control::arm_kinematics::Robot;
use arm_control::hydro_model::{FirstOrderModel, HydraulicParameters};
use arm_control::supervisor::EventKind;
use arm_control::{
    CartesianController, Controller, ControllerConfig, Measurement, OperatorCommand, ValveCommand,
};

/// The stand-in machine: the first-order model of each cylinder (eq 3.26).
struct StandInMachine {
    models: [FirstOrderModel; 4],
    lengths: [f64; 4],
    flows: [f64; 4],
}

impl StandInMachine {
    /// Holds `command` over `h` seconds.
    fn run(&mut self, command: &ValveCommand, h: f64) {
        let substeps = 20;
        let dt = h / f64::from(substeps);
        for _ in 0..substeps {
            for i in 0..4 {
                let m = &self.models[i];
                self.flows[i] += dt / m.valve_time_constant * (command.flows[i] - self.flows[i]);
                self.lengths[i] += dt * self.flows[i] / m.scheduled_area(self.flows[i]);
            }
        }
    }

    /// What its sensors read: the lengths (no pressure sensors fitted).
    fn measure(&self) -> Measurement {
        Measurement::lengths(self.lengths)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // 1. Build once: settings, the arm, the hydraulics (the nominal parameters of the four
    //    actuators; the controller takes its first-order models and valve limits from them).
    let robot = Robot::default_machine();
    let hydraulics = HydraulicParameters::from_ron_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/hydraulics/arm.ron"
    )))?;
    let h = 0.02;
    let mut config = ControllerConfig::thesis(h);
    config.ik.null_space.enabled = true;
    config.ik.null_space.weights = [100.0, 100.0, 1.0, 1.0];
    // Settings are checked when the controller is built; a bad one is one line naming it.
    let mut bad = config.clone();
    bad.mpc.pump_flow_limit = -1.0;
    if let Err(e) = CartesianController::new(bad, &robot, &hydraulics) {
        println!("a bad setting is refused: {e}");
    }
    let mut controller = CartesianController::new(config, &robot, &hydraulics)?;

    // 2. Start at the machine's measured state (at rest).
    let mut machine = StandInMachine {
        models: std::array::from_fn(|i| FirstOrderModel::from_actuator(&hydraulics.actuators[i])),
        lengths: robot.home_lengths().into(),
        flows: [0.0; 4],
    };
    controller.reset(&machine.measure())?;
    let start = robot.evaluate(&machine.lengths.into())?.pose;
    println!(
        "start: tool at x = {:.3} m, z = {:.3} m, pitch = {:.3} rad",
        start.x, start.y, start.z
    );

    // 3. Every interval: measure, step, send, look at the events.
    let script = [
        (2.0, [0.1, 0.0, 0.0]), // right at 0.1 m/s for 2 s
        (2.0, [0.0, 0.1, 0.0]), // then up
        (1.0, [0.0, 0.0, 0.0]), // then release the sticks: the arm holds
    ];
    let mut t = 0.0;
    for (duration, velocity) in script {
        let command = OperatorCommand::new(velocity);
        for _ in 0..(duration / h).round() as usize {
            let mut measurement = machine.measure();
            // A lost sample: the supervisor bridges it with its valve model.
            if (t - 1.0f64).abs() < 1e-9 {
                measurement.lengths[2] = f64::NAN;
            }
            let valves = *controller.step(t, &measurement, &command);
            assert!(valves.flows.iter().all(|u| u.is_finite()));
            for event in controller.events() {
                if event.kind != EventKind::CartesianLimit {
                    println!("  event: {event}");
                }
            }
            machine.run(&valves, h);
            t += h;
        }
        let pose = robot.evaluate(&machine.lengths.into())?.pose;
        let report = controller.report();
        println!(
            "t = {t:.2} s: tool at x = {:.3} m, z = {:.3} m; valves {:+.2} {:+.2} {:+.2} {:+.2} L/min; IK {:.0} us, MPC {:.0} us",
            pose.x,
            pose.y,
            report.flow_references[0] * 6e4,
            report.flow_references[1] * 6e4,
            report.flow_references[2] * 6e4,
            report.flow_references[3] * 6e4,
            report.ik_us,
            report.mpc_us,
        );
    }
    let end = robot.evaluate(&machine.lengths.into())?.pose;
    println!(
        "moved {:+.3} m in x and {:+.3} m in z (commanded +0.200 and +0.200)",
        end.x - start.x,
        end.y - start.y
    );
    Ok(())
}
