//! Generated code of the `linkavoid.v1` API.
