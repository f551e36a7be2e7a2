//! File formats, compatible with SALib's command line and NumPy's `savetxt`:
//!
//! - **Design CSV**: a header of parameter names, then one row per run in physical (SI) units,
//!   trajectories in consecutive blocks of `k + 1` rows. Columns may come in any order (they are
//!   matched by name). A file without a header (as `salib sample morris` writes it) is read in
//!   the problem's parameter order.
//! - **Outputs CSV**: a header of metric names, then one row per run. An empty, `NaN` or
//!   infinite cell is a missing value (a failed run for that metric); in a file of one metric
//!   that makes a blank line, which is a run too (every line after the header is one). A
//!   file without a header gets the metric names `y` (one column) or `y1, y2, ...`.
//! - **Shards**: the outputs of a slice of a design say which, in a first comment line
//!   ([`ShardLabel`]: `# morris-outputs shard=1/4 rows=550..1100 of 2200
//!   design=fnv1a64:...`), so that [`read_outputs`] puts shards in order and refuses a shard
//!   given twice, a missing one, shards of different splits or of another design.
//!
//! Delimiters: a comma, or a tab, or runs of spaces (detected from the first line). Lines that
//! start with `#` are comments (NumPy writes its header that way). Numbers are written in the
//! shortest form that reads back to the same `f64`.
//!
//! Files are read only if they are regular files (not a folder, a device such as `/dev/zero`
//! or a pipe) of at most [`DEFAULT_MAX_FILE_BYTES`] (or a stated limit), as UTF-8 text; a
//! leading byte-order mark (Excel writes one) is dropped.

use std::fmt::Write as _;
use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::evaluate::Shard;
use crate::morris::MorrisAnalysis;
use crate::space::ParameterSpace;
use crate::table::Table;

/// The largest design or outputs file read by default \[bytes\]: 1 GiB, a design of about
/// 4 million runs of ten parameters.
pub const DEFAULT_MAX_FILE_BYTES: u64 = 1 << 30;

