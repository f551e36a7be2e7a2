//! Diagnosis of the end-stop touch (docs/faults.md "End stops"): runs an
//! out-of-reach drive (`reach`: the fault cases' base at 0.5 m/s along +x, +z, -x, -z, the
//! first case of `driving_out_of_reach_keeps_every_cylinder_out_of_its_end_stops`; `square`:
//! the noisy square with 4 m sides) and writes the plant's raw states (piston position and
//! velocity, chamber pressures, spool position, the flow reference held, the measured length,
//! the external force; supply pressure and swash) `substeps` times per control interval.
//!
//! `cargo run -p sim-harness --example end_stop_trace -- OUT.csv [reach|square] [seed] [substeps]`

use std::io::Write;
use std::path::Path;

use sim_harness::arm_control::Controller;
use sim_harness::closed_loop;
use sim_harness::hydro_model::model::{
    CAP_PRESSURE, CYLINDER_STATES, POSITION, ROD_PRESSURE, SPOOL, VELOCITY,
};
use sim_harness::operator::{Operator, OperatorScript};
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::Setup;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or("trace.csv".into());
    let case = args.get(2).cloned().unwrap_or("reach".into());
    let seed: u64 = args.get(3).map_or(Ok(7), |s| s.parse())?;
    let sub: usize = args.get(4).map_or(Ok(10), |s| s.parse())?.max(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut setup = if case == "square" {
        let mut s = Setup::load(&root.join("square/noise.ron"))?;
        if let OperatorScript::Square { side_m, .. } = &mut s.scenario.operator {
            *side_m = 4.0;
        }
        s
    } else {
        let mut s = Setup::load(&root.join("faults/baseline.ron"))?;
        s.scenario.faults.clear();
        let v = 0.5;
        s.scenario.operator = OperatorScript::from_segments(&[
            (3.0, [v, 0.0, 0.0]),
            (3.0, [0.0, v, 0.0]),
            (6.0, [-v, 0.0, 0.0]),
            (6.0, [0.0, -v, 0.0]),
        ]);
        s
    };
    setup.scenario.sensors.seed = seed;
    let h = setup.scenario.control_interval_s;
    let operator = Operator::new(&setup.scenario.operator)?;
    let steps = setup.scenario.steps()?;
    let mut machine = SimulatedMachine::new(&setup)?;
    let mut controller = closed_loop::controller(&setup, &mut machine)?;
    let (l_min, _) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    let mut f = std::io::BufWriter::new(std::fs::File::create(&out)?);
    write!(f, "t,ps,alpha")?;
    for i in 1..=4 {
        write!(f, ",x{i},v{i},p1_{i},p2_{i},xv{i},u{i},ym{i},fext{i}")?;
    }
    writeln!(f)?;
    let mut deepest = (0.0f64, 0, 0.0);
    for k in 0..steps {
        let t = k as f64 * h;
        let truth = machine.begin_step(k)?;
        let measurement = machine.observe(k, &truth);
        let command = machine.operator_command(k, operator.command(t, h));
        let flows = controller.step(t, &measurement, &command).flows;
        let forces = machine.apply(k, &truth, &flows)?;
        for s in 0..sub {
            let x = machine.plant().state().to_vec();
            let n = 4 * CYLINDER_STATES;
            write!(
                f,
                "{:.5},{:.6e},{:.6e}",
                t + s as f64 * h / sub as f64,
                x[n],
                x[n + 1]
            )?;
            for i in 0..4 {
                let b = CYLINDER_STATES * i;
                write!(
                    f,
                    ",{:.9e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.9e},{:.6e}",
                    x[b + POSITION],
                    x[b + VELOCITY],
                    x[b + CAP_PRESSURE],
                    x[b + ROD_PRESSURE],
                    x[b + SPOOL],
                    flows[i],
                    measurement.lengths[i] - l_min[i],
                    forces[i]
                )?;
                if -x[b + POSITION] > deepest.0 {
                    deepest = (-x[b + POSITION], i + 1, t);
                }
            }
            writeln!(f)?;
            machine.advance(h / sub as f64)?;
        }
    }
    f.flush()?;
    eprintln!(
        "deepest below a lower stop {:.4} mm (cylinder {} at {:.2} s)",
        deepest.0 * 1e3,
        deepest.1,
        deepest.2
    );
    Ok(())
}
