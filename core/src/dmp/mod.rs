//! Dynamic movement primitives (eq. 1 of the report).
