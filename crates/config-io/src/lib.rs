//! Reading the workspace's configuration files: one reader for every RON file (the robot, the
//! hydraulics, the IK settings, the Morris problems, the scenarios and the step tests) and a
//! bounded reader of text files for everything else a command reads.
//!
//! What a user gets from it, whichever file they got wrong:
//! - **One line per mistake, naming the file, the position and the whole path of the field**:
//!   `scenarios/square/nominal.ron:12:30: Expected float (field `operator.segments\[2\].duration_s`,
//!   found `"two"`)`. The path comes from [`serde_path_to_error`] wrapped around RON's own
//!   deserializer (RON alone names only the innermost field, and for a wrong type no field at
//!   all); line and column are RON's.
//! - **Bounded reads** ([`read_text`]): only regular files (a character device such as
//!   `/dev/zero` or a folder is refused before anything is read), at most a stated number of
//!   bytes ([`DEFAULT_MAX_BYTES`] for configuration files; a file that grows while it is read is
//!   cut at the limit and refused), UTF-8 checked, a leading byte-order mark dropped (editors on
//!   Windows write one).
//! - **I/O errors that say what was being done** ([`Action`]: reading or writing) and to which
//!   path.
//! - **One vocabulary for a bad field** ([`field`]): [`FieldError`] (field, value, expected) and
//!   the checks `finite`, `positive`, `non_negative`, `within` and `at_most`.
//!
//! Each crate that reads a file keeps its own error type and wraps [`Error`] in a variant of it;
//! the message is printed once ([`Error`] has no `source()`: its text already holds the cause, so
//! a chain printer such as anyhow's `{:#}` does not repeat it).
//!
//! Why serde_path_to_error: it is the community's crate for exactly this (a `Deserializer`
//! wrapper that tracks the path, used with serde_json, toml and others) and works with any serde
//! format, so the path logic is not written again here.
//!
//! No thesis equations live here.

pub mod field;

pub use field::FieldError;

use std::fmt;
use std::io::Read as _;
use std::path::Path;

use serde::de::DeserializeOwned;

/// Largest configuration file read by default \[bytes\]: 16 MiB. Every configuration file of the
/// workspace is a few kB; a file beyond this is not a configuration file.
pub const DEFAULT_MAX_BYTES: u64 = 16 << 20;

/// What was being done with a file when the operating system refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Reading a file or its metadata.
    Reading,
    /// Creating, writing or renaming a file or folder.
    Writing,
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Reading => "reading",
            Self::Writing => "writing",
        })
    }
}

/// Everything that can go wrong while reading a configuration file. Each message is one line
/// that names the file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// The operating system refused.
    #[error("{action} {path}: {message}")]
    Io {
        /// Reading or writing.
        action: Action,
        /// The path.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// The path is not a regular file (a folder, a device, a pipe, a socket).
    #[error("reading {path}: not a regular file ({kind})")]
    NotAFile {
        /// The path.
        path: String,
        /// What it is instead.
        kind: &'static str,
    },
    /// The file is larger than the limit.
    #[error("reading {path}: {size} bytes, more than the limit of {limit} bytes")]
    TooLarge {
        /// The path.
        path: String,
        /// Its size (at least; a growing file is cut at limit + 1) \[bytes\].
        size: u64,
        /// The limit \[bytes\].
        limit: u64,
    },
    /// The file is not UTF-8 text.
    #[error("reading {path}: not UTF-8 text (invalid byte at offset {offset})")]
    NotUtf8 {
        /// The path.
        path: String,
        /// Offset of the first invalid byte.
        offset: usize,
    },
    /// The text is not valid RON for the expected type.
    #[error("{source_name}:{line}:{column}: {message}")]
    Parse {
        /// The file's name (or `<string>`).
        source_name: String,
        /// Line of the error, 1-based.
        line: usize,
        /// Column of the error, 1-based, in characters.
        column: usize,
        /// The full path of the field being read when the error happened (`.` for the top
        /// level), as [`serde_path_to_error`] writes it: `operator.segments[2].duration_s`.
        field: String,
        /// The parser's message with the field and the text found at the position.
        message: String,
    },
}

impl Error {
    /// An [`Error::Io`].
    pub fn io(action: Action, path: &Path, error: &std::io::Error) -> Self {
        Self::Io {
            action,
            path: path.display().to_string(),
            message: error.to_string(),
        }
    }
}

/// Result type of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What a path is, for [`Error::NotAFile`].
fn kind_of(metadata: &std::fs::Metadata) -> &'static str {
    let t = metadata.file_type();
    if t.is_dir() {
        return "a folder";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a named pipe";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "not a file"
}

