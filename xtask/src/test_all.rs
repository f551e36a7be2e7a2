//! `cargo xtask test`: every test of the project, in one command that installs what it needs.
//!
//! This is the README's test command and exactly what `.ci/run` calls. It runs stages in order
//! and stops at the first that fails, naming it:
//!
//! - `rust`: `cargo test --workspace` with the cargo that runs this command, then mpc-core's
//!   OSQP backend (cmake installed with apt-get when missing; its tests and benchmark build).
//! - `python`: the Python module of `crates/py` ([`python`]): a virtual environment
//!   `target/py-venv` with pinned maturin, numpy, pytest and matplotlib, the module built and
//!   installed into it by `maturin develop --release`, then `pytest crates/py/tests`.
//! - `browser`: the operator station's page end to end in a real headless browser
//!   (`crates/operator-station/browser-test/operator.test.mjs`: a desktop test at 1240 px with
//!   keyboard, mouse and a faked gamepad, the link-loss stop, the emergency stop and a takeover,
//!   and a phone test at 390 px with touch; screenshots in `target/browser-test/`; any console
//!   error fails): Debian's `chromium` (installed with apt-get when /usr/bin/chromium is
//!   missing) driven by `playwright-core` (pinned in the test's package.json and its lock,
//!   installed with `npm ci` into its node_modules when missing; its own browser is never
//!   downloaded), against the operator server of this very binary.
//!
//! - `fmu`: the machine and the controller as FMI 2.0 FMUs (`crate::fmu::test_stage`): FMPy
//!   (pinned, from PyPI) installed into `target/py-venv`, both FMUs built by `cargo xtask fmu`,
//!   validated by FMPy, refused parameters checked, and co-simulated in a loop by FMPy against
//!   the native nominal square (`crates/fmi2/python`).
//!
//! - `slurm`: the robustness study as a Slurm job array for real ([`slurm`]): a single-node
//!   Slurm on localhost (`scenarios/robustness/slurm/local-cluster.sh`: Debian's slurm-wlm and
//!   munge installed with apt-get when missing, configured and started), the small study
//!   submitted by `submit.sh` as an array of 3 shards and a dependent merge job, and the merged
//!   result compared with the same study run in one process.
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
    /// The FMUs: FMPy's validation and the co-simulation of the two in a loop (see
    /// `crate::fmu::test_stage`).
    Fmu,
    /// The operator station's page in headless chromium (node's test runner, playwright-core).
    Browser,
    /// The robustness study as a Slurm job array on a single-node Slurm started here.
    Slurm,
}

impl Stage {
    /// Every stage, in the order they run.
    const ALL: [Stage; 5] = [
        Stage::Rust,
        Stage::Python,
        Stage::Fmu,
        Stage::Browser,
        Stage::Slurm,
    ];

