//! Scenes of the `step` tests that draw their obstacles at random (`step_frames`,
//! `step_properties`): one way to turn drawn numbers into an obstacle, and the request with no
//! base pose and the description's velocity limits.
#![allow(dead_code)] // each test binary uses a different subset

use linkavoid::{Obstacle, ObstacleShape, Params, StepInput, Task};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// Obstacle shape `kind` (0 sphere, 1 box, 2 capsule, 3 cylinder) sized by `size`: the radius
/// is `size[0]`, the half length `size[1]`, a box's half extents all three.
pub fn obstacle_shape(kind: u8, size: [f64; 3]) -> ObstacleShape {
    match kind {
        0 => ObstacleShape::Sphere { radius: size[0] },
        1 => ObstacleShape::Box {
            half_extents: Vector3::from(size),
        },
        2 => ObstacleShape::Capsule {
            half_length: size[1],
            radius: size[0],
        },
        3 => ObstacleShape::Cylinder {
            half_length: size[1],
            radius: size[0],
        },
        _ => panic!("obstacle shape kind {kind} is not 0 to 3"),
    }
}

/// An obstacle at `center`, turned by the rotation vector `axis_angle` (axis times angle, rad),
/// moving at `velocity`.
pub fn obstacle(
    shape: ObstacleShape,
    center: Point3<f64>,
    axis_angle: Vector3<f64>,
    velocity: Vector3<f64>,
) -> Obstacle {
    Obstacle {
        shape,
        pose: Isometry3::from_parts(
            Translation3::from(center.coords),
            UnitQuaternion::from_scaled_axis(axis_angle),
        ),
        velocity,
    }
}

/// The request in the robot's root frame (no base pose) within the description's velocity
/// limits.
pub fn request<'a>(
    q: &'a [f64],
    obstacles: &'a [Obstacle],
    task: Task,
    params: &'a Params,
) -> StepInput<'a> {
    StepInput {
        q,
        obstacles,
        task,
        params,
        base_pose: None,
        joint_velocity_limits: &[],
    }
}
