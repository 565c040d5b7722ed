//! The obstacle coupling term `Phi` of eq. 1 and the obstacles it sees.
//!
//! Both couplings are functions of the DMP's position `y` and its scaled velocity `z = tau * ydot`
//! (eq. 1's own variable). Using `z` rather than `ydot` makes the coupled system invariant to
//! temporal scaling: a rollout with another `tau` traces the same path, only faster or slower.

use nalgebra::{Point3, Vector3};

use crate::error::{
    ensure_all_finite, ensure_finite, ensure_non_negative, Error, FieldPath, Result,
};
use crate::obstacle::{Obstacle, ObstacleShape};

/// The smallest distance to an obstacle surface, m, at which the dynamic potential field is
/// evaluated. Closer (touching or inside the sphere) the field is evaluated at this distance and
/// keeps pushing outwards, so `Phi` stays finite when the path touches the surface.
pub const MIN_DISTANCE: f64 = 1e-3;

/// Below this speed (m per unit of `t / tau`) the path counts as standing still and neither
/// coupling acts: both need a direction of motion.
const MIN_SPEED: f64 = 1e-9;

/// A sphere the DMP's path keeps away from.
///
/// The DMP generates the path of one point (the end effector), so the distance to an obstacle
/// and its direction are those from a point to a centre: a sphere gives both in closed form, with
/// no proximity query in the inner loop. Other shapes enter through their bounding sphere (see
/// [`SphereObstacle::from_obstacle`]); the links of the arm are kept clear by the avoidance step
/// (eq. 26), not by the DMP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereObstacle {
    /// Centre in the world frame, m.
    pub center: Point3<f64>,
    /// Radius, m (positive).
    pub radius: f64,
}

impl SphereObstacle {
    /// A sphere of `radius` m at `center`.
    pub fn new(center: Point3<f64>, radius: f64) -> Self {
        Self { center, radius }
    }

    /// The sphere of an [`Obstacle`] of sphere shape, or the smallest sphere about the obstacle's
    /// origin that encloses any other shape (conservative: the path keeps clear of the whole
    /// shape). The obstacle's velocity is not used: the couplings treat obstacles as standing.
    pub fn from_obstacle(obstacle: &Obstacle) -> Self {
        let radius = match &obstacle.shape {
            ObstacleShape::Sphere { radius } => *radius,
            ObstacleShape::Box { half_extents } => half_extents.norm(),
            ObstacleShape::Capsule {
                half_length,
                radius,
            } => half_length + radius,
            ObstacleShape::Cylinder {
                half_length,
                radius,
            } => half_length.hypot(*radius),
            ObstacleShape::ConvexHull(hull) => hull
                .points()
                .iter()
                .map(|p| p.coords.norm())
                .fold(0.0, f64::max),
        };
        Self {
            center: Point3::from(obstacle.pose.translation.vector),
            radius,
        }
    }

    /// Checks the sphere, naming fields `obstacles[index].center`, `obstacles[index].radius`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a centre that is not finite or a radius that is not finite
    /// and positive.
    pub fn validate(&self, index: usize) -> Result<()> {
        let field = |name: &'static str| FieldPath::new("obstacles").index(index).field(name);
        ensure_all_finite(|| field("center"), self.center.coords.as_slice())?;
        crate::error::ensure_positive(|| field("radius"), self.radius)
    }

    /// Signed distance from `y` to the surface, m (negative inside).
    pub fn distance(&self, y: &Point3<f64>) -> f64 {
        (y - self.center).norm() - self.radius
    }
}

