//! Every input file of the workspace with the mistakes people make: a missing field, an unknown
//! field, a wrong type, a negative or zero physical quantity, an inconsistent geometry, a design
//! whose rows do not form trajectories. Each gives one line of error naming the file, the field
//! (with line and column where the parser knows them) and what was expected.

use std::path::{Path, PathBuf};

use sim_harness::arm_kinematics::Robot;
use sim_harness::hydro_model::HydraulicParameters;
use sim_harness::scenario::{Scenario, Setup};
use sim_harness::sensitivity::files;
use sim_harness::sensitivity::morris::Trajectories;
use sim_harness::sensitivity::{ParameterSpace, Table};
use sim_harness::step::StepTestParameters;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(relative: &str) -> String {
    std::fs::read_to_string(root().join(relative)).unwrap_or_else(|e| panic!("{relative}: {e}"))
}

/// A file of its own in the system's temporary folder.
fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bad-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    path
}

/// Asserts a one-line error that contains every one of `expected` (`SHOW_ERRORS=1` prints them).
fn check(what: &str, error: Option<String>, expected: &[&str]) {
    let message = error.unwrap_or_else(|| panic!("{what}: accepted"));
    if std::env::var_os("SHOW_ERRORS").is_some() {
        eprintln!("{what}: {message}");
    }
    assert!(
        !message.contains('\n'),
        "{what}: more than one line: {message}"
    );
    for e in expected {
        assert!(message.contains(e), "{what}: `{e}` missing in: {message}");
    }
}

fn changed(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "`{from}` is not in the file");
    text.replacen(from, to, 1)
}

#[test]
fn robot_files() {
    let good = read("scenarios/robot/dxr.ron");
    let load = |name: &str, text: &str| {
        let path = temp_file(name, text);
        Robot::load(&path).err().map(|e| e.to_string())
    };
    assert_eq!(load("robot_ok.ron", &good), None);
    let home = good
        .lines()
        .find(|l| l.trim_start().starts_with("home_lengths:"))
        .expect("home line");
    check(
        "missing",
        load("robot_missing.ron", &changed(&good, home, "")),
        &["robot_missing.ron", "missing field", "home_lengths", ":"],
    );
    check(
        "unknown",
        load(
            "robot_unknown.ron",
            &changed(&good, "gravity: 9.81", "gravity_m_s2: 9.81"),
        ),
        &[
            "robot_unknown.ron",
            "gravity_m_s2",
            "expected one of",
            "gravity",
        ],
    );
    check(
        "wrong type",
        load(
            "robot_type.ron",
            &changed(&good, "gravity: 9.81", "gravity: \"9.81\""),
        ),
        &[
            "robot_type.ron",
            "Expected float",
            "field `gravity`",
            "found `\"9.81\"`",
        ],
    );
    check(
        "negative",
        load(
            "robot_negative.ron",
            &changed(&good, "length: 1.75", "length: -1.75"),
        ),
        &["robot_negative.ron", "links[0].length", "-1.75", "> 0"],
    );
    check(
        "zero",
        load(
            "robot_zero.ron",
            &changed(&good, "gravity: 9.81", "gravity: 0.0"),
        ),
        &["robot_zero.ron", "gravity", "0", "> 0"],
    );
    check(
        "a base 1e300 m high",
        load(
            "robot_tall.ron",
            &changed(&good, "height: 0.75", "height: 1e300"),
        ),
        &["robot_tall.ron", "base.height", "1e300", "100 m"],
    );
    check(
        "inconsistent geometry",
        load(
            "robot_geometry.ron",
            &changed(&good, "b: 0.4940", "b: 4.940"),
        ),
        &["robot_geometry.ron", "linkages.joint1", "closes only for"],
    );
    check(
        "stroke",
        load(
            "robot_stroke.ron",
            &changed(
                &good,
                "length_min: 0.75, length_max: 1.31",
                "length_min: 1.31, length_max: 0.75",
            ),
        ),
        &["robot_stroke.ron", "linkages.joint1.length"],
    );
    check(
        "missing file",
        Robot::load(Path::new("/nonexistent/robot.ron"))
            .err()
            .map(|e| e.to_string()),
        &["/nonexistent/robot.ron"],
    );
}

