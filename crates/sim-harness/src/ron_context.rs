//! Parse errors of RON files with the field they are in.
//!
//! The RON parser gives line and column, and names the field for unknown and missing fields,
//! but a wrong type reads only "12:13-12:14: Expected float". [`describe`] adds the field
//! written before the error's column on its line and the text found there:
//! "12:13-12:14: Expected float (field `gravity`, found `"x"`)".
//!
//! The same small module is kept in each crate that reads RON (arm-kinematics, hydro-model,
//! sensitivity, sim-harness): none of them may depend on another for it.

/// The parser's message, with the field and the text found at the error's position where the
/// message does not name a field already.
pub(crate) fn describe(text: &str, error: &ron::error::SpannedError) -> String {
    let message = error.to_string();
    if message.contains("field") {
        return message;
    }
    let (line, col) = (error.span.start.line, error.span.start.col);
    match (field_at(text, line, col), found_at(text, line, col)) {
        (Some(field), Some(found)) => format!("{message} (field `{field}`, found `{found}`)"),
        (Some(field), None) => format!("{message} (field `{field}`)"),
        (None, Some(found)) => format!("{message} (found `{found}`)"),
        (None, None) => message,
    }
}

/// The characters of line `line` (1-based) before column `col` (1-based, in characters), with
/// string contents blanked so that a `:` inside a string does not count, and a line comment cut.
fn code_before(text: &str, line: usize, col: usize) -> Option<String> {
    let line_text = text.lines().nth(line.checked_sub(1)?)?;
    let mut code = String::new();
    let (mut in_string, mut escaped) = (false, false);
    for c in line_text.chars().take(col.saturating_sub(1)) {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            code.push(' ');
        } else if c == '"' {
            in_string = true;
            code.push(' ');
        } else {
            code.push(c);
        }
    }
    Some(match code.find("//") {
        Some(comment) => code[..comment].to_owned(),
        None => code,
    })
}

/// The field name written before column `col` of line `line`: the identifier in front of the
/// last `:` ahead of the column.
fn field_at(text: &str, line: usize, col: usize) -> Option<String> {
    let code = code_before(text, line, col)?;
    let colon = code.rfind(':')?;
    let name: Vec<char> = code[..colon]
        .trim_end()
        .chars()
        .rev()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect();
    (!name.is_empty()).then(|| name.into_iter().rev().collect())
}

/// The token at column `col` of line `line`, up to the next separator, at most 40 characters.
fn found_at(text: &str, line: usize, col: usize) -> Option<String> {
    let line_text = text.lines().nth(line.checked_sub(1)?)?;
    let token: String = line_text
        .chars()
        .skip(col.saturating_sub(1))
        .take_while(|c| !matches!(c, ',' | ')' | ']' | '}'))
        .take(40)
        .collect();
    let token = token.trim();
    (!token.is_empty()).then(|| token.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Sample {
        name: String,
        gravity: f64,
        links: Vec<(f64, f64)>,
    }

    fn message(text: &str) -> String {
        match ron::from_str::<Sample>(text) {
            Ok(_) => String::new(),
            Err(e) => describe(text, &e),
        }
    }

    #[test]
    fn wrong_types_name_the_field_and_what_was_found() {
        let m = message("(\n  name: \"a: b\",\n  gravity: \"x\",\n  links: [],\n)");
        assert!(m.starts_with("3:"), "{m}");
        assert!(
            m.contains("field `gravity`") && m.contains("found `\"x\"`"),
            "{m}"
        );
        let m = message("(name: \"a\", gravity: 9.8, links: [(1.0, true)])");
        assert!(
            m.contains("field `links`") && m.contains("found `true`"),
            "{m}"
        );
        // A message that names its field already is left as it is.
        let m = message("(name: \"a\", gravity: 9.8, links: [], extra: 1)");
        assert!(m.contains("extra") && !m.contains("found"), "{m}");
        // Nothing to add at the very start.
        assert!(!message("").is_empty());
    }
}