/// One record of a text table: its 1-based line number and its fields; a blank line is a
/// record with one empty field.
struct Record {
    line: usize,
    fields: Vec<String>,
    blank: bool,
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

/// Splits `text` into records, one per line, detecting the delimiter from the first
/// non-comment line. Blank lines after the first record are kept as blank records (the callers
/// decide what they mean); comment lines are dropped. A field may be quoted, but not span lines.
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
    let blank = |line: usize| Record {
        line,
        fields: vec![String::new()],
        blank: true,
    };
    let mut out: Vec<Record> = Vec::new();
    // Line by line, so that blank lines (which the csv crate skips, and which shift its line
    // numbers) are seen, and every error names the line of the file.
    for (i, l) in text.lines().enumerate() {
        let line = i + 1;
        let trimmed = l.trim();
        if trimmed.starts_with('#') || (trimmed.is_empty() && out.is_empty()) {
            continue;
        }
        if trimmed.is_empty() {
            out.push(blank(line));
            continue;
        }
        let fields = match delimiter {
            Some(d) => {
                let mut reader = csv::ReaderBuilder::new()
                    .delimiter(d)
                    .has_headers(false)
                    .flexible(true)
                    .trim(csv::Trim::All)
                    .buffer_capacity(l.len() + 1)
                    .from_reader(l.as_bytes());
                let mut record = csv::StringRecord::new();
                reader
                    .read_record(&mut record)
                    .map_err(|e| csv_error(source_name, Some(line), None, e.to_string()))?;
                record.iter().map(str::to_owned).collect()
            }
            None => trimmed.split_whitespace().map(str::to_owned).collect(),
        };
        out.push(Record {
            line,
            fields,
            blank: false,
        });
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

/// Reads the text file at `path` with `config_io::read_text`: a regular file (not a folder,
/// a device or a pipe) of at most `max_bytes` bytes, UTF-8, a leading byte-order mark dropped.
/// Every error names the path.
pub fn read_text(path: &Path, max_bytes: u64) -> Result<String> {
    Ok(config_io::read_text(path, max_bytes)?)
}

/// Parses a design CSV held in `text` (see the module documentation) against `space`, and
/// returns it in physical units with the columns in the space's order. `source_name` names the
/// text in errors. Every cell must be a finite number.
pub fn parse_design(text: &str, source_name: &str, space: &ParameterSpace) -> Result<Table> {
    // A blank line cannot be a run of a design: skipped.
    let mut records = records(text, source_name)?;
    records.retain(|r| !r.blank);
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

/// Reads the design CSV at `path` (see [`parse_design`]; at most [`DEFAULT_MAX_FILE_BYTES`]).
pub fn read_design(path: &Path, space: &ParameterSpace) -> Result<Table> {
    read_design_limited(path, space, DEFAULT_MAX_FILE_BYTES)
}

/// [`read_design`] with a limit on the file's size \[bytes\].
pub fn read_design_limited(path: &Path, space: &ParameterSpace, max_bytes: u64) -> Result<Table> {
    parse_design(
        &read_text(path, max_bytes)?,
        &path.display().to_string(),
        space,
    )
}

/// Parses an outputs CSV held in `text` (see the module documentation). Missing values
/// (empty, NaN, infinite) become NaN; a shard's label line, if any, is checked for its form
/// and otherwise ignored (see [`parse_labelled_outputs`]).
pub fn parse_outputs(text: &str, source_name: &str) -> Result<Table> {
    parse_labelled_outputs(text, source_name).map(|(table, _)| table)
}

/// Parses an outputs CSV held in `text` and its [`ShardLabel`], if it has one.
pub fn parse_labelled_outputs(
    text: &str,
    source_name: &str,
) -> Result<(Table, Option<ShardLabel>)> {
    let label = ShardLabel::find(text, source_name)?;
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
        if record.blank && names.len() > 1 {
            return Err(csv_error(
                source_name,
                Some(record.line),
                None,
                format!(
                    "a blank line in a file of {} metrics: write a failed run as one empty cell per metric ({} commas)",
                    names.len(),
                    names.len() - 1
                ),
            ));
        }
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
    if let Some(label) = &label
        && table.rows() != label.rows().len()
    {
        return Err(csv_error(
            source_name,
            None,
            None,
            format!(
                "the label says shard {} holds design rows {:?} ({} rows), but the file has {} rows",
                label.shard,
                label.rows(),
                label.rows().len(),
                table.rows()
            ),
        ));
    }
    Ok((table, label))
}

/// Reads outputs CSV files (at most [`DEFAULT_MAX_FILE_BYTES`] each) as the outputs of one
/// design. One file is taken as it is. Several must be shards that say which rows they hold
/// ([`ShardLabel`], written by [`write_outputs`]): they are put in shard order, whatever the
/// order given, and a shard given twice, a missing shard, shards of different splits or of
/// different designs are refused. All files must have the same metric columns.
pub fn read_outputs(paths: &[PathBuf]) -> Result<Table> {
    read_outputs_checked(paths, None, DEFAULT_MAX_FILE_BYTES)
}

/// [`read_outputs`] for the design `design`: a labelled file must also be a shard of this
/// design (its fingerprint, [`fingerprint`]), and the files must hold its rows.
pub fn read_outputs_for(paths: &[PathBuf], design: &Table, max_bytes: u64) -> Result<Table> {
    read_outputs_checked(paths, Some(design), max_bytes)
}

fn read_outputs_checked(
    paths: &[PathBuf],
    design: Option<&Table>,
    max_bytes: u64,
) -> Result<Table> {
    if paths.is_empty() {
        return Err(csv_error(
            "(no outputs files)",
            None,
            None,
            "at least one outputs file is needed",
        ));
    }
    let design_print = design.map(fingerprint);
    let mut files: Vec<(&PathBuf, Table, Option<ShardLabel>)> = Vec::with_capacity(paths.len());
    for path in paths {
        let name = path.display().to_string();
        let (table, label) = parse_labelled_outputs(&read_text(path, max_bytes)?, &name)?;
        if let Some((first_path, first, _)) = files.first()
            && first.names() != table.names()
        {
            return Err(csv_error(
                &name,
                None,
                None,
                format!(
                    "metric columns {:?} differ from those of {}: {:?}",
                    table.names(),
                    first_path.display(),
                    first.names()
                ),
            ));
        }
        if let (Some(label), Some(print), Some(design)) = (&label, design_print, design)
            && (label.design != print || label.design_rows != design.rows())
        {
            return Err(csv_error(
                &name,
                None,
                None,
                format!(
                    "holds outputs of another design (fnv1a64:{:016x}, {} rows) than the one given (fnv1a64:{print:016x}, {} rows)",
                    label.design,
                    label.design_rows,
                    design.rows()
                ),
            ));
        }
        files.push((path, table, label));
    }
    if files.len() == 1 {
        let (_, table, label) = files.pop().ok_or_else(|| csv_error("", None, None, ""))?;
        if let Some(label) = label
            && label.shard.count > 1
        {
            return Err(csv_error(
                &paths[0].display().to_string(),
                None,
                None,
                format!(
                    "is shard {} only; give all {} shards",
                    label.shard, label.shard.count
                ),
            ));
        }
        return Ok(table);
    }
    // Several files: shards that say which.
    let mut labelled = Vec::with_capacity(files.len());
    for (path, table, label) in files {
        let Some(label) = label else {
            return Err(csv_error(
                &path.display().to_string(),
                None,
                None,
                "does not say which rows of the design it holds (no `# morris-outputs` label, as `morris run` writes): several outputs files must be labelled shards; join other files into one yourself, in design order",
            ));
        };
        labelled.push((path, table, label));
    }
    let (first_path, first) = (labelled[0].0, labelled[0].2);
    for (path, _, label) in &labelled[1..] {
        if (label.shard.count, label.design, label.design_rows)
            != (first.shard.count, first.design, first.design_rows)
        {
            return Err(csv_error(
                &path.display().to_string(),
                None,
                None,
                format!(
                    "is shard {} of a design of {} rows (fnv1a64:{:016x}), but {} is shard {} of a design of {} rows (fnv1a64:{:016x}): shards of one split of one design only",
                    label.shard,
                    label.design_rows,
                    label.design,
                    first_path.display(),
                    first.shard,
                    first.design_rows,
                    first.design
                ),
            ));
        }
    }
    labelled.sort_by_key(|(_, _, label)| label.shard.index);
    for pair in labelled.windows(2) {
        if pair[0].2.shard.index == pair[1].2.shard.index {
            return Err(csv_error(
                &pair[1].0.display().to_string(),
                None,
                None,
                format!(
                    "is shard {}, given already as {}",
                    pair[1].2.shard,
                    pair[0].0.display()
                ),
            ));
        }
    }
    if labelled.len() != first.shard.count {
        let missing: Vec<String> = (0..first.shard.count)
            .filter(|i| !labelled.iter().any(|(_, _, l)| l.shard.index == *i))
            .take(10)
            .map(|i| format!("{i}/{}", first.shard.count))
            .collect();
        return Err(csv_error(
            &first_path.display().to_string(),
            None,
            None,
            format!(
                "{} of {} shards given; missing: {}",
                labelled.len(),
                first.shard.count,
                missing.join(", ")
            ),
        ));
    }
    let tables: Vec<Table> = labelled.into_iter().map(|(_, table, _)| table).collect();
    Table::concat(&tables)
}

/// The fingerprint of a design: FNV-1a (64 bit) over its columns in the order of their names,
/// each name followed by the bits of its values. The order of the columns does not matter
/// (designs are matched by name), every value does, to the last bit.
pub fn fingerprint(design: &Table) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut hash = OFFSET;
    let mut feed = |bytes: &[u8]| {
        for &b in bytes {
            hash ^= u64::from(b);
            hash = hash.wrapping_mul(PRIME);
        }
    };
    let mut columns: Vec<usize> = (0..design.columns()).collect();
    columns.sort_by(|&a, &b| design.names()[a].cmp(&design.names()[b]));
    feed(&(design.rows() as u64).to_le_bytes());
    for c in columns {
        feed(design.names()[c].as_bytes());
        feed(&[0]);
        for row in 0..design.rows() {
            feed(&design.value(row, c).to_bits().to_le_bytes());
        }
    }
    hash
}

/// What an outputs file of a slice of a design says about itself, in its first line:
/// `# morris-outputs shard=I/N rows=A..B of R design=fnv1a64:HEX`, shard `I` of `N` of the
/// design of `R` rows whose [`fingerprint`] is `HEX`, holding its rows `A..B`. It is a
/// comment for NumPy and SALib, which read the file as before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardLabel {
    /// Which slice.
    pub shard: Shard,
    /// The rows of the whole design.
    pub design_rows: usize,
    /// The design's [`fingerprint`].
    pub design: u64,
}

/// The first words of a [`ShardLabel`] line.
const LABEL_PREFIX: &str = "# morris-outputs";

impl ShardLabel {
    /// The label of `shard` of `design`.
    pub fn new(shard: Shard, design: &Table) -> Self {
        Self {
            shard,
            design_rows: design.rows(),
            design: fingerprint(design),
        }
    }

