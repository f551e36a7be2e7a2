//! One vocabulary for a bad field: [`FieldError`] (the field's path, the value, what was
//! expected) and the small checks every configuration uses ([`finite`], [`positive`],
//! [`non_negative`], [`within`], [`at_most`]). Each crate wraps a [`FieldError`] in its own
//! error type (`From`), whose message keeps the crate's prefix.

use std::borrow::Cow;

use crate::readable_number;

/// A value outside its field's domain. Its message is one line: ``` `field` = value: expected ```.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}` = {}: {expected}", readable_number(*value))]
pub struct FieldError {
    /// The field's path, for example `actuators[0].cylinder.rod_side_area`.
    pub field: String,
    /// The rejected value (NaN where it is not a number).
    pub value: f64,
    /// What would have been accepted, for example `must be finite and > 0`.
    pub expected: Cow<'static, str>,
}

impl FieldError {
    /// A field error of `field` for `value`, `expected` saying what is accepted.
    pub fn new(field: &str, value: f64, expected: impl Into<Cow<'static, str>>) -> Self {
        Self {
            field: field.to_owned(),
            value,
            expected: expected.into(),
        }
    }
}

/// The result of a field check: the value, or why it is refused.
pub type FieldResult = Result<f64, FieldError>;

/// `value` if it is finite ("must be finite").
///
/// # Errors
/// [`FieldError`] for NaN and the infinities.
pub fn finite(field: &str, value: f64) -> FieldResult {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(FieldError::new(field, value, "must be finite"))
    }
}

/// `value` if it is finite and > 0 ("must be finite and > 0").
///
/// # Errors
/// [`FieldError`] for zero, a negative number, NaN and the infinities.
pub fn positive(field: &str, value: f64) -> FieldResult {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(FieldError::new(field, value, "must be finite and > 0"))
    }
}

/// `value` if it is finite and >= 0 ("must be finite and >= 0").
///
/// # Errors
/// [`FieldError`] for a negative number, NaN and the infinities.
pub fn non_negative(field: &str, value: f64) -> FieldResult {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(FieldError::new(field, value, "must be finite and >= 0"))
    }
}

/// `value` if it lies in `[min, max]`; `expected` says so in the caller's words (a
/// plausibility bound names the machine it stands for).
///
/// # Errors
/// [`FieldError`] with `expected` for a value outside the range and for NaN.
pub fn within(
    field: &str,
    value: f64,
    min: f64,
    max: f64,
    expected: impl Into<Cow<'static, str>>,
) -> FieldResult {
    if (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(FieldError::new(field, value, expected))
    }
}

/// `value` if its magnitude is at most `max`; `expected` says so in the caller's words.
///
/// # Errors
/// [`FieldError`] with `expected` for a larger magnitude and for NaN.
pub fn at_most(
    field: &str,
    value: f64,
    max: f64,
    expected: impl Into<Cow<'static, str>>,
) -> FieldResult {
    if value.abs() <= max {
        Ok(value)
    } else {
        Err(FieldError::new(field, value, expected))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each check at its boundary and beyond, on both sides; NaN and the infinities refused by
    /// every check; the message names the field and the value (large ones in exponent form).
    #[test]
    fn checks_accept_their_domain_and_name_field_and_value() {
        let accepted = |r: FieldResult| r.is_ok();
        assert!(accepted(finite("a", -1e300)));
        assert!(accepted(positive("a", f64::MIN_POSITIVE)));
        assert!(!accepted(positive("a", 0.0)));
        assert!(!accepted(positive("a", -1.0)));
        assert!(accepted(non_negative("a", 0.0)));
        assert!(accepted(non_negative("a", -0.0)));
        assert!(!accepted(non_negative("a", -1e-300)));
        assert!(accepted(within("a", 1.0, 1.0, 2.0, "in [1, 2]")));
        assert!(accepted(within("a", 2.0, 1.0, 2.0, "in [1, 2]")));
        assert!(!accepted(within("a", 2.000_000_1, 1.0, 2.0, "in [1, 2]")));
        assert!(!accepted(within("a", 0.999_999_9, 1.0, 2.0, "in [1, 2]")));
        assert!(accepted(at_most("a", -3.0, 3.0, "|a| <= 3")));
        assert!(!accepted(at_most("a", 3.1, 3.0, "|a| <= 3")));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(!accepted(finite("a", bad)));
            assert!(!accepted(positive("a", bad)));
            assert!(!accepted(non_negative("a", bad)));
            assert!(!accepted(at_most("a", bad, 3.0, "x")));
            assert!(!accepted(within("a", bad, f64::MIN, f64::MAX, "x")));
        }
        let e = positive("pump.displacement", -1e300).expect_err("negative");
        assert_eq!(
            e.to_string(),
            "`pump.displacement` = -1e300: must be finite and > 0"
        );
        let e = at_most("x", 1e12, 100.0, format!("must be within {} m", 100)).expect_err("big");
        assert_eq!(e.to_string(), "`x` = 1e12: must be within 100 m");
        assert_eq!(e.field, "x");
        assert_eq!(e.value, 1e12);
    }
}
