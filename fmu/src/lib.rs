//! The linkavoid FMU.