#[test]
fn hydraulics_files() {
    let good = read("scenarios/hydraulics/arm.ron");
    let load = |name: &str, text: &str| {
        let path = temp_file(name, text);
        HydraulicParameters::from_ron_file(&path)
            .err()
            .map(|e| e.to_string())
    };
    assert_eq!(load("arm_ok.ron", &good), None);
    check(
        "missing",
        load("arm_missing.ron", &changed(&good, "density: 850.0,", "")),
        &[
            "arm_missing.ron",
            "missing field",
            "density",
            "FluidParameters",
        ],
    );
    check(
        "unknown",
        load(
            "arm_unknown.ron",
            &changed(&good, "bulk_modulus:", "bulk_modulus_pa:"),
        ),
        &["arm_unknown.ron", "bulk_modulus_pa", "expected"],
    );
    check(
        "wrong type",
        load(
            "arm_type.ron",
            &changed(&good, "density: 850.0", "density: true"),
        ),
        &[
            "arm_type.ron",
            "Expected float",
            "field `fluid.density`",
            "found `true`",
        ],
    );
    check(
        "negative",
        load(
            "arm_negative.ron",
            &changed(&good, "density: 850.0", "density: -850.0"),
        ),
        &["arm_negative.ron", "fluid.density", "-850", "> 0"],
    );
    check(
        "zero",
        load(
            "arm_zero.ron",
            &changed(&good, "stroke: 0.56,", "stroke: 0.0,"),
        ),
        &["arm_zero.ron", "actuators[0].cylinder.stroke", "> 0"],
    );
    check(
        "a piston of 1e12 kg",
        load(
            "arm_piston.ron",
            &changed(&good, "piston_mass: 10.0", "piston_mass: 1e12"),
        ),
        &[
            "arm_piston.ron",
            "actuators[0].cylinder.piston_mass",
            "1e4 kg",
        ],
    );
    check(
        "a valve of 1e-12 s",
        load(
            "arm_valve.ron",
            &changed(&good, "time_constant: 0.125", "time_constant: 1e-12"),
        ),
        &[
            "arm_valve.ron",
            "actuators[0].valve.time_constant",
            "1e-4 s",
        ],
    );
    check(
        "a pump of 1e12 Pa",
        load(
            "arm_pump.ron",
            &changed(
                &good,
                "max_supply_pressure: 28000000.0",
                "max_supply_pressure: 1e12",
            ),
        ),
        &["arm_pump.ron", "pump.max_supply_pressure", "1000 bar"],
    );
    check(
        "inconsistent areas",
        load(
            "arm_areas.ron",
            &changed(&good, "rod_side_area: 0.001348", "rod_side_area: 0.002"),
        ),
        &[
            "arm_areas.ron",
            "actuators[0].cylinder.rod_side_area",
            "smaller than cap_area",
        ],
    );
}

/// Loads `text` as the scenario file `nominal.ron` in a folder of its own, its robot and
/// hydraulics files by absolute path.
fn setup_error(text: &str) -> Option<String> {
    let square = root().join("scenarios/square");
    let text = text.replace("\"../", &format!("\"{}/../", square.display()));
    let path = temp_file("nominal.ron", &text);
    // The same text through the in-memory parser names its source too.
    if let Err(e) = Scenario::from_ron_str(&text, "nominal.ron") {
        assert!(e.to_string().contains("nominal.ron"), "{e}");
    }
    Setup::load(&path).err().map(|e| e.to_string())
}

