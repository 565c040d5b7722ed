//! The linkavoid core as an FMI co-simulation FMU: FMI 2.0 ([`fmi2`]) and FMI 3.0 ([`fmi3`]),
//! thin `extern "C"` shells over the call bodies they share ([`calls`]), and one variable
//! table ([`variables`]) that also generates both `modelDescription.xml` files
//! ([`model_description`]).
//!
//! Each instance ([`instance::Instance`]) owns its robot model, scratch data and values; there
//! is no global mutable state, so several instances run side by side and on any threads. The
//! outputs at a communication point come from the inputs set at the previous one: `doStep`
//! runs the core step ([`linkavoid::step()`]), `Get` only reads (a zero-order hold with one step
//! of delay, as FMI's step mode demands).
//!
//! The library is built as a `cdylib` (the FMU binary, `linkavoid.so` once packed by
//! `pack-fmu`) and an `rlib` (for the packer, the JSON oracle, tests and benches).

pub mod calls;
pub mod ffi;
pub mod fmi2;
pub mod fmi3;
pub mod instance;
pub mod log;
pub mod model_description;
pub mod pack;
pub mod variables;
