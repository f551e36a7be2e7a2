//! The plant's accuracy on a closed-loop run's own inputs, without the loop
//! (docs/hydraulics.md "What the last digits do in the closed loop"): reads the flow references
//! and external forces that a run of `SCENARIO` recorded in its `trajectory.csv` (one row per
//! control interval, held over the interval that follows), feeds them open loop into the
//! scenario's plant, started as the harness starts it (`plant::start_plant`), and compares the plant at the
//! scenario's `plant_solver` (and at its relative tolerance scaled by 0.8 ... 1.2) with a tight
//! reference plant (ESDIRK3(4) at rtol 1e-10) on the same inputs: the worst piston-position
//! and chamber-pressure differences at the interval ends and the mean pressure difference.
//! In the closed loop a controller reacts to every plant error, which can grow a small one
//! into a different run; here the plants see the same inputs, so only the integrator differs.
//!
//! `cargo run --release -p sim-harness --example plant_replay -- SCENARIO TRAJECTORY
//! [velocity_tolerance] [pressure_tolerance]`, for example after `cargo xtask faults --case
//! tool_load`: `... -- scenarios/faults/tool_load.ron target/faults/tool_load/trajectory.csv`.

use std::path::Path;

use sim_harness::hydro_model::{IntegrationMethod, SolverSettings};
use sim_harness::plant::{plant_hydraulics, start_plant};
use sim_harness::scenario::Setup;

/// The inputs of one control interval.
struct Row {
    flows: [f64; 4],
    forces: [f64; 4],
}

fn read_rows(path: &Path) -> Result<Vec<Row>, Box<dyn std::error::Error>> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty trajectory")?.split(',').collect();
    let column = |name: String| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or(format!("no column {name} in {}", path.display()))
    };
    let flow_columns = (1..=4)
        .map(|i| column(format!("flow_reference{i}_m3_s")))
        .collect::<Result<Vec<_>, _>>()?;
    let force_columns = (1..=4)
        .map(|i| column(format!("external_force{i}_n")))
        .collect::<Result<Vec<_>, _>>()?;
    lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let value = |c: usize| -> Result<f64, Box<dyn std::error::Error>> {
                Ok(cells.get(c).ok_or("short row")?.parse::<f64>()?)
            };
            let mut row = Row {
                flows: [0.0; 4],
                forces: [0.0; 4],
            };
            for i in 0..4 {
                row.flows[i] = value(flow_columns[i])?;
                row.forces[i] = value(force_columns[i])?;
            }
            Ok(row)
        })
        .collect()
}

/// What a replay gives: the states at the interval ends, and the accepted steps.
type Replayed = (Vec<Vec<f64>>, usize);

/// The plant at `settings` on the inputs of `rows`.
fn replay(
    setup: &Setup,
    rows: &[Row],
    settings: SolverSettings,
) -> Result<Replayed, Box<dyn std::error::Error>> {
    let first = rows.first().ok_or("no rows")?;
    let mut plant = start_plant(setup, plant_hydraulics(setup), &first.forces, settings)?;
    let interval = setup.scenario.control_interval_s;
    let mut states = Vec::with_capacity(rows.len());
    for row in rows {
        plant.set_inputs(&row.flows, &row.forces)?;
        plant.advance(interval)?;
        states.push(plant.state().to_vec());
    }
    Ok((states, plant.statistics().steps))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(scenario), Some(trajectory)) = (args.get(1), args.get(2)) else {
        return Err(
            "usage: plant_replay SCENARIO TRAJECTORY [velocity_tolerance] \
                    [pressure_tolerance]"
                .into(),
        );
    };
    let setup = Setup::load(Path::new(scenario))?;
    let rows = read_rows(Path::new(trajectory))?;
    let mut base = setup.scenario.plant_solver;
    if let Some(v) = args.get(3) {
        base.velocity_tolerance = v.parse()?;
    }
    if let Some(p) = args.get(4) {
        base.pressure_tolerance = p.parse()?;
    }
    let tight = SolverSettings {
        method: IntegrationMethod::Esdirk34,
        relative_tolerance: 1e-10,
        position_tolerance: 1e-12,
        velocity_tolerance: 1e-10,
        pressure_tolerance: 1e-3,
        restart_step: 1e-5,
        ..SolverSettings::default()
    };
    let (reference, reference_steps) = replay(&setup, &rows, tight)?;
    println!(
        "{} intervals; reference ESDIRK3(4) at rtol 1e-10: {reference_steps} steps",
        rows.len()
    );
    println!(
        "plant: {:?}, velocity tolerance {:e} m/s, pressure tolerance {:e} Pa",
        base.method, base.velocity_tolerance, base.pressure_tolerance
    );
    for scale in [0.8, 0.9, 1.0, 1.1, 1.2] {
        let settings = SolverSettings {
            relative_tolerance: base.relative_tolerance * scale,
            ..base
        };
        let (states, steps) = replay(&setup, &rows, settings)?;
        let (mut position, mut pressure, mut sum, mut count) = (0.0_f64, 0.0_f64, 0.0, 0);
        let mut worst_at = 0;
        for (k, (got, want)) in states.iter().zip(&reference).enumerate() {
            for c in 0..4 {
                let d = (got[5 * c] - want[5 * c]).abs();
                if d > position {
                    position = d;
                    worst_at = k + 1;
                }
                for j in [2, 3] {
                    let d = (got[5 * c + j] - want[5 * c + j]).abs();
                    pressure = pressure.max(d);
                    sum += d;
                    count += 1;
                }
            }
        }
        println!(
            "rtol {:.1e}: {steps} steps, worst position {:.1} um (at {:.2} s), worst chamber \
             pressure {:.2} bar, mean {:.3} bar",
            settings.relative_tolerance,
            position * 1e6,
            worst_at as f64 * setup.scenario.control_interval_s,
            pressure * 1e-5,
            sum / f64::from(count.max(1)) * 1e-5
        );
    }
    Ok(())
}
