//! Parameter validation errors shared by every constructor and spec.

use thiserror::Error;

/// A rejected parameter, naming the offending field by its dotted path
/// (e.g. `controller.kp`) so a user can find it in the experiment file.
#[derive(Clone, Debug, Error, PartialEq)]
#[error("{field}: {reason}")]
pub struct ParamError {
    /// Dotted path of the field, outermost first.
    pub field: String,
    /// What is wrong with it, including the offending value.
    pub reason: String,
}

impl ParamError {
    /// A new error for `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Prefixes the field path, so inner constructors need not know where they sit.
    pub fn within(mut self, prefix: &str) -> Self {
        if !prefix.is_empty() {
            self.field = if self.field.is_empty() {
                prefix.to_string()
            } else {
                format!("{prefix}.{}", self.field)
            };
        }
        self
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError::new(
            field,
            format!("must be finite, got {value}"),
        ))
    }
}

/// Checks that `value` is finite and `>= 0`.
pub(crate) fn non_negative(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ParamError::new(
            field,
            format!("must be finite and >= 0, got {value}"),
        ))
    }
}

/// Checks that `value` is finite and `> 0`.
pub fn positive(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::new(
            field,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// Checks a sample period: finite and `> 0`.
pub(crate) fn sample_period(field: &str, ts: f64) -> Result<f64, ParamError> {
    positive(field, ts)
}
