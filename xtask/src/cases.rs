//! The cases of `square` and `faults`, loaded and checked together before any of them runs:
//! every scenario file and the files it names, a case name that is one plain folder name and
//! differs from every other case's (it names the case's output folder), and the number of
//! control intervals of each case against `--max-steps`. A bad file anywhere in `--all` or in
//! the fault folder stops the command before its first case runs.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use sim_harness::operator::DEFAULT_MAX_STEPS;
use sim_harness::scenario::Setup;

use crate::limits::OutputLimit;
use crate::output::{self, OutputDir};
use crate::text;

/// The limits of a closed-loop command: control intervals per case and the size of its files.
#[derive(Debug, Clone, Copy, Args)]
pub struct Limits {
    /// Largest number of control intervals of one case (its operator's duration over its
    /// control interval), checked for every case before any runs.
    #[arg(long, default_value_t = DEFAULT_MAX_STEPS, value_parser = crate::args::count::<1>)]
    pub max_steps: usize,
    #[command(flatten)]
    pub output: OutputLimit,
}

/// A scenario loaded and checked, ready to run.
#[derive(Debug)]
pub struct Case {
    /// The file it was loaded from.
    pub path: PathBuf,
    /// The scenario and the files it names.
    pub setup: Setup,
    /// Its number of control intervals.
    pub steps: usize,
}

/// Loads and checks every file of `paths` (see the module documentation); `what` names a
/// case in messages ("scenario", "fault case").
pub fn load(paths: &[PathBuf], what: &str, max_steps: usize) -> Result<Vec<Case>> {
    let mut cases: Vec<Case> = Vec::with_capacity(paths.len());
    for path in paths {
        let setup =
            Setup::load(path).with_context(|| format!("loading {what} {}", path.display()))?;
        let scenario = &setup.scenario;
        output::check_folder_name(&scenario.name)
            .with_context(|| format!("{what} {}", path.display()))?;
        if let Some(other) = cases
            .iter()
            .find(|c| c.setup.scenario.name == scenario.name)
        {
            bail!(
                "{what}s {} and {} are both named \"{}\": each case writes into the folder of its name, so names must differ",
                other.path.display(),
                path.display(),
                text::name(&scenario.name)
            );
        }
        let steps = scenario
            .operator
            .steps(scenario.control_interval_s, max_steps)
            .with_context(|| {
                format!(
                    "{what} {} (the limit is raised with --max-steps)",
                    path.display()
                )
            })?;
        cases.push(Case {
            path: path.clone(),
            setup,
            steps,
        });
    }
    Ok(cases)
}

/// The control intervals of all `cases` together.
pub fn total_steps(cases: &[Case]) -> u128 {
    cases.iter().map(|c| c.steps as u128).sum()
}

/// Creates the folder of every case in `out` and removes from it the `files` an earlier run
/// left (and their partial versions), before the first case runs; returns the folders.
pub fn prepare(out: &OutputDir, cases: &[Case], files: &[&str]) -> Result<Vec<PathBuf>> {
    let mut dirs = Vec::with_capacity(cases.len());
    for case in cases {
        let dir = out.case_dir(&case.setup.scenario.name)?;
        let stale: Vec<PathBuf> = files.iter().map(|f| dir.join(f)).collect();
        output::remove_stale(&stale.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
        dirs.push(dir);
    }
    Ok(dirs)
}

/// The case folders of `out` that this run does not write: subfolders holding any of a case's
/// `files` whose name is none of `cases`' (left by an earlier run with other cases, such as
/// `faults --case A` after a full run), sorted. The report names them, so that their files
/// cannot be taken for this run's.
pub fn earlier_folders(out: &OutputDir, cases: &[Case], files: &[&str]) -> Result<Vec<String>> {
    let dir = out.path("");
    let mut earlier = Vec::new();
    for entry in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))? {
        let entry = entry.with_context(|| format!("reading {}", dir.display()))?;
        if !entry.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let name = entry.file_name().to_string_lossy().into_owned();
        if cases.iter().any(|c| c.setup.scenario.name == name) {
            continue;
        }
        if files.iter().any(|f| entry.path().join(f).exists()) {
            earlier.push(name);
        }
    }
    earlier.sort();
    Ok(earlier)
}

