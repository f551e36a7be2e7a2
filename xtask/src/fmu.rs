//! `cargo xtask fmu [--scenario FILE] [--out DIR]`: the simulated machine and the controller as
//! FMI 2.0 co-simulation FMUs (`DIR/hydraulic_arm_machine.fmu`, `DIR/hydraulic_arm_controller.fmu`),
//! and the `fmu` test stage that validates and co-simulates them with FMPy.
//!
//! Each archive holds `modelDescription.xml` (written by the FMU's own description program from
//! the model's variable table, start values read from the model: `crates/fmi2`),
//! `binaries/linux64/<modelIdentifier>.so` (the crate's cdylib, built here in release mode) and
//! `resources/`: the scenario's robot and hydraulics files as `robot.ron` and `hydraulics.ron`,
//! and for the controller the scenario's controller settings as `controller.ron`
//! (`arm_control_ffi::ControllerSettings`: the scenario's `controller` field and
//! `Scenario::controller_config`).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use arm_control_ffi::ControllerSettings;
use sim_harness::scenario::Setup;

/// Arguments of `cargo xtask fmu`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The scenario whose robot, hydraulics and controller settings the FMUs carry.
    #[arg(long, default_value = "scenarios/square/nominal.ron")]
    scenario: PathBuf,
    /// Where the two .fmu archives go.
    #[arg(long, default_value = "target/fmu")]
    out: PathBuf,
}

/// The two FMUs: (cargo package, modelIdentifier, whether it carries the controller settings).
const FMUS: [(&str, &str, bool); 2] = [
    ("fmu-machine", "hydraulic_arm_machine", false),
    ("fmu-controller", "hydraulic_arm_controller", true),
];

/// Builds both FMUs for `args.scenario` into `args.out`.
pub(crate) fn run(args: Args) -> Result<()> {
    let root = crate::workspace_root();
    let scenario = root.join(&args.scenario);
    let out = root.join(&args.out);
    for path in build(&root, &scenario, &out)? {
        println!("{}", path.display());
    }
    Ok(())
}

/// The scenario's controller settings as the controller FMU's `controller.ron` (RON that reads
/// back to the same settings).
fn controller_settings(setup: &Setup) -> Result<String> {
    let settings = ControllerSettings {
        controller: setup.scenario.controller.clone(),
        config: setup.scenario.controller_config(),
    };
    let body = ron::ser::to_string_pretty(&settings, ron::ser::PrettyConfig::default())
        .context("writing the controller settings as RON")?;
    Ok(format!(
        "// The controller settings of scenario {:?} (written by `cargo xtask fmu`): which\n// controller runs and ControllerConfig, SI units.\n{body}\n",
        setup.scenario.name
    ))
}

/// Builds the cdylibs and description programs in release mode, then packs each FMU; returns
/// the archives' paths.
pub(crate) fn build(root: &Path, scenario: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let setup = Setup::load(scenario).with_context(|| format!("loading {}", scenario.display()))?;
    let base = scenario.parent().unwrap_or(Path::new("."));
    let robot = std::fs::read_to_string(base.join(&setup.scenario.robot)).with_context(|| {
        format!(
            "reading the scenario's robot file {}",
            setup.scenario.robot.display()
        )
    })?;
    let hydraulics =
        std::fs::read_to_string(base.join(&setup.scenario.hydraulics)).with_context(|| {
            format!(
                "reading the scenario's hydraulics file {}",
                setup.scenario.hydraulics.display()
            )
        })?;
    let settings = controller_settings(&setup)?;
    let mut command = cargo();
    command.args(["build", "--release", "--quiet"]);
    for (package, _, _) in FMUS {
        command.args(["-p", package]);
    }
    status(
        command,
        root,
        "building the FMUs' binaries (cargo build --release)",
    )?;
    let release = root.join("target/release");
    let mut archives = Vec::new();
    for (_, id, is_controller) in FMUS {
        let staging = out.join(id);
        if staging.exists() {
            std::fs::remove_dir_all(&staging)
                .with_context(|| format!("removing {}", staging.display()))?;
        }
        let resources = staging.join("resources");
        let binaries = staging.join("binaries/linux64");
        std::fs::create_dir_all(&resources)?;
        std::fs::create_dir_all(&binaries)?;
        std::fs::write(resources.join("robot.ron"), &robot)?;
        std::fs::write(resources.join("hydraulics.ron"), &hydraulics)?;
        if is_controller {
            std::fs::write(resources.join("controller.ron"), &settings)?;
        }
        let library = release.join(format!("lib{id}.so"));
        std::fs::copy(&library, binaries.join(format!("{id}.so")))
            .with_context(|| format!("copying {}", library.display()))?;
        let mut describe = Command::new(release.join(format!("{id}-description")));
        describe.arg(&resources).arg(format!(
            "cargo xtask fmu (hydraulic-arm-control {})",
            env!("CARGO_PKG_VERSION")
        ));
        let xml = quiet(
            describe,
            root,
            &format!("writing {id}'s modelDescription.xml"),
        )?;
        std::fs::write(staging.join("modelDescription.xml"), xml)?;
        let archive = out.join(format!("{id}.fmu"));
        zip_folder(&staging, &archive)?;
        archives.push(archive);
    }
    Ok(archives)
}

