//! Shared by the `step_*` tests: the robot they run on and small helpers.
#![allow(dead_code)]

use linkavoid::{RobotModel, UrdfOptions};

/// The project's KUKA LBR iiwa 14 description (capsule collision shapes).
pub fn iiwa() -> RobotModel {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    RobotModel::from_urdf_file(path, &UrdfOptions::default())
        .unwrap_or_else(|e| panic!("cannot load {path}: {e}"))
}

/// A comfortable configuration away from singularities and limits (rad).
pub const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];

pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
