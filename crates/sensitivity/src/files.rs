//! File formats, compatible with SALib's command line and NumPy's `savetxt`:
//!
//! - **Design CSV**: a header of parameter names, then one row per run in physical (SI) units,
//!   trajectories in consecutive blocks of `k + 1` rows. Columns may come in any order (they are
//!   matched by name). A file without a header (as `salib sample morris` writes it) is read in
//!   the problem's parameter order.
//! - **Outputs CSV**: a header of metric names, then one row per run. An empty, `NaN` or
//!   infinite cell is a missing value (a failed run for that metric). A file without a header
//!   gets the metric names `y` (one column) or `y1, y2, ...`.
//!
//! Delimiters: a comma, or a tab, or runs of spaces (detected from the first line). Lines that
//! start with `#` are comments (NumPy writes its header that way). Numbers are written in the
//! shortest form that reads back to the same `f64`.

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::morris::MorrisAnalysis;
use crate::space::ParameterSpace;
use crate::table::Table;

/// One record of a text table: its 1-based line number and its fields.
struct Record {
    line: usize,
    fields: Vec<String>,
}

fn csv_error(
    source_name: &str,
    line: Option<usize>,
    column: Option<&str>,
    message: impl Into<String>,
) -> Error {
    Error::Csv {
        source_name: source_name.to_owned(),
        line,
        column: column.map(str::to_owned),
        message: message.into(),
    }
}

/// Splits `text` into records, detecting the delimiter from the first non-comment line.
fn records(text: &str, source_name: &str) -> Result<Vec<Record>> {
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    let Some(first) = first else {
        return Ok(Vec::new());
    };
    let delimiter = if first.contains(',') {
        Some(b',')
    } else if first.contains('\t') {
        Some(b'\t')
    } else {
        None
    };
    let mut out = Vec::new();
    match delimiter {
        Some(d) => {
            let mut reader = csv::ReaderBuilder::new()
                .delimiter(d)
                .has_headers(false)
                .flexible(true)
                .comment(Some(b'#'))
                .trim(csv::Trim::All)
                .from_reader(text.as_bytes());
            for record in reader.records() {
                let record = record.map_err(|e| {
                    let line = e.position().and_then(|p| usize::try_from(p.line()).ok());
                    csv_error(source_name, line, None, e.to_string())
                })?;
                let line = record
                    .position()
                    .and_then(|p| usize::try_from(p.line()).ok())
                    .unwrap_or(0);
                if record.len() == 1 && record[0].is_empty() {
                    continue;
                }
                out.push(Record {
                    line,
                    fields: record.iter().map(str::to_owned).collect(),
                });
            }
        }
        None => {
            for (i, l) in text.lines().enumerate() {
                let l = l.trim();
                if l.is_empty() || l.starts_with('#') {
                    continue;
                }
                out.push(Record {
                    line: i + 1,
                    fields: l.split_whitespace().map(str::to_owned).collect(),
                });
            }
        }
    }
    Ok(out)
}

/// A cell of a data row: a number, or missing (empty, NaN, infinite).
fn parse_cell(text: &str) -> Option<Option<f64>> {
    if text.is_empty() {
        return Some(None);
    }
    let v: f64 = text.parse().ok()?;
    Some(v.is_finite().then_some(v))
}

/// True if every field of `record` reads as a number or a missing value: a data row, not a header.
fn is_numeric(record: &Record) -> bool {
    record.fields.iter().all(|f| parse_cell(f).is_some())
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|error| Error::Io {
        path: path.to_owned(),
        error,
    })
}

