//! `cargo xtask end-stop`: the end-stop guard's figure of `docs/faults.md` ("End stops",
//! `studies::end_stop`): out of reach at 0.5 m/s from the equilibrium start
//! (`scenarios/end_stop/out_of_reach.ron`), with the guard's valve model alone and with its
//! meter-out gain. Writes `end_stop_starved.csv` (cylinder 3, every interval of both runs) and
//! `end_stop_starved.png` around cylinder 3's approach to its lower end: distance to the end,
//! velocity, supply and rod-side pressure, flow reference.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use sim_harness::scenario::Setup;
use studies::end_stop::{self, GuardRun, Sample};

use crate::output;
use crate::plot::{Panel, Series, save_png};

/// Arguments of `cargo xtask end-stop`.
#[derive(Debug, Parser)]
pub struct Args {
    /// The scenario.
    #[arg(long, default_value = studies::end_stop::DEFAULT_SCENARIO)]
    scenario: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "target/end_stop")]
    out: PathBuf,
    /// Length-noise seed [default: the scenario's].
    #[arg(long)]
    seed: Option<u64>,
    /// Plotted window start \[s\].
    #[arg(long, default_value_t = 5.3)]
    from: f64,
    /// Plotted window end \[s\].
    #[arg(long, default_value_t = 6.1)]
    to: f64,
}

/// Runs both guards and writes the CSV and the figure.
pub fn run(args: Args) -> Result<()> {
    let mut setup = Setup::load(&args.scenario)
        .with_context(|| format!("loading {}", args.scenario.display()))?;
    if let Some(seed) = args.seed {
        setup.scenario.sensors.seed = seed;
    }
    let runs = end_stop::run(&setup).context("the end-stop runs")?;
    for run in &runs {
        println!(
            "{}: cylinder 3 at most {:.4} mm into its lower end stop",
            run.guard,
            run.depth_m * 1e3
        );
    }
    let out = output::OutputDir::lock(&args.out)?;
    let mut csv = String::from(
        "guard,time_s,distance_to_lower_end_m,velocity_m_s,flow_reference_m3_s,cap_pressure_pa,rod_pressure_pa,supply_pressure_pa\n",
    );
    for run in &runs {
        for r in &run.samples {
            writeln!(
                csv,
                "{},{},{},{},{},{},{},{}",
                run.guard,
                r.time_s,
                r.distance_to_lower_end_m,
                r.velocity_m_s,
                r.flow_reference_m3_s,
                r.cap_pressure_pa,
                r.rod_pressure_pa,
                r.supply_pressure_pa
            )?;
        }
    }
    output::write_atomically(&out.path("end_stop_starved.csv"), csv)?;
    let window = |run: &GuardRun, f: &dyn Fn(&Sample) -> f64| {
        run.samples
            .iter()
            .filter(|r| r.time_s >= args.from && r.time_s <= args.to)
            .map(|r| (r.time_s, f(r)))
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
    for (k, result) in runs.iter().enumerate() {
        let name = &result.guard;
        distance = distance.with(
            Series::line(*name, window(result, &|r| r.distance_to_lower_end_m * 1e3)).with_color(k),
        );
        speed = speed
            .with(Series::line(*name, window(result, &|r| r.velocity_m_s * 1e3)).with_color(k));
        reference = reference.with(
            Series::line(*name, window(result, &|r| r.flow_reference_m3_s * 6e4)).with_color(k),
        );
        pressure = pressure
            .with(
                Series::line(
                    format!("P_s, {name}"),
                    window(result, &|r| r.supply_pressure_pa * 1e-5),
                )
                .with_color(2 * k),
            )
            .with(
                Series::dashed(
                    format!("P_C2, {name}"),
                    window(result, &|r| r.rod_pressure_pa * 1e-5),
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