/// The obstacle coupling term `Phi` of eq. 1, `tau zdot = K(g - y) - D z + f(x) + Phi`.
///
/// Each variant sums its effect over every obstacle. Both vanish when the path stands still or
/// moves away from an obstacle, so neither shifts the goal: the DMP still converges to `g`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Coupling {
    /// No coupling: `Phi = 0`, the plain DMP.
    #[default]
    None,
    /// The dynamic potential field of Park et al. (2008), which depends on position and
    /// velocity: with `r = y - c` from the sphere's centre, `p` the distance to its surface
    /// (at least [`MIN_DISTANCE`]) and `theta` the angle between `z` and `r`,
    ///
    /// `U(y, z) = lambda (-cos theta)^beta |z| / p` when `cos theta < 0` (heading towards the
    /// obstacle), else `0`, and `Phi = -grad_y U`.
    ///
    /// The repulsion grows as the path heads more directly at the obstacle, moves faster or comes
    /// closer, and vanishes when it moves away. Head-on (`z` along `-r`) it only brakes: a goal
    /// straight behind a sphere is a local minimum, the limitation of section 2.5.
    DynamicPotential {
        /// Gain `lambda` (m², not negative).
        lambda: f64,
        /// Exponent `beta` of `-cos theta` (at least 1, so that the gradient stays finite where
        /// the heading becomes tangential).
        beta: f64,
    },
    /// The steering-angle coupling of Hoffmann et al. (2009) and Pastor et al. (2009): with
    /// `phi` the angle between `z` and the direction `c - y` to the sphere's centre,
    ///
    /// `Phi = gamma R z phi exp(-beta phi)`,
    ///
    /// where `R` turns `z` by 90 degrees about `(c - y) x z`, that is away from the obstacle, in
    /// the plane of the heading and the obstacle. The term is strongest for a heading about
    /// `1 / beta` rad off the centre and fades as the path turns away.
    ///
    /// # Behavior
    /// Heading exactly at the centre the plane is undefined; the path is then turned about a
    /// fixed axis perpendicular to `z` (the world axis least aligned with `z`), so it still
    /// swerves instead of stopping.
    ///
    /// The term turns `z` by about `gamma phi exp(-beta phi) dt / tau` rad per step, at most
    /// `gamma dt / (e beta tau)`; keep that well below 1 (the defaults at `dt / tau = 1/2000`:
    /// 0.09), or the explicit turn inflates `|z|`.
    SteeringAngle {
        /// Gain `gamma` (not negative; unitless, `Phi` scales with `|z|`).
        gamma: f64,
        /// Angular decay `beta`, 1/rad (not negative).
        beta: f64,
    },
}

impl Coupling {
    /// The dynamic potential field with `lambda = 0.1` m² and `beta = 2`: tuned, not taken from
    /// Park et al. (2008), whose gains belong to their units. On the tests' scene (a 0.5 m, 2 s
    /// demonstration through a 5 cm sphere) the path clears the surface by about 2 cm; larger
    /// `lambda` keeps it farther, `beta = 1` reacts more sharply (larger accelerations).
    pub fn dynamic_potential() -> Self {
        Coupling::DynamicPotential {
            lambda: 0.1,
            beta: 2.0,
        }
    }

    /// The steering angle with `gamma = 3000` and the `beta = 20 / pi` of Hoffmann et al.
    /// (2009). Their `gamma = 1000` does not account for an obstacle's size (the angle is taken
    /// to the centre) and lets the tests' path cut 7 mm into the 5 cm sphere; 3000 clears it by
    /// about 1 cm. A smaller `beta` turns away earlier and wider, and can turn the path past a
    /// goal that lies close behind an obstacle.
    pub fn steering_angle() -> Self {
        Coupling::SteeringAngle {
            gamma: 3000.0,
            beta: 20.0 / std::f64::consts::PI,
        }
    }

    /// The name of the variant as the service's messages spell it.
    pub fn kind(&self) -> &'static str {
        match self {
            Coupling::None => "none",
            Coupling::DynamicPotential { .. } => "dynamic_potential",
            Coupling::SteeringAngle { .. } => "steering_angle",
        }
    }

    /// Checks the gains, naming `coupling.{kind}.{gain}`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a gain that is not finite, is negative, or (dynamic
    /// potential) an exponent `beta` below 1.
    pub fn validate(&self) -> Result<()> {
        let field = |name: &'static str| FieldPath::new("coupling").field(self.kind()).field(name);
        match *self {
            Coupling::None => Ok(()),
            Coupling::DynamicPotential { lambda, beta } => {
                ensure_non_negative(|| field("lambda"), lambda)?;
                ensure_finite(|| field("beta"), beta)?;
                if beta < 1.0 {
                    return Err(Error::invalid(
                        field("beta"),
                        format!("must be at least 1, got {beta}"),
                    ));
                }
                Ok(())
            }
            Coupling::SteeringAngle { gamma, beta } => {
                ensure_non_negative(|| field("gamma"), gamma)?;
                ensure_non_negative(|| field("beta"), beta)
            }
        }
    }

    /// `Phi` of eq. 1 at position `y` with scaled velocity `z = tau * ydot`, summed over
    /// `obstacles`.
    ///
    /// # Behavior
    /// Finite for every finite input: zero when `z` is (nearly) zero, when `y` sits on a centre,
    /// or when the path moves away from every obstacle. Closer than [`MIN_DISTANCE`] to a
    /// surface, or inside, the dynamic potential's `Phi` is that at [`MIN_DISTANCE`] on the same
    /// ray from the centre: bounded, and still pushing outwards. Expects validated gains
    /// ([`Coupling::validate`]) and obstacles ([`SphereObstacle::validate`]).
    pub fn phi(
        &self,
        obstacles: &[SphereObstacle],
        y: &Point3<f64>,
        z: &Vector3<f64>,
    ) -> Vector3<f64> {
        let speed = z.norm();
        if speed < MIN_SPEED {
            return Vector3::zeros();
        }
        match *self {
            Coupling::None => Vector3::zeros(),
            Coupling::DynamicPotential { lambda, beta } => obstacles
                .iter()
                .map(|o| dynamic_potential_phi(lambda, beta, o, y, z, speed))
                .sum(),
            Coupling::SteeringAngle { gamma, beta } => obstacles
                .iter()
                .map(|o| steering_angle_phi(gamma, beta, o, y, z, speed))
                .sum(),
        }
    }
}