/// Parses a design CSV held in `text` (see the module documentation) against `space`, and
/// returns it in physical units with the columns in the space's order. `source_name` names the
/// text in errors. Every cell must be a finite number.
pub fn parse_design(text: &str, source_name: &str, space: &ParameterSpace) -> Result<Table> {
    let records = records(text, source_name)?;
    let Some(first) = records.first() else {
        return Err(csv_error(
            source_name,
            None,
            None,
            "the design is empty: expected a header of parameter names and one row per run",
        ));
    };
    let names = space.names();
    // column_of[j] = the file column holding parameter j.
    let (column_of, data_rows): (Vec<usize>, &[Record]) = if is_numeric(first) {
        if first.fields.len() != names.len() {
            return Err(csv_error(
                source_name,
                Some(first.line),
                None,
                format!(
                    "no header, and {} columns where the problem has {} parameters; add a header of parameter names",
                    first.fields.len(),
                    names.len()
                ),
            ));
        }
        ((0..names.len()).collect(), &records)
    } else {
        let header = &first.fields;
        for (c, h) in header.iter().enumerate() {
            if space.index_of(h).is_none() {
                return Err(csv_error(
                    source_name,
                    Some(first.line),
                    Some(h),
                    format!(
                        "header column {} is not a parameter of the problem {names:?}",
                        c + 1
                    ),
                ));
            }
            if header[..c].contains(h) {
                return Err(csv_error(
                    source_name,
                    Some(first.line),
                    Some(h),
                    "the column appears twice in the header",
                ));
            }
        }
        let mut column_of = Vec::with_capacity(names.len());
        for n in &names {
            let c = header.iter().position(|h| h == n).ok_or_else(|| {
                csv_error(
                    source_name,
                    Some(first.line),
                    Some(n),
                    "the problem's parameter has no column in the header",
                )
            })?;
            column_of.push(c);
        }
        (column_of, &records[1..])
    };
    let width = if is_numeric(first) {
        names.len()
    } else {
        first.fields.len()
    };
    let mut table = Table::with_columns(names.clone())?;
    let mut row = vec![0.0; names.len()];
    for record in data_rows {
        if record.fields.len() != width {
            return Err(csv_error(
                source_name,
                Some(record.line),
                None,
                format!("expected {width} values, found {}", record.fields.len()),
            ));
        }
        for (j, &c) in column_of.iter().enumerate() {
            let text = &record.fields[c];
            row[j] = match parse_cell(text) {
                Some(Some(v)) => v,
                _ => {
                    return Err(csv_error(
                        source_name,
                        Some(record.line),
                        Some(&names[j]),
                        format!("expected a finite number, found {text:?}"),
                    ));
                }
            };
        }
        table.push_row(&row)?;
    }
    if table.rows() == 0 {
        return Err(csv_error(
            source_name,
            None,
            None,
            "the design has a header but no rows",
        ));
    }
    Ok(table)
}

/// Reads the design CSV at `path` (see [`parse_design`]).
pub fn read_design(path: &Path, space: &ParameterSpace) -> Result<Table> {
    parse_design(&read_text(path)?, &path.display().to_string(), space)
}

/// Parses an outputs CSV held in `text` (see the module documentation). Missing values
/// (empty, NaN, infinite) become NaN.
pub fn parse_outputs(text: &str, source_name: &str) -> Result<Table> {
    let records = records(text, source_name)?;
    let Some(first) = records.first() else {
        return Err(csv_error(
            source_name,
            None,
            None,
            "the outputs file is empty: expected a header of metric names and one row per run",
        ));
    };
    let (names, data_rows): (Vec<String>, &[Record]) = if is_numeric(first) {
        let n = first.fields.len();
        let names = if n == 1 {
            vec!["y".to_owned()]
        } else {
            (1..=n).map(|i| format!("y{i}")).collect()
        };
        (names, &records)
    } else {
        for (c, h) in first.fields.iter().enumerate() {
            if h.is_empty() {
                return Err(csv_error(
                    source_name,
                    Some(first.line),
                    None,
                    format!("header column {} has no metric name", c + 1),
                ));
            }
            if first.fields[..c].contains(h) {
                return Err(csv_error(
                    source_name,
                    Some(first.line),
                    Some(h),
                    "the metric appears twice in the header",
                ));
            }
        }
        (first.fields.clone(), &records[1..])
    };
    let mut table = Table::with_columns(names.clone())?;
    let mut row = vec![0.0; names.len()];
    for record in data_rows {
        if record.fields.len() != names.len() {
            return Err(csv_error(
                source_name,
                Some(record.line),
                None,
                format!(
                    "expected {} values (one per metric), found {}",
                    names.len(),
                    record.fields.len()
                ),
            ));
        }
        for ((cell, text), name) in row.iter_mut().zip(&record.fields).zip(&names) {
            *cell = match parse_cell(text) {
                Some(v) => v.unwrap_or(f64::NAN),
                None => {
                    return Err(csv_error(
                        source_name,
                        Some(record.line),
                        Some(name),
                        format!("expected a number or an empty cell, found {text:?}"),
                    ));
                }
            };
        }
        table.push_row(&row)?;
    }
    Ok(table)
}

