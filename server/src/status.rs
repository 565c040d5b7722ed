//! The one place where errors become gRPC statuses.
//!
//! Bad input is `INVALID_ARGUMENT` with the field path and the reason, an unknown robot is
//! `NOT_FOUND` listing the known ones, a request past a server limit is `RESOURCE_EXHAUSTED`.
//! Nothing a client sends maps to `INTERNAL`.

use tonic::{Code, Status};

/// Why the service refused a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// The core refused the input (or could not do what was asked).
    #[error(transparent)]
    Core(#[from] linkavoid::Error),
    /// The request names a robot the server does not serve.
    #[error("{field}: unknown robot '{name}'; robots are: {known}")]
    UnknownRobot {
        field: &'static str,
        name: String,
        known: String,
    },
    /// More obstacles than the server accepts in one request.
    #[error("obstacles: {got} obstacles, the limit is {limit}")]
    TooManyObstacles { got: usize, limit: usize },
    /// A size past a server limit other than the obstacle count.
    #[error("{field}: {got} exceeds the limit of {limit}")]
    TooLarge {
        field: String,
        got: usize,
        limit: usize,
    },
    /// Every request slot is taken.
    #[error("server busy: {limit} requests already in flight")]
    Busy { limit: usize },
}

impl ServiceError {
    /// The gRPC code of this error.
    pub fn code(&self) -> Code {
        match self {
            ServiceError::Core(e) => match e {
                linkavoid::Error::WrongLength { .. }
                | linkavoid::Error::InvalidInput { .. }
                | linkavoid::Error::UnknownLink { .. }
                | linkavoid::Error::Mesh { .. }
                | linkavoid::Error::UrdfRead { .. }
                | linkavoid::Error::UrdfInvalid { .. } => Code::InvalidArgument,
            },
            ServiceError::UnknownRobot { .. } => Code::NotFound,
            ServiceError::TooManyObstacles { .. }
            | ServiceError::TooLarge { .. }
            | ServiceError::Busy { .. } => Code::ResourceExhausted,
        }
    }
}

impl From<ServiceError> for Status {
    fn from(err: ServiceError) -> Self {
        Status::new(err.code(), err.to_string())
    }
}

/// tonic refuses a message over the decoding limit with `OUT_OF_RANGE`; the gRPC convention
/// (and this service's contract) for a limit is `RESOURCE_EXHAUSTED`.
pub fn map_transport_status(status: Status) -> Status {
    if is_message_too_large(status.code(), status.message()) {
        Status::new(Code::ResourceExhausted, status.message().to_string())
    } else {
        status
    }
}

/// Whether a status is tonic's "message larger than the limit".
pub fn is_message_too_large(code: Code, message: &str) -> bool {
    code == Code::OutOfRange && message.contains("message length too large")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_input_errors_are_invalid_argument_with_the_field_first() {
        let status: Status =
            ServiceError::from(linkavoid::Error::invalid("q[2]", "must be finite, got NaN")).into();
        assert_eq!(status.code(), Code::InvalidArgument);
        assert_eq!(status.message(), "q[2]: must be finite, got NaN");
    }

    #[test]
    fn unknown_robot_lists_the_known_ones() {
        let status: Status = ServiceError::UnknownRobot {
            field: "robot",
            name: "ur5".into(),
            known: "iiwa14".into(),
        }
        .into();
        assert_eq!(status.code(), Code::NotFound);
        assert_eq!(
            status.message(),
            "robot: unknown robot 'ur5'; robots are: iiwa14"
        );
    }

    #[test]
    fn too_large_messages_become_resource_exhausted() {
        let s = map_transport_status(Status::out_of_range(
            "Error, decoded message length too large: found 9 bytes, the limit is: 4 bytes",
        ));
        assert_eq!(s.code(), Code::ResourceExhausted);
        let other = map_transport_status(Status::out_of_range("something else"));
        assert_eq!(other.code(), Code::OutOfRange);
    }
}
