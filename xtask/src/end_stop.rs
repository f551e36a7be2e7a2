//! `cargo xtask end-stop`: the end-stop guard's figure of `docs/faults.md` ("End stops"). The
//! operator drives out of reach at 0.5 m/s from the equilibrium start (the fault cases' base,
//! `scenarios/faults/baseline.ron`, 0.2 mm noise, seed 7: the first case of sim-harness's
//! `driving_out_of_reach_keeps_every_cylinder_out_of_its_end_stops`), once with the guard's
//! valve model alone (`supervisor.end_stop_meter_out = false`, the guard before the fix) and
//! once with the meter-out gain. Writes `end_stop_starved.csv` (cylinder 3, every interval of
//! both runs) and `end_stop_starved.png` around cylinder 3's approach to its lower end:
//! distance to the end, velocity, supply and rod-side pressure, flow reference.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::Setup;

use crate::output;
use crate::plot::{Panel, Series, save_png};

/// Arguments of `cargo xtask end-stop`.
#[derive(Debug, Parser)]
pub struct Args {
    /// The base scenario.
    #[arg(long, default_value = "scenarios/faults/baseline.ron")]
    scenario: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "target/end_stop")]
    out: PathBuf,
    /// Length-noise seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Plotted window start \[s\].
    #[arg(long, default_value_t = 5.3)]
    from: f64,
    /// Plotted window end \[s\].
    #[arg(long, default_value_t = 6.1)]
    to: f64,
}

/// Cylinder 3 (index 2), the one driven against its lower end.
const CYLINDER: usize = 2;

/// Runs both guards and writes the CSV and the figure.
pub fn run(args: Args) -> Result<()> {
    let mut setup = Setup::load(&args.scenario)
        .with_context(|| format!("loading {}", args.scenario.display()))?;
    setup.scenario.faults.clear();
    setup.scenario.sensors.seed = args.seed;
    setup.scenario.stop.max_position_error_m = 100.0;
    let v = 0.5;
    setup.scenario.operator = OperatorScript::from_segments(&[
        (3.0, [v, 0.0, 0.0]),
        (3.0, [0.0, v, 0.0]),
        (6.0, [-v, 0.0, 0.0]),
        (6.0, [0.0, -v, 0.0]),
    ]);
    let l_min = setup.robot.cylinder_min()[CYLINDER];
    let mut runs: Vec<(&str, RunResult)> = Vec::new();
    for (name, meter_out) in [("model only", false), ("meter-out gain", true)] {
        let mut s = setup.clone();
        s.scenario.supervisor.end_stop_meter_out = meter_out;
        let result = closed_loop::run(&s, &mut |_| {})?;
        let depth = result
            .records
            .iter()
            .map(|r| l_min - r.lengths[CYLINDER])
            .fold(0.0, f64::max);
        println!(
            "{name}: cylinder 3 at most {:.4} mm into its lower end stop",
            depth * 1e3
        );
        runs.push((name, result));
    }
    let out = output::OutputDir::lock(&args.out)?;
    let mut csv = String::from(
        "guard,time_s,distance_to_lower_end_m,velocity_m_s,flow_reference_m3_s,cap_pressure_pa,rod_pressure_pa,supply_pressure_pa\n",
    );
    for (name, result) in &runs {
        for r in &result.records {
            writeln!(
                csv,
                "{name},{},{},{},{},{},{},{}",
                r.time,
                r.lengths[CYLINDER] - l_min,
                r.velocities[CYLINDER],
                r.flow_references[CYLINDER],
                r.cap_pressures[CYLINDER],
                r.rod_pressures[CYLINDER],
                r.supply_pressure
            )?;
        }
    }
    output::write_atomically(&out.path("end_stop_starved.csv"), csv)?;
    let window = |result: &RunResult, f: &dyn Fn(&closed_loop::Record) -> f64| {
        result
            .records
            .iter()
            .filter(|r| r.time >= args.from && r.time <= args.to)
            .map(|r| (r.time, f(r)))
            .collect::<Vec<_>>()
    };
    let t = "t [s]";
    let mut distance = Panel::new("Cylinder 3: distance to its lower end", t, "mm");
    let mut speed = Panel::new("Cylinder 3: velocity", t, "mm/s");
    let mut pressure = Panel::new(
        "Supply and cylinder 3's rod side (its meter-in side retracting)",
        t,
        "bar",
    );
    let mut reference = Panel::new("Cylinder 3: flow reference sent", t, "L/min");
    for (k, (name, result)) in runs.iter().enumerate() {
        distance = distance.with(
            Series::line(
                *name,
                window(result, &|r| (r.lengths[CYLINDER] - l_min) * 1e3),
            )
            .with_color(k),
        );
        speed = speed.with(
            Series::line(*name, window(result, &|r| r.velocities[CYLINDER] * 1e3)).with_color(k),
        );
        reference = reference.with(
            Series::line(
                *name,
                window(result, &|r| r.flow_references[CYLINDER] * 6e4),
            )
            .with_color(k),
        );
        pressure = pressure
            .with(
                Series::line(
                    format!("P_s, {name}"),
                    window(result, &|r| r.supply_pressure * 1e-5),
                )
                .with_color(2 * k),
            )
            .with(
                Series::dashed(
                    format!("P_C2, {name}"),
                    window(result, &|r| r.rod_pressures[CYLINDER] * 1e-5),
                )
                .with_color(2 * k + 1),
            );
    }
    distance = distance.with(Series::dashed(
        "end stop",
        vec![(args.from, 0.0), (args.to, 0.0)],
    ));
    save_png(
        &out.path("end_stop_starved.png"),
        &[distance, speed, pressure, reference],
        1,
        (1000, 300),
    )?;
    println!("wrote {}", out.dir().display());
    Ok(())
}
