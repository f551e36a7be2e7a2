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