    /// The design rows the shard holds.
    pub fn rows(&self) -> Range<usize> {
        self.shard.rows(self.design_rows)
    }

    /// The label line of `text` (the comment lines before its first record), if any.
    fn find(text: &str, source_name: &str) -> Result<Option<Self>> {
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            if !line.starts_with('#') {
                return Ok(None);
            }
            if let Some(rest) = line.strip_prefix(LABEL_PREFIX) {
                return Self::parse(rest).map(Some).ok_or_else(|| {
                    csv_error(
                        source_name,
                        Some(i + 1),
                        None,
                        format!(
                            "a malformed shard label {line:?}; expected `{LABEL_PREFIX} shard=I/N rows=A..B of R design=fnv1a64:HEX`"
                        ),
                    )
                });
            }
        }
        Ok(None)
    }

    fn parse(rest: &str) -> Option<Self> {
        let mut shard = None;
        let mut rows = None;
        let mut design_rows = None;
        let mut design = None;
        let mut words = rest.split_whitespace();
        while let Some(word) = words.next() {
            if let Some(v) = word.strip_prefix("shard=") {
                shard = v.parse::<Shard>().ok();
            } else if let Some(v) = word.strip_prefix("rows=") {
                let (a, b) = v.split_once("..")?;
                rows = Some(a.parse::<usize>().ok()?..b.parse::<usize>().ok()?);
                if words.next() != Some("of") {
                    return None;
                }
                design_rows = words.next()?.parse::<usize>().ok();
            } else if let Some(v) = word.strip_prefix("design=fnv1a64:") {
                design = u64::from_str_radix(v, 16).ok();
            } else {
                return None;
            }
        }
        let label = Self {
            shard: shard?,
            design_rows: design_rows?,
            design: design?,
        };
        (label.rows() == rows?).then_some(label)
    }
}

impl std::fmt::Display for ShardLabel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rows = self.rows();
        write!(
            f,
            "{LABEL_PREFIX} shard={} rows={}..{} of {} design=fnv1a64:{:016x}",
            self.shard, rows.start, rows.end, self.design_rows, self.design
        )
    }
}

/// Writes an outputs table as [`write_table`] does, after its label line if it has one.
pub fn write_outputs<W: Write>(
    mut writer: W,
    table: &Table,
    label: Option<&ShardLabel>,
) -> Result<()> {
    if let Some(label) = label {
        writeln!(writer, "{label}").map_err(|e| write_err("shard label", e))?;
    }
    write_table(writer, table)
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
mod tests;