/// Reads at most `max_bytes` of the regular file at `path` (symbolic links followed).
///
/// # Errors
/// [`Error::Io`] (reading), [`Error::NotAFile`] for anything but a regular file (checked before
/// a byte is read), [`Error::TooLarge`] beyond `max_bytes` (by its size, and again while reading,
/// for a file that grows).
pub fn read_bytes(path: &Path, max_bytes: u64) -> Result<Vec<u8>> {
    let metadata = std::fs::metadata(path).map_err(|e| Error::io(Action::Reading, path, &e))?;
    if !metadata.is_file() {
        return Err(Error::NotAFile {
            path: path.display().to_string(),
            kind: kind_of(&metadata),
        });
    }
    let too_large = |size| Error::TooLarge {
        path: path.display().to_string(),
        size,
        limit: max_bytes,
    };
    if metadata.len() > max_bytes {
        return Err(too_large(metadata.len()));
    }
    let file = std::fs::File::open(path).map_err(|e| Error::io(Action::Reading, path, &e))?;
    // The size is known to be at most max_bytes; reserve it, and read one byte more to see a
    // file that grew meanwhile.
    let capacity = usize::try_from(metadata.len()).unwrap_or(0);
    let mut bytes = Vec::with_capacity(capacity);
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(Action::Reading, path, &e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// Reads the regular file at `path` as UTF-8 text of at most `max_bytes`, without a leading
/// byte-order mark.
///
/// # Errors
/// As [`read_bytes`], and [`Error::NotUtf8`].
pub fn read_text(path: &Path, max_bytes: u64) -> Result<String> {
    let bytes = read_bytes(path, max_bytes)?;
    let mut text = String::from_utf8(bytes).map_err(|e| Error::NotUtf8 {
        path: path.display().to_string(),
        offset: e.utf8_error().valid_up_to(),
    })?;
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

/// `text` without a leading UTF-8 byte-order mark.
pub fn strip_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// Parses RON text into `T`; `source_name` names the text in errors (a file's path, or
/// `<string>`). A leading byte-order mark is ignored.
///
/// # Errors
/// [`Error::Parse`] with line, column, the full path of the field and the text found there.
pub fn from_ron_str<T: DeserializeOwned>(text: &str, source_name: &str) -> Result<T> {
    let text = strip_bom(text);
    let mut deserializer = ron::Deserializer::from_str(text)
        .map_err(|e| parse_error(text, source_name, &e, String::from(".")))?;
    let value = match serde_path_to_error::deserialize::<_, T>(&mut deserializer) {
        Ok(value) => value,
        Err(e) => {
            let field = e.path().to_string();
            let spanned = deserializer.span_error(e.into_inner());
            return Err(parse_error(text, source_name, &spanned, field));
        }
    };
    deserializer
        .end()
        .map_err(|e| parse_error(text, source_name, &deserializer.span_error(e), ".".into()))?;
    Ok(value)
}

/// Reads (at most [`DEFAULT_MAX_BYTES`]) and parses the RON file at `path`.
///
/// # Errors
/// As [`read_text`] and [`from_ron_str`]; the file's path names it.
pub fn load_ron<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = read_text(path, DEFAULT_MAX_BYTES)?;
    from_ron_str(&text, &path.display().to_string())
}

/// The parser's error as an [`Error::Parse`]: the field's full path and the text found at the
/// position are added where the parser's message does not name a field already.
fn parse_error(
    text: &str,
    source_name: &str,
    error: &ron::error::SpannedError,
    field: String,
) -> Error {
    let (line, column) = (error.span.start.line, error.span.start.col);
    let mut message = error.code.to_string();
    let named = message.contains("field");
    let found = found_at(text, line, column);
    let has_path = field != "." && !field.is_empty();
    match (named, has_path, found) {
        (true, true, _) => message.push_str(&format!(" (in `{field}`)")),
        (true, false, _) => {}
        (false, true, Some(found)) => {
            message.push_str(&format!(" (field `{field}`, found `{found}`)"));
        }
        (false, true, None) => message.push_str(&format!(" (field `{field}`)")),
        (false, false, Some(found)) => message.push_str(&format!(" (found `{found}`)")),
        (false, false, None) => {}
    }
    Error::Parse {
        source_name: source_name.to_owned(),
        line,
        column,
        field,
        message: one_line(&message),
    }
}

/// A number as a person reads it in an error message: very large and very small magnitudes in
/// exponent form (`1e300`, not 301 digits; `1e-12`), the rest as Rust prints them.
pub fn readable_number(value: f64) -> String {
    let a = value.abs();
    if a.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{value:e}")
    } else {
        value.to_string()
    }
}

/// `text` on one line: line breaks and other control characters shown escaped.
pub fn one_line(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// The token at column `col` (1-based, characters) of line `line` (1-based), up to the next
/// separator, at most 40 characters.
fn found_at(text: &str, line: usize, col: usize) -> Option<String> {
    let line_text = text.lines().nth(line.checked_sub(1)?)?;
    let token: String = line_text
        .chars()
        .skip(col.saturating_sub(1))
        .take_while(|c| !matches!(c, ',' | ')' | ']' | '}'))
        .take(40)
        .collect();
    let token = token.trim();
    (!token.is_empty()).then(|| one_line(token))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Segment {
        duration_s: f64,
        velocity: [f64; 3],
    }

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Operator {
        segments: Vec<Segment>,
    }

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Sample {
        name: String,
        gravity: f64,
        operator: Operator,
    }

    fn message(text: &str) -> String {
        match from_ron_str::<Sample>(text, "x.ron") {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        }
    }

    const GOOD: &str = "(\n  name: \"a: b\",\n  gravity: 9.81,\n  operator: (segments: [\n    (duration_s: 1.0, velocity: (0.1, 0.0, 0.0)),\n    (duration_s: 2.0, velocity: (0.0, 0.1, 0.0)),\n  ]),\n)";

    #[test]
    fn a_good_file_parses_with_or_without_a_byte_order_mark() {
        let a: Sample = from_ron_str(GOOD, "x").expect("parses");
        let b: Sample = from_ron_str(&format!("\u{feff}{GOOD}"), "x").expect("parses");
        assert_eq!(a, b);
        assert_eq!(a.operator.segments[1].duration_s, 2.0);
    }

    #[test]
    fn a_wrong_type_deep_inside_names_the_whole_path_the_position_and_the_text() {
        let m = message(&GOOD.replace("duration_s: 2.0", "duration_s: \"two\""));
        assert!(m.starts_with("x.ron:6:"), "{m}");
        assert!(m.contains("Expected float"), "{m}");
        assert!(m.contains("field `operator.segments[1].duration_s`"), "{m}");
        assert!(m.contains("found `\"two\"`"), "{m}");
        let m = message(&GOOD.replace("gravity: 9.81", "gravity: true"));
        assert!(
            m.contains("field `gravity`") && m.contains("found `true`"),
            "{m}"
        );
    }

    #[test]
    fn unknown_and_missing_fields_keep_the_parsers_words_and_add_where() {
        let m = message(&GOOD.replace("velocity: (0.0, 0.1", "speed: (0.0, 0.1"));
        assert!(m.contains("speed") && m.contains("duration_s"), "{m}");
        assert!(m.contains("operator.segments[1]"), "{m}");
        let m = message(&GOOD.replace("  gravity: 9.81,\n", ""));
        assert!(m.contains("gravity") && m.contains("missing"), "{m}");
        assert!(!m.contains('\n'));
    }

    #[test]
    fn trailing_text_and_empty_text_are_errors() {
        assert!(message(&format!("{GOOD} extra")).contains("x.ron:"));
        assert!(!message("").is_empty());
    }

    #[test]
    fn control_characters_are_escaped() {
        let m = message(&GOOD.replace("gravity: 9.81", "gravity: \"\u{0}\u{7}\""));
        assert!(!m.contains('\u{0}') && !m.contains('\u{7}'), "{m:?}");
        assert!(m.contains("\\u{0}"), "{m}");
    }

    proptest::proptest! {
        #[test]
        fn no_text_makes_the_reader_panic_or_print_two_lines(text in "\\PC{0,200}") {
            if let Err(e) = from_ron_str::<Sample>(&text, "p.ron") {
                let m = e.to_string();
                proptest::prop_assert!(!m.contains('\n'));
                proptest::prop_assert!(m.starts_with("p.ron:"));
            }
        }

        #[test]
        fn mutations_of_a_good_file_never_panic(at in 0usize..200, with in "\\PC{0,3}") {
            let mut text: Vec<char> = GOOD.chars().collect();
            let at = at.min(text.len());
            text.splice(at..(at + 1).min(text.len()), with.chars());
            let text: String = text.into_iter().collect();
            let _ = from_ron_str::<Sample>(&text, "m.ron");
        }
    }
}