/// Reads outputs CSV files and stacks them in the order given (the shards of one design). All
/// files must have the same metric columns.
pub fn read_outputs(paths: &[PathBuf]) -> Result<Table> {
    if paths.is_empty() {
        return Err(csv_error(
            "(no outputs files)",
            None,
            None,
            "at least one outputs file is needed",
        ));
    }
    let mut tables = Vec::with_capacity(paths.len());
    for path in paths {
        let table = parse_outputs(&read_text(path)?, &path.display().to_string())?;
        if let Some(first) = tables.first().map(Table::names)
            && first != table.names()
        {
            return Err(csv_error(
                &path.display().to_string(),
                None,
                None,
                format!(
                    "metric columns {:?} differ from those of {}: {first:?}",
                    table.names(),
                    paths[0].display()
                ),
            ));
        }
        tables.push(table);
    }
    Table::concat(&tables)
}

/// Formats `v` in the shortest form that parses back to the same `f64`: plain notation for
/// moderate magnitudes, exponent notation otherwise; `NaN` for a missing value.
pub fn format_number(v: f64) -> String {
    if v.is_nan() {
        return "NaN".to_owned();
    }
    let a = v.abs();
    if a == 0.0 || (1e-4..1e7).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn write_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Write {
        what: what.to_owned(),
        message: e.to_string(),
    }
}

/// Writes `table` as CSV: a header of its column names and one row per table row (missing
/// values as `NaN`). The layout of both designs and outputs.
pub fn write_table<W: Write>(writer: W, table: &Table) -> Result<()> {
    let mut w = csv::Writer::from_writer(writer);
    w.write_record(table.names())
        .map_err(|e| write_err("CSV header", e))?;
    let mut cells = Vec::with_capacity(table.columns());
    for row in table.iter_rows() {
        cells.clear();
        cells.extend(row.iter().map(|&v| format_number(v)));
        w.write_record(&cells)
            .map_err(|e| write_err("CSV row", e))?;
    }
    w.flush().map_err(|e| write_err("CSV", e))
}

/// Writes the elementary effects of every metric, one per line:
/// `metric,trajectory,parameter,elementary_effect` (trajectory 1-based; `NaN` where a failed
/// run removed the effect).
pub fn write_effects<W: Write>(writer: W, analysis: &MorrisAnalysis) -> Result<()> {
    let mut w = csv::Writer::from_writer(writer);
    w.write_record(["metric", "trajectory", "parameter", "elementary_effect"])
        .map_err(|e| write_err("effects header", e))?;
    let k = analysis.parameters.len();
    let mut trajectory = String::new();
    for metric in &analysis.metrics {
        for (index, &e) in metric.effects.iter().enumerate() {
            trajectory.clear();
            let _ = write!(trajectory, "{}", index / k + 1);
            w.write_record([
                metric.metric.as_str(),
                trajectory.as_str(),
                analysis.parameters[index % k].as_str(),
                format_number(e).as_str(),
            ])
            .map_err(|e| write_err("effects row", e))?;
        }
    }
    w.flush().map_err(|e| write_err("effects", e))
}