    /// The stage's name as `--stage` takes it.
    fn name(self) -> &'static str {
        match self {
            Stage::Rust => "rust",
            Stage::Python => "python",
            Stage::Fmu => "fmu",
            Stage::Browser => "browser",
            Stage::Slurm => "slurm",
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
            Stage::Fmu => fmu(&root),
            Stage::Browser => browser(&root),
            Stage::Slurm => slurm(&root),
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

/// The Rust stage: `cargo test --workspace`, then mpc-core's OSQP backend ([`osqp`]).
fn rust(root: &Path) -> Result<()> {
    let mut command = cargo();
    command.args(["test", "--workspace"]);
    status(command, root)?;
    osqp(root)
}

/// mpc-core's OSQP backend (feature `osqp`, which builds OSQP from source with cmake): cmake
/// installed with apt-get when missing, the backend's tests run and the benchmark built.
fn osqp(root: &Path) -> Result<()> {
    let found = Command::new("cmake")
        .arg("--version")
        .output()
        .is_ok_and(|output| output.status.success());
    if !found {
        eprintln!("installing cmake with apt-get");
        let mut update = Command::new("apt-get");
        update.args(["update", "-q"]);
        status(update, root)?;
        let mut install = Command::new("apt-get");
        install.args(["install", "-y", "-q", "cmake"]);
        status(install, root)?;
    }
    let mut test = cargo();
    test.args([
        "test",
        "-p",
        "mpc-core",
        "--features",
        "osqp",
        "--test",
        "osqp",
    ]);
    status(test, root)?;
    let mut bench = cargo();
    bench.args(["bench", "-p", "mpc-core", "--features", "osqp", "--no-run"]);
    status(bench, root)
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

/// The FMU stage: the `python` stage's venv (that stage runs first when it is missing), then
/// `crate::fmu::test_stage`.
fn fmu(root: &Path) -> Result<()> {
    if !root.join("target/py-venv/bin/python").is_file() {
        python(root)?;
    }
    crate::fmu::test_stage(root)
}

/// Chromium as Debian packages it; the browser test drives this one.
const CHROMIUM: &str = "/usr/bin/chromium";

/// The browser stage: installs what is missing (chromium, node and npm with apt-get;
/// playwright-core with `npm ci`), then runs
/// `crates/operator-station/browser-test/operator.test.mjs` with node's test
/// runner against `xtask operator` of this binary (the release build `cargo xtask` runs); the
/// screenshots go to `target/browser-test/` (`operator-desktop.png` is the README's figure,
/// `docs/figures/operator.png`).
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
        .env("OPERATOR_ROOT", root)
        .env("OPERATOR_SCREENSHOTS", root.join("target/browser-test"));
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

/// The small robustness study of the `slurm` stage: the problem, r, samples, seed, shards.
const SLURM_STUDY: (&str, &str, &str, &str, &str) =
    ("scenarios/robustness/small.ron", "2", "4", "42", "3");

/// The Slurm stage: starts a single-node Slurm (`local-cluster.sh`, as root: it installs and
/// starts daemons; idempotent), submits the small robustness study with `submit.sh` (an array
/// of shards of this very binary and a dependent merge job; `WAIT=1`, at most 15 minutes), runs
/// the same study in one process, and compares: `outputs.csv`, `design.csv` and
/// `monte_carlo.csv` byte for byte, `robustness.json` but for `timing`.
fn slurm(root: &Path) -> Result<()> {
    let mut id = Command::new("id");
    id.arg("-u");
    let uid = quiet(id, root, "id -u")?;
    if uid.trim() != "0" {
        bail!("the slurm stage installs and starts Slurm's daemons: run it as root");
    }
    let mut setup = Command::new("bash");
    setup.arg("scenarios/robustness/slurm/local-cluster.sh");
    status(setup, root).context("starting the single-node Slurm (local-cluster.sh)")?;
    let work = root.join("target/slurm-test");
    if work.exists() {
        std::fs::remove_dir_all(&work).with_context(|| format!("removing {}", work.display()))?;
    }
    let xtask = std::env::current_exe().context("the path of the running xtask")?;
    let (problem, r, samples, seed, shards) = SLURM_STUDY;
    let mut submit = Command::new("timeout");
    submit
        .args(["900", "bash", "scenarios/robustness/slurm/submit.sh"])
        .env("PROBLEM", problem)
        .env("R", r)
        .env("SAMPLES", samples)
        .env("SEED", seed)
        .env("SHARDS", shards)
        .env("WORK", "target/slurm-test")
        .env("XTASK", &xtask)
        .env("WAIT", "1");
    let t = Instant::now();
    status(submit, root).context("the job array and its merge (submit.sh)")?;
    eprintln!(
        "slurm: array of {shards} shards and merge in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    let mut single = Command::new(&xtask);
    single
        .args([
            "robustness",
            "--problem",
            problem,
            "--r",
            r,
            "--samples",
            samples,
        ])
        .args(["--seed", seed, "--out", "target/slurm-test/single"]);
    status(single, root).context("the same study in one process")?;
    compare_studies(&work.join("results"), &work.join("single"))?;
    eprintln!("slurm: the merged shards equal the single-process study");
    Ok(())
}

/// Compares two robustness result folders: the data files byte for byte, `robustness.json`
/// without its `timing`; an error names the first file that differs.
fn compare_studies(merged: &Path, single: &Path) -> Result<()> {
    let read = |dir: &Path, name: &str| {
        std::fs::read(dir.join(name))
            .with_context(|| format!("reading {}", dir.join(name).display()))
    };
    for name in [
        "outputs.csv",
        "design.csv",
        "monte_carlo.csv",
        "elementary_effects.csv",
    ] {
        if read(merged, name)? != read(single, name)? {
            bail!("{name} of the merged shards differs from the single-process run's");
        }
    }
    let json = |dir: &Path| -> Result<serde_json::Value> {
        let mut v: serde_json::Value = serde_json::from_slice(&read(dir, "robustness.json")?)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("timing");
        }
        Ok(v)
    };
    if json(merged)? != json(single)? {
        bail!(
            "robustness.json of the merged shards differs from the single-process run's (timing aside)"
        );
    }
    Ok(())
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

    #[test]
    fn studies_compare_equal_but_for_timing_and_name_the_file_that_differs() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-compare-{}", std::process::id()));
        let (a, b) = (dir.join("a"), dir.join("b"));
        for (d, wall) in [(&a, 1.0), (&b, 2.0)] {
            std::fs::create_dir_all(d)?;
            for name in [
                "outputs.csv",
                "design.csv",
                "monte_carlo.csv",
                "elementary_effects.csv",
            ] {
                std::fs::write(d.join(name), format!("{name}\n1,2\n"))?;
            }
            let json = serde_json::json!({"runs": 3, "timing": {"wall_time_s": wall}});
            std::fs::write(d.join("robustness.json"), json.to_string())?;
        }
        compare_studies(&a, &b)?;
        std::fs::write(b.join("monte_carlo.csv"), "monte_carlo.csv\n1,3\n")?;
        let e = compare_studies(&a, &b)
            .expect_err("a cell differs")
            .to_string();
        assert!(e.starts_with("monte_carlo.csv"), "{e}");
        std::fs::write(b.join("monte_carlo.csv"), "monte_carlo.csv\n1,2\n")?;
        std::fs::write(b.join("robustness.json"), r#"{"runs": 4, "timing": {}}"#)?;
        let e = compare_studies(&a, &b)
            .expect_err("runs differ")
            .to_string();
        assert!(e.starts_with("robustness.json"), "{e}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
