//! Obstacles: convex shapes with a pose and an optional linear velocity, in the world frame.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::shape::{Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, Shape};

use crate::error::{ensure_all_finite, ensure_positive, Error, Result};

/// The shape of an obstacle, in its own frame. Sizes in m.
#[derive(Debug, Clone)]
pub enum ObstacleShape {
    /// A sphere of the given radius centred on the frame's origin.
    Sphere { radius: f64 },
    /// A box with the given half extents along x, y, z.
    Box { half_extents: Vector3<f64> },
    /// A capsule along the frame's z axis: segment of length `2 * half_length`, then `radius`.
    Capsule { half_length: f64, radius: f64 },
    /// A cylinder along the frame's z axis.
    Cylinder { half_length: f64, radius: f64 },
    /// The convex hull of points given in the obstacle frame (build with
    /// [`ObstacleShape::convex_hull`]).
    ConvexHull(ConvexPolyhedron),
}

impl ObstacleShape {
    /// The convex hull of `points` (obstacle frame).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `field` when a point is not finite or the points span no
    /// volume (fewer than 4, or all on a plane).
    pub fn convex_hull(field: &str, points: &[Point3<f64>]) -> Result<Self> {
        for (i, p) in points.iter().enumerate() {
            ensure_all_finite(&format!("{field}[{i}]"), p.coords.as_slice())?;
        }
        if points.len() < 4 {
            return Err(Error::invalid(
                field,
                format!(
                    "a convex hull needs at least 4 points, got {}",
                    points.len()
                ),
            ));
        }
        let no_volume = || Error::invalid(field, "the points span no volume (all on a plane)");
        if !crate::mesh::spans_volume(points) {
            return Err(no_volume());
        }
        // parry's hull can panic on some degenerate inputs: bad input must be an error.
        std::panic::catch_unwind(|| ConvexPolyhedron::from_convex_hull(points))
            .ok()
            .flatten()
            .map(ObstacleShape::ConvexHull)
            .ok_or_else(no_volume)
    }

    /// The name of the shape kind as the service's messages spell it.
    pub fn kind(&self) -> &'static str {
        match self {
            ObstacleShape::Sphere { .. } => "sphere",
            ObstacleShape::Box { .. } => "box",
            ObstacleShape::Capsule { .. } => "capsule",
            ObstacleShape::Cylinder { .. } => "cylinder",
            ObstacleShape::ConvexHull(_) => "convex",
        }
    }

    /// Checks every size, naming the field `{prefix}.{kind}.{size}` of the first bad one.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a size that is not finite and positive.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if self.sizes_valid() {
            return Ok(());
        }
        let field = |name: &str| format!("{prefix}.{}.{name}", self.kind());
        match self {
            ObstacleShape::Sphere { radius } => ensure_positive(&field("radius"), *radius),
            ObstacleShape::Box { half_extents } => {
                for (axis, v) in ["x", "y", "z"].iter().zip(half_extents.iter()) {
                    ensure_positive(&field(&format!("half_extents.{axis}")), *v)?;
                }
                Ok(())
            }
            ObstacleShape::Capsule {
                half_length,
                radius,
            }
            | ObstacleShape::Cylinder {
                half_length,
                radius,
            } => {
                ensure_positive(&field("radius"), *radius)?;
                crate::error::ensure_non_negative(&field("half_length"), *half_length)?;
                if matches!(self, ObstacleShape::Cylinder { .. }) {
                    ensure_positive(&field("half_length"), *half_length)?;
                }
                Ok(())
            }
            ObstacleShape::ConvexHull(_) => Ok(()),
        }
    }

    /// The checks of [`ObstacleShape::validate`] without naming anything: the field names are
    /// only formatted once a size is known to be bad, which keeps a valid step allocation-free.
    fn sizes_valid(&self) -> bool {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        match self {
            ObstacleShape::Sphere { radius } => positive(*radius),
            ObstacleShape::Box { half_extents } => half_extents.iter().all(|v| positive(*v)),
            ObstacleShape::Capsule {
                half_length,
                radius,
            } => positive(*radius) && half_length.is_finite() && *half_length >= 0.0,
            ObstacleShape::Cylinder {
                half_length,
                radius,
            } => positive(*radius) && positive(*half_length),
            ObstacleShape::ConvexHull(_) => true,
        }
    }

    /// Runs `f` with the parry shape, built on the stack (no allocation).
    pub(crate) fn with_shape<R>(&self, f: impl FnOnce(&dyn Shape) -> R) -> R {
        match self {
            ObstacleShape::Sphere { radius } => f(&Ball::new(*radius)),
            ObstacleShape::Box { half_extents } => f(&Cuboid::new(*half_extents)),
            ObstacleShape::Capsule {
                half_length,
                radius,
            } => f(&Capsule::new_z(*half_length, *radius)),
            // parry's cylinder stands along y; `pose_offset` turns it to z.
            ObstacleShape::Cylinder {
                half_length,
                radius,
            } => f(&Cylinder::new(*half_length, *radius)),
            ObstacleShape::ConvexHull(hull) => f(hull),
        }
    }

    /// The extra rotation between the obstacle frame and the parry shape's frame.
    pub(crate) fn pose_offset(&self) -> Option<Isometry3<f64>> {
        match self {
            ObstacleShape::Cylinder { .. } => Some(Isometry3::rotation(
                Vector3::x() * std::f64::consts::FRAC_PI_2,
            )),
            _ => None,
        }
    }
}

/// An obstacle in the world.
#[derive(Debug, Clone)]
pub struct Obstacle {
    /// Its shape in its own frame.
    pub shape: ObstacleShape,
    /// `worldMobstacle`.
    pub pose: Isometry3<f64>,
    /// Linear velocity of the obstacle in m/s, world frame (zero when it stands still).
    pub velocity: Vector3<f64>,
}

impl Obstacle {
    /// A sphere of `radius` m at `center`, standing still.
    pub fn sphere(center: Point3<f64>, radius: f64) -> Self {
        Self {
            shape: ObstacleShape::Sphere { radius },
            pose: Isometry3::translation(center.x, center.y, center.z),
            velocity: Vector3::zeros(),
        }
    }

    /// Checks shape sizes, pose and velocity, naming fields under `obstacles[index]`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming the first bad field.
    pub fn validate(&self, index: usize) -> Result<()> {
        let finite = |values: &[f64]| values.iter().all(|v| v.is_finite());
        if self.shape.sizes_valid()
            && finite(self.pose.translation.vector.as_slice())
            && finite(self.pose.rotation.coords.as_slice())
            && finite(self.velocity.as_slice())
        {
            return Ok(());
        }
        // Something is bad: the checks below find and name the first bad field.
        let prefix = format!("obstacles[{index}]");
        self.shape.validate(&prefix)?;
        ensure_all_finite(
            &format!("{prefix}.pose.position"),
            self.pose.translation.vector.as_slice(),
        )?;
        ensure_all_finite(
            &format!("{prefix}.pose.orientation"),
            self.pose.rotation.coords.as_slice(),
        )?;
        ensure_all_finite(&format!("{prefix}.velocity"), self.velocity.as_slice())
    }

    /// The pose of the parry shape (the obstacle pose with the shape's frame offset).
    pub(crate) fn shape_pose(&self) -> Isometry3<f64> {
        match self.shape.pose_offset() {
            Some(offset) => self.pose * offset,
            None => self.pose,
        }
    }
}