#[test]
fn scenario_files() {
    let good = read("scenarios/square/nominal.ron");
    assert_eq!(setup_error(&good), None);
    check(
        "missing",
        setup_error(&changed(&good, "    control_interval_s: 0.02,\n", "")),
        &["nominal.ron", "missing field", "control_interval_s"],
    );
    check(
        "unknown",
        setup_error(&changed(&good, "side_m: 0.8", "side: 0.8")),
        &["nominal.ron", "side", "expected one of", "side_m"],
    );
    check(
        "wrong type",
        setup_error(&changed(&good, "speed_m_s: 0.1", "speed_m_s: fast")),
        &["nominal.ron", "field `operator.Square.speed_m_s`"],
    );
    check(
        "zero",
        setup_error(&changed(
            &good,
            "control_interval_s: 0.02",
            "control_interval_s: 0.0",
        )),
        &["nominal.ron", "control_interval_s", "positive"],
    );
    check(
        "negative",
        setup_error(&changed(&good, "side_m: 0.8", "side_m: -0.8")),
        &["nominal.ron", "operator.side_m", "-0.8", "positive"],
    );
    check(
        "inconsistent intervals",
        setup_error(&changed(
            &good,
            "        interval: 0.02,",
            "        interval: 0.01,",
        )),
        &["nominal.ron", "ik.interval", "control_interval_s"],
    );
    check(
        "outside the stroke",
        setup_error(&changed(
            &good,
            "    control_interval_s: 0.02,",
            "    initial_lengths_m: Some((2.0, 1.5, 1.0, 0.7)),\n    control_interval_s: 0.02,",
        )),
        &["nominal.ron", "initial_lengths_m[0]", "stroke"],
    );
    check(
        "robot file",
        setup_error(&changed(&good, "../robot/dxr.ron", "../hydraulics/arm.ron")),
        &["arm.ron", "Unexpected field named `fluid`"],
    );
    check(
        "bad fault",
        setup_error(&changed(
            &good,
            "    external_force: Gravity,",
            "    external_force: Gravity,\n    faults: [(start_s: 1.0, kind: SensorNan(cylinder: 7))],",
        )),
        &[
            "nominal.ron",
            "faults[0].kind.SensorNan.cylinder",
            "7",
            "1 to 4",
        ],
    );
    check(
        "bad supervisor",
        setup_error(&changed(
            &good,
            "    external_force: Gravity,",
            "    external_force: Gravity,\n    supervisor: (recovery_s: -1.0),",
        )),
        &["nominal.ron", "supervisor.recovery_s", "-1"],
    );
    check(
        "bad unified controller",
        setup_error(&changed(
            &good,
            "    external_force: Gravity,",
            "    external_force: Gravity,\n    controller: Unified((disturbance_gain: 1.5)),",
        )),
        &[
            "nominal.ron",
            "controller.disturbance_gain",
            "1.5",
            "[0, 1]",
        ],
    );
    check(
        "no input weight at all",
        setup_error(
            &changed(&good, "input_weight: 1.0,", "input_weight: 0.0,").replacen(
                "rate_weight: 1000000.0,",
                "rate_weight: 0.0,",
                1,
            ),
        ),
        &["nominal.ron", "mpc.input_weight + mpc.rate_weight", "> 0"],
    );
    check(
        "a payload the machine cannot hold",
        setup_error(&changed(
            &good,
            "    external_force: Gravity,",
            "    external_force: Gravity,\n    faults: [(start_s: 1.0, kind: ToolLoad(mass_kg: 3000.0))],",
        )),
        &[
            "nominal.ron",
            "faults[0].kind.ToolLoad.mass_kg",
            "3000",
            "port relief",
        ],
    );
    // A 30 bar pump cannot lift the arm (its boom holds it at about 60 bar at home).
    let weak = temp_file(
        "arm_weak_pump.ron",
        &changed(
            &read("scenarios/hydraulics/arm.ron"),
            "max_supply_pressure: 28000000.0",
            "max_supply_pressure: 3000000.0",
        ),
    );
    check(
        "a pump that cannot lift the arm",
        setup_error(&changed(
            &good,
            "\"../hydraulics/arm.ron\"",
            &format!("{:?}", weak.display().to_string()),
        )),
        &[
            "nominal.ron",
            "pump.max_supply_pressure",
            "arm_weak_pump.ron",
            "cylinder 1",
            "30 bar",
        ],
    );
    check(
        "unknown unified setting",
        setup_error(&changed(
            &good,
            "    external_force: Gravity,",
            "    external_force: Gravity,\n    controller: Unified((task_weights: (1.0, 1.0, 1.0))),",
        )),
        &["nominal.ron", "task_weights", "task_weight"],
    );
}

