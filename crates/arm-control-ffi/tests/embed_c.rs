//! `examples/embed.c`, compiled with the system's C compiler against the static library and the
//! checked-in header, runs the loop of arm-control's `examples/embed.rs` and gives the same
//! valve commands as that loop in Rust, bit for bit, step for step (250 control intervals, one
//! with a lost sample). The Rust side below is embed.rs's loop as it is: the same settings built
//! in code, the same stand-in machine.

mod common;

use std::process::Command;

use arm_control::arm_kinematics::Robot;
use arm_control::hydro_model::{FirstOrderModel, HydraulicParameters};
use arm_control::{
    CartesianController, Controller, ControllerConfig, Measurement, OperatorCommand, ValveCommand,
};
use arm_control_ffi::ControllerSettings;

/// embed.rs's settings, built in code as it builds them.
fn embed_rs_config() -> ControllerConfig {
    let mut config = ControllerConfig::thesis(0.02);
    config.ik.null_space.enabled = true;
    config.ik.null_space.weights = [100.0, 100.0, 1.0, 1.0];
    config
}

/// embed.rs's loop: the valve commands of every interval.
fn embed_rs_valves() -> Vec<[f64; 4]> {
    struct StandInMachine {
        models: [FirstOrderModel; 4],
        lengths: [f64; 4],
        flows: [f64; 4],
    }
    impl StandInMachine {
        fn run(&mut self, command: &ValveCommand, h: f64) {
            let substeps = 20;
            let dt = h / f64::from(substeps);
            for _ in 0..substeps {
                for i in 0..4 {
                    let m = &self.models[i];
                    self.flows[i] +=
                        dt / m.valve_time_constant * (command.flows[i] - self.flows[i]);
                    self.lengths[i] += dt * self.flows[i] / m.scheduled_area(self.flows[i]);
                }
            }
        }
    }
    let robot = Robot::default_machine();
    let hydraulics =
        HydraulicParameters::from_ron_file(&common::root().join("scenarios/hydraulics/arm.ron"))
            .expect("hydraulics");
    let h: f64 = 0.02;
    let mut controller =
        CartesianController::new(embed_rs_config(), &robot, &hydraulics).expect("controller");
    let mut machine = StandInMachine {
        models: std::array::from_fn(|i| FirstOrderModel::from_actuator(&hydraulics.actuators[i])),
        lengths: robot.home_lengths().into(),
        flows: [0.0; 4],
    };
    controller
        .reset(&Measurement::lengths(machine.lengths))
        .expect("reset");
    let script: [(f64, [f64; 3]); 3] = [
        (2.0, [0.1, 0.0, 0.0]),
        (2.0, [0.0, 0.1, 0.0]),
        (1.0, [0.0, 0.0, 0.0]),
    ];
    let mut t = 0.0;
    let mut out = Vec::new();
    for (duration, velocity) in script {
        let command = OperatorCommand::new(velocity);
        for _ in 0..(duration / h).round() as usize {
            let mut measurement = Measurement::lengths(machine.lengths);
            if (t - 1.0f64).abs() < 1e-9 {
                measurement.lengths[2] = f64::NAN;
            }
            let valves = *controller.step(t, &measurement, &command);
            out.push(valves.flows);
            machine.run(&valves, h);
            t += h;
        }
    }
    out
}

#[test]
fn the_settings_text_of_embed_c_is_embed_rs_configuration() {
    let settings = ControllerSettings::from_ron_str(&common::text(
        "crates/arm-control-ffi/examples/embed_settings.ron",
    ))
    .expect("settings");
    assert_eq!(settings.config, embed_rs_config());
    assert_eq!(settings.controller, arm_control::ControllerKind::Cascade);
}

#[test]
fn embed_c_gives_embed_rs_valve_commands_bit_for_bit() {
    let dir = common::root().join("target/embed-c");
    std::fs::create_dir_all(&dir).expect("target/embed-c");
    let exe = dir.join("embed");
    let crate_dir = common::root().join("crates/arm-control-ffi");
    let compiler = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
    let output = Command::new(&compiler)
        .args([
            "-std=c11",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
        ])
        // No fused multiply-adds: the Rust loop rounds every product.
        .arg("-ffp-contract=off")
        .arg("-I")
        .arg(crate_dir.join("include"))
        .arg(crate_dir.join("examples/embed.c"))
        .arg(common::artifact("libarm_control_ffi.a"))
        // The system libraries a Rust static library needs (`rustc --print native-static-libs`).
        .args([
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
        ])
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("the C compiler runs");
    assert!(
        output.status.success(),
        "{compiler} failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let run = Command::new(&exe)
        .arg(crate_dir.join("examples/embed_settings.ron"))
        .arg(common::root().join("scenarios/robot/dxr.ron"))
        .arg(common::root().join("scenarios/hydraulics/arm.ron"))
        .output()
        .expect("embed runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "embed failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let c_valves: Vec<[u64; 4]> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("valves "))
        .map(|l| {
            let words: Vec<&str> = l.split_whitespace().collect();
            std::array::from_fn(|i| u64::from_str_radix(words[i + 1], 16).expect("hex bits"))
        })
        .collect();
    let rust_valves = embed_rs_valves();
    assert_eq!(c_valves.len(), 250);
    assert_eq!(c_valves.len(), rust_valves.len());
    for (k, (c, r)) in c_valves.iter().zip(&rust_valves).enumerate() {
        assert_eq!(
            *c,
            r.map(f64::to_bits),
            "interval {k}: C {c:x?}, Rust {r:?}"
        );
    }
    // The arm moved (the commands are not all zero) and the lost sample was bridged.
    assert!(rust_valves.iter().any(|v| v.iter().any(|u| u.abs() > 1e-5)));
    assert!(stdout.contains("SensorNonFinite"), "{stdout}");
    assert!(
        stdout.contains("a bad setting is refused: HAC_INVALID_CONFIG"),
        "{stdout}"
    );
    assert!(stdout.contains("pump_flow_limit"), "{stdout}");
    assert!(
        stdout.contains("emergency stop: latched 1, flows 0 0 0 0, released 1"),
        "{stdout}"
    );
}
