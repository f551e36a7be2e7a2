//! `cargo xtask test`: every test of the project, in one command that installs what it needs.
//!
//! This is the README's test command and exactly what `.ci/run` calls. It runs stages in order
//! and stops at the first that fails, naming it:
//!
//! - `rust`: `cargo test --workspace` with the cargo that runs this command.
//!
//! Each stage prints its name before it starts and its wall time when it ends; a stage that has
//! to install something (a virtual environment, an npm package, a Debian package) does it itself,
//! so that a fresh clone needs nothing but the machine's Rust toolchain. `--stage NAME` (repeated)
//! runs only the named stages, in the order above.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};

/// One stage of the test run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Stage {
    /// The Rust tests of every crate: `cargo test --workspace`.
    Rust,
}

impl Stage {
    /// Every stage, in the order they run.
    const ALL: [Stage; 1] = [Stage::Rust];

    /// The stage's name as `--stage` takes it.
    fn name(self) -> &'static str {
        match self {
            Stage::Rust => "rust",
        }
    }
}

/// Arguments of `cargo xtask test`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Run only these stages (repeat the flag for several); default: every stage.
    #[arg(long = "stage", value_enum)]
    stages: Vec<Stage>,
}

/// Runs the selected stages in order; the first failure ends the run with its stage named.
pub(crate) fn run(args: Args) -> Result<()> {
    let root = workspace_root()?;
    let selected: Vec<Stage> = Stage::ALL
        .into_iter()
        .filter(|s| args.stages.is_empty() || args.stages.contains(s))
        .collect();
    let start = Instant::now();
    for stage in &selected {
        eprintln!("==> test stage `{}`", stage.name());
        let t = Instant::now();
        let result = match stage {
            Stage::Rust => rust(&root),
        };
        result.with_context(|| format!("test stage `{}` failed", stage.name()))?;
        eprintln!(
            "==> test stage `{}` passed in {:.0} s",
            stage.name(),
            t.elapsed().as_secs_f64()
        );
    }
    eprintln!(
        "==> all {} test stages passed in {:.0} s",
        selected.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The workspace root: the parent of this crate's manifest directory, as compiled in.
pub(crate) fn workspace_root() -> Result<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest
        .parent()
        .context("xtask's manifest directory has no parent")?;
    if !root.join("Cargo.toml").is_file() {
        bail!("no Cargo.toml in the workspace root {}", root.display());
    }
    Ok(root.to_path_buf())
}

/// The cargo that runs this command (`CARGO`, set by `cargo run`), or `cargo` on the `PATH`.
pub(crate) fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// Runs a command in the workspace root, its output passed through; a non-zero exit is an error
/// naming the command.
pub(crate) fn status(mut command: Command, root: &Path) -> Result<()> {
    command.current_dir(root);
    let shown = format!("{command:?}");
    let status = command
        .status()
        .with_context(|| format!("could not start {shown}"))?;
    if !status.success() {
        bail!("{shown} exited with {status}");
    }
    Ok(())
}

/// The Rust stage: `cargo test --workspace`.
fn rust(root: &Path) -> Result<()> {
    let mut command = cargo();
    command.args(["test", "--workspace"]);
    status(command, root)
}
