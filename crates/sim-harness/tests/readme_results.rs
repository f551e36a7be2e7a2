//! The README's results table, regenerated: each row's scenario runs the closed loop and its
//! largest x and z errors must be the table's within 0.05 mm (the table rounds to 0.1 mm, so a
//! number off by more than half its last digit is stale), its "completes" must complete, and
//! its stop must come at the stated time within 0.05 s (the stated 0.1 s digit).

use std::path::{Path, PathBuf};

use sim_harness::closed_loop;
use sim_harness::scenario::Setup;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The rows of the README's results table: (case, this workspace's cell).
fn table() -> Vec<(String, String)> {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let start = readme
        .find("| case | this workspace x / z [mm] |")
        .expect("the results table");
    readme[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[1].to_owned(), cells[2].to_owned())
        })
        .collect()
}

/// The scenario of a row.
fn scenario(case: &str) -> &'static str {
    match case {
        "nominal, no noise" => "nominal",
        "nominal, with sensor noise (seed 1)" => "noise",
        "open-loop IK (CLIK off)" => "open_loop_ik",
        "large model error (Table 3.1 maxima), CLIK on" => "large_model_error",
        "large model error, CLIK off" => "large_model_error_open_loop",
        other => panic!("a README row without a scenario here: {other}"),
    }
}

/// The first number of `text` after `after`.
fn number_after(text: &str, after: &str) -> f64 {
    let at = text
        .find(after)
        .unwrap_or_else(|| panic!("{after} in {text}"))
        + after.len();
    let digits: String = text[at..]
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("a number in {text}"))
}

#[test]
fn the_readme_results_table_is_what_the_loop_gives() {
    let rows = table();
    assert_eq!(rows.len(), 5, "{rows:?}");
    for (case, cell) in rows {
        let name = scenario(&case);
        let path = root().join(format!("scenarios/square/{name}.ron"));
        let setup = Setup::load(&path).expect("the scenario");
        let s = closed_loop::run(&setup, &mut |_| {})
            .expect("the run")
            .summary;
        if let Some(stop) = cell.strip_prefix("stops:") {
            assert!(!s.completed, "{case}: completed, the README says it stops");
            let off = number_after(stop, "drifts");
            let at = number_after(stop, "off in");
            assert!(
                (s.sim_time_s - at).abs() <= 0.05,
                "{case}: stops at {} s, the README says {at} s",
                s.sim_time_s
            );
            assert!(
                s.max_position_error_xz_m >= off,
                "{case}: drifted {} m, the README says {off} m",
                s.max_position_error_xz_m
            );
            continue;
        }
        let x = number_after(&cell, "");
        let z = number_after(&cell, "/");
        let (sx, sz) = (
            s.max_abs_position_error_m.x * 1e3,
            s.max_abs_position_error_m.z * 1e3,
        );
        assert!(
            (sx - x).abs() <= 0.05 + 1e-9 && (sz - z).abs() <= 0.05 + 1e-9,
            "{case}: {sx:.3} / {sz:.3} mm, the README says {x} / {z} mm"
        );
        assert!(s.completed, "{case}: did not complete: {:?}", s.stop_reason);
        if cell.contains("completes") {
            assert!(s.completed);
        }
    }
}
