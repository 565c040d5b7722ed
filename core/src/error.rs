//! The one error type of the core. Every front maps it once: the service to `tonic::Status`,
//! the FMU to an FMI status and a log line.

use std::borrow::Cow;
use std::fmt;

use thiserror::Error;

/// One step of a [`FieldPath`]: a field by name, or an element of a repeated field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    /// A field, by the name the service's `.proto` gives it (`obstacles`, `radius`).
    Name(Cow<'static, str>),
    /// An element, counted from 0.
    Index(usize),
}

/// Where in the input a bad value lies, from the outermost field in: `obstacles`, `2`,
/// `sphere`, `radius`. Each front renders it for its users: [`Display`](fmt::Display) gives the
/// service's spelling (`obstacles[2].sphere.radius`), the FMU names its own variable
/// (`obstacle[3].radius`) from the [`segments`](FieldPath::segments).
///
/// A front that names a field of its own making may give the whole path as one name
/// (`From<&str>`, `From<String>`); it is rendered as given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldPath(Vec<Segment>);

impl FieldPath {
    /// The top-level field `name`.
    pub fn new(name: impl Into<Cow<'static, str>>) -> Self {
        Self(vec![Segment::Name(name.into())])
    }

    /// The field `name` of this one.
    #[must_use]
    pub fn field(mut self, name: impl Into<Cow<'static, str>>) -> Self {
        self.0.push(Segment::Name(name.into()));
        self
    }

    /// Element `index` of this one.
    #[must_use]
    pub fn index(mut self, index: usize) -> Self {
        self.0.push(Segment::Index(index));
        self
    }

    /// This path seen from the enclosing field `name` (`weights.x` within `dmp` is
    /// `dmp.weights.x`).
    #[must_use]
    pub fn within(mut self, name: impl Into<Cow<'static, str>>) -> Self {
        self.0.insert(0, Segment::Name(name.into()));
        self
    }

    /// The names and indices, outermost first.
    pub fn segments(&self) -> &[Segment] {
        &self.0
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, segment) in self.0.iter().enumerate() {
            match segment {
                Segment::Name(name) if k == 0 => f.write_str(name)?,
                Segment::Name(name) => write!(f, ".{name}")?,
                Segment::Index(i) => write!(f, "[{i}]")?,
            }
        }
        Ok(())
    }
}

impl From<&str> for FieldPath {
    fn from(name: &str) -> Self {
        Self::new(name.to_string())
    }
}

impl From<&String> for FieldPath {
    fn from(name: &String) -> Self {
        Self::new(name.clone())
    }
}

impl From<String> for FieldPath {
    fn from(name: String) -> Self {
        Self::new(name)
    }
}

/// `(owner, name)`: the field `name` of the top-level field `owner` (`params.damping`).
impl From<(&'static str, &'static str)> for FieldPath {
    fn from((owner, name): (&'static str, &'static str)) -> Self {
        Self::new(owner).field(name)
    }
}

/// A path equals the text of its rendering (`path == "q[3]"`).
impl PartialEq<str> for FieldPath {
    fn eq(&self, other: &str) -> bool {
        /// Consumes the text as the rendering is written; a mismatch fails the write.
        struct Rest<'a>(&'a str);
        impl fmt::Write for Rest<'_> {
            fn write_str(&mut self, s: &str) -> fmt::Result {
                self.0 = self.0.strip_prefix(s).ok_or(fmt::Error)?;
                Ok(())
            }
        }
        let mut rest = Rest(other);
        fmt::write(&mut rest, format_args!("{self}")).is_ok() && rest.0.is_empty()
    }
}

/// Names a field for a check, made into a [`FieldPath`] only when the check fails, so a valid
/// value costs no allocation: a top-level name, an `(owner, name)` pair, or a closure.
pub(crate) trait Names {
    fn path(self) -> FieldPath;
}

impl Names for &'static str {
    fn path(self) -> FieldPath {
        FieldPath::new(self)
    }
}

impl Names for (&'static str, &'static str) {
    fn path(self) -> FieldPath {
        self.into()
    }
}

impl<F: FnOnce() -> FieldPath> Names for F {
    fn path(self) -> FieldPath {
        self()
    }
}

/// Everything that can go wrong in the core, with the context a caller needs to fix it.
///
/// Variants about input carry the typed [`FieldPath`] of the bad value, which each front
/// renders in its own terms (the message of this error uses the service's spelling:
/// `q[3]`, `obstacles[2].sphere.radius`, `params.influence_distance`).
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
        field: FieldPath,
        expected: usize,
        got: usize,
    },
    /// A value that is not acceptable, with the reason.
    #[error("{field}: {reason}")]
    InvalidInput { field: FieldPath, reason: String },
}

impl Error {
    /// The input field the error is about, where it is about one.
    pub fn field(&self) -> Option<&FieldPath> {
        match self {
            Error::WrongLength { field, .. } | Error::InvalidInput { field, .. } => Some(field),
            _ => None,
        }
    }

