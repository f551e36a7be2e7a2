//! `cargo xtask stability`: the stability and feasibility map of the unconstrained MPC + CLIK
//! loop on the first-order model (the analysis is `sim_harness::stability`).
//!
//! `stability [--scenario FILE] [--grid N] [--out DIR]` linearises the cascade of the scenario
//! (default `scenarios/square/nominal.ron`) at the four sides of its square, maps the spectral
//! radius of the loop against a first-order plant with the valve time constant, the piston
//! areas and the leakage in error over an N x N grid (and the leakage axis), searches the
//! feasible initial error at the start pose, checks the eigenvalues against simulations of the
//! same controller code, and writes into `DIR` (default `target/stability`):
//! `stability_map.csv` (one row per grid point), `decay_checks.csv`, `growth_checks.csv` (the
//! growth at unstable grid points against the spectral radius), `stability.json` (settings,
//! points, gain checks, the rho = 1 boundary per point, the checks, timing) and
//! `stability_map.png`.

use crate::workspace_root;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use sim_harness::stability::{MapSettings, StabilityMap};
use studies::stability::{self, Along, Report, boundary};

use crate::args;
use crate::output::{OutputDir, write_atomically};
use crate::plot::{Panel, Series, save_png};

/// The stability and feasibility map of the unconstrained loop.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Scenario (RON) whose controller, robot and hydraulics are analysed [default:
    /// scenarios/square/nominal.ron].
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Points per axis of the tau ratio x area ratio grid (log-spaced; at most 200).
    #[arg(long, default_value_t = 9, value_parser = args::count::<1>)]
    pub grid: usize,
    /// Smallest and largest tau_v,true / tau_v,model of the grid.
    #[arg(long, num_args = 2, value_names = ["FROM", "TO"], value_parser = args::positive, default_values_t = [0.25, 64.0])]
    pub tau_range: Vec<f64>,
    /// Smallest and largest A_true / A_model of the grid.
    #[arg(long, num_args = 2, value_names = ["FROM", "TO"], value_parser = args::positive, default_values_t = [0.125, 8.0])]
    pub area_range: Vec<f64>,
    /// Output folder [default: target/stability].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `cargo xtask stability ...`.
pub fn run(args: Args) -> Result<()> {
    let scenario = args
        .scenario
        .clone()
        .unwrap_or_else(|| workspace_root().join("scenarios/square/nominal.ron"));
    if args.grid > 200 {
        anyhow::bail!("--grid {}: at most 200 points per axis", args.grid);
    }
    let out = OutputDir::lock(
        &args
            .out
            .clone()
            .unwrap_or_else(|| workspace_root().join("target/stability")),
    )?;
    let settings = MapSettings {
        grid: args.grid,
        tau_range: (args.tau_range[0], args.tau_range[1]),
        area_range: (args.area_range[0], args.area_range[1]),
        ..MapSettings::default()
    };
    let report = stability::run(&scenario, &settings)?;
    write(&out, &report)?;
    print_summary(&report);
    println!("wrote {}", out.dir().display());
    Ok(())
}

fn write(out: &OutputDir, report: &Report) -> Result<()> {
    let result = &report.map;
    let mut csv = String::from(
        "point,tau_ratio,area_ratio,leakage_m3_per_pa_s,spectral_radius,argument_rad,stable,feasible_error_m\n",
    );
    for g in &result.grid {
        let feasible = g
            .feasibility
            .map_or_else(String::new, |f| format!("{:e}", f.error_m));
        writeln!(
            csv,
            "{},{:e},{:e},{:e},{:.12e},{:.6},{},{}",
            result.points[g.point].name,
            g.error.tau_ratio,
            g.error.area_ratio,
            g.error.leakage,
            g.spectrum.radius,
            g.spectrum.argument,
            u8::from(g.spectrum.radius < 1.0),
            feasible
        )?;
    }
    write_atomically(&out.path("stability_map.csv"), csv)?;
    let mut checks = String::from(
        "point,tau_ratio,area_ratio,leakage_m3_per_pa_s,spectral_radius,radius_at_kick,measured_factor,predicted_factor,measured_vs_predicted,constrained_intervals,window_from,window_to\n",
    );
    for c in &result.decay_checks {
        write_check_point(&mut checks, &c.point, &c.error, c.radius, c.radius_at_kick)?;
        writeln!(
            checks,
            "{:.9},{:.9},{:.3e},{},{},{}",
            c.measured_factor,
            c.predicted_factor,
            (c.measured_factor - c.predicted_factor) / c.predicted_factor,
            c.constrained_intervals,
            c.window.0,
            c.window.1
        )?;
    }
    write_atomically(&out.path("decay_checks.csv"), checks)?;
    let mut growth = String::from(
        "point,tau_ratio,area_ratio,leakage_m3_per_pa_s,spectral_radius,radius_at_kick,argument_at_kick_rad,measured_radius,measured_argument_rad,predicted_radius,predicted_argument_rad,measured_rate_vs_log_rho,measured_log_slope_factor,predicted_log_slope_factor,kick_step,window_from,window_to,linear_intervals,left_by\n",
    );
    for c in &result.growth_checks {
        write_check_point(&mut growth, &c.point, &c.error, c.radius, c.radius_at_kick)?;
        writeln!(
            growth,
            "{:.6},{:.9},{:.6},{:.9},{:.6},{:.4},{:.9},{:.9},{},{},{},{},\"{}\"",
            c.argument_at_kick,
            c.measured_eigenvalue.0,
            c.measured_eigenvalue.1,
            c.predicted_eigenvalue.0,
            c.predicted_eigenvalue.1,
            c.measured_eigenvalue.0.ln() / c.radius_at_kick.ln(),
            c.measured_factor,
            c.predicted_factor,
            c.kick_step,
            c.window.0,
            c.window.1,
            c.linear_intervals,
            c.left_by.as_deref().unwrap_or("")
        )?;
    }
    write_atomically(&out.path("growth_checks.csv"), growth)?;
    write_atomically(
        &out.path("stability.json"),
        serde_json::to_string_pretty(&serde_json::to_value(report)?)?,
    )?;
    plot(out, result)
}

