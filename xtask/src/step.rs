//! `cargo xtask step`: the thesis's open-loop extension test (eqs 3.18-3.19) on the nominal
//! single actuator, with the spool-controlled valve, the flow-controlled valve and the
//! first-order model. Writes `step.csv` (SI units), `step_position.png` (the thesis's Figure
//! 4.9, with the valve flows), `step_pressures.png` and `summary.json` into the output folder.

use crate::workspace_root;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args as ClapArgs;
use sim_harness::step::{StepComparison, StepTestParameters, run_comparison};

use crate::limits::OutputLimit;
use crate::output::{self, AtomicFile, OutputDir};
use crate::plot::{Panel, Series, save_png};

/// Arguments of `cargo xtask step`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Output folder [default: target/step in the workspace].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Step-test parameter file (RON) [default: scenarios/hydraulics/step_test.ron].
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Override a Table 3.1 parameter, SI units (repeatable), for example `--set tau_ls=0.05`.
    /// Names: tau_v, tau_ls, c_v, f_c, c_s, c_l, dp_ls, m_p, beta, f_ext.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub overrides: Vec<String>,
    /// Largest number of samples per run (duration / sample_interval + 1), checked before
    /// anything runs [default: the parameter file's `max_samples`, 1000000 if it has none].
    #[arg(long, value_parser = crate::args::count::<2>)]
    pub max_samples: Option<usize>,
    #[command(flatten)]
    pub output: OutputLimit,
}

/// The files `step` writes, removed before a run.
const FILES: [&str; 4] = [
    "step.csv",
    "step_position.png",
    "step_pressures.png",
    "summary.json",
];

/// The columns of `step.csv`.
const CSV_COLUMNS: usize = 13;

/// Loads a step-test file (a regular file of bounded size) with `max_samples` in place of the
/// file's limit on the samples of a run, if given. When the limit is what refuses the file, the
/// error says which flag raises it.
pub fn load_params(path: &Path, max_samples: Option<usize>) -> Result<StepTestParameters> {
    match StepTestParameters::from_ron_file_with_limit(path, max_samples) {
        Ok(params) => Ok(params),
        Err(error)
            if StepTestParameters::from_ron_file_with_limit(path, Some(usize::MAX)).is_ok() =>
        {
            Err(anyhow::Error::new(error)
                .context("the step test (its sample limit is raised with --max-samples)"))
        }
        Err(error) => Err(error.into()),
    }
}

/// Runs the step test and writes its files.
pub fn run(args: Args) -> Result<()> {
    let params_path = args
        .params
        .unwrap_or_else(|| workspace_root().join("scenarios/hydraulics/step_test.ron"));
    let out = OutputDir::lock(
        &args
            .out
            .unwrap_or_else(|| workspace_root().join("target/step")),
    )?;
    let paths: Vec<PathBuf> = FILES.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&paths.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let mut params = load_params(&params_path, args.max_samples)?;
    for assignment in &args.overrides {
        let (name, value) = assignment
            .split_once('=')
            .with_context(|| format!("--set {assignment}: expected NAME=VALUE"))?;
        let value: f64 = value
            .trim()
            .parse()
            .with_context(|| format!("--set {assignment}: `{value}` is not a number"))?;
        params.set(name.trim(), value)?;
    }
    params.validate()?;
    args.output.check_csv(
        &[("step.csv", params.sample_count() as u128, CSV_COLUMNS)],
        &format!("{} samples", params.sample_count()),
    )?;
    let comparison = run_comparison(&params).context("running the step test")?;

    write_csv(&out.path("step.csv"), &comparison)?;
    plot_position(&out.path("step_position.png"), &comparison)?;
    plot_pressures(&out.path("step_pressures.png"), &comparison)?;
    let summary = serde_json::to_string_pretty(&comparison.summary)?;
    output::write_atomically(&out.path("summary.json"), summary + "\n")?;
    let out = out.dir();

    let s = &comparison.summary;
    let mm = |m: f64| m * 1e3;
    let rise = |r: Option<f64>| r.map_or_else(|| "-".to_owned(), |r| format!("{r:.3} s"));
    println!(
        "step test ({}), results in {}",
        params_path.display(),
        out.display()
    );
    println!(
        "  {:<20} {:>10} {:>12} {:>12} {:>22}",
        "model", "rise time", "travel [mm]", "final [mm]", "pressures [bar]"
    );
    for (name, m) in [
        ("position controlled", &s.position_controlled),
        ("flow controlled", &s.flow_controlled),
    ] {
        println!(
            "  {:<20} {:>10} {:>12.2} {:>12.2} {:>9.1} .. {:>6.1} {}",
            name,
            rise(m.rise_time_s),
            mm(m.travel_m),
            mm(m.final_position_m),
            m.min_pressure_pa / 1e5,
            m.max_pressure_pa / 1e5,
            if m.plausible {
                "plausible"
            } else {
                "IMPLAUSIBLE"
            }
        );
    }
    let f = &s.first_order;
    println!(
        "  {:<20} {:>10} {:>12.2} {:>12.2}",
        "first order",
        rise(f.rise_time_s),
        mm(f.travel_m),
        mm(f.final_position_m)
    );
    println!(
        "  RMSE first order vs flow controlled: {:.2} mm; wall time {:.1} ms",
        mm(s.rmse_first_order_vs_flow_controlled_m),
        s.wall_time_s * 1e3
    );
    Ok(())
}

