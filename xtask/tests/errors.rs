//! `cargo xtask` with bad files and arguments: exit code 1, one line of error on stderr that
//! names the file and the field, and no summary left over from an earlier run.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("xtask-errors-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Runs xtask with `args` in the workspace root; returns (exit code, stderr).
fn xtask(args: &[&str]) -> (Option<i32>, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("xtask runs");
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

fn assert_one_line_error(args: &[&str], expected: &[&str]) {
    let (code, stderr) = xtask(args);
    assert_eq!(code, Some(1), "{args:?}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: not one line: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for e in expected {
        assert!(lines[0].contains(e), "{args:?}: `{e}` missing in: {stderr}");
    }
}

#[test]
fn bad_scenario_file() {
    let dir = temp_dir("square");
    let text = std::fs::read_to_string(root().join("scenarios/square/nominal.ron"))
        .expect("nominal")
        .replace("control_interval_s: 0.02", "control_interval_s: \"fast\"")
        .replace(
            "\"../",
            &format!("\"{}/scenarios/square/../", root().display()),
        );
    let path = dir.join("bad.ron");
    std::fs::write(&path, text).expect("write");
    let path = path.display().to_string();
    let out = dir.join("out").display().to_string();
    assert_one_line_error(
        &["square", "--scenario", &path, "--out", &out],
        &["bad.ron", "field `control_interval_s`", "Expected float"],
    );
}

#[test]
fn bad_fault_case_leaves_no_report() {
    let dir = temp_dir("faults");
    let cases = dir.join("cases");
    std::fs::create_dir_all(&cases).expect("dir");
    let text = std::fs::read_to_string(root().join("scenarios/faults/sensor_nan.ron"))
        .expect("case")
        .replace("SensorNan(cylinder: 3)", "SensorNan(cylinder: 0)")
        .replace(
            "\"../",
            &format!("\"{}/scenarios/faults/../", root().display()),
        );
    std::fs::write(cases.join("sensor_nan.ron"), text).expect("write");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    std::fs::write(out.join("report.md"), "# stale").expect("stale");
    assert_one_line_error(
        &[
            "faults",
            "--scenarios",
            &cases.display().to_string(),
            "--out",
            &out.display().to_string(),
        ],
        &[
            "sensor_nan.ron",
            "faults[0].kind.SensorNan.cylinder",
            "1 to 4",
        ],
    );
    assert!(!out.join("report.md").exists(), "a stale report survived");
}

#[test]
fn design_that_is_not_trajectories() {
    let dir = temp_dir("morris");
    let fixtures = root().join("crates/sensitivity/tests/fixtures/salib");
    let design = std::fs::read_to_string(fixtures.join("design.csv")).expect("design");
    let mut lines: Vec<&str> = design.lines().collect();
    lines.swap(2, 3);
    let bad = dir.join("design.csv");
    std::fs::write(&bad, lines.join("\n")).expect("write");
    assert_one_line_error(
        &[
            "morris",
            "analyze",
            "--problem",
            &fixtures.join("problem.ron").display().to_string(),
            "--design",
            &bad.display().to_string(),
            "--outputs",
            &fixtures.join("outputs.csv").display().to_string(),
        ],
        &[
            "design.csv",
            "not a set of Morris trajectories",
            "trajectory 1",
        ],
    );
}

#[test]
fn bad_design_cell() {
    let dir = temp_dir("cell");
    let fixtures = root().join("crates/sensitivity/tests/fixtures/salib");
    let design = std::fs::read_to_string(fixtures.join("design.csv"))
        .expect("design")
        .replacen(",0.5\n", ",half\n", 1);
    let bad = dir.join("design.csv");
    std::fs::write(&bad, design).expect("write");
    assert_one_line_error(
        &[
            "morris",
            "analyze",
            "--problem",
            &fixtures.join("problem.ron").display().to_string(),
            "--design",
            &bad.display().to_string(),
            "--outputs",
            &fixtures.join("outputs.csv").display().to_string(),
        ],
        &["design.csv", "line 2", "column 'x4'", "half"],
    );
}

#[test]
fn missing_step_file_removes_the_stale_summary() {
    let dir = temp_dir("step");
    std::fs::write(dir.join("summary.json"), "{}").expect("stale");
    assert_one_line_error(
        &[
            "step",
            "--params",
            "/nonexistent/step.ron",
            "--out",
            &dir.display().to_string(),
        ],
        &["/nonexistent/step.ron"],
    );
    assert!(
        !dir.join("summary.json").exists(),
        "a stale summary survived"
    );
}

#[test]
fn bad_robot_file() {
    let dir = temp_dir("robot");
    let text = std::fs::read_to_string(root().join("scenarios/robot/dxr.ron"))
        .expect("robot")
        .replacen("mass: 50.0", "mass: -50.0", 1);
    let path = dir.join("robot.ron");
    std::fs::write(&path, text).expect("write");
    assert_one_line_error(
        &[
            "workspace",
            "--robot",
            &path.display().to_string(),
            "--out",
            &dir.join("out").display().to_string(),
        ],
        &["robot.ron", "links[0].mass", "-50"],
    );
}

#[test]
fn bad_argument_values() {
    assert_one_line_error(
        &["faults", "--recovered-error-mm=-1", "--case", "baseline"],
        &["--recovered-error-mm", "-1"],
    );
    assert_one_line_error(
        &["step", "--set", "tau_v=slow"],
        &["--set tau_v=slow", "not a number"],
    );
}

#[test]
fn unknown_argument_is_one_line_with_exit_code_2() {
    let (code, stderr) = xtask(&["faults", "--cases", "x"]);
    assert_eq!(code, Some(2), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains("--cases"),
        "{stderr}"
    );
}

/// Runs xtask with `args`, failing the test if it takes longer than `seconds` (a command that
/// reads a device or allocates without bound would hang here); returns (exit code, stderr).
fn xtask_within(args: &[&str], seconds: u64) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("xtask starts");
    let started = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            let mut stderr = String::new();
            if let Some(mut pipe) = child.stderr.take() {
                use std::io::Read;
                let _ = pipe.read_to_string(&mut stderr);
            }
            return (status.code(), stderr);
        }
        if started.elapsed().as_secs() > seconds {
            let _ = child.kill();
            panic!("{args:?} still running after {seconds} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

fn assert_one_line_error_within(args: &[&str], expected: &[&str]) -> String {
    let (code, stderr) = xtask_within(args, 60);
    assert_eq!(code, Some(1), "{args:?}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: not one line: {stderr}");
    for e in expected {
        assert!(lines[0].contains(e), "{args:?}: `{e}` missing in: {stderr}");
    }
    lines[0].to_owned()
}

/// A copy of a scenario of `scenarios/` with `edits` (from, to) applied and its relative paths
/// made absolute, written as `dir/name`.
fn scenario_copy(source: &str, dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let folder = Path::new(source).parent().expect("a folder");
    let mut text = std::fs::read_to_string(root().join(source))
        .expect("scenario")
        .replace(
            "\"../",
            &format!("\"{}/{}/../", root().display(), folder.display()),
        );
    for (from, to) in edits {
        assert!(text.contains(from), "{source} has no {from:?}");
        text = text.replacen(from, to, 1);
    }
    std::fs::create_dir_all(dir).expect("dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    path
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// Every command checks the size of its work against a stated limit before it allocates or
/// writes: one line naming the setting and the limit, exit code 1, nothing written.
#[test]
fn work_beyond_its_limit_is_refused_before_anything_runs() {
    let dir = temp_dir("limits");
    let out = dir.join("out");
    let out_s = out.display().to_string();
    // A denormal control interval (the IK's interval must equal it).
    let denormal = scenario_copy(
        "scenarios/square/nominal.ron",
        &dir,
        "denormal.ron",
        &[
            ("control_interval_s: 0.02", "control_interval_s: 5e-324"),
            ("interval: 0.02", "interval: 5e-324"),
        ],
    );
    assert_one_line_error_within(
        &[
            "square",
            "--scenario",
            &denormal.display().to_string(),
            "--out",
            &out_s,
        ],
        &[
            // Refused by the controller's own domain check (h >= 1e-6 s) before the step
            // count is even computed; the segments below reach the step limit.
            "denormal.ron",
            "control_interval_s",
            "5e-324",
            "1e-6",
        ],
    );
    // Segments of 1e300 s.
    let long = scenario_copy(
        "scenarios/faults/baseline.ron",
        &dir,
        "long.ron",
        &[(
            "(duration_s: 2.0, velocity: (0.1, 0.0, 0.0))",
            "(duration_s: 1e300, velocity: (0.1, 0.0, 0.0))",
        )],
    );
    let line = assert_one_line_error_within(
        &[
            "square",
            "--scenario",
            &long.display().to_string(),
            "--out",
            &out_s,
        ],
        &["long.ron", "control_interval_s", "e301", "--max-steps"],
    );
    assert!(line.len() < 400, "{line}");
    // The limit can be raised: the same file with --max-steps 1 fails on the baseline's 300.
    let baseline = scenario_copy("scenarios/faults/baseline.ron", &dir, "baseline.ron", &[]);
    assert_one_line_error_within(
        &[
            "square",
            "--scenario",
            &baseline.display().to_string(),
            "--out",
            &out_s,
            "--max-steps",
            "299",
        ],
        &["at most 299 control intervals", "it gives 300"],
    );
    // A step test sampled every 1e-8 s: refused, and no step.csv begun.
    let params = dir.join("step.ron");
    std::fs::write(
        &params,
        std::fs::read_to_string(root().join("scenarios/hydraulics/step_test.ron"))
            .expect("step test")
            .replace("sample_interval: 0.001,", "sample_interval: 1e-8,"),
    )
    .expect("write");
    let step_out = dir.join("step");
    assert_one_line_error_within(
        &[
            "step",
            "--params",
            &params.display().to_string(),
            "--out",
            &step_out.display().to_string(),
        ],
        &[
            "sample_interval",
            "1e-8",
            "max_samples = 1000000",
            "300000001",
            "--max-samples",
        ],
    );
    assert!(
        !files_in(&step_out).iter().any(|f| f.contains("step")),
        "{:?}",
        files_in(&step_out)
    );
    // Raising the sample limit hits the output limit: 300 million rows of CSV.
    assert_one_line_error_within(
        &[
            "step",
            "--params",
            &params.display().to_string(),
            "--out",
            &step_out.display().to_string(),
            "--max-samples",
            "400000000",
        ],
        &["step.csv would take about", "MB", "--max-output-mb"],
    );
    // A workspace grid of 1e5 per axis.
    assert_one_line_error_within(
        &[
            "workspace",
            "--per-axis",
            "100000",
            "--out",
            &dir.join("ws").display().to_string(),
        ],
        &[
            "--per-axis 100000",
            "1e20 configurations",
            "1000000",
            "--max-samples",
        ],
    );
    // A Morris design of 1e10 trajectories.
    assert_one_line_error_within(
        &[
            "morris",
            "sample",
            "--problem",
            "scenarios/morris/sobol_g.ron",
            "--r",
            "10000000000",
        ],
        &[
            "trajectories",
            "110000000000 runs",
            "max_runs = 1000000",
            "--max-runs",
        ],
    );
    // Bootstrap work.
    let fixtures = root().join("crates/sensitivity/tests/fixtures/salib");
    assert_one_line_error_within(
        &[
            "morris",
            "analyze",
            "--problem",
            &fixtures.join("problem.ron").display().to_string(),
            "--design",
            &fixtures.join("design.csv").display().to_string(),
            "--outputs",
            &fixtures.join("outputs.csv").display().to_string(),
            "--resamples",
            "1000000000",
        ],
        &["--resamples 1000000000", "bootstrap draws", "--max-draws"],
    );
}

/// Only regular files are read: a character device as the robot, the step test, a design or
/// outputs is refused at once (it would be read forever), naming the path.
#[test]
fn devices_are_refused_as_input_files() {
    let dir = temp_dir("devices");
    let fixtures = root().join("crates/sensitivity/tests/fixtures/salib");
    let problem = fixtures.join("problem.ron").display().to_string();
    let design = fixtures.join("design.csv").display().to_string();
    for args in [
        vec!["workspace", "--robot", "/dev/zero", "--out"],
        vec!["step", "--params", "/dev/zero", "--out"],
        vec![
            "morris",
            "analyze",
            "--problem",
            &problem,
            "--design",
            "/dev/zero",
            "--outputs",
            &design,
            "--plots",
        ],
        vec![
            "morris",
            "analyze",
            "--problem",
            &problem,
            "--design",
            &design,
            "--outputs",
            "/dev/zero",
            "--plots",
        ],
    ] {
        let out = dir.join(args[0]).display().to_string();
        let mut args = args.clone();
        args.push(&out);
        assert_one_line_error_within(&args, &["/dev/zero", "not a regular file"]);
    }
}

/// A scenario's name is a folder name: `..` would write into the parent of --out.
#[test]
fn a_scenario_name_cannot_leave_the_output_folder() {
    let dir = temp_dir("names");
    let out = dir.join("out");
    let up = scenario_copy(
        "scenarios/faults/baseline.ron",
        &dir,
        "up.ron",
        &[("name: \"baseline\"", "name: \"..\"")],
    );
    assert_one_line_error_within(
        &[
            "square",
            "--scenario",
            &up.display().to_string(),
            "--out",
            &out.display().to_string(),
        ],
        &["up.ron", "`name`", "folder name"],
    );
    assert!(!dir.join("trajectory.csv").exists() && !dir.join("summary.json").exists());
    // A NUL in a name is shown escaped, never raw.
    let nul = scenario_copy(
        "scenarios/faults/baseline.ron",
        &dir,
        "nul.ron",
        &[("name: \"baseline\"", "name: \"a\\0b\"")],
    );
    let line = assert_one_line_error_within(
        &[
            "square",
            "--scenario",
            &nul.display().to_string(),
            "--out",
            &out.display().to_string(),
        ],
        &["nul.ron", "a\\0b"],
    );
    assert!(!line.contains('\0'), "{line:?}");
}

/// `--all` and `faults` check every file before running any: two cases of one name, or a bad
/// file after a good one, stop the command before the good one runs.
#[test]
fn every_case_is_checked_before_any_runs() {
    let dir = temp_dir("all");
    let cases = dir.join("cases");
    scenario_copy("scenarios/faults/baseline.ron", &cases, "a.ron", &[]);
    scenario_copy("scenarios/faults/baseline.ron", &cases, "b.ron", &[]);
    let out = dir.join("out");
    for command in ["square", "faults"] {
        let flag = if command == "square" {
            "--all"
        } else {
            "--no-comparison"
        };
        assert_one_line_error_within(
            &[
                command,
                flag,
                "--scenarios",
                &cases.display().to_string(),
                "--out",
                &out.display().to_string(),
            ],
            &["a.ron", "b.ron", "both named \"baseline\""],
        );
        assert!(
            !out.join("baseline").join("trajectory.csv").exists(),
            "{command} ran a case"
        );
    }
    std::fs::remove_file(cases.join("b.ron")).expect("remove");
    scenario_copy(
        "scenarios/faults/baseline.ron",
        &cases,
        "z.ron",
        &[
            ("name: \"baseline\"", "name: \"late\""),
            ("control_interval_s: 0.02", "control_interval_s: -1.0"),
        ],
    );
    assert_one_line_error_within(
        &[
            "square",
            "--all",
            "--scenarios",
            &cases.display().to_string(),
            "--out",
            &out.display().to_string(),
        ],
        &["z.ron", "control_interval_s"],
    );
    assert!(
        !out.join("baseline").join("trajectory.csv").exists(),
        "a.ron ran before z.ron was checked"
    );
}

/// A large number in a message is printed in scientific notation, not with 300 digits.
#[test]
fn large_numbers_in_messages_are_short() {
    let dir = temp_dir("numbers");
    let path = scenario_copy(
        "scenarios/faults/baseline.ron",
        &dir,
        "huge.ron",
        &[("control_interval_s: 0.02", "control_interval_s: 1e300")],
    );
    let line = assert_one_line_error_within(
        &[
            "square",
            "--scenario",
            &path.display().to_string(),
            "--out",
            &dir.join("o").display().to_string(),
        ],
        &["huge.ron", "1e300"],
    );
    assert!(line.len() < 300, "{line}");
}

/// A spike of 1e300 m in a fault case: the case runs (the supervisor rejects the samples) and
/// the report describes the fault in exponent form with its sign, as every offset is written
/// (`+50 mm`), not with 300 digits.
#[test]
fn a_spike_of_1e300_is_reported_in_exponent_form() {
    let dir = temp_dir("spike");
    let cases = dir.join("cases");
    scenario_copy(
        "scenarios/faults/sensor_spike.ron",
        &cases,
        "sensor_spike.ron",
        &[("offset_m: 0.05", "offset_m: 1e300")],
    );
    let out = dir.join("out");
    let (code, stderr) = xtask_within(
        &[
            "faults",
            "--scenarios",
            &cases.display().to_string(),
            "--no-comparison",
            "--out",
            &out.display().to_string(),
        ],
        600,
    );
    assert_eq!(code, Some(0), "{stderr}");
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(
        report.contains("length sensor 3 offset by +1e303 mm"),
        "{report}"
    );
    let longest_digits = report
        .split(|c: char| !c.is_ascii_digit())
        .map(str::len)
        .max()
        .unwrap_or(0);
    assert!(longest_digits < 22, "a number of {longest_digits} digits");
}

/// `--seed -1` is a seed (the bits of -1 as a signed 64-bit integer): it draws the design of
/// seed 18446744073709551615, not "unexpected argument"; a negative count is refused naming the
/// flag and its range.
#[test]
fn negative_seed_is_a_seed() {
    let dir = temp_dir("seed");
    let design = |seed: &str, name: &str| {
        let path = dir.join(name);
        let (code, stderr) = xtask(&[
            "morris",
            "sample",
            "--problem",
            "scenarios/morris/sobol_g.ron",
            "--r",
            "3",
            "--seed",
            seed,
            "--out",
            &path.display().to_string(),
        ]);
        assert_eq!(code, Some(0), "--seed {seed}: {stderr}");
        std::fs::read_to_string(path).expect("the design")
    };
    let negative = design("-1", "minus_one.csv");
    assert_eq!(negative, design("18446744073709551615", "max.csv"));
    assert_ne!(negative, design("42", "default.csv"));
    assert!(negative.lines().count() > 3);
    let (code, stderr) = xtask(&[
        "morris",
        "sample",
        "--problem",
        "scenarios/morris/sobol_g.ron",
        "--r",
        "-1",
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].contains("'-1'") && lines[0].contains("--r") && lines[0].contains("from 1 to"),
        "{stderr}"
    );
}

/// Outputs of +-1e308: the effects are beyond f64, so their results are null, and a warning on
/// stderr (and in the JSON) says so instead of silent nulls; the command succeeds.
#[test]
fn outputs_beyond_the_f64_range_are_warned_about() {
    let dir = temp_dir("overflow");
    let fixtures = root().join("crates/sensitivity/tests/fixtures/salib");
    let design = std::fs::read_to_string(fixtures.join("design.csv")).expect("design");
    let rows = design
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .count()
        - 1;
    let mut outputs = String::from("y\n");
    for row in 0..rows {
        outputs.push_str(if row % 2 == 0 { "1e308\n" } else { "-1e308\n" });
    }
    let path = dir.join("outputs.csv");
    std::fs::write(&path, outputs).expect("write");
    let output = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["morris", "analyze", "--problem"])
        .arg(fixtures.join("problem.ron"))
        .arg("--design")
        .arg(fixtures.join("design.csv"))
        .arg("--outputs")
        .arg(&path)
        .current_dir(root())
        .output()
        .expect("xtask runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let warning = stderr
        .lines()
        .find(|l| l.starts_with("warning: "))
        .unwrap_or_else(|| panic!("no warning: {stderr}"));
    for needle in [
        "metric 'y'",
        "e308",
        "beyond the largest f64",
        "null",
        "divide the outputs",
    ] {
        assert!(warning.contains(needle), "`{needle}` missing in: {warning}");
    }
    let json: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("the JSON report on stdout");
    let warnings = json["warnings"].as_array().expect("warnings in the JSON");
    assert_eq!(warnings.len(), 1, "{json}");
    assert_eq!(
        format!("warning: {}", warnings[0].as_str().unwrap_or_default()),
        warning
    );
}

/// Waits until `done()` holds, failing the test after `seconds`.
fn wait_for(what: &str, seconds: u64, done: impl Fn() -> bool) {
    let started = std::time::Instant::now();
    while !done() {
        assert!(
            started.elapsed().as_secs() < seconds,
            "waited {seconds} s for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// `square --all` interrupted part-way: the previous report and every file of the previous
/// cases are gone before the first case runs, so nothing stale looks current; what is there is
/// complete (written under a partial name and renamed), and no summary claims a finished run.
#[test]
fn an_interrupted_run_leaves_nothing_stale_that_looks_current() {
    let dir = temp_dir("interrupted");
    let cases = dir.join("cases");
    scenario_copy("scenarios/square/nominal.ron", &cases, "a.ron", &[]);
    scenario_copy(
        "scenarios/square/nominal.ron",
        &cases,
        "b.ron",
        &[("name: \"nominal\"", "name: \"second\"")],
    );
    let out = dir.join("out");
    for (path, text) in [
        ("report.md", "# old report"),
        ("nominal/summary.json", "{}"),
        ("nominal/xz_path.png", "old"),
        ("second/summary.json", "{}"),
        ("second/pressures.png", "old"),
    ] {
        std::fs::create_dir_all(out.join(path).parent().expect("folder")).expect("dir");
        std::fs::write(out.join(path), text).expect("stale");
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["square", "--all", "--scenarios"])
        .arg(&cases)
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("xtask starts");
    // The stale files go before the first case runs; the run is then stopped in its first case.
    wait_for("the stale files to go", 60, || {
        !out.join("second/pressures.png").exists() && !out.join("report.md").exists()
    });
    child.kill().expect("kill");
    let _ = child.wait();
    for stale in [
        "report.md",
        "nominal/summary.json",
        "nominal/xz_path.png",
        "second/summary.json",
        "second/pressures.png",
    ] {
        assert!(!out.join(stale).exists(), "{stale} survived");
    }
    for case in ["nominal", "second"] {
        for name in files_in(&out.join(case)) {
            assert!(
                name.contains(".partial.") || name != "summary.json",
                "{case}/{name}: a summary of an unfinished case"
            );
        }
    }
}

/// Two runs into the same output folder at once: the second is refused with one line naming the
/// folder (exit 1) while the first holds it, and the first finishes with complete files.
#[test]
fn two_runs_into_one_folder_at_once_do_not_both_succeed() {
    let dir = temp_dir("concurrent");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    // The first run removes this stale summary once it holds the folder.
    std::fs::write(out.join("report.md"), "# stale").expect("stale");
    let scenario = scenario_copy("scenarios/square/nominal.ron", &dir, "nominal.ron", &[]);
    let first = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["square", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("xtask starts");
    wait_for("the first run to hold the folder", 60, || {
        !out.join("report.md").exists()
    });
    let (code, stderr) = xtask_within(
        &[
            "square",
            "--scenario",
            &scenario.display().to_string(),
            "--out",
            &out.display().to_string(),
        ],
        60,
    );
    let first = first.wait_with_output().expect("the first run ends");
    assert_eq!(code, Some(1), "the second run: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].contains(&out.display().to_string()) && lines[0].contains("another run"),
        "{stderr}"
    );
    assert!(
        first.status.success(),
        "the first run: {}",
        String::from_utf8_lossy(&first.stderr)
    );
    let summary = std::fs::read_to_string(out.join("nominal/summary.json")).expect("summary");
    assert!(summary.trim_end().ends_with('}'), "{summary}");
    let csv = std::fs::read_to_string(out.join("nominal/trajectory.csv")).expect("csv");
    let widths: Vec<usize> = csv.lines().map(|l| l.split(',').count()).collect();
    assert!(
        widths.len() > 100 && widths.iter().all(|w| *w == widths[0]),
        "a torn CSV"
    );
    assert!(
        !files_in(&out.join("nominal"))
            .iter()
            .any(|f| f.contains(".partial"))
    );
}

/// A control character in a name from a file is printed escaped.
#[test]
fn control_characters_in_names_are_escaped_in_messages() {
    let dir = temp_dir("escape");
    let fixtures = root().join("crates/sensitivity/tests/fixtures/salib");
    let outputs = dir.join("outputs.csv");
    std::fs::write(&outputs, "ok,bad\u{0}\u{1b}[2Jname\n1,x\n").expect("write");
    let line = assert_one_line_error_within(
        &[
            "morris",
            "analyze",
            "--problem",
            &fixtures.join("problem.ron").display().to_string(),
            "--design",
            &fixtures.join("design.csv").display().to_string(),
            "--outputs",
            &outputs.display().to_string(),
        ],
        &["outputs.csv, line 2", "column 'bad\\0\\u{1b}[2Jname'"],
    );
    assert!(!line.chars().any(char::is_control), "{line:?}");
}

#[test]
fn bad_robustness_problems_and_sizes_are_one_line() {
    let dir = temp_dir("robustness");
    let small = std::fs::read_to_string(root().join("scenarios/robustness/small.ron"))
        .expect("small.ron")
        .replace(
            "\"short_square.ron\"",
            &format!(
                "\"{}/scenarios/robustness/short_square.ron\"",
                root().display()
            ),
        );
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).expect("write");
        path.display().to_string()
    };
    let out = dir.join("out").display().to_string();
    let unknown = write("unknown.ron", small.replace("\"c_l.2\"", "\"c_l.7\""));
    assert_one_line_error(
        &["robustness", "--problem", &unknown, "--out", &out],
        &["unknown.ron", "c_l.7", "tool_mass"],
    );
    let negative = write(
        "negative.ron",
        small.replace("min: 50.0, max: 150.0", "min: -50.0, max: 150.0"),
    );
    assert_one_line_error(
        &["robustness", "--problem", &negative, "--out", &out],
        &["tool_mass", "-50"],
    );
    let good = write("good.ron", small);
    assert_one_line_error(
        &[
            "robustness",
            "--problem",
            &good,
            "--r",
            "10",
            "--samples",
            "20",
            "--max-runs",
            "60",
            "--out",
            &out,
        ],
        &["70 runs", "--max-runs"],
    );
    assert!(!dir.join("out").join("robustness.json").exists());
    std::fs::remove_dir_all(&dir).expect("clean up");
}
