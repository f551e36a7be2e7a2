//! `cargo xtask workspace [--out DIR] [--robot FILE]`: the machine at a glance.
//!
//! Samples the cylinder box of the robot (default: the bundled `scenarios/robot/dxr.ron`), and
//! writes into DIR (default `target/workspace`):
//! - `workspace.png`: the reachable tool positions in XZ with the arm drawn in a few poses; the
//!   positions reachable at the home pitch with the suggested square; the cylinder strokes and the
//!   gravity-holding cylinder forces along the square.
//! - `workspace.csv`: every sample (cylinder lengths, joint angles, tool pose; SI units).
//! - `square.csv`: the square traced from the home pose (pose, cylinder lengths and gravity-holding
//!   cylinder forces per point).
//! - `workspace.json`: the summary of `studies::workspace` (reach, joint ranges, linkage margins,
//!   gravity-holding forces and their pressures over the box, home pose, square margins; SI).
//!
//! The study is `studies::workspace`; this module only wires, draws and prints (in degrees, mm,
//! kN and bar).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Result;
use sim_harness::arm_kinematics::nalgebra::Vector2;
use sim_harness::arm_kinematics::workspace::WorkspaceSample;
use sim_harness::arm_kinematics::{Robot, Skeleton};
use studies::workspace::{self, SQUARE_POINTS_PER_SIDE, Settings, Workspace};

use crate::limits::{OutputLimit, check_count};
use crate::output::{self, AtomicFile, OutputDir};
use crate::plot::{Panel, Series, save_png};

/// Plot and tabulate the reachable workspace of the arm.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "target/workspace")]
    out: PathBuf,
    /// Robot description (RON); default: the bundled default machine.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Samples per cylinder stroke (the box has n^4 configurations).
    #[arg(long, default_value_t = 11, value_parser = crate::args::count::<2>)]
    per_axis: usize,
    /// Side of the square traced from the home pose \[m\].
    #[arg(long, default_value_t = 0.8, value_parser = crate::args::positive)]
    square_side: f64,
    /// Half-width of the pitch band around the home pitch for the second panel \[deg\].
    #[arg(long, default_value_t = 5.0, value_parser = crate::args::non_negative)]
    pitch_band: f64,
    /// Cap-side piston area for the pressure equivalents in the report [m^2] (thesis Table 3.2).
    #[arg(long, default_value_t = 1.963e-3, value_parser = crate::args::positive)]
    cap_area: f64,
    /// Rod-side annulus area for the pressure equivalents in the report [m^2] (thesis Table 3.2).
    #[arg(long, default_value_t = 1.348e-3, value_parser = crate::args::positive)]
    rod_area: f64,
    /// Largest number of sampled configurations (per-axis^4), checked before anything runs.
    #[arg(long, default_value_t = 1_000_000, value_parser = crate::args::count::<16>)]
    max_samples: usize,
    #[command(flatten)]
    output: OutputLimit,
}

/// The files `workspace` writes, removed before a run.
const FILES: [&str; 4] = [
    "workspace.png",
    "workspace.csv",
    "square.csv",
    "workspace.json",
];

fn xz(point: &Vector2<f64>) -> (f64, f64) {
    (point.x, point.y)
}

/// The arm in one pose as drawable series: links solid, cylinders and the tool four-bar dashed.
fn arm_series(robot: &Robot, skeleton: &Skeleton, label: &str, color: usize) -> Vec<Series> {
    let base = robot.description().base;
    let mut links = vec![
        xz(&skeleton.ground),
        (0.0, base.height),
        xz(&skeleton.joints[0]),
    ];
    links.extend(skeleton.joints[1..].iter().map(xz));
    links.push(xz(&skeleton.tool_point));
    let mut series = vec![Series::line(label, links).with_color(color)];
    for (a, b) in &skeleton.cylinders {
        series.push(Series::dashed("", vec![xz(a), xz(b)]).with_color(color));
    }
    let [pivot, rocker, pin] = skeleton.four_bar;
    series.push(
        Series::dashed(
            "",
            vec![xz(&skeleton.joints[3]), xz(&pivot), xz(&rocker), xz(&pin)],
        )
        .with_color(color),
    );
    series
}

