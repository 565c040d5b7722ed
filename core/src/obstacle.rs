//! Obstacles: convex shapes with a pose and an optional linear velocity, in the world frame.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::shape::{Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, Shape};

use crate::error::{check_all_within, check_size, Error, FieldPath, Result, SizeRule};

/// The largest size of an obstacle (a radius, half extent or half length) and the largest
/// coordinate of a hull's point, in m: 1e6 m (1000 km) is beyond any scene, and keeps every sum
/// and square the proximity query forms finite (a capsule half length of 1e308 used to
/// overflow into a NaN blamed on a point).
pub const MAX_OBSTACLE_SIZE: f64 = 1e6;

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
    /// [`ObstacleShape::convex_hull`]). Boxed: the hull is 200 bytes of vectors, and inline it
    /// would make every obstacle, of any shape, that large to move.
    ConvexHull(Box<ConvexPolyhedron>),
}

impl ObstacleShape {
    /// The convex hull of `points` (obstacle frame).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `field` when a coordinate is not finite or beyond
    /// ±[`MAX_OBSTACLE_SIZE`], or the points span no volume (fewer than 4, or all on a plane).
    pub fn convex_hull(field: impl Into<FieldPath>, points: &[Point3<f64>]) -> Result<Self> {
        let field = field.into();
        for (i, p) in points.iter().enumerate() {
            check_all_within(
                || field.clone().index(i),
                p.coords.as_slice(),
                MAX_OBSTACLE_SIZE,
            )?;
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
            .map(|hull| ObstacleShape::ConvexHull(Box::new(hull)))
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

    /// Checks every size, naming the field `{within}.{kind}.{size}` of the first bad one.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a size that is not finite and positive (a capsule's
    /// `half_length` may be 0: a sphere) or above [`MAX_OBSTACLE_SIZE`].
    pub fn validate(&self, within: &FieldPath) -> Result<()> {
        self.check_sizes(|size| within.clone().field(self.kind()).field(size))
    }

    /// The one statement of the size rules; `field` names a size (`radius`, `half_extents`)
    /// and is called only for a bad one, so a valid obstacle is checked without allocating.
    fn check_sizes(&self, field: impl Fn(&'static str) -> FieldPath) -> Result<()> {
        use SizeRule::{NonNegative, Positive};
        let size = |name: &'static str, value: f64, rule| {
            check_size(|| field(name), value, rule, MAX_OBSTACLE_SIZE)
        };
        match self {
            ObstacleShape::Sphere { radius } => size("radius", *radius, Positive),
            ObstacleShape::Box { half_extents } => {
                for (axis, v) in ["x", "y", "z"].into_iter().zip(half_extents.iter()) {
                    check_size(
                        || field("half_extents").field(axis),
                        *v,
                        Positive,
                        MAX_OBSTACLE_SIZE,
                    )?;
                }
                Ok(())
            }
            ObstacleShape::Capsule {
                half_length,
                radius,
            } => {
                size("radius", *radius, Positive)?;
                size("half_length", *half_length, NonNegative)
            }
            ObstacleShape::Cylinder {
                half_length,
                radius,
            } => {
                size("radius", *radius, Positive)?;
                size("half_length", *half_length, Positive)
            }
            // Its points were checked when it was built (`ObstacleShape::convex_hull`).
            ObstacleShape::ConvexHull(_) => Ok(()),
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
            ObstacleShape::ConvexHull(hull) => f(hull.as_ref()),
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
        let field = |name: &'static str| FieldPath::new("obstacles").index(index).field(name);
        self.shape
            .check_sizes(|size| field(self.shape.kind()).field(size))?;
        check_all_within(
            || field("pose").field("position"),
            self.pose.translation.vector.as_slice(),
            f64::INFINITY,
        )?;
        check_all_within(
            || field("pose").field("orientation"),
            self.pose.rotation.coords.as_slice(),
            f64::INFINITY,
        )?;
        check_all_within(
            || field("velocity"),
            self.velocity.as_slice(),
            f64::INFINITY,
        )
    }

    /// The pose of the parry shape (the obstacle pose with the shape's frame offset).
    pub(crate) fn shape_pose(&self) -> Isometry3<f64> {
        match self.shape.pose_offset() {
            Some(offset) => self.pose * offset,
            None => self.pose,
        }
    }
}
