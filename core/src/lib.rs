//! linkavoid: real-time link collision avoidance for redundant robot arms.
//!
//! The core of the project: the robot model from URDF, forward kinematics and Jacobians,
//! link–obstacle proximity, the potential fields, the null-space avoidance step (eq. 26 of the
//! report) and dynamic movement primitives. It knows nothing of gRPC or FMI; each front converts
//! at its edge.

pub mod dmp;
pub mod error;
pub mod kinematics;
pub mod mesh;
pub mod model;
pub mod obstacle;
pub mod proximity;
pub mod robots;
pub mod urdf;

pub use error::{Error, FieldPath, Result, Segment};
pub use kinematics::KinematicsData;
pub use model::{
    BoundingSphere, CollisionShape, EndEffector, Joint, JointKind, JointLimits, Link, RobotModel,
};
pub use obstacle::{Obstacle, ObstacleShape};
pub use proximity::{corner_proximities, link_obstacle_proximity, Proximity};
pub use robots::IIWA14_URDF;
pub use urdf::UrdfOptions;
pub mod step;
pub use step::{
    step, step_into, ActivePoint, AvoidanceMode, Params, StepData, StepInput, StepOutput,
    StepStatus, Task, TaskRows, Twist,
};

// The README's Rust example is compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeDoctests;
