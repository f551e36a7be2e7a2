//! `cargo xtask`: the project's command line.
//!
//! A thin layer over `sim-harness` and `sensitivity`: it parses arguments, shows progress bars,
//! draws plots (PNG, through [`plot`]) and writes reports. It holds no physics and no control logic.
//! Each command lives in its own module with an `Args` struct and a `run` function.
//!
//! The alias in `.cargo/config.toml` builds it in release mode: simulations in a debug build are many
//! times slower.

mod args;
mod cases;
mod end_stop;
mod estimators;
mod faults;
mod fmu;
mod limits;
mod lookahead;
mod morris;
mod mpc_qps;
mod oat;
mod operator;
mod output;
mod plot;
mod progress;
mod robustness;
mod safety;
mod square;
mod stability;
mod step;
mod test_all;
mod text;
mod tipping;
mod walls;
mod workspace;

/// The workspace root as compiled in (the parent of this crate's manifest directory), where the
/// commands look for their default scenario files and write their default `target/` folders.
pub(crate) fn workspace_root() -> std::path::PathBuf {
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map_or_else(
        || std::path::PathBuf::from("."),
        std::path::Path::to_path_buf,
    )
}

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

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
    /// The safety case's fault matrix (scenarios/safety/matrix.ron, docs/safety.md): every
    /// failure mode on every component, operating point and magnitude, for both controllers,
    /// with and without supervision; JSON, CSV, markdown and the matrix as a picture.
    Safety(safety::Args),
    /// The MPC benchmark's recorded steps as QPs in OSQP's form (P upper CSC, A CSC, q, l, u,
    /// scaling, certified optimum), one JSON file per step.
    MpcQps(mpc_qps::Args),
    /// The operator station: drive the simulated arm from a browser in real time (a local web
    /// server on 127.0.0.1; prints the URL to open, with its session token).
    Operator(operator::Args),
    /// Every test of the project (the README's test command, what `.ci/run` calls): the Rust
    /// tests of the workspace and every further stage, each installing what it needs.
    Test(test_all::Args),
    /// Finite differences against the Kalman filter on the noisy square, over a sweep of the
    /// MPC's rate penalty S (thesis 6.2): table, CSV and plot.
    Estimators(estimators::Args),
    /// The tipping margin under three null-space objectives (centre of mass, the thesis's W,
    /// none) on the square and a far reach with a heavy tool (thesis 6.2): table, CSV, plot.
    Tipping(tipping::Args),
    /// The virtual walls' campaign: randomized full-stick approaches to a wall with both
    /// controllers (penetration, stopping distance, slide, chatter): table, CSV, JSON, plot.
    Walls(walls::Args),
    /// Whole-machine robustness of the closed loop: Morris screening and Monte Carlo
    /// over every actuator, the pump, the tool and the sensors; shards for batch jobs.
    Robustness(robustness::Args),
    /// The operator look-ahead's trade-off: max and RMS contour error against the
    /// added delay of a command shaping (a delay, a moving average), on the square and on paths
    /// with diagonals, quick reversals and pitch changes; CSV, JSON and a PNG plot.
    Lookahead(lookahead::Args),
    /// The end-stop guard's figure: out of reach at 0.5 m/s with the guard's valve
    /// model alone and with its meter-out gain; cylinder 3's approach to its lower end (CSV, PNG).
    EndStop(end_stop::Args),
    /// The stability and feasibility map of the unconstrained MPC + CLIK loop: the
    /// closed-loop eigenvalues over valve time constant, area and leakage errors, checked by
    /// simulation; CSV, JSON and a PNG map.
    Stability(stability::Args),
    /// The simulated machine and the controller as FMI 2.0 co-simulation FMUs (.fmu archives for
    /// Simulink, Dymola, FMPy): modelDescription.xml, binaries/linux64, resources/.
    Fmu(fmu::Args),
}

/// Parses the command line; every argument that takes a value accepts negative numbers, so that
/// its value parser (not clap's flag detection) answers `--seed -1`.
fn parse() -> Result<Cli, clap::Error> {
    let mut matches = args::accept_negative_values(Cli::command()).try_get_matches()?;
    Cli::from_arg_matches_mut(&mut matches)
}

