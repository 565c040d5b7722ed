//! The linkavoid.v1 gRPC API: messages, the `LinkAvoidance` service (client and server) and the
//! benchmarking `Echo` service, generated at build time from `linkavoid/v1/linkavoid.proto`.
//!
//! The `.proto` is the contract; its comments give every field's unit and meaning.

/// Generated code of the `linkavoid.v1` package.
pub mod v1 {
    #![allow(
        missing_docs,
        clippy::doc_lazy_continuation,
        clippy::large_enum_variant
    )]
    tonic::include_proto!("linkavoid.v1");

    /// The encoded `FileDescriptorSet` of the package, for gRPC server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        include_bytes!(concat!(env!("OUT_DIR"), "/linkavoid_v1_descriptor.bin"));
}