/// The dynamic potential `U(y, z)` of Park et al. (2008) for one sphere (see
/// [`Coupling::DynamicPotential`]); `Phi` is minus its gradient in `y`. Public so that a caller can
/// plot the field, and a test can differentiate it.
pub fn dynamic_potential(
    lambda: f64,
    beta: f64,
    obstacle: &SphereObstacle,
    y: &Point3<f64>,
    z: &Vector3<f64>,
) -> f64 {
    let r = y - obstacle.center;
    let (d, speed) = (r.norm(), z.norm());
    if d == 0.0 || speed < MIN_SPEED {
        return 0.0;
    }
    let cos_theta = r.dot(z) / (d * speed);
    if cos_theta >= 0.0 {
        return 0.0;
    }
    let p = (d - obstacle.radius).max(MIN_DISTANCE);
    lambda * (-cos_theta).powf(beta) * speed / p
}

/// `-grad_y U` for one sphere. With `r_hat = r / d` and `grad cos theta = (z_hat - cos theta r_hat)
/// / d`:
/// `Phi = lambda |z| [beta (-cos theta)^(beta-1) grad cos theta / p + (-cos theta)^beta r_hat / p^2]`.
fn dynamic_potential_phi(
    lambda: f64,
    beta: f64,
    obstacle: &SphereObstacle,
    y: &Point3<f64>,
    z: &Vector3<f64>,
    speed: f64,
) -> Vector3<f64> {
    let r = y - obstacle.center;
    let d = r.norm();
    if d == 0.0 {
        return Vector3::zeros();
    }
    let r_hat = r / d;
    let z_hat = z / speed;
    let cos_theta = r_hat.dot(&z_hat);
    if cos_theta >= 0.0 {
        return Vector3::zeros();
    }
    let p = (d - obstacle.radius).max(MIN_DISTANCE);
    // Clamped (touching or inside): the field at the clamp distance on the same ray.
    let d = obstacle.radius + p;
    let grad_cos = (z_hat - r_hat * cos_theta) / d;
    let c = -cos_theta;
    (grad_cos * (beta * c.powf(beta - 1.0) / p) + r_hat * (c.powf(beta) / (p * p)))
        * (lambda * speed)
}

/// `gamma R z phi exp(-beta phi)` for one sphere.
fn steering_angle_phi(
    gamma: f64,
    beta: f64,
    obstacle: &SphereObstacle,
    y: &Point3<f64>,
    z: &Vector3<f64>,
    speed: f64,
) -> Vector3<f64> {
    let to_obstacle = obstacle.center - y;
    let d = to_obstacle.norm();
    if d == 0.0 {
        return Vector3::zeros();
    }
    let cos_phi = (to_obstacle.dot(z) / (d * speed)).clamp(-1.0, 1.0);
    let phi = cos_phi.acos();
    let axis = to_obstacle.cross(z);
    let axis_norm = axis.norm();
    // Relative test: the axis is as long as d |z| sin(phi).
    let axis_hat = if axis_norm > 1e-9 * d * speed {
        axis / axis_norm
    } else {
        perpendicular_to(z)
    };
    // R z: z turned by 90 degrees about axis_hat (axis_hat is perpendicular to z).
    axis_hat.cross(z) * (gamma * phi * (-beta * phi).exp())
}

/// A unit vector perpendicular to `v` (non-zero): `v` crossed with the world axis least
/// aligned with it, so the choice is deterministic.
fn perpendicular_to(v: &Vector3<f64>) -> Vector3<f64> {
    let a = v.abs();
    let axis = if a.x <= a.y && a.x <= a.z {
        Vector3::x()
    } else if a.y <= a.z {
        Vector3::y()
    } else {
        Vector3::z()
    };
    v.cross(&axis).normalize()
}