/// Packs the files under `dir` into the zip archive `archive` (paths relative to `dir`, with
/// forward slashes, in a fixed order).
fn zip_folder(dir: &Path, archive: &Path) -> Result<()> {
    let mut files = Vec::new();
    collect(dir, dir, &mut files)?;
    files.sort();
    let file = std::fs::File::create(archive)
        .with_context(|| format!("creating {}", archive.display()))?;
    let mut zip = zip::ZipWriter::new(file);
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for relative in files {
        let name = relative
            .components()
            .map(|c| c.as_os_str().to_string_lossy())
            .collect::<Vec<_>>()
            .join("/");
        zip.start_file(name, options)?;
        zip.write_all(&std::fs::read(dir.join(&relative))?)?;
    }
    zip.finish()
        .with_context(|| format!("writing {}", archive.display()))?;
    Ok(())
}

fn collect(base: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            collect(base, &path, out)?;
        } else {
            out.push(path.strip_prefix(base)?.to_path_buf());
        }
    }
    Ok(())
}

/// The cargo that runs this command (`CARGO`), or `cargo` on the `PATH`.
fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// Runs `command` in `root` with its output passed through; a failure names `what`.
fn status(mut command: Command, root: &Path, what: &str) -> Result<()> {
    let done = command
        .current_dir(root)
        .status()
        .with_context(|| format!("{what}: could not start {command:?}"))?;
    if !done.success() {
        bail!("{what}: {command:?} exited with {done}");
    }
    Ok(())
}

/// Runs `command` in `root` and returns its stdout; a failure names `what` after the last lines
/// of its stderr.
fn quiet(mut command: Command, root: &Path, what: &str) -> Result<String> {
    let output = command
        .current_dir(root)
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

/// FMPy, pinned (the `fmu` test stage installs it into the Python stage's venv when missing).
const FMPY: &str = "fmpy==0.3.32";

/// The `fmu` test stage: the venv of the `python` stage (`target/py-venv`, which `cargo xtask
/// test` makes first when it is missing) with the module `hydraulic_arm_control` rebuilt
/// into it (`maturin develop --release`, cached by cargo), FMPy installed when missing, both
/// FMUs built for the nominal square into `target/fmu`, then `pytest crates/fmi2/python`:
/// FMPy's validation of both, the bad-parameter checks, and the two FMUs co-simulated in a loop
/// against the native run.
pub(crate) fn test_stage(root: &Path) -> Result<()> {
    let venv = root.join("target/py-venv");
    let bin = venv.join("bin");
    let python = bin.join("python");
    if !python.is_file() {
        bail!(
            "no virtual environment in {}: the python stage makes it",
            venv.display()
        );
    }
    let path = std::env::join_paths(std::iter::once(bin.clone()).chain(std::env::split_paths(
        &std::env::var_os("PATH").unwrap_or_default(),
    )))
    .context("the PATH with the venv's bin folder")?;
    let mut maturin = Command::new(bin.join("maturin"));
    maturin
        .args(["develop", "--release", "-m", "crates/py/Cargo.toml"])
        .env("VIRTUAL_ENV", &venv)
        .env("PATH", &path);
    quiet(
        maturin,
        root,
        "building the module (maturin develop --release)",
    )?;
    let mut freeze = Command::new(&python);
    freeze.args(["-m", "pip", "freeze", "--disable-pip-version-check"]);
    let installed = quiet(freeze, root, "listing the venv's packages (pip freeze)")?;
    if !installed
        .lines()
        .any(|l| l.trim().eq_ignore_ascii_case(FMPY))
    {
        let mut pip = Command::new(&python);
        pip.args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            FMPY,
        ]);
        quiet(pip, root, &format!("pip install {FMPY}"))?;
    }
    let out = root.join("target/fmu");
    let archives = build(root, &root.join("scenarios/square/nominal.ron"), &out)?;
    if archives.len() != 2 {
        bail!("expected two FMUs, built {}", archives.len());
    }
    let mut pytest = Command::new(&python);
    pytest
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "crates/fmi2/python",
        ])
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .env("MPLBACKEND", "Agg")
        .env("HAC_FMU_DIR", &out);
    status(pytest, root, "the FMU tests (pytest crates/fmi2/python)")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The controller FMU's `controller.ron` reads back to the scenario's controller exactly, for
    /// the cascade and the unified MPC.
    #[test]
    fn the_settings_file_reads_back_to_the_scenarios_controller() -> Result<()> {
        let root = crate::workspace_root();
        for case in ["nominal", "unified", "lookahead", "predefined_square"] {
            let setup = Setup::load(&root.join(format!("scenarios/square/{case}.ron")))?;
            let text = controller_settings(&setup)?;
            let back = ControllerSettings::from_ron_str(&text).map_err(anyhow::Error::msg)?;
            assert_eq!(back.config, setup.scenario.controller_config(), "{case}");
            assert_eq!(back.controller, setup.scenario.controller, "{case}");
        }
        Ok(())
    }
}
