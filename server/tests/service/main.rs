//! The service end to end: the real server on a free loopback port, a real tonic client.

#[path = "../common/mod.rs"]
mod common;

mod batch;
mod deadline;
mod dmp;
mod health;
mod status;
mod streaming;
mod unary;