/// Runs the command; an error is printed on one line (the context chain joined by `: `) and the
/// exit code is 1.
fn main() -> std::process::ExitCode {
    let cli = match parse() {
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
        Command::Safety(args) => safety::run(args),
        Command::MpcQps(args) => mpc_qps::run(args),
        Command::Operator(args) => operator::run(args),
        Command::Test(args) => test_all::run(args),
        Command::Estimators(args) => estimators::run(args),
        Command::Tipping(args) => tipping::run(args),
        Command::Walls(args) => walls::run(args),
        Command::Robustness(args) => robustness::run(args),
        Command::Lookahead(args) => lookahead::run(args),
        Command::EndStop(args) => end_stop::run(args),
        Command::Stability(args) => stability::run(args),
        Command::Fmu(args) => fmu::run(args),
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
        text::for_terminal(message.strip_prefix("error: ").unwrap_or(&message))
    );
    std::process::ExitCode::from(2)
}

/// The error and its causes on one line, outermost first, fit for a terminal (control
/// characters escaped, long numbers in scientific notation).
fn one_line(error: &anyhow::Error) -> String {
    let line = format!("{error:#}")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    text::for_terminal(&line)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every option of every command that takes a value, given `-1`, is answered by its value
    /// parser (accepted, or refused naming the option), never as an unknown flag `-1`.
    #[test]
    fn negative_numbers_reach_every_value_parser() {
        fn walk(command: &clap::Command, path: &mut Vec<String>, checked: &mut usize) {
            for arg in command.get_arguments() {
                let Some(long) = arg.get_long() else { continue };
                if !arg.get_action().takes_values() {
                    continue;
                }
                let mut argv = vec!["xtask".to_owned()];
                argv.extend(path.iter().cloned());
                argv.push(format!("--{long}"));
                argv.push("-1".to_owned());
                let root = args::accept_negative_values(Cli::command());
                if let Err(error) = root.try_get_matches_from(&argv) {
                    use clap::error::ErrorKind;
                    assert_ne!(
                        error.kind(),
                        ErrorKind::UnknownArgument,
                        "{argv:?}: {error}"
                    );
                    if error.kind() == ErrorKind::ValueValidation {
                        assert!(error.to_string().contains(&format!("--{long}")), "{error}");
                    }
                }
                *checked += 1;
            }
            for sub in command.get_subcommands() {
                path.push(sub.get_name().to_owned());
                walk(sub, path, checked);
                path.pop();
            }
        }
        let mut checked = 0;
        walk(&Cli::command(), &mut Vec::new(), &mut checked);
        assert!(checked > 20, "only {checked} options seen");
    }

    /// Every command parses into its arguments with their defaults (a flag whose type and value
    /// parser disagree fails here, not in a user's run).
    #[test]
    fn every_command_parses_with_its_defaults() {
        Cli::command().debug_assert();
        for argv in [
            &["morris"][..],
            &["morris", "sample", "--problem", "p.ron", "--r", "2"],
            &["morris", "run", "--design", "d.csv"],
            &[
                "morris",
                "analyze",
                "--problem",
                "p",
                "--design",
                "d",
                "--outputs",
                "o",
            ],
            &["oat"],
            &["workspace"],
            &["step"],
            &["square"],
            &["faults"],
            &["test"],
            &["test", "--stage", "rust"],
            &["estimators", "--rate-weight", "1e4"],
            &["tipping"],
            &["walls", "--count", "10"],
            &["lookahead", "--delay-ms", "40", "--delay-ms", "0"],
        ] {
            let mut full = vec!["xtask"];
            full.extend_from_slice(argv);
            let mut matches = args::accept_negative_values(Cli::command())
                .try_get_matches_from(&full)
                .unwrap_or_else(|e| panic!("{full:?}: {e}"));
            if let Err(e) = Cli::from_arg_matches_mut(&mut matches) {
                panic!("{full:?}: {e}");
            }
        }
    }

    #[test]
    fn seed_minus_one_is_a_seed_and_a_negative_count_names_its_range() {
        let parse = |argv: &[&str]| {
            let mut matches =
                args::accept_negative_values(Cli::command()).try_get_matches_from(argv)?;
            Cli::from_arg_matches_mut(&mut matches)
        };
        let cli = parse(&["xtask", "morris", "--seed", "-1"]).expect("a negative seed");
        assert!(
            format!("{cli:?}").contains("seed: 18446744073709551615"),
            "{cli:?}"
        );
        let error = parse(&["xtask", "morris", "--r", "-1"]).expect_err("a negative count");
        let text = error.to_string();
        assert!(
            text.contains("'--r <R>'") && text.contains("from 1 to 18446744073709551615"),
            "{text}"
        );
    }
}