/// The columns a decay and a growth check's CSV row both open with: the check's point, its
/// model error (tau ratio, area ratio, leakage), the spectral radius and the radius at the kick,
/// each followed by a comma.
fn write_check_point(
    row: &mut String,
    point: &str,
    error: &sim_harness::stability::ModelError,
    radius: f64,
    radius_at_kick: f64,
) -> std::fmt::Result {
    write!(
        row,
        "{point},{:e},{:e},{:e},{radius:.9},{radius_at_kick:.9},",
        error.tau_ratio, error.area_ratio, error.leakage
    )
}

fn plot(out: &OutputDir, result: &StabilityMap) -> Result<()> {
    let leak0 = result.settings.leakages[0];
    let mut panels = Vec::new();
    for (p, point) in result.points.iter().enumerate() {
        let (mut stable, mut unstable) = (Vec::new(), Vec::new());
        for g in result
            .grid
            .iter()
            .filter(|g| g.point == p && g.error.leakage == leak0)
        {
            let xy = (g.error.tau_ratio.log2(), g.error.area_ratio.log2());
            if g.spectrum.radius < 1.0 {
                stable.push(xy);
            } else {
                unstable.push(xy);
            }
        }
        let mut edge: Vec<(f64, f64)> = boundary(result, p, Along::Area)
            .into_iter()
            .chain(boundary(result, p, Along::Tau))
            .map(|(t, a)| (t.log2(), a.log2()))
            .collect();
        edge.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut panel = Panel::new(
            format!("{}: stable (rho < 1) and unstable", point.name),
            "log2(tau_v,true / tau_v,model)",
            "log2(A_true / A_model)",
        )
        .with(Series::points("rho < 1", stable).with_color(2))
        .with(Series::points("rho >= 1", unstable).with_color(3));
        if !edge.is_empty() {
            panel = panel.with(Series::points("rho = 1 (interpolated)", edge).with_color(0));
        }
        panels.push(panel);
    }
    // rho against the tau ratio at area ratio 1 (nearest grid row), every point.
    let mid_area = result.area_ratios[result.area_ratios.len() / 2];
    let mut rho_panel = Panel::new(
        format!("spectral radius at A_true / A_model = {mid_area:.3}"),
        "log2(tau_v,true / tau_v,model)",
        "rho",
    );
    for (p, point) in result.points.iter().enumerate() {
        let line: Vec<(f64, f64)> = result
            .grid
            .iter()
            .filter(|g| g.point == p && g.error.leakage == leak0 && g.error.area_ratio == mid_area)
            .map(|g| (g.error.tau_ratio.log2(), g.spectrum.radius))
            .collect();
        rho_panel = rho_panel.with(Series::line(point.name.clone(), line));
    }
    let (t0, t1) = result.settings.tau_range;
    rho_panel = rho_panel.with(Series::dashed(
        "rho = 1",
        vec![(t0.log2(), 1.0), (t1.log2(), 1.0)],
    ));
    panels.push(rho_panel);
    // The checks: measured factor against the linear loop's prediction over the same window.
    let pairs = |constrained: bool| -> Vec<(f64, f64)> {
        result
            .decay_checks
            .iter()
            .filter(|c| (c.constrained_intervals > 0) == constrained)
            .map(|c| (c.predicted_factor, c.measured_factor))
            .collect()
    };
    let all: Vec<(f64, f64)> = pairs(false).into_iter().chain(pairs(true)).collect();
    let lo = all
        .iter()
        .map(|p| p.0.min(p.1))
        .fold(f64::INFINITY, f64::min);
    let hi = all.iter().map(|p| p.0.max(p.1)).fold(0.0, f64::max);
    panels.push(
        Panel::new(
            "simulation checks: factor per interval after a kick",
            "linear loop's prediction (same window)",
            "measured with the controller's code",
        )
        .with(Series::points("unconstrained runs", pairs(false)).with_color(2))
        .with(Series::points("a constraint active", pairs(true)).with_color(3))
        .with(Series::dashed("equal", vec![(lo, lo), (hi, hi)])),
    );
    // The growth checks: the difference after the kick, measured and predicted, against rho^k.
    let mut growth = Panel::new(
        "growth at unstable points: |length difference| after the kick",
        "intervals after the kick",
        "log10 |difference| [m]",
    );
    for (n, c) in result.growth_checks.iter().enumerate() {
        let label = format!("tau ratio {:.0}", c.error.tau_ratio);
        let log = |v: &[f64]| -> Vec<(f64, f64)> {
            v.iter()
                .enumerate()
                .map(|(j, d)| (j as f64, d.log10()))
                .filter(|p| p.1.is_finite())
                .collect()
        };
        growth = growth
            .with(Series::line(format!("{label}: measured"), log(&c.series)).with_color(2 * n))
            .with(
                Series::dashed(format!("{label}: linear loop"), log(&c.predicted))
                    .with_color(2 * n + 1),
            );
        // rho^k through the highest point of the window (an envelope of the oscillation).
        let (k0, k1) = (c.window.0, c.window.1.min(c.series.len().saturating_sub(1)));
        let rho = c.radius_at_kick.log10();
        let top = (k0..=k1)
            .map(|k| c.series[k].log10() - (k - k0) as f64 * rho)
            .filter(|v| v.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        if top.is_finite() && k1 > k0 {
            growth = growth.with(
                Series::dashed(
                    format!("{label}: rho^k (rho {:.5})", c.radius_at_kick),
                    vec![(k0 as f64, top), (k1 as f64, top + (k1 - k0) as f64 * rho)],
                )
                .with_color(6 + n),
            );
        }
    }
    panels.push(growth);
    // Feasibility at the start pose against tau ratio, per area ratio row (mm).
    let mut feasible = Panel::new(
        format!(
            "{}: largest unconstrained initial error",
            result.points[0].name
        ),
        "log2(tau_v,true / tau_v,model)",
        "initial task error [mm]",
    );
    for &area in &result.area_ratios {
        let line: Vec<(f64, f64)> = result
            .grid
            .iter()
            .filter(|g| g.point == 0 && g.error.leakage == leak0 && g.error.area_ratio == area)
            .filter_map(|g| {
                g.feasibility
                    .map(|f| (g.error.tau_ratio.log2(), f.error_m * 1e3))
            })
            .collect();
        feasible = feasible.with(Series::line(format!("A ratio {area:.2}"), line));
    }
    panels.push(feasible);
    save_png(&out.path("stability_map.png"), &panels, 3, (640, 480))
}

fn print_summary(report: &Report) {
    let (result, wall) = (&report.map, report.wall_time_s);
    for (p, point) in result.points.iter().enumerate() {
        let check = &result.gain_checks[p];
        let edge = boundary(result, p, Along::Tau);
        println!(
            "{}: MPC gain vs solver {:.1e} (relative, {} points); rho = 1 at tau ratio {}",
            point.name,
            check.max_relative_error,
            check.points,
            edge.iter()
                .map(|(t, a)| format!("{t:.2} (A {a:.2})"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let leading: Vec<String> = result.nominal_eigenvalues[p]
            .iter()
            .take(8)
            .map(|(r, a)| format!("{r:.4}@{a:.3}"))
            .collect();
        println!("  nominal |lambda|@arg: {}", leading.join(" "));
    }
    for c in &result.decay_checks {
        println!(
            "check tau {:.3} A {:.3} c_l {:.0e}: rho {:.5} (at the kick {:.5}), measured {:.5}, linear prediction {:.5}, constrained intervals {}",
            c.error.tau_ratio,
            c.error.area_ratio,
            c.error.leakage,
            c.radius,
            c.radius_at_kick,
            c.measured_factor,
            c.predicted_factor,
            c.constrained_intervals
        );
        if std::env::var_os("STABILITY_SERIES").is_some() {
            for (k, (d, p)) in c.series.iter().zip(&c.predicted).enumerate() {
                println!("  {k} {d:.4e} {p:.4e}");
            }
        }
    }
    for c in &result.growth_checks {
        println!(
            "growth tau {:.3} A {:.3} at {}: rho {:.5} (at the kick {:.5}, argument {:.4}), measured {:.5} at {:.4} rad, linear prediction {:.5} at {:.4} rad, over intervals {}..{} after the kick ({})",
            c.error.tau_ratio,
            c.error.area_ratio,
            c.point,
            c.radius,
            c.radius_at_kick,
            c.argument_at_kick,
            c.measured_eigenvalue.0,
            c.measured_eigenvalue.1,
            c.predicted_eigenvalue.0,
            c.predicted_eigenvalue.1,
            c.window.0,
            c.window.1,
            c.left_by.as_deref().unwrap_or("linear to the end")
        );
    }
    println!(
        "leakage changes rho by at most {:.1e}; {:.1} s",
        result.leakage_radius_change, wall
    );
}
