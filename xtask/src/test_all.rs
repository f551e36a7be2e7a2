//! `cargo xtask test`: every test of the project, in one command that installs what it needs.
//!
//! This is the README's test command and exactly what `.ci/run` calls. It runs stages in order
//! and stops at the first that fails, naming it:
//!
//! - `rust`: `cargo test --workspace` with the cargo that runs this command.
//! - `python`: the Python module of `crates/py` ([`python`]): a virtual environment
//!   `target/py-venv` with pinned maturin, numpy, pytest and matplotlib, the module built and
//!   installed into it by `maturin develop --release`, then `pytest crates/py/tests`.
//! - `browser`: the operator station's page end to end in a real headless browser
//!   (`crates/operator-station/browser-test/operator.test.mjs`): Debian's `chromium` (installed
//!   with apt-get when /usr/bin/chromium is missing) driven by `playwright-core` (pinned in the
//!   test's package.json and its lock, installed with `npm ci` into its node_modules when
//!   missing; its own browser is never downloaded), against the operator server of this very
//!   binary.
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
    /// The Python module's tests: venv, maturin, pytest (see [`python`]).
    Python,
    /// The operator station's page in headless chromium (node's test runner, playwright-core).
    Browser,
}

impl Stage {
    /// Every stage, in the order they run.
    const ALL: [Stage; 3] = [Stage::Rust, Stage::Python, Stage::Browser];

    /// The stage's name as `--stage` takes it.
    fn name(self) -> &'static str {
        match self {
            Stage::Rust => "rust",
            Stage::Python => "python",
            Stage::Browser => "browser",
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
            Stage::Python => python(&root),
            Stage::Browser => browser(&root),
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

/// The Python stage's tools, pinned (installed only when `pip freeze` lacks one of them).
const PYTHON_PACKAGES: [&str; 4] = [
    "maturin==1.16.0",
    "numpy==2.4.6",
    "pytest==9.2.0",
    "matplotlib==3.11.2",
];

/// Runs a command in the workspace root with its output captured; a non-zero exit is a one-line
/// error naming `what`, after the command's last lines of output.
fn quiet(mut command: Command, root: &Path, what: &str) -> Result<String> {
    command.current_dir(root);
    let output = command
        .output()
        .with_context(|| format!("{what}: could not start {command:?}"))?;
    if !output.status.success() {
        let text = String::from_utf8_lossy(&output.stderr);
        let lines: Vec<&str> = text.lines().collect();
        for line in &lines[lines.len().saturating_sub(20)..] {
            eprintln!("    {line}");
        }
        bail!("{what} failed ({})", output.status);
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// The Python stage: creates `target/py-venv` (`python3 -m venv`) if missing, installs the
/// pinned [`PYTHON_PACKAGES`] that `pip freeze` does not list, builds and installs the module
/// (`maturin develop --release -m crates/py/Cargo.toml`, cached by cargo like any release
/// build; its output passes through), and runs `pytest crates/py/tests`. The tests compare against this very binary
/// (`HAC_XTASK`), so `cargo xtask square` and `morris` are not built twice.
pub(crate) fn python(root: &Path) -> Result<()> {
    let venv = root.join("target/py-venv");
    let bin = venv.join("bin");
    let python = bin.join("python");
    if !python.is_file() {
        let mut command = Command::new("python3");
        command.args(["-m", "venv"]).arg(&venv);
        quiet(
            command,
            root,
            "creating the virtual environment target/py-venv (python3 -m venv)",
        )?;
    }
    let mut freeze = Command::new(&python);
    freeze.args(["-m", "pip", "freeze", "--disable-pip-version-check"]);
    let installed = quiet(freeze, root, "listing the venv's packages (pip freeze)")?;
    let missing: Vec<&str> = PYTHON_PACKAGES
        .into_iter()
        .filter(|p| !installed.lines().any(|l| l.trim().eq_ignore_ascii_case(p)))
        .collect();
    if !missing.is_empty() {
        let mut pip = Command::new(&python);
        pip.args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ])
        .args(&missing);
        quiet(pip, root, &format!("pip install {}", missing.join(" ")))?;
    }
    let path = std::env::join_paths(std::iter::once(bin.clone()).chain(std::env::split_paths(
        &std::env::var_os("PATH").unwrap_or_default(),
    )))
    .context("the PATH with the venv's bin folder")?;
    // The build's output passes through: on a fresh machine it is the stage's long part.
    let mut maturin = Command::new(bin.join("maturin"));
    maturin
        .args(["develop", "--release", "-m", "crates/py/Cargo.toml"])
        .env("VIRTUAL_ENV", &venv)
        .env("PATH", &path);
    status(maturin, root).context(
        "building and installing the module (maturin develop --release -m crates/py/Cargo.toml)",
    )?;
    let mut pytest = Command::new(&python);
    pytest
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "crates/py/tests",
        ])
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .env("MPLBACKEND", "Agg")
        .env("PATH", &path);
    if let Ok(exe) = std::env::current_exe() {
        pytest.env("HAC_XTASK", exe);
    }
    status(pytest, root)
}