fn write_samples(path: &Path, samples: &[WorkspaceSample]) -> Result<()> {
    let mut out = AtomicFile::create(path)?;
    writeln!(
        out,
        "L1_m,L2_m,L3_m,L4_m,q1_rad,q2_rad,q3_rad,q4_rad,x_m,z_m,pitch_rad"
    )?;
    for s in samples {
        let l = &s.lengths;
        let q = &s.joints;
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{}",
            l[0], l[1], l[2], l[3], q[0], q[1], q[2], q[3], s.pose.x, s.pose.y, s.pose.z
        )?;
    }
    out.commit()
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let out = OutputDir::lock(&args.out)?;
    let paths: Vec<PathBuf> = FILES.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&paths.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let count = check_count(
        (args.per_axis as f64).powi(4),
        args.max_samples,
        "configurations (per-axis^4)",
        &format!("--per-axis {}", args.per_axis),
        "--max-samples",
    )?;
    args.output.check_csv(
        &[
            ("workspace.csv", count as u128, 11),
            ("square.csv", 4 * SQUARE_POINTS_PER_SIDE as u128 + 1, 8),
        ],
        &format!("{count} configurations"),
    )?;
    let robot = match &args.robot {
        Some(path) => Robot::load(path)?,
        None => Robot::default_machine(),
    };
    let settings = Settings {
        per_axis: args.per_axis,
        square_side_m: args.square_side,
        cap_area_m2: args.cap_area,
        rod_area_m2: args.rod_area,
    };
    let study = workspace::run(&robot, &settings)?;
    let png = out.path("workspace.png");
    let mut panels = reach_panels(&robot, &study, args.pitch_band)?;
    panels.extend(square_panels(&robot, &study));
    save_png(&png, &panels, 2, (1000, 800))?;
    let csv = out.path("workspace.csv");
    write_samples(&csv, &study.samples)?;
    let square_csv = out.path("square.csv");
    write_square(&square_csv, &study)?;
    let json_path = out.path("workspace.json");
    output::write_atomically(
        &json_path,
        serde_json::to_string_pretty(&serde_json::to_value(study.report(&robot))?)?,
    )?;
    print_summary(&study, &args);
    for path in [&png, &csv, &square_csv, &json_path] {
        println!("  wrote {}", path.display());
    }
    Ok(())
}

/// The reachable tool positions with the arm in its drawn poses, and those reachable within
/// `pitch_band` degrees of the home pitch with the square.
fn reach_panels(robot: &Robot, study: &Workspace, pitch_band: f64) -> Result<Vec<Panel>> {
    let samples = &study.samples;
    let mut all = Panel::new(
        format!("{}: reachable tool positions (all pitches)", robot.name()),
        "x [m]",
        "z [m]",
    )
    .with(Series::points("", samples.iter().map(|s| (s.pose.x, s.pose.y)).collect()).with_color(7));
    all.equal_aspect = true;
    for (i, pose) in study.poses.iter().enumerate() {
        all.series
            .extend(arm_series(robot, &pose.skeleton, pose.label, i));
    }
    all.series
        .push(Series::line("ground", vec![(-0.5, 0.0), (5.5, 0.0)]).with_color(5));

    let pitch = study.home_pose[2];
    let band = pitch_band.to_radians();
    let square_xz: Vec<(f64, f64)> = study.square.poses.iter().map(|p| (p.x, p.y)).collect();
    let mut slice = Panel::new(
        format!(
            "reachable at pitch {:.0} ± {:.0} deg, {} m square",
            pitch.to_degrees(),
            pitch_band,
            study.settings.square_side_m
        ),
        "x [m]",
        "z [m]",
    )
    .with(
        Series::points(
            "",
            samples
                .iter()
                .filter(|s| (s.pose.z - pitch).abs() <= band)
                .map(|s| (s.pose.x, s.pose.y))
                .collect(),
        )
        .with_color(7),
    )
    .with(Series::line("square", square_xz).with_color(1));
    slice.equal_aspect = true;
    slice.series.extend(arm_series(
        robot,
        &robot.skeleton(&study.home_joints)?,
        "home",
        0,
    ));
    Ok(vec![all, slice])
}

