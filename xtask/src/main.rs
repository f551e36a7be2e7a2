//! `cargo xtask`: the project's command line.
//!
//! A thin layer over `sim-harness` and `sensitivity`: it parses arguments, shows progress bars,
//! draws plots (PNG, through [`plot`]) and writes reports. It holds no physics and no control logic.
//! Each command lives in its own module with an `Args` struct and a `run` function.
//!
//! The alias in `.cargo/config.toml` builds it in release mode: simulations in a debug build are many
//! times slower.

mod faults;
mod morris;
mod oat;
mod output;
mod plot;
mod progress;
mod square;
mod step;
mod workspace;

use clap::{Parser, Subcommand};

/// Hydraulic manipulator: cartesian control by CLIK-QP and MPC, after the thesis in `docs/`.
#[derive(Debug, Parser)]
#[command(name = "cargo xtask", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The commands. One module per command.
#[derive(Debug, Subcommand)]
enum Command {
    /// Morris screening: bare `morris` runs the hydraulic study (Table 3.1, rise time and RMSE);
    /// `morris sample` draws a design, `morris run --shard I/N` evaluates a slice of it with the
    /// hydraulic model, `morris analyze` analyses outputs (SALib's file layout).
    Morris(morris::Args),
    /// The one-at-a-time study of Table 3.1, both valve variants: piston trajectories per
    /// parameter (PNG, CSV) and the plausibility table (CSV, markdown).
    Oat(oat::Args),
    /// The reachable workspace of the arm: XZ plot with the arm in a few poses, the suggested
    /// square, sample CSV and a summary (linkage margins, gravity-holding forces).
    Workspace(workspace::Args),
    /// The thesis's open-loop step test (eqs 3.18-3.19): spool-controlled, flow-controlled and
    /// first-order models; CSV, PNG plots and summary.json.
    Step(step::Args),
    /// The closed-loop square trajectory (thesis section 4.2): one scenario or all of them.
    Square(square::Args),
    /// Fault injection in the closed loop (scenarios/faults/): detection, safe stop and recovery
    /// per fault, with and without the supervisor; markdown and JSON report, plots.
    Faults(faults::Args),
}

/// Runs the command; an error is printed on one line (the context chain joined by `: `) and the
/// exit code is 1.
fn main() -> std::process::ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => return usage_error(&error),
    };
    let result = match cli.command {
        Command::Morris(args) => morris::run(args),
        Command::Oat(args) => oat::run(args),
        Command::Workspace(args) => workspace::run(args),
        Command::Step(args) => step::run(args),
        Command::Square(args) => square::run(args),
        Command::Faults(args) => faults::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {}", one_line(&error));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Help and version go to stdout as clap writes them; a usage error is printed on one line
/// (clap's message and tip, without the usage block) with exit code 2.
fn usage_error(error: &clap::Error) -> std::process::ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        error.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = error.print();
        return if error.use_stderr() {
            std::process::ExitCode::from(2)
        } else {
            std::process::ExitCode::SUCCESS
        };
    }
    let text = error.to_string();
    let message: Vec<&str> = text
        .lines()
        .take_while(|l| !l.starts_with("Usage:"))
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let message = message.join("; ");
    eprintln!(
        "error: {}",
        message.strip_prefix("error: ").unwrap_or(&message)
    );
    std::process::ExitCode::from(2)
}

/// The error and its causes on one line, outermost first.
fn one_line(error: &anyhow::Error) -> String {
    format!("{error:#}")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}
