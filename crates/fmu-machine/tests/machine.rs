//! The machine FMU's model in Rust (its `fmi2::Model`, what `fmi2DoStep` runs): stepped with a
//! tool load from the second interval on, it is sim-harness's machine under a `ToolLoad` fault
//! of that mass from the same interval (the fault injector's payload, independent code), state
//! for state, bit for bit; and the files it is given are checked.

use std::path::Path;

use fmi2::Model;
use hydraulic_arm_machine::Machine;
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::{Scenario, Setup};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn machine() -> Machine {
    let mut m = Machine::instantiate(None).expect("instantiate");
    let robot = root().join("scenarios/robot/dxr.ron");
    let hydraulics = root().join("scenarios/hydraulics/arm.ron");
    m.set_string(0, &robot.display().to_string())
        .expect("robot_file");
    m.set_string(1, &hydraulics.display().to_string())
        .expect("hydraulics_file");
    m
}

#[test]
fn a_tool_load_input_is_the_tool_load_fault_of_the_simulator() {
    let h = 0.02;
    let mut fmu = machine();
    fmu.exit_initialization(0.0).expect("initialise");
    let text = "(name: \"load\", robot: \"../robot/dxr.ron\", hydraulics: \"../hydraulics/arm.ron\", control_interval_s: 0.02, ik: (interval: 0.02), operator: Segments([(duration_s: 1.0, velocity: (0.0, 0.0, 0.0))]), faults: [(start_s: 0.02, kind: ToolLoad(mass_kg: 200.0))])";
    let scenario = Scenario::from_ron_str(text, "test").expect("scenario");
    let setup = Setup::from_scenario(scenario, &root().join("scenarios/square")).expect("setup");
    let mut native = SimulatedMachine::new(&setup).expect("machine");
    let flows = [2e-5, -1e-5, 0.0, 1e-5];
    for (i, q) in flows.iter().enumerate() {
        fmu.set_real(i as u32, *q).expect("flow");
    }
    let start = fmu.get_real(10);
    for k in 0..25 {
        let truth = native.begin_step(k).expect("truth");
        // The FMU's outputs are the native state at the same time, bit for bit.
        for i in 0..4 {
            assert_eq!(
                fmu.get_real(10 + i as u32).to_bits(),
                truth.lengths[i].to_bits(),
                "k {k} length {i}"
            );
            assert_eq!(
                fmu.get_real(22 + i as u32).to_bits(),
                truth.cap_pressures[i].to_bits(),
                "k {k} cap pressure {i}"
            );
        }
        assert_eq!(fmu.get_real(32), truth.pose[0]);
        assert_eq!(fmu.get_real(33), truth.pose[1]);
        if k == 1 {
            fmu.set_real(4, 200.0).expect("tool_load");
        }
        native.apply(k, &truth, &flows).expect("apply");
        native.advance(h).expect("advance");
        fmu.do_step(k as f64 * h, h).expect("step");
    }
    assert!((fmu.get_real(10) - start).abs() > 1e-5, "cylinder 1 moved");
    // The load did something: the same run without it ends elsewhere.
    let mut unloaded = machine();
    unloaded.exit_initialization(0.0).expect("initialise");
    for (i, q) in flows.iter().enumerate() {
        unloaded.set_real(i as u32, *q).expect("flow");
    }
    for k in 0..25 {
        unloaded.do_step(k as f64 * h, h).expect("step");
    }
    assert!(
        (unloaded.get_real(22) - fmu.get_real(22)).abs() > 1e3,
        "the payload raises a holding pressure"
    );
}

#[test]
fn bad_files_and_loads_are_refused_with_their_name() {
    let mut m = machine();
    m.set_string(
        1,
        &root().join("scenarios/robot/dxr.ron").display().to_string(),
    )
    .expect("a file name");
    let e = m
        .exit_initialization(0.0)
        .expect_err("robot text as hydraulics is refused");
    assert!(e.contains("hydraulics"), "{e}");
    let mut m = machine();
    m.set_string(0, "/nonexistent/robot.ron")
        .expect("a file name");
    let e = m
        .exit_initialization(0.0)
        .expect_err("a missing file is refused");
    assert!(
        e.starts_with("robot_file: /nonexistent/robot.ron is not a file"),
        "{e}"
    );
    assert!(
        m.set_string(0, " ")
            .expect_err("empty")
            .contains("robot_file")
    );
    let mut m = machine();
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let e = m.set_real(4, bad).expect_err("a bad tool load is refused");
        assert!(e.starts_with("tool_load: "), "{e}");
    }
    // Before initialisation the state is unknown.
    assert!(m.get_real(10).is_nan());
}