/// Writes the convergence of mu*: `metric,trajectories,<parameter 1>,...,<parameter k>`, one
/// line per metric and number of trajectories `n = 1..=r`.
pub fn write_convergence<W: Write>(writer: W, analysis: &MorrisAnalysis) -> Result<()> {
    let mut w = csv::Writer::from_writer(writer);
    let mut header = vec!["metric".to_owned(), "trajectories".to_owned()];
    header.extend(analysis.parameters.iter().cloned());
    w.write_record(&header)
        .map_err(|e| write_err("convergence header", e))?;
    let mut cells = Vec::with_capacity(header.len());
    for metric in &analysis.metrics {
        for n in 0..analysis.trajectories {
            cells.clear();
            cells.push(metric.metric.clone());
            cells.push((n + 1).to_string());
            cells.extend(
                metric
                    .convergence
                    .mu_star
                    .iter()
                    .map(|curve| format_number(curve[n])),
            );
            w.write_record(&cells)
                .map_err(|e| write_err("convergence row", e))?;
        }
    }
    w.flush().map_err(|e| write_err("convergence", e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::{Parameter, Scale};
    use proptest::prelude::*;

    fn space() -> ParameterSpace {
        ParameterSpace::new(vec![
            Parameter::new("a", 0.0, 1.0, Scale::Linear),
            Parameter::new("b", 1e-15, 1e-11, Scale::Log),
        ])
        .expect("valid space")
    }

    #[test]
    fn design_columns_are_matched_by_name() -> Result<()> {
        let t = parse_design("b,a\n1e-15,0.5\n1e-13, 1\n", "d.csv", &space())?;
        assert_eq!(t.names(), ["a", "b"]);
        assert_eq!(t.row(0), &[0.5, 1e-15]);
        assert_eq!(t.row(1), &[1.0, 1e-13]);
        Ok(())
    }

    #[test]
    fn headerless_whitespace_designs_as_salib_writes_them() -> Result<()> {
        let t = parse_design(
            "# SALib sample\n5.000000000000000000e-01 1.000000000000000000e-15\n1.0   1e-13\n",
            "salib.txt",
            &space(),
        )?;
        assert_eq!(t.rows(), 2);
        assert_eq!(t.row(1), &[1.0, 1e-13]);
        Ok(())
    }

    #[test]
    fn design_errors_name_file_line_and_column() {
        let cases = [
            ("a,c\n0,0\n", "line 1, column 'c'"),
            ("a\n0\n", "column 'b'"),
            ("a,b\n0,1e-15\n0.5,abc\n", "d.csv, line 3, column 'b'"),
            ("a,b\n0,1e-15\n0.5,\n", "line 3, column 'b'"),
            ("a,b\n0,1e-15,3\n", "line 2"),
            ("", "empty"),
            ("a,b\n", "no rows"),
            ("0 1 2\n", "no header"),
        ];
        for (text, needle) in cases {
            let msg = parse_design(text, "d.csv", &space())
                .expect_err("bad design accepted")
                .to_string();
            assert!(msg.contains(needle), "{msg:?} should contain {needle:?}");
        }
    }

    #[test]
    fn outputs_mark_missing_values() -> Result<()> {
        let t = parse_outputs("rise_time,rmse\n0.5,1e-3\n,2e-3\nNaN,nan\ninf,4\n", "o.csv")?;
        assert_eq!(t.names(), ["rise_time", "rmse"]);
        assert_eq!(t.row(0), &[0.5, 1e-3]);
        assert!(t.value(1, 0).is_nan() && t.value(1, 1) == 2e-3);
        assert!(t.value(2, 0).is_nan() && t.value(2, 1).is_nan());
        assert!(t.value(3, 0).is_nan());
        let salib = parse_outputs("1.5\n2.5\n", "y.txt")?;
        assert_eq!(salib.names(), ["y"]);
        let err = parse_outputs("y\n1\nfoo\n", "o.csv")
            .expect_err("text cell accepted")
            .to_string();
        assert!(err.contains("o.csv, line 3, column 'y'"), "{err}");
        Ok(())
    }

    #[test]
    fn shards_concatenate_and_must_agree() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("sensitivity-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|error| Error::Io {
            path: dir.clone(),
            error,
        })?;
        let write = |name: &str, text: &str| -> Result<PathBuf> {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(|error| Error::Io {
                path: p.clone(),
                error,
            })?;
            Ok(p)
        };
        let a = write("a.csv", "y,z\n1,2\n")?;
        let b = write("b.csv", "y,z\n3,\n")?;
        let c = write("c.csv", "z,y\n3,4\n")?;
        let both = read_outputs(&[a.clone(), b])?;
        assert_eq!(both.rows(), 2);
        assert_eq!(both.value(1, 0), 3.0);
        let msg = read_outputs(&[a, c])
            .expect_err("different metrics accepted")
            .to_string();
        assert!(msg.contains("c.csv"), "{msg}");
        let missing = read_outputs(&[dir.join("nope.csv")])
            .expect_err("missing file accepted")
            .to_string();
        assert!(missing.contains("nope.csv"), "{missing}");
        std::fs::remove_dir_all(&dir).map_err(|error| Error::Io {
            path: dir.clone(),
            error,
        })?;
        Ok(())
    }

    proptest! {
        #[test]
        fn written_tables_read_back_bit_identical(values in proptest::collection::vec(prop_oneof![any::<f64>(), Just(f64::NAN)], 1..40)) {
            let rows = values.len() / 2;
            prop_assume!(rows > 0);
            let data: Vec<f64> = values[..rows * 2].iter().map(|v| if v.is_finite() { *v } else { f64::NAN }).collect();
            let table = Table::new(vec!["m1".into(), "m2".into()], data).expect("two columns");
            let mut buffer = Vec::new();
            write_table(&mut buffer, &table).expect("write to memory");
            let text = String::from_utf8(buffer).expect("utf-8");
            let back = parse_outputs(&text, "mem").expect("read back");
            prop_assert_eq!(back.rows(), table.rows());
            for (a, b) in back.data().iter().zip(table.data()) {
                prop_assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
            }
        }
    }
}