    /// The same error seen from the enclosing field `name` (see [`FieldPath::within`]); other
    /// errors unchanged.
    #[must_use]
    pub fn within(self, name: &'static str) -> Self {
        match self {
            Error::InvalidInput { field, reason } => Error::InvalidInput {
                field: field.within(name),
                reason,
            },
            Error::WrongLength {
                field,
                expected,
                got,
            } => Error::WrongLength {
                field: field.within(name),
                expected,
                got,
            },
            other => other,
        }
    }

    /// Shorthand for [`Error::InvalidInput`].
    pub fn invalid(field: impl Into<FieldPath>, reason: impl Into<String>) -> Self {
        Error::InvalidInput {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// `Result` with the core's [`Error`](enum@Error).
pub type Result<T> = std::result::Result<T, Error>;

/// The error of a failed check, built out of line: the checks stay small enough to inline,
/// so a valid value costs its comparisons only.
#[cold]
#[inline(never)]
pub(crate) fn rejected(field: impl Names, reason: impl FnOnce() -> String) -> Error {
    Error::invalid(field.path(), reason())
}

/// Checks that `value` is finite, naming `field` otherwise.
#[inline]
pub(crate) fn ensure_finite(field: impl Names, value: f64) -> Result<()> {
    check_size(field, value, SizeRule::Any, f64::INFINITY)
}

/// Checks that `value` is finite and strictly positive.
#[inline]
pub(crate) fn ensure_positive(field: impl Names, value: f64) -> Result<()> {
    check_size(field, value, SizeRule::Positive, f64::INFINITY)
}

/// Checks that `value` is finite and not negative.
#[inline]
pub(crate) fn ensure_non_negative(field: impl Names, value: f64) -> Result<()> {
    check_size(field, value, SizeRule::NonNegative, f64::INFINITY)
}

/// Checks that every element of `values` is finite, naming the first that is not (`field[i]`).
#[inline]
pub(crate) fn ensure_all_finite(field: impl Names, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(rejected(
            || field.path().index(i),
            || format!("must be finite, got {}", values[i]),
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
    /// Finite.
    Any,
}

/// Checks that `value` follows `rule` and is at most `max`: the one copy of the finite,
/// positive, non-negative and at-most rules and of their messages.
///
/// The test is one expression and the error is built out of line from the values themselves
/// (no closure over them), so that a valid value costs its comparisons only: a closure capturing
/// `value` by reference made every check store its field's name and value on the stack first.
#[inline]
pub(crate) fn check_size(field: impl Names, value: f64, rule: SizeRule, max: f64) -> Result<()> {
    // Comparisons only (NaN fails each): `is_finite` beside them compiled to integer work.
    let above_floor = match rule {
        SizeRule::Positive => value > 0.0,
        SizeRule::NonNegative => value >= 0.0,
        SizeRule::Any => value >= -f64::MAX,
    };
    if above_floor && value <= max.min(f64::MAX) {
        Ok(())
    } else {
        Err(size_rejected(field, value, rule, max))
    }
}

/// The error of a failed [`check_size`].
#[cold]
#[inline(never)]
fn size_rejected(field: impl Names, value: f64, rule: SizeRule, max: f64) -> Error {
    let reason = if !value.is_finite() {
        format!("must be finite, got {value}")
    } else if rule == SizeRule::Positive && value <= 0.0 {
        format!("must be positive, got {}", short(value))
    } else if value < 0.0 && rule != SizeRule::Any {
        format!("must not be negative, got {}", short(value))
    } else {
        format!("must be at most {}, got {}", short(max), short(value))
    };
    Error::invalid(field.path(), reason)
}

/// Checks that every element of `values` is finite and within `±max`, naming the first that
/// is not (`field[i]`).
#[inline]
pub(crate) fn check_all_within(field: impl Names, values: &[f64], max: f64) -> Result<()> {
    match values.iter().position(|v| !v.is_finite() || v.abs() > max) {
        None => Ok(()),
        Some(i) => {
            let v = values[i];
            Err(rejected(
                || field.path().index(i),
                || {
                    if v.is_finite() {
                        format!("must be within ±{}, got {}", short(max), short(v))
                    } else {
                        format!("must be finite, got {v}")
                    }
                },
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_path_renders_in_the_service_spelling_and_equals_only_its_whole_text() {
        let path = FieldPath::new("obstacles")
            .index(2)
            .field("convex")
            .field("points")
            .index(3)
            .index(1);
        assert_eq!(path.to_string(), "obstacles[2].convex.points[3][1]");
        assert!(path == *"obstacles[2].convex.points[3][1]");
        assert!(path != *"obstacles[2].convex.points[3]");
        assert!(path != *"obstacles[2].convex.points[3][1].x");
        let dmp = Error::invalid(("weights", "x"), "must be finite").within("dmp");
        assert_eq!(dmp.to_string(), "dmp.weights.x: must be finite");
        assert_eq!(dmp.field().unwrap().segments().len(), 3);
    }
}
