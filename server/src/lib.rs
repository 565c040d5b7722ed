//! The linkavoid gRPC service.
