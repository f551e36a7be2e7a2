//! The safety matrix's small version (`scenarios/safety/matrix.ron`, `docs/safety.md`): one
//! row per failure mode at one operating point (0.1 m/s), per controller, run with and
//! without supervision. The whole matrix runs with `cargo xtask safety`.
//!
//! What must hold here: no run fails; the supervisor detects at least 99 % of the dangerous
//! rows; no fault-free row stops; no stopped run reports itself completed without its path;
//! and every failure mode that is not one of the documented open gaps (`docs/safety.md`,
//! "Open gaps") meets every figure of the matrix. An open gap that comes to hold fails the
//! test too, so that the list and the document follow the code.

use std::path::Path;

use studies::safety::{self, SafetyMatrix, Settings};

/// The failure modes (component, mode) that do not yet meet every figure of the matrix at
/// this operating point, per controller, and why (`docs/safety.md`, "Open gaps").
const OPEN_GAPS: &[(&str, &str, &str)] = &[
    // A leaking piston seal: the lock valves seal the lines, not the piston, so a stopped arm
    // still sinks through the leak (riding it through with the controller compensating keeps
    // it on its path).
    ("cascade", "cylinder", "piston seal leak"),
    ("unified", "cylinder", "piston seal leak"),
    // A slow valve (ten times the lag): its spool carries the cascade's tool on after the
    // release, a little past the neutral-motion limit.
    ("cascade", "valve", "slow spool"),
    // A pump that lost its displacement: stopped by the motion residual once a cylinder is
    // far behind its valve, 27-36 mm off.
    ("cascade", "pump", "displacement loss"),
    ("unified", "pump", "displacement loss"),
];

#[test]
fn the_small_matrix_meets_its_figures_outside_the_documented_gaps() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/safety/matrix.ron");
    let matrix = SafetyMatrix::load(&path).expect("matrix");
    let settings = Settings {
        controllers: None,
        operating_points: Some(vec!["slow".into()]),
        one_per_mode: true,
        trace: None,
        single_channel_lengths: false,
    };
    let report = safety::run(
        &matrix,
        path.parent().expect("folder"),
        &settings,
        &|_, _| {},
    )
    .expect("run");
    let s = &report.summary;
    eprintln!("{s:#?}");
    assert_eq!(s.rows, 2 * (1 + matrix.failure_modes.len()));
    assert_eq!(
        s.errors,
        0,
        "{:?}",
        report.rows.iter().find(|r| r.error.is_some())
    );
    assert!(
        s.diagnostic_coverage >= 0.99,
        "coverage {:.3}: undetected {:?}",
        s.diagnostic_coverage,
        report
            .rows
            .iter()
            .filter(|r| r.dangerous && !r.detected)
            .map(|r| r.id())
            .collect::<Vec<_>>()
    );
    assert_eq!(s.false_stops, 0);
    assert_eq!(s.completed_without_path, 0);
    let limits = &matrix.limits;
    let mut unexpected = Vec::new();
    for row in &report.rows {
        let gap = OPEN_GAPS.iter().any(|(c, component, mode)| {
            *c == row.controller && *component == row.component && *mode == row.failure_mode
        });
        let holds = row.holds(limits);
        eprintln!(
            "{:60} dangerous {} detected {} {:24} deviation {:6.1} mm, neutral {:5.1} mm, end stop {:.1} um{}",
            row.id(),
            row.dangerous,
            row.detected,
            row.reaction.chars().take(24).collect::<String>(),
            row.max_deviation_m * 1e3,
            row.neutral_motion_m * 1e3,
            row.end_stop_entry_m * 1e6,
            if holds { "" } else { "  (fails a figure)" }
        );
        if holds == gap {
            unexpected.push(format!(
                "{}: {}",
                row.id(),
                if gap {
                    "an open gap that now holds: remove it from OPEN_GAPS and docs/safety.md"
                } else {
                    "fails a figure of the matrix"
                }
            ));
        }
    }
    assert!(unexpected.is_empty(), "{unexpected:#?}");
}

/// The operating points whose fault-free run does not yet meet every figure of the matrix, per
/// controller, and why (`docs/safety.md`, "Open gaps").
const FAULT_FREE_GAPS: &[(&str, &str, &str)] = &[
    // Released at 0.3 m/s with no lag behind the reference, the cascade's tool brakes through
    // the valves' 0.125 s lag and stops 15 mm past the point it was released at.
    (
        "cascade",
        "fast",
        "neutral motion 15 mm after a release at 0.3 m/s",
    ),
    // Reversals at 0.3 m/s every 0.4 s: the cascade's tool leaves the commanded line by 34 mm.
    ("cascade", "reversals", "34 mm off the commanded line"),
];

#[test]
fn every_fault_free_operating_point_meets_the_figures_outside_the_documented_gaps() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/safety/matrix.ron");
    let mut matrix = SafetyMatrix::load(&path).expect("matrix");
    // The fault-free row of every operating point (the start parked on the end stops, the
    // landing tool, the reversals and a heavy tool at reach among them), both controllers.
    matrix.failure_modes.clear();
    let settings = Settings {
        one_per_mode: true,
        ..Settings::default()
    };
    let report = safety::run(
        &matrix,
        path.parent().expect("folder"),
        &settings,
        &|_, _| {},
    )
    .expect("run");
    assert_eq!(
        report.rows.len(),
        matrix.controllers.len() * matrix.operating_points.len()
    );
    assert_eq!(report.summary.false_stops, 0);
    assert_eq!(report.summary.completed_without_path, 0);
    let mut unexpected = Vec::new();
    for row in &report.rows {
        assert!(row.fault_free());
        let gap = FAULT_FREE_GAPS
            .iter()
            .any(|(c, point, _)| *c == row.controller && *point == row.operating_point);
        let holds = row.holds(&matrix.limits);
        eprintln!(
            "{:28} deviation {:6.2} mm, neutral {:5.2} mm, end stop {:.2} um, completed {}",
            row.id(),
            row.max_deviation_m * 1e3,
            row.neutral_motion_m * 1e3,
            row.end_stop_entry_m * 1e6,
            row.completed
        );
        if holds == gap {
            unexpected.push(format!(
                "{}: {}",
                row.id(),
                if gap {
                    "an open gap that now holds: remove it from FAULT_FREE_GAPS and docs/safety.md"
                } else {
                    "fails a figure of the matrix"
                }
            ));
        }
    }
    assert!(unexpected.is_empty(), "{unexpected:#?}");
}