/// Chromium as Debian packages it; the browser test drives this one.
const CHROMIUM: &str = "/usr/bin/chromium";

/// The browser stage: installs what is missing (chromium, node and npm with apt-get;
/// playwright-core with `npm ci`), then runs
/// `crates/operator-station/browser-test/operator.test.mjs` with node's test
/// runner against `xtask operator` of this binary (the release build `cargo xtask` runs).
fn browser(root: &Path) -> Result<()> {
    let apt = |packages: &[&str]| -> Result<()> {
        eprintln!("installing {} with apt-get", packages.join(" "));
        let mut update = Command::new("apt-get");
        update.args(["update", "-qq"]);
        status(update, root)?;
        let mut install = Command::new("apt-get");
        install
            .args(["install", "-y", "-qq", "--no-install-recommends"])
            .args(packages)
            .env("DEBIAN_FRONTEND", "noninteractive");
        status(install, root)
    };
    if !Path::new(CHROMIUM).is_file() {
        apt(&["chromium"])?;
    }
    let on_path = |tool: &str| {
        Command::new(tool)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if !on_path("node") || !on_path("npm") {
        apt(&["nodejs", "npm"])?;
    }
    let dir = root.join("crates/operator-station/browser-test");
    if !playwright_installed(&dir)? {
        let mut npm = Command::new("npm");
        npm.args(["ci", "--no-audit", "--no-fund"])
            .env("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1");
        status(npm, &dir)?;
    }
    let xtask = std::env::current_exe().context("the path of the running xtask")?;
    let mut node = Command::new("node");
    node.args(["--test", "operator.test.mjs"])
        .env("OPERATOR_XTASK", &xtask)
        .env("OPERATOR_ROOT", root);
    status(node, &dir)
}

/// Whether the browser test's node_modules holds playwright-core at the version package.json pins.
fn playwright_installed(dir: &Path) -> Result<bool> {
    let read = |path: &Path| -> Result<serde_json::Value> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("could not read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
    };
    let pinned = read(&dir.join("package.json"))?["dependencies"]["playwright-core"].clone();
    let installed = dir.join("node_modules/playwright-core/package.json");
    Ok(installed.is_file() && read(&installed)?["version"] == pinned)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failing_quiet_step_is_one_line_naming_it() {
        let root = std::env::temp_dir();
        let mut command = Command::new("sh");
        command.args(["-c", "echo some pip noise >&2; exit 3"]);
        let error = quiet(command, &root, "pip install numpy==2.4.6").expect_err("exit 3 fails");
        assert_eq!(
            error.to_string(),
            "pip install numpy==2.4.6 failed (exit status: 3)"
        );
        let missing = Command::new("/nonexistent/python3");
        let error = quiet(missing, &root, "creating the venv").expect_err("no such program");
        assert!(
            error
                .to_string()
                .starts_with("creating the venv: could not start")
        );
        let mut ok = Command::new("sh");
        ok.args(["-c", "echo pinned==1.0"]);
        assert_eq!(
            quiet(ok, &root, "pip freeze").expect("runs"),
            "pinned==1.0\n"
        );
    }
}
