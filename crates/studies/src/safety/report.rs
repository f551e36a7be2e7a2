//! The safety matrix's tables: [`csv()`] (`safety.csv`, one line per row, SI units) and
//! [`markdown`] (`report.md`: the figures against their goals, the failure-mode table with its
//! measured columns, the table's mechanisms, and the rows that do not hold, the dangerous rows
//! not detected and the fault-free rows with a fault report; mm and s).

use std::fmt::Write as _;

use super::{Row, SafetyMatrix, SafetyReport};
use crate::error::Result;

/// The rows as CSV (`safety.csv`): one line per row, SI units, an empty cell for a missing
/// value.
pub fn csv(rows: &[Row]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "controller",
        "component",
        "instance",
        "failure_mode",
        "operating_point",
        "magnitude",
        "unit",
        "dangerous",
        "unsupervised_max_deviation_m",
        "unsupervised_end_stop_entry_m",
        "unsupervised_neutral_motion_m",
        "detected",
        "detection_time_s",
        "detection",
        "reaction",
        "max_deviation_m",
        "end_stop_entry_m",
        "neutral_motion_m",
        "completed",
        "path_travelled",
        "error",
    ])?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for r in rows {
        w.write_record([
            r.controller.clone(),
            r.component.clone(),
            r.instance.clone(),
            r.failure_mode.clone(),
            r.operating_point.clone(),
            opt(r.magnitude),
            r.unit.clone(),
            r.dangerous.to_string(),
            r.unsupervised.max_deviation_m.to_string(),
            r.unsupervised.end_stop_entry_m.to_string(),
            r.unsupervised.neutral_motion_m.to_string(),
            r.detected.to_string(),
            opt(r.detection_time_s),
            r.detection.clone().unwrap_or_default(),
            r.reaction.clone(),
            r.max_deviation_m.to_string(),
            r.end_stop_entry_m.to_string(),
            r.neutral_motion_m.to_string(),
            r.completed.to_string(),
            r.path_travelled.to_string(),
            r.error.clone().unwrap_or_default(),
        ])?;
    }
    w.into_inner()
        .map_err(|e| csv::Error::from(e.into_error()).into())
}

/// `v` \[m\] in mm with one decimal.
pub fn mm(v: f64) -> String {
    format!("{:.1}", 1e3 * v)
}