/// The paragraph of a report (and the line printed) that names the case folders of an earlier
/// run, or nothing when there are none.
pub fn earlier_note(earlier: &[String]) -> String {
    if earlier.is_empty() {
        return String::new();
    }
    let names: Vec<String> = earlier
        .iter()
        .map(|n| format!("`{}`", text::name(n)))
        .collect();
    format!(
        "Not from this run: the case folders {} hold the results of an earlier run, as it left them; this report does not cover them.\n",
        names.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    /// The `*.ron` files of `dir`, sorted.
    fn ron_files(dir: &Path) -> Result<Vec<PathBuf>> {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "ron"))
            .collect();
        paths.sort();
        Ok(paths)
    }

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    /// A copy of `scenarios/faults/baseline.ron` named `name` with `edit` applied, its
    /// relative paths made absolute.
    fn copy(dir: &Path, file: &str, edit: (&str, &str)) -> Result<PathBuf> {
        let source = root().join("scenarios/faults/baseline.ron");
        let text = std::fs::read_to_string(&source)?
            .replace(
                "\"../",
                &format!("\"{}/scenarios/faults/../", root().display()),
            )
            .replacen(edit.0, edit.1, 1);
        let path = dir.join(file);
        std::fs::write(&path, text)?;
        Ok(path)
    }

    #[test]
    fn every_shipped_case_loads_with_a_unique_plain_name_and_a_bounded_step_count() -> Result<()> {
        for folder in ["scenarios/square", "scenarios/faults"] {
            let paths = ron_files(&root().join(folder))?;
            assert!(paths.len() >= 2, "{folder}");
            let cases = load(&paths, "scenario", DEFAULT_MAX_STEPS)?;
            for case in &cases {
                let s = &case.setup.scenario;
                // The step count is the closed loop's: round(duration / h).
                let expected = (s.operator.duration() / s.control_interval_s).round();
                assert_eq!(case.steps as f64, expected, "{}", case.path.display());
                assert!(case.steps > 0);
            }
            let one = cases.iter().map(|c| c.steps).max().unwrap_or(0);
            let e = load(&paths, "scenario", one - 1)
                .expect_err("below the longest case")
                .to_string();
            assert!(e.contains("--max-steps"), "{e}");
        }
        Ok(())
    }

    #[test]
    fn duplicate_and_unsafe_names_are_refused_naming_both_files() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-cases-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        let a = copy(&dir, "a.ron", ("", ""))?;
        let b = copy(&dir, "b.ron", ("", ""))?;
        let e = load(&[a.clone(), b], "fault case", DEFAULT_MAX_STEPS)
            .expect_err("two of one name")
            .to_string();
        assert!(
            e.contains("a.ron") && e.contains("b.ron") && e.contains("both named \"baseline\""),
            "{e}"
        );
        for bad in ["..", ".", "tab\\tname"] {
            let path = copy(
                &dir,
                "bad.ron",
                ("name: \"baseline\"", &format!("name: \"{bad}\"")),
            )?;
            let e = format!(
                "{:#}",
                load(&[a.clone(), path], "scenario", DEFAULT_MAX_STEPS).expect_err(bad)
            );
            assert!(
                e.contains("bad.ron") && e.contains("plain folder name"),
                "{bad}: {e}"
            );
            assert!(!e.chars().any(char::is_control), "{e:?}");
        }
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// A folder of an earlier run's case is named as not from this run; this run's own case
    /// folders, folders without a case's files and plain files are not.
    #[test]
    fn earlier_case_folders_are_named() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-earlier-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let scenarios = dir.join("scenarios");
        std::fs::create_dir_all(&scenarios)?;
        let a = copy(&scenarios, "a.ron", ("", ""))?;
        let cases = load(&[a], "fault case", DEFAULT_MAX_STEPS)?;
        let out = OutputDir::lock(&dir.join("out"))?;
        for (folder, file) in [
            ("baseline", "report.json"),
            ("sensor_nan", "report.json"),
            ("end_stop", "trajectory.csv"),
            ("notes", "readme.txt"),
        ] {
            std::fs::create_dir_all(out.path(folder))?;
            std::fs::write(out.path(folder).join(file), "x")?;
        }
        std::fs::write(out.path("loose.csv"), "x")?;
        let files = ["report.json", "trajectory.csv"];
        let earlier = earlier_folders(&out, &cases, &files)?;
        assert_eq!(earlier, ["end_stop", "sensor_nan"]);
        let note = earlier_note(&earlier);
        assert!(note.contains("`end_stop`, `sensor_nan`") && note.contains("earlier run"));
        assert_eq!(earlier_note(&[]), "");
        drop(out);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
