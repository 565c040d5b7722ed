//! The one error type of the core. Every front maps it once: the service to `tonic::Status`,
//! the FMU to an FMI status and a log line.

use thiserror::Error;

/// Everything that can go wrong in the core, with the context a caller needs to fix it.
///
/// Variants about input carry a `field` path in the same spelling the service's messages use
/// (`q[3]`, `obstacles[2].sphere.radius`, `params.influence_distance`), so a front can report
/// it without translating.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// The robot description could not be read or parsed.
    #[error("{path}: cannot read robot description: {reason}")]
    UrdfRead { path: String, reason: String },
    /// The robot description was read but does not describe a robot we can use.
    #[error("{path}: {reason}")]
    UrdfInvalid { path: String, reason: String },
    /// A collision mesh could not be read or is degenerate.
    #[error("mesh {path}: {reason}")]
    Mesh { path: String, reason: String },
    /// A link name that the model does not have.
    #[error("unknown link '{name}'; links are: {known}")]
    UnknownLink { name: String, known: String },
    /// A vector of the wrong length.
    #[error("{field}: expected {expected} values, got {got}")]
    WrongLength {
        field: String,
        expected: usize,
        got: usize,
    },
    /// A value that is not acceptable, with the reason.
    #[error("{field}: {reason}")]
    InvalidInput { field: String, reason: String },
}

impl Error {
    /// The input field the error is about, where it is about one.
    pub fn field(&self) -> Option<&str> {
        match self {
            Error::WrongLength { field, .. } | Error::InvalidInput { field, .. } => Some(field),
            _ => None,
        }
    }

    /// Shorthand for [`Error::InvalidInput`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidInput {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// `Result` with the core's [`Error`](enum@Error).
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that `value` is finite, naming `field` otherwise.
pub(crate) fn ensure_finite(field: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("must be finite, got {value}"),
        ))
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn ensure_positive(field: &str, value: f64) -> Result<()> {
    ensure_finite(field, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("must be positive, got {}", short(value)),
        ))
    }
}

/// Checks that `value` is finite and not negative.
pub(crate) fn ensure_non_negative(field: &str, value: f64) -> Result<()> {
    ensure_finite(field, value)?;
    if value >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("must not be negative, got {}", short(value)),
        ))
    }
}

/// Checks that every element of `values` is finite, naming the first that is not (`field[i]`).
pub(crate) fn ensure_all_finite(field: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("must be finite, got {}", values[i]),
        )),
    }
}

/// `value` written short for a message: plain where that is short (up to 12 characters) or not
/// longer than the exponent form, otherwise in exponent notation (`1e308`, not 309 digits).
/// Either way it reads back as the same number.
pub fn short(value: f64) -> String {
    let plain = value.to_string();
    let exponent = format!("{value:e}");
    if plain.len() <= 12 || plain.len() <= exponent.len() {
        plain
    } else {
        exponent
    }
}

/// How a size must lie, for [`check_size`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SizeRule {
    /// Finite and strictly positive.
    Positive,
    /// Finite and not negative.
    NonNegative,
}

/// Checks that `value` follows `rule` and is at most `max`; the field's name is made by
/// `field` only when it does not, so a valid value costs no allocation.
pub(crate) fn check_size(
    field: impl FnOnce() -> String,
    value: f64,
    rule: SizeRule,
    max: f64,
) -> Result<()> {
    let reason = if !value.is_finite() {
        format!("must be finite, got {value}")
    } else if rule == SizeRule::Positive && value <= 0.0 {
        format!("must be positive, got {}", short(value))
    } else if value < 0.0 {
        format!("must not be negative, got {}", short(value))
    } else if value > max {
        format!("must be at most {}, got {}", short(max), short(value))
    } else {
        return Ok(());
    };
    Err(Error::invalid(field(), reason))
}

/// Checks that every element of `values` is finite and within `±max`, naming the first that
/// is not (`field[i]`, the name made by `field` only then).
pub(crate) fn check_all_within(
    field: impl FnOnce() -> String,
    values: &[f64],
    max: f64,
) -> Result<()> {
    match values.iter().position(|v| !v.is_finite() || v.abs() > max) {
        None => Ok(()),
        Some(i) => {
            let v = values[i];
            let reason = if v.is_finite() {
                format!("must be within ±{}, got {}", short(max), short(v))
            } else {
                format!("must be finite, got {v}")
            };
            Err(Error::invalid(format!("{}[{i}]", field()), reason))
        }
    }
}
