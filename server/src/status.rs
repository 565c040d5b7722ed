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
    /// A message of a stream that is not a valid protobuf encoding of its type.
    #[error("{reason}")]
    Undecodable { reason: String },
    /// Every request slot is taken.
    #[error("server busy: {limit} requests already in flight")]
    Busy { limit: usize },
    /// The caller's connection has its share of the slots.
    #[error("connection busy: {limit} requests of this connection already in flight")]
    ConnectionBusy { limit: usize },
    /// The answers computed for this connection (or all) and not yet sent fill their budget:
    /// the client is not reading them.
    #[error("{held} bytes of answers not yet read{whose}; the limit is {limit}")]
    AnswersUnread {
        held: usize,
        limit: usize,
        whose: &'static str,
    },
    /// Work stopped early: its caller's deadline passed or the caller went away (the caller
    /// was answered, or is gone, before this).
    #[error("stopped: the caller's deadline passed or the caller went away")]
    Abandoned,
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
            ServiceError::Undecodable { .. } => Code::InvalidArgument,
            ServiceError::UnknownRobot { .. } => Code::NotFound,
            ServiceError::Abandoned => Code::DeadlineExceeded,
            ServiceError::TooManyObstacles { .. }
            | ServiceError::TooLarge { .. }
            | ServiceError::Busy { .. }
            | ServiceError::ConnectionBusy { .. }
            | ServiceError::AnswersUnread { .. } => Code::ResourceExhausted,
        }
    }
}

impl From<ServiceError> for Status {
    fn from(err: ServiceError) -> Self {
        Status::new(err.code(), err.to_string())
    }
}

/// The code a status tonic made itself (before or around a handler) should have:
/// a message over the decoding limit is `OUT_OF_RANGE` in tonic, `RESOURCE_EXHAUSTED` by the
/// gRPC convention for a limit (and this service's contract); bytes that do not decode, a
/// truncated frame and a unary call with no message are `INTERNAL` in tonic, though the client
/// sent them: `INVALID_ARGUMENT`. Any other status keeps its code.
pub fn transport_code(code: Code, message: &str) -> Code {
    const CLIENT_FAULTS: [&str; 3] = [
        "failed to decode Protobuf message",
        "Unexpected EOF decoding stream",
        "Missing request message",
    ];
    if is_message_too_large(code, message) {
        Code::ResourceExhausted
    } else if code == Code::Internal && CLIENT_FAULTS.iter().any(|f| message.starts_with(f)) {
        Code::InvalidArgument
    } else {
        code
    }
}

/// A status of the transport with the code [`transport_code`] gives it.
pub fn map_transport_status(status: Status) -> Status {
    let code = transport_code(status.code(), status.message());
    if code == status.code() {
        status
    } else {
        Status::new(code, status.message().to_string())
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
        let undecodable = map_transport_status(Status::internal(
            "failed to decode Protobuf message: buffer underflow",
        ));
        assert_eq!(undecodable.code(), Code::InvalidArgument);
        let ours = map_transport_status(Status::internal("the computation failed"));
        assert_eq!(ours.code(), Code::Internal);
    }
}
