//! `cargo xtask walls [--count N] [--seed S] [--out DIR]`: the virtual walls' campaign
//! (`studies::walls`): randomized full-stick approaches to a tilted wall from random poses,
//! along random directions at random speeds up to the IK's limit, with payloads of 0-500 kg and
//! the sensors' noise, alternately with the cascade (`scenarios/square/noise.ron`) and the
//! unified MPC (`unified_noise.ron`). Writes `walls.csv` (one row per approach, SI),
//! `walls.json` (the report), `walls.md` (the figures per controller) and `walls.png` (the
//! distribution of the stopping distance, the arm's smallest clearance from the wall).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Parser;

use crate::output::{self, OutputDir};
use crate::plot::{Panel, Series, save_png};

/// Arguments of `cargo xtask walls`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Approaches to run (half with each controller).
    #[arg(long, default_value_t = 10_000)]
    count: usize,
    /// Seed of the draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The cascade's scenario (machine, sensors, controller settings).
    #[arg(long, default_value = "scenarios/square/noise.ron")]
    cascade: PathBuf,
    /// The unified MPC's scenario.
    #[arg(long, default_value = "scenarios/square/unified_noise.ron")]
    unified: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "target/walls")]
    out: PathBuf,
}

/// Most approaches of one campaign.
const MAX_COUNT: usize = 1_000_000;
const MM: f64 = 1e3;

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    if args.count == 0 || args.count > MAX_COUNT {
        bail!("--count {} outside 1..={MAX_COUNT}", args.count);
    }
    let out = OutputDir::lock(&args.out)?;
    let files = ["walls.csv", "walls.json", "walls.md", "walls.png"];
    let targets: Vec<PathBuf> = files.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&targets.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let report = studies::walls::run(&args.cascade, &args.unified, args.count, args.seed)?;

    let mut csv = String::from(
        "index,controller,direction_rad,speed_m_s,tilt_rad,payload_kg,penetration_m,stopping_distance_m,stopped,slide_ratio,ripple_m,completed,first_stop_s,first_stop\n",
    );
    for a in &report.approaches {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"",
            a.index,
            a.controller,
            a.direction_rad,
            a.speed_m_s,
            a.tilt_rad,
            a.payload_kg,
            a.penetration_m,
            a.stopping_distance_m,
            a.stopped,
            a.slide_ratio,
            a.ripple_m,
            a.completed,
            a.first_stop.as_ref().map_or(f64::NAN, |s| s.0),
            a.first_stop
                .as_ref()
                .map_or(String::new(), |s| s.1.replace('"', "'")),
        );
    }
    let mut md = String::from(
        "# Virtual walls: randomized full-stick approaches\n\nWritten by `cargo xtask walls`. Penetration: deepest any point of the arm (links, tool point; true lengths) went past the wall. Stopping distance: the arm's smallest clearance from the wall (the IK keeps 20 mm). Ripple: peak-to-peak clearance over the last second of the approaches that ended at the wall. Slide: the tool's speed along the wall over the command's part along it.\n\n| controller | approaches | max penetration [mm] | > 10 mm | stopped by the supervisor | stopping distance min / 1 % / median / 99 % [mm] | ripple median / max [mm] | slide 10 % / median |\n|---|---|---|---|---|---|---|---|\n",
    );
    for f in &report.figures {
        let s = f.stopping_distance_m;
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {} | {} | {:.1} / {:.1} / {:.1} / {:.1} | {:.1} / {:.1} | {:.2} / {:.2} |",
            f.controller,
            f.approaches,
            f.max_penetration_m * MM,
            f.over_10_mm,
            f.stopped,
            s[0] * MM,
            s[1] * MM,
            s[2] * MM,
            s[3] * MM,
            f.ripple_m[0] * MM,
            f.ripple_m[1] * MM,
            f.slide_ratio[0],
            f.slide_ratio[1],
        );
    }
    // The stopping distance's distribution: counts per 2 mm bin from -60 to +100 mm.
    let (low, width, bins) = (-60.0, 2.0, 80);
    let mut panel = Panel::new(
        "stopping distance (the arm's smallest clearance from the wall)",
        "stopping distance [mm]",
        "approaches per 2 mm",
    );
    for (k, name) in ["cascade", "unified"].iter().enumerate() {
        let mut counts = vec![0usize; bins];
        for a in report.approaches.iter().filter(|a| a.controller == *name) {
            let x = a.stopping_distance_m * MM;
            let i = ((x - low) / width).floor();
            if i >= 0.0 && (i as usize) < bins {
                counts[i as usize] += 1;
            }
        }
        let points = counts
            .iter()
            .enumerate()
            .map(|(i, c)| (low + (i as f64 + 0.5) * width, *c as f64))
            .collect();
        panel = panel.with(Series::line(*name, points).with_color(k));
    }
    output::write_atomically(&targets[0], &csv)?;
    output::write_atomically(&targets[1], serde_json::to_string_pretty(&report)?)?;
    output::write_atomically(&targets[2], &md)?;
    output::with_partial(&targets[3], |partial| {
        save_png(partial, &[panel], 1, (1000, 420))
    })?;
    print!("{md}");
    println!("\nwritten: {}", out.dir().display());
    Ok(())
}