/// The cylinder strokes and the gravity-holding cylinder forces along the square.
fn square_panels(robot: &Robot, study: &Workspace) -> [Panel; 2] {
    let distance = &study.square_distance_m;
    let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
    let mut strokes = Panel::new(
        "cylinder strokes along the square (W = diag(100, 100, 1, 1))",
        "distance along the square [m]",
        "L - L_min [mm]",
    );
    let end = distance.last().copied().unwrap_or(1.0);
    for i in 0..4 {
        let points = distance
            .iter()
            .zip(&study.square.lengths)
            .map(|(s, l)| (*s, 1e3 * (l[i] - low[i])))
            .collect();
        strokes
            .series
            .push(Series::line(format!("cylinder {}", i + 1), points).with_color(i));
        strokes.series.push(
            Series::dashed(
                "",
                vec![
                    (0.0, 1e3 * (high[i] - low[i])),
                    (end, 1e3 * (high[i] - low[i])),
                ],
            )
            .with_color(i),
        );
    }
    strokes
        .series
        .push(Series::dashed("stroke ends", vec![(0.0, 0.0), (end, 0.0)]).with_color(5));

    let mut loads = Panel::new(
        "gravity-holding cylinder forces along the square (> 0 pushes)",
        "distance along the square [m]",
        "F = xi^T g(q) [kN]",
    );
    for i in 0..4 {
        let points = distance
            .iter()
            .zip(&study.square_forces_n)
            .map(|(s, f)| (*s, f[i] / 1e3))
            .collect();
        loads
            .series
            .push(Series::line(format!("cylinder {}", i + 1), points).with_color(i));
    }
    [strokes, loads]
}

fn write_square(path: &Path, study: &Workspace) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    writeln!(file, "distance_m,x_m,z_m,pitch_rad,L1_m,L2_m,L3_m,L4_m")?;
    let square = &study.square;
    for ((s, p), l) in study
        .square_distance_m
        .iter()
        .zip(&square.poses)
        .zip(&square.lengths)
    {
        writeln!(
            file,
            "{s},{},{},{},{},{},{},{}",
            p.x, p.y, p.z, l[0], l[1], l[2], l[3]
        )?;
    }
    file.commit()
}

/// The printed summary: reach, per cylinder its joint range, linkage margin, gravity-holding
/// forces (kN, and bar over the piston areas) and square margin (mm), the home pose.
fn print_summary(study: &Workspace, args: &Args) {
    let [z_min, z_max] = study.tool_height_range_m();
    println!(
        "{}: reach {:.2} m forward, tool height {:.2} .. {:.2} m",
        study.machine,
        study.reach_forward_m(),
        z_min,
        z_max
    );
    let margins = &study.margins;
    for i in 0..4 {
        let (push, _) = study.envelope.max_compression[i];
        let (pull, _) = study.envelope.max_tension[i];
        println!(
            "  cylinder {}: joint {:6.1} .. {:6.1} deg, smallest linkage angle {:5.1} deg, gravity push {:5.1} kN ({:4.0} bar cap side), pull {:5.1} kN ({:4.0} bar rod side), square margin {:4.0} mm",
            i + 1,
            margins.joint_range[i].0.to_degrees(),
            margins.joint_range[i].1.to_degrees(),
            margins.min_angle[i].to_degrees(),
            push / 1e3,
            push / args.cap_area / 1e5,
            pull / 1e3,
            pull / args.rod_area / 1e5,
            study.square.min_margin[i] * 1e3,
        );
    }
    let [x, z, pitch] = study.home_pose;
    println!(
        "  home: x {x:.3} m, z {z:.3} m, pitch {:.1} deg; square {} m from there",
        pitch.to_degrees(),
        args.square_side
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_the_plot_the_tables_and_the_summary() -> Result<()> {
        let out = std::env::temp_dir().join(format!("xtask-workspace-test-{}", std::process::id()));
        let args = Args {
            out: out.clone(),
            robot: None,
            per_axis: 3,
            square_side: 0.5,
            pitch_band: 10.0,
            cap_area: 1.963e-3,
            rod_area: 1.348e-3,
            max_samples: 1_000_000,
            output: OutputLimit::new(2000),
        };
        run(args)?;
        let png = std::fs::read(out.join("workspace.png"))?;
        assert_eq!(&png[1..4], b"PNG");
        let csv = std::fs::read_to_string(out.join("workspace.csv"))?;
        assert_eq!(csv.lines().count(), 1 + 81);
        let square = std::fs::read_to_string(out.join("square.csv"))?;
        assert_eq!(square.lines().count(), 1 + 201);
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("workspace.json"))?)?;
        assert_eq!(summary["samples"], 81);
        assert!(
            summary["square"]["min_stroke_margin_m"][0]
                .as_f64()
                .is_some_and(|m| m > 0.0)
        );
        std::fs::remove_dir_all(&out)?;
        Ok(())
    }
}