#[test]
fn step_test_files() {
    let good = read("scenarios/hydraulics/step_test.ron");
    let load = |text: &str| {
        StepTestParameters::from_ron_str(text, "step_test.ron")
            .err()
            .map(|e| e.to_string())
    };
    assert_eq!(load(&good), None);
    check(
        "wrong type",
        load(&changed(
            &good,
            "bulk_modulus: 1000000000.0",
            "bulk_modulus: [1]",
        )),
        &["step_test.ron", "field `system.fluid.bulk_modulus`"],
    );
    check(
        "negative",
        load(&changed(&good, "density: 850.0", "density: -1.0")),
        &["step_test.ron", "fluid.density", "-1"],
    );
}

#[test]
fn morris_problem_files() {
    let good = read("scenarios/morris/thesis_table_3_1.ron");
    let load = |text: &str| {
        ParameterSpace::from_ron_str(text, "thesis_table_3_1.ron")
            .err()
            .map(|e| e.to_string())
    };
    assert!(load(&good).is_none());
    check(
        "missing",
        load(&changed(&good, "min: 0.05, max: 0.20", "max: 0.20")),
        &["thesis_table_3_1.ron", "missing field", "min"],
    );
    check(
        "unknown",
        load(&changed(&good, "scale: Linear", "scaling: Linear")),
        &["thesis_table_3_1.ron", "scaling", "expected one of"],
    );
    check(
        "wrong type",
        load(&changed(&good, "min: 0.05", "min: \"small\"")),
        &[
            "thesis_table_3_1.ron",
            "field `parameters[0].min`",
            "found `\"small\"`",
        ],
    );
    check(
        "negative on a log scale",
        load(&changed(
            &good,
            "min: 1.0, max: 1000.0, scale: Log",
            "min: -1.0, max: 1000.0, scale: Log",
        )),
        &["thesis_table_3_1.ron", "c_v", "min", "-1", "log"],
    );
    check(
        "empty range",
        load(&changed(
            &good,
            "min: 0.05, max: 0.20",
            "min: 0.20, max: 0.20",
        )),
        &["thesis_table_3_1.ron", "tau_v", "max"],
    );
}

fn space() -> ParameterSpace {
    ParameterSpace::from_ron_str(
        &read("crates/sensitivity/tests/fixtures/salib/problem.ron"),
        "problem.ron",
    )
    .expect("problem")
}

#[test]
fn design_and_output_csv_files() {
    let good = read("crates/sensitivity/tests/fixtures/salib/design.csv");
    let space = space();
    let design = |text: &str| {
        files::parse_design(text, "design.csv", &space)
            .err()
            .map(|e| e.to_string())
    };
    let table: Table = files::parse_design(&good, "design.csv", &space).expect("design");
    Trajectories::from_physical(&space, &table).expect("trajectories");
    let mut lines: Vec<&str> = good.lines().collect();
    check(
        "not a number",
        design(&changed(&good, "0.5\n", "half\n")),
        &[
            "design.csv",
            "line 2",
            "column 'x4'",
            "finite number",
            "half",
        ],
    );
    let short = good.replacen(",0.5\n", "\n", 1);
    check(
        "missing value",
        design(&short),
        &["design.csv", "line 2", "expected 4 values, found 3"],
    );
    check(
        "unknown column",
        design(&changed(&good, "x1,x2,x3,x4", "x1,x2,x3,x5")),
        &["design.csv", "line 1", "x5", "not a parameter"],
    );
    // Rows that do not form trajectories: swap two rows inside the first trajectory.
    lines.swap(2, 3);
    let swapped = lines.join("\n");
    let table = files::parse_design(&swapped, "design.csv", &space).expect("still a table");
    let message = Trajectories::from_physical(&space, &table)
        .err()
        .map(|e| e.to_string());
    check(
        "not trajectories",
        message,
        &["not a set of Morris trajectories", "trajectory 1", "rows"],
    );
    // A row count that is not a whole number of trajectories.
    let cut: String = good.lines().take(4).collect::<Vec<_>>().join("\n");
    let table = files::parse_design(&cut, "design.csv", &space).expect("table");
    check(
        "partial trajectory",
        Trajectories::from_physical(&space, &table)
            .err()
            .map(|e| e.to_string()),
        &["3 rows", "k + 1 = 5"],
    );
    let outputs = read("crates/sensitivity/tests/fixtures/salib/outputs.csv");
    check(
        "outputs",
        files::parse_outputs(
            &changed(&outputs, "ishigami,product", "ishigami,ishigami"),
            "outputs.csv",
        )
        .err()
        .map(|e| e.to_string()),
        &["outputs.csv", "line 1", "twice"],
    );
    check(
        "missing file",
        files::read_design(Path::new("/nonexistent/design.csv"), &space)
            .err()
            .map(|e| e.to_string()),
        &["/nonexistent/design.csv"],
    );
}

