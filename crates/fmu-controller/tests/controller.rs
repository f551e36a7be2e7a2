//! The controller FMU's model in Rust (its `fmi2::Model`, what `fmi2DoStep` runs): its valve
//! commands are arm-control's `SelectedController` stepped by hand with the same settings and
//! measurements, bit for bit; a step allocates nothing; the step size and the files are checked.

use std::alloc::System;
use std::path::Path;

use arm_control_ffi::ControllerSettings;
use arm_control_ffi::arm_control::arm_kinematics::Robot;
use arm_control_ffi::arm_control::hydro_model::HydraulicParameters;
use arm_control_ffi::arm_control::{Controller, Measurement, OperatorCommand, SelectedController};
use fmi2::Model;
use hydraulic_arm_controller::ControllerFmu;
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

const SETTINGS: &str = "crates/arm-control-ffi/examples/embed_settings.ron";

fn fmu() -> ControllerFmu {
    let mut c = ControllerFmu::instantiate(None).expect("instantiate");
    for (vr, file) in [
        (0, SETTINGS),
        (1, "scenarios/robot/dxr.ron"),
        (2, "scenarios/hydraulics/arm.ron"),
    ] {
        c.set_string(vr, &root().join(file).display().to_string())
            .expect("a file");
    }
    c
}

#[test]
fn the_fmu_steps_the_selected_controller_and_allocates_nothing() {
    let mut c = fmu();
    c.exit_initialization(0.0).expect("initialise");
    let text = std::fs::read_to_string(root().join(SETTINGS)).expect("settings");
    let settings = ControllerSettings::from_ron_str(&text).expect("settings");
    let robot = Robot::default_machine();
    let hydraulics =
        HydraulicParameters::from_ron_file(&root().join("scenarios/hydraulics/arm.ron"))
            .expect("hydraulics");
    let mut native =
        SelectedController::new(settings.config, &settings.controller, &robot, &hydraulics)
            .expect("controller");
    let home: [f64; 4] = robot.home_lengths().into();
    // The chamber pressures of the arm held at rest: the rod sides at 20 bar, the cap sides
    // carrying the arm's own weight (the supervisor's force balance checks exactly that).
    let load = robot
        .gravity_cylinder_forces(&robot.home_lengths())
        .expect("statics");
    let rod = 20e5;
    let pressures: [f64; 4] = std::array::from_fn(|i| {
        let cylinder = &hydraulics.actuators[i].cylinder;
        (load[i] + rod * cylinder.rod_side_area) / cylinder.cap_area
    });
    native.reset(&Measurement::lengths(home)).expect("reset");
    let mut measurement = Measurement::lengths(home);
    measurement.cap_pressures = pressures.map(Some);
    measurement.rod_pressures = [Some(rod); 4];
    measurement.supply_pressure = Some(100e5);
    measurement.load_sense_pressure = Some(80e5);
    for i in 0..4 {
        c.set_real(i as u32, home[i]).expect("length");
        c.set_real(4 + i as u32, pressures[i]).expect("cap");
        c.set_real(8 + i as u32, rod).expect("rod");
    }
    c.set_real(12, 100e5).expect("supply");
    c.set_real(13, 80e5).expect("load sense");
    c.set_real(14, 0.1).expect("command");
    let command = OperatorCommand::new([0.1, 0.0, 0.0]);
    let h = 0.02;
    let mut sent = 0.0f64;
    for k in 0..5 {
        let t = k as f64 * h;
        c.do_step(t, h).expect("step");
        let flows = native.step(t, &measurement, &command).flows;
        for i in 0..4 {
            assert_eq!(
                c.get_real(20 + i as u32).to_bits(),
                flows[i].to_bits(),
                "k {k} valve {i}"
            );
        }
    }
    let region = Region::new(GLOBAL);
    for k in 5..40 {
        let t = k as f64 * h;
        c.do_step(t, h).expect("step");
        sent = sent.max(c.get_real(20).abs());
    }
    let stats = region.change();
    assert_eq!(
        (stats.allocations, stats.reallocations),
        (0, 0),
        "{stats:?}"
    );
    assert!(sent > 1e-6, "the controller commanded flow");
}

#[test]
fn a_step_that_is_not_the_control_interval_and_bad_files_are_refused() {
    let mut c = fmu();
    c.exit_initialization(0.0).expect("initialise");
    let e = c.do_step(0.0, 0.01).expect_err("refused");
    assert!(e.starts_with("communicationStepSize: 0.01 s"), "{e}");
    let mut c = fmu();
    c.set_string(0, "/nonexistent/controller.ron")
        .expect("a name");
    let e = c.exit_initialization(0.0).expect_err("refused");
    assert!(e.starts_with("settings_file: "), "{e}");
    let mut c = fmu();
    c.set_string(
        0,
        &root()
            .join("scenarios/hydraulics/arm.ron")
            .display()
            .to_string(),
    )
    .expect("a name");
    let e = c.exit_initialization(0.0).expect_err("refused");
    assert!(e.starts_with("settings"), "{e}");
}
