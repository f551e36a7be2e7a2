//! The simulated machine starts at static equilibrium: held at rest with its valves
//! closed, from every shipped scenario's start pose and with a 250 kg tool, its chamber and
//! supply pressures move less than 1 bar and its tool less than 0.1 mm over 2 s. The default
//! machine (scenarios/hydraulics/arm.ron) has its port valves on and entrained air; the start's
//! chambers obey the force balance and the stated preload (the unloaded side at tank).

use std::path::{Path, PathBuf};

use arm_kinematics::Robot;
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::{PlantStart, Setup};

fn scenario_files() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut files = Vec::new();
    for dir in ["square", "faults"] {
        for entry in std::fs::read_dir(root.join(dir)).expect("scenario folder") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "ron") {
                files.push(path);
            }
        }
    }
    files.sort();
    assert!(files.len() > 20, "scenario files: {files:?}");
    files
}

/// Holds `setup`'s machine at rest (zero flow references, its loads) for 2 s in control
/// intervals; returns the largest change of any chamber or the supply pressure \[Pa\] and of the
/// tool's position \[m\].
fn hold(setup: &Setup) -> (f64, f64) {
    let mut machine = SimulatedMachine::new(setup).expect("machine");
    let h = setup.scenario.control_interval_s;
    let steps = (2.0 / h).round() as usize;
    let first = machine.begin_step(0).expect("truth");
    let (mut dp, mut dx) = (0.0f64, 0.0f64);
    for k in 0..=steps {
        let truth = machine.begin_step(k).expect("truth");
        for i in 0..4 {
            dp = dp
                .max((truth.cap_pressures[i] - first.cap_pressures[i]).abs())
                .max((truth.rod_pressures[i] - first.rod_pressures[i]).abs());
        }
        dp = dp.max((truth.supply_pressure - first.supply_pressure).abs());
        dx = dx.max((truth.pose[0] - first.pose[0]).hypot(truth.pose[1] - first.pose[1]));
        if k < steps {
            machine.apply(k, &truth, &[0.0; 4]).expect("apply");
            machine.advance(h).expect("advance");
        }
    }
    (dp, dx)
}

/// The setup of `path` on the default machine: its plant changes and faults left out (the
/// large-model-error plant's 1e-11 leakage is a worn seal that creeps by design; faults start
/// later and are not a machine at rest).
fn default_machine(path: &Path) -> Setup {
    let mut setup = Setup::load(path).expect("scenario loads");
    setup.plant_hydraulics = setup.nominal_hydraulics.clone();
    setup.scenario.faults.clear();
    setup
}

#[test]
fn the_default_machine_has_port_valves_and_entrained_air() {
    let setup = default_machine(&scenario_files()[0]);
    assert!(setup.nominal_hydraulics.fluid.entrained_air.is_some());
    for a in &setup.nominal_hydraulics.actuators {
        assert!(a.port_valves.relief.is_some() && a.port_valves.anti_cavitation.is_some());
    }
    assert_eq!(setup.scenario.plant_start, PlantStart::Equilibrium);
}

#[test]
fn a_machine_started_at_equilibrium_stays_at_rest_from_every_start_pose() {
    for path in scenario_files() {
        let setup = default_machine(&path);
        let (dp, dx) = hold(&setup);
        assert!(
            dp < 1e5 && dx < 1e-4,
            "{}: pressures moved {:.3} bar, tool {:.4} mm",
            path.display(),
            dp * 1e-5,
            dx * 1e3
        );
    }
}

#[test]
fn a_machine_with_a_250_kg_tool_stays_at_rest_and_its_start_balances_the_loads() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/nominal.ron");
    let mut setup = default_machine(&path);
    let mut description = setup.robot.description().clone();
    description.tool.mass = 250.0;
    setup.robot = Robot::from_description(description).expect("robot");
    let (dp, dx) = hold(&setup);
    assert!(
        dp < 1e5 && dx < 1e-4,
        "pressures moved {:.3} bar, tool {:.4} mm",
        dp * 1e-5,
        dx * 1e3
    );
    // The start: each cylinder's force balance, the unloaded side at tank, the pump at
    // stand-by above the highest chamber (the thesis's max-chamber load sensing).
    let mut machine = SimulatedMachine::new(&setup).expect("machine");
    let truth = machine.begin_step(0).expect("truth");
    let forces = arm_dynamics::Dynamics::new(&setup.robot)
        .gravity_cylinder_forces(&truth.lengths)
        .expect("forces");
    let hydraulics = &setup.plant_hydraulics;
    let mut highest = f64::NEG_INFINITY;
    for i in 0..4 {
        let c = &hydraulics.actuators[i].cylinder;
        let (p1, p2) = (truth.cap_pressures[i], truth.rod_pressures[i]);
        let balance = p1 * c.cap_area - p2 * c.rod_side_area;
        assert!(
            (balance - forces[i]).abs() < 1e-6 * forces[i].abs().max(1.0),
            "cylinder {i}: {balance} N against {} N",
            forces[i]
        );
        assert!(p1.min(p2).abs() < 1e-6, "cylinder {i}: {p1} / {p2} Pa");
        highest = highest.max(p1).max(p2);
    }
    let standby = highest + hydraulics.pump.margin_pressure;
    assert!(
        (truth.supply_pressure - standby).abs() < 1.0,
        "supply {} Pa, stand-by {standby} Pa",
        truth.supply_pressure
    );
    // Heavier than the 100 kg tool: the boom's holding pressure grows with it.
    let light = SimulatedMachine::new(&default_machine(&path))
        .expect("machine")
        .begin_step(0)
        .expect("truth");
    assert!(truth.cap_pressures[0] > light.cap_pressures[0] + 5e5);
}