/// The one reader behind every file (config-io): the whole path of a bad field deep inside,
/// a byte-order mark accepted, a device or folder refused before it is read, reading or
/// writing said in I/O errors.
#[test]
fn every_reader_names_the_whole_path_accepts_a_bom_and_refuses_what_is_not_a_file() {
    let good = read("scenarios/faults/baseline.ron");
    let dir = root().join("scenarios/faults");
    let load = |text: &str| {
        Scenario::from_ron_str(text, "baseline.ron")
            .err()
            .map(|e| e.to_string())
    };
    check(
        "deep wrong type",
        load(&changed(
            &good,
            "(duration_s: 2.0, velocity: (0.0, 0.1, 0.0))",
            "(duration_s: \"two\", velocity: (0.0, 0.1, 0.0))",
        )),
        &[
            "baseline.ron:",
            "Expected float",
            "field `operator.Segments[3].duration_s`",
            "found `\"two\"`",
        ],
    );
    // A byte-order mark in front of a good file is accepted by every reader.
    let bom = |name: &str, relative: &str| temp_file(name, &format!("\u{feff}{}", read(relative)));
    assert!(Robot::load(&bom("bom_robot.ron", "scenarios/robot/dxr.ron")).is_ok());
    assert!(
        HydraulicParameters::from_ron_file(&bom("bom_arm.ron", "scenarios/hydraulics/arm.ron"))
            .is_ok()
    );
    assert!(Scenario::from_ron_str(&format!("\u{feff}{good}"), "bom.ron").is_ok());
    assert!(Setup::load(&dir.join("baseline.ron")).is_ok());
    // What is not a regular file is refused before a byte is read (/dev/zero never ends).
    #[cfg(unix)]
    for result in [
        Robot::load(Path::new("/dev/zero"))
            .err()
            .map(|e| e.to_string()),
        HydraulicParameters::from_ron_file(Path::new("/dev/zero"))
            .err()
            .map(|e| e.to_string()),
        Setup::load(Path::new("/dev/zero"))
            .err()
            .map(|e| e.to_string()),
        StepTestParameters::from_ron_file(Path::new("/dev/zero"))
            .err()
            .map(|e| e.to_string()),
        ParameterSpace::load(Path::new("/dev/zero"))
            .err()
            .map(|e| e.to_string()),
    ] {
        check(
            "device",
            result,
            &[
                "reading /dev/zero",
                "not a regular file (a character device)",
            ],
        );
    }
    check(
        "folder",
        Setup::load(&dir).err().map(|e| e.to_string()),
        &["reading", "not a regular file (a folder)"],
    );
    check(
        "missing",
        Setup::load(&dir.join("none.ron"))
            .err()
            .map(|e| e.to_string()),
        &["reading ", "none.ron"],
    );
}
