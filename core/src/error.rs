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
            format!("must be positive, got {value}"),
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
            format!("must not be negative, got {value}"),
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
