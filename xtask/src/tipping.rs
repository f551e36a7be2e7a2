//! `cargo xtask tipping [--scenario FILE ...] [--out DIR]`: the tipping margin of the machine
//! under three null-space objectives (`studies::tipping`, thesis 6.2). Each scenario (by default
//! `scenarios/square/centre_of_mass.ron`, the square, and `far_reach_heavy_tool.ron`, a far reach
//! with a 250 kg tool) runs once per objective. Writes `tipping.csv` (the margin over time of
//! every run, SI), `tipping.md` (smallest and mean margin, tracking error and energy per metre)
//! and `tipping.png` (the margin over time, one panel per scenario).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use sim_harness::scenario::Setup;
use studies::tipping;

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

const MM: f64 = 1e3;

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let paths = if args.scenarios.is_empty() {
        tipping::DEFAULT_SCENARIOS
            .iter()
            .map(PathBuf::from)
            .collect()
    } else {
        args.scenarios.clone()
    };
    if paths.len() > tipping::MAX_SCENARIOS {
        bail!(
            "{} scenarios given, at most {} may be compared",
            paths.len(),
            tipping::MAX_SCENARIOS
        );
    }
    let out = OutputDir::lock(&args.out)?;
    let files = ["tipping.csv", "tipping.md", "tipping.png"];
    let targets: Vec<PathBuf> = files.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&targets.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let mut setups = Vec::with_capacity(paths.len());
    for path in &paths {
        setups.push(Setup::load(path).with_context(|| format!("loading {}", path.display()))?);
    }
    let bar = progress::bar((3 * setups.len()) as u64, "tipping");
    let runs = tipping::run(&setups, &mut |done, _, running| {
        bar.set_position(done as u64);
        bar.set_message(text::name(running));
    })
    .context("the tipping comparison")?;
    bar.finish_and_clear();

    let csv = tipping::csv(&runs);
    let md = tipping::markdown(&runs);
    let panels: Vec<Panel> = setups
        .iter()
        .map(|setup| {
            let case = &setup.scenario.name;
            let mut panel =
                Panel::new(format!("tipping margin, {case}"), "time [s]", "margin [mm]");
            for (k, r) in runs.iter().filter(|r| &r.case == case).enumerate() {
                panel = panel.with(
                    Series::line(
                        r.objective.label(),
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