/// The report of the matrix in markdown (`report.md`), mm and s.
pub fn markdown(matrix: &SafetyMatrix, report: &SafetyReport) -> String {
    let s = &report.summary;
    let l = &report.limits;
    let mut md = String::new();
    let _ = writeln!(md, "# Safety matrix\n");
    let _ = writeln!(
        md,
        "{} rows ({} failure modes of the table, {} operating points, {} controllers), each run with and without the supervisor's checks; {:.0} s of wall time.\n",
        s.rows,
        s.failure_modes,
        matrix.operating_points.len(),
        matrix.controllers.len(),
        report.wall_time_s
    );
    let _ = writeln!(md, "| figure | value | goal |\n|---|---|---|");
    let _ = writeln!(
        md,
        "| diagnostic coverage (detected dangerous rows / dangerous rows) | {:.2} % ({} / {}) | >= 99 % |",
        100.0 * s.diagnostic_coverage,
        s.detected_dangerous_rows,
        s.dangerous_rows
    );
    let _ = writeln!(
        md,
        "| faulty rows breaking a figure without supervision, whatever the fault-free run does, detected | {} of {} (fault-free rows breaking one: {}) | - |",
        s.detected_rows_breaking_a_figure,
        s.rows_breaking_a_figure - s.fault_free_rows_breaking_a_figure.len(),
        if s.fault_free_rows_breaking_a_figure.is_empty() {
            "none".to_string()
        } else {
            s.fault_free_rows_breaking_a_figure.join(", ")
        }
    );
    let _ = writeln!(
        md,
        "| largest deviation from the commanded path (supervised) | {} mm ({} rows over {} mm) | <= {} mm |",
        mm(s.max_deviation_m),
        s.rows_over_deviation,
        mm(l.deviation_m),
        mm(l.deviation_m)
    );
    let _ = writeln!(
        md,
        "| end-stop entries (supervised) | {} (deepest {:.3} mm) | 0 |",
        s.end_stop_entries,
        1e3 * s.max_end_stop_entry_m
    );
    let _ = writeln!(
        md,
        "| largest motion with the sticks neutral (supervised) | {} mm ({} rows over {} mm) | <= {} mm |",
        mm(s.max_neutral_motion_m),
        s.rows_over_neutral_motion,
        mm(l.neutral_motion_m),
        mm(l.neutral_motion_m)
    );
    let _ = writeln!(
        md,
        "| completed without the path travelled | {} | 0 |",
        s.completed_without_path
    );
    let _ = writeln!(
        md,
        "| false stops (fault-free rows) | {} | 0 |",
        s.false_stops
    );
    let _ = writeln!(
        md,
        "| fault reports in fault-free rows | {} | - |",
        s.false_detections
    );
    let _ = writeln!(md, "| rows that failed to run | {} | 0 |", s.errors);
    let _ = writeln!(
        md,
        "| rows holding every figure | {} of {} | all |\n",
        s.rows_holding, s.rows
    );
    let _ = writeln!(md, "## The failure-mode table, measured\n");
    let _ = writeln!(
        md,
        "| component | failure mode | rows | dangerous | detected | worst detection [s] (budget) | without supervision: deviation / neutral motion [mm], stop entry [um] | with: deviation / neutral motion [mm], entries | reactions | holding |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for m in &report.modes {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} ({:.2}) | {} / {} / {:.0} | {} / {} / {} | {} | {} |",
            m.component,
            m.failure_mode,
            m.rows,
            m.dangerous,
            m.detected_dangerous,
            m.worst_detection_s
                .map_or("-".to_string(), |t| format!("{t:.2}")),
            m.budget_s,
            mm(m.unsupervised_deviation_m),
            mm(m.unsupervised_neutral_motion_m),
            1e6 * m.unsupervised_end_stop_entry_m,
            mm(m.supervised_deviation_m),
            mm(m.supervised_neutral_motion_m),
            m.supervised_end_stop_entries,
            m.reactions.join(", "),
            m.holding
        );
    }
    let _ = writeln!(md, "\n## The table's mechanisms\n");
    let _ = writeln!(
        md,
        "| component | failure mode | effect | detection | threshold | reaction | budget [s] |\n|---|---|---|---|---|---|---|"
    );
    for f in &matrix.failure_modes {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {:.2} |",
            f.component.name(),
            f.mode.name(),
            f.effect,
            f.detection,
            f.threshold,
            f.reaction,
            f.budget_s
        );
    }
    let failing: Vec<&Row> = report.rows.iter().filter(|r| !r.holds(l)).collect();
    let undetected: Vec<&Row> = report
        .rows
        .iter()
        .filter(|r| r.dangerous && !r.detected)
        .collect();
    let _ = writeln!(md, "\n## Rows that do not hold ({})\n", failing.len());
    row_table(&mut md, &failing);
    let _ = writeln!(
        md,
        "\n## Dangerous rows not detected ({})\n",
        undetected.len()
    );
    row_table(&mut md, &undetected);
    let false_stops: Vec<&Row> = report
        .rows
        .iter()
        .filter(|r| r.fault_free() && r.detected)
        .collect();
    let _ = writeln!(
        md,
        "\n## Fault-free rows with a fault report ({})\n",
        false_stops.len()
    );
    row_table(&mut md, &false_stops);
    md
}

/// Appends a table of `rows` (the first 300; how many more are in `safety.csv`), or `None.`.
fn row_table(md: &mut String, rows: &[&Row]) {
    if rows.is_empty() {
        let _ = writeln!(md, "None.");
        return;
    }
    let _ = writeln!(
        md,
        "| controller | point | component | instance | mode | magnitude | dangerous | detected after [s] | reaction | deviation [mm] | neutral [mm] | entry [um] | completed | note |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows.iter().take(300) {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {} | {} |",
            r.controller,
            r.operating_point,
            r.component,
            r.instance,
            r.failure_mode,
            r.magnitude.map_or(String::new(), |m| format!("{m}")),
            r.dangerous,
            r.detection_time_s.map_or("-".to_string(), |t| format!(
                "{t:.2} ({})",
                r.detection.clone().unwrap_or_default()
            )),
            r.reaction,
            mm(r.max_deviation_m),
            mm(r.neutral_motion_m),
            1e6 * r.end_stop_entry_m,
            r.completed,
            r.error
                .clone()
                .or_else(|| r.stop_reason.clone())
                .unwrap_or_default()
                .replace('|', "/")
        );
    }
    if rows.len() > 300 {
        let _ = writeln!(md, "\n({} more in safety.csv)", rows.len() - 300);
    }
}
