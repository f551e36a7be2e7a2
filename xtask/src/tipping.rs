//! `cargo xtask tipping [--scenario FILE ...] [--out DIR]`: the tipping margin of the machine
//! under three null-space objectives (thesis 6.2): the centre of mass towards the middle of the
//! support polygon (`ik_qp::NullSpaceObjective::CentreOfMass`, as the scenario files say), the
//! thesis's W pulling the cylinders to their start lengths (eq 3.31, W = diag(100, 100, 1, 1),
//! k = 1), and none (the minimum-norm solution).
//!
//! Each scenario (by default `scenarios/square/centre_of_mass.ron`, the square, and
//! `far_reach_heavy_tool.ron`, a far reach with a 250 kg tool) runs once per objective. The
//! margin is the distance of the ground projection of the whole machine's centre of mass
//! (chassis, arm, tool; `arm_kinematics::Robot::balance` at the true lengths) from the nearest
//! edge of the support polygon. Writes `tipping.csv` (the margin over time of every run, SI),
//! `tipping.md` (smallest and mean margin, tracking error and energy per metre) and
//! `tipping.png` (the margin over time, one panel per scenario).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use sim_harness::arm_kinematics::nalgebra::Vector4;
use sim_harness::closed_loop;
use sim_harness::ik_qp::NullSpaceObjective;
use sim_harness::scenario::Setup;

use crate::output::{self, OutputDir};
use crate::plot::{Panel, Series, save_png};
use crate::{progress, text};

/// Arguments of `cargo xtask tipping`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Scenario files with the centre-of-mass objective (repeatable). Default: the square and
    /// the far reach with a heavy tool of scenarios/square/.
    #[arg(long = "scenario")]
    scenarios: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "target/tipping")]
    out: PathBuf,
}

/// Most scenarios of one comparison.
const MAX_SCENARIOS: usize = 8;
const MM: f64 = 1e3;

/// The three objectives compared.
const OBJECTIVES: [&str; 3] = ["centre of mass", "W (thesis)", "none"];

/// The scenario with objective `which` (an index into [`OBJECTIVES`]).
fn variant(setup: &Setup, which: usize) -> Setup {
    let mut setup = setup.clone();
    let null_space = &mut setup.scenario.ik.null_space;
    match which {
        0 => {}
        1 => {
            null_space.enabled = true;
            null_space.weights = [100.0, 100.0, 1.0, 1.0];
            null_space.gain = 1.0;
            null_space.objective = NullSpaceObjective::DesiredLengths;
        }
        _ => null_space.enabled = false,
    }
    setup
}

/// The figures of one run.
struct Run {
    case: String,
    objective: &'static str,
    completed: bool,
    margins: Vec<(f64, f64)>,
    max_error_m: f64,
    energy_per_metre_j_m: Option<f64>,
}

fn run_one(setup: &Setup, which: usize) -> Result<Run> {
    let setup = variant(setup, which);
    let case = setup.scenario.name.clone();
    let bar = progress::bar(1000, &text::name(&format!("{case}, {}", OBJECTIVES[which])));
    let result = closed_loop::run(&setup, &mut |f| bar.set_position((f * 1000.0) as u64))
        .with_context(|| format!("running {case} with the {} objective", OBJECTIVES[which]))?;
    bar.finish_and_clear();
    let mut margins = Vec::with_capacity(result.records.len());
    let mut max_error = 0.0f64;
    for r in &result.records {
        let balance = setup
            .robot
            .balance(&Vector4::from(r.lengths), 0.0)
            .with_context(|| format!("{case}: the balance at t = {} s", r.time))?;
        margins.push((r.time, balance.margin));
        max_error = max_error.max((r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]));
    }
    Ok(Run {
        case,
        objective: OBJECTIVES[which],
        completed: result.summary.completed,
        margins,
        max_error_m: max_error,
        energy_per_metre_j_m: result.summary.energy.pump_energy_per_metre_j_m,
    })
}

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let paths = if args.scenarios.is_empty() {
        vec![
            PathBuf::from("scenarios/square/centre_of_mass.ron"),
            PathBuf::from("scenarios/square/far_reach_heavy_tool.ron"),
        ]
    } else {
        args.scenarios.clone()
    };
    if paths.len() > MAX_SCENARIOS {
        bail!(
            "{} scenarios given, at most {MAX_SCENARIOS} may be compared",
            paths.len()
        );
    }
    let out = OutputDir::lock(&args.out)?;
    let files = ["tipping.csv", "tipping.md", "tipping.png"];
    let targets: Vec<PathBuf> = files.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&targets.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let mut setups = Vec::with_capacity(paths.len());
    for path in &paths {
        let setup = Setup::load(path).with_context(|| format!("loading {}", path.display()))?;
        if !matches!(
            setup.scenario.ik.null_space.objective,
            NullSpaceObjective::CentreOfMass { .. }
        ) || !setup.scenario.ik.null_space.enabled
        {
            bail!(
                "{}: the scenario must use the centre-of-mass objective (ik.null_space.objective: CentreOfMass(...))",
                path.display()
            );
        }
        setups.push(setup);
    }
    let mut runs = Vec::with_capacity(3 * setups.len());
    for setup in &setups {
        for which in 0..OBJECTIVES.len() {
            runs.push(run_one(setup, which)?);
        }
    }

    let mut csv = String::from("case,objective,time_s,tipping_margin_m\n");
    for r in &runs {
        for (t, m) in &r.margins {
            let _ = writeln!(csv, "{},{},{t},{m}", r.case, r.objective);
        }
    }
    let mut md = String::from(
        "# Tipping margin under three null-space objectives\n\nWritten by `cargo xtask tipping`. Margin: distance of the ground projection of the machine's centre of mass (chassis, arm, tool) from the nearest edge of the support polygon, at every control interval. Error: |operator path - tool| in the x/z plane.\n\n| case | objective | completed | smallest margin [mm] | mean margin [mm] | margin at the end [mm] | max error [mm] | pump energy per metre [kJ/m] |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in &runs {
        let min = r.margins.iter().map(|m| m.1).fold(f64::INFINITY, f64::min);
        let mean = r.margins.iter().map(|m| m.1).sum::<f64>() / r.margins.len().max(1) as f64;
        let last = r.margins.last().map_or(f64::NAN, |m| m.1);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {} |",
            r.case,
            r.objective,
            if r.completed { "yes" } else { "no" },
            min * MM,
            mean * MM,
            last * MM,
            r.max_error_m * MM,
            r.energy_per_metre_j_m
                .map_or_else(|| "-".to_owned(), |v| format!("{:.2}", v * 1e-3)),
        );
    }
    let panels: Vec<Panel> = setups
        .iter()
        .map(|setup| {
            let case = &setup.scenario.name;
            let mut panel =
                Panel::new(format!("tipping margin, {case}"), "time [s]", "margin [mm]");
            for (k, r) in runs.iter().filter(|r| &r.case == case).enumerate() {
                panel = panel.with(
                    Series::line(
                        r.objective,
                        r.margins.iter().map(|(t, m)| (*t, m * MM)).collect(),
                    )
                    .with_color(k),
                );
            }
            panel
        })
        .collect();
    output::write_atomically(&targets[0], &csv)?;
    output::write_atomically(&targets[1], &md)?;
    output::with_partial(&targets[2], |partial| {
        save_png(partial, &panels, 1, (1000, 380))
    })?;
    print!("{md}");
    println!("\nwritten: {}", out.dir().display());
    Ok(())
}