fn write_csv(path: &Path, c: &StepComparison) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    writeln!(
        file,
        "time_s,\
         position_controlled_position_m,position_controlled_valve_flow_m3_s,position_controlled_cap_pressure_pa,\
         position_controlled_rod_pressure_pa,position_controlled_supply_pressure_pa,\
         flow_controlled_position_m,flow_controlled_valve_flow_m3_s,flow_controlled_cap_pressure_pa,\
         flow_controlled_rod_pressure_pa,flow_controlled_supply_pressure_pa,\
         first_order_position_m,first_order_valve_flow_m3_s"
    )?;
    let (p, f, o) = (&c.position_controlled, &c.flow_controlled, &c.first_order);
    for k in 0..p.time.len().min(f.time.len()).min(o.time.len()) {
        writeln!(
            file,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.time[k],
            p.position[k],
            p.valve_flow[k],
            p.cap_pressure[k],
            p.rod_pressure[k],
            p.supply_pressure[k],
            f.position[k],
            f.valve_flow[k],
            f.cap_pressure[k],
            f.rod_pressure[k],
            f.supply_pressure[k],
            o.position[k],
            o.valve_flow[k]
        )?;
    }
    file.commit()
}

/// Converts a series for plotting: `scale` times the SI values.
fn scaled(time: &[f64], values: &[f64], scale: f64) -> Vec<(f64, f64)> {
    time.iter()
        .zip(values)
        .map(|(t, v)| (*t, v * scale))
        .collect()
}

fn plot_position(path: &Path, c: &StepComparison) -> Result<()> {
    let (p, f, o) = (&c.position_controlled, &c.flow_controlled, &c.first_order);
    let position = Panel::new(
        "Piston position, step test (thesis Fig. 4.9)",
        "time [s]",
        "piston position x_c [mm]",
    )
    .with(
        Series::line(
            "nonlinear, flow controlled",
            scaled(&f.time, &f.position, 1e3),
        )
        .with_color(0),
    )
    .with(Series::dashed("first-order model", scaled(&o.time, &o.position, 1e3)).with_color(1))
    .with(
        Series::line(
            "nonlinear, spool-position controlled",
            scaled(&p.time, &p.position, 1e3),
        )
        .with_color(2),
    );
    let litres_per_minute = 6.0e4;
    let flow = Panel::new("Valve flow", "time [s]", "valve flow Q_v [L/min]")
        .with(
            Series::line(
                "nonlinear, flow controlled",
                scaled(&f.time, &f.valve_flow, litres_per_minute),
            )
            .with_color(0),
        )
        .with(
            Series::dashed(
                "first-order model",
                scaled(&o.time, &o.valve_flow, litres_per_minute),
            )
            .with_color(1),
        )
        .with(
            Series::line(
                "nonlinear, spool-position controlled",
                scaled(&p.time, &p.valve_flow, litres_per_minute),
            )
            .with_color(2),
        );
    save_png(path, &[position, flow], 1, (1000, 420))
}

fn plot_pressures(path: &Path, c: &StepComparison) -> Result<()> {
    let panel = |title: &str, run: &sim_harness::step::StepTrajectory| {
        Panel::new(title, "time [s]", "pressure [bar]")
            .with(
                Series::line("supply P_s", scaled(&run.time, &run.supply_pressure, 1e-5))
                    .with_color(3),
            )
            .with(
                Series::line("cap side P_C1", scaled(&run.time, &run.cap_pressure, 1e-5))
                    .with_color(0),
            )
            .with(
                Series::line("rod side P_C2", scaled(&run.time, &run.rod_pressure, 1e-5))
                    .with_color(1),
            )
    };
    save_png(
        path,
        &[
            panel("Pressures, flow-controlled valve", &c.flow_controlled),
            panel(
                "Pressures, spool-position-controlled valve",
                &c.position_controlled,
            ),
        ],
        1,
        (1000, 400),
    )
}
