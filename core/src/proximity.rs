//! Link–obstacle proximity: the closest pair of points between each link and each obstacle
//! within the influence distance.
//!
//! Two narrow phases give the same answer: a closed form for the common case of a sphere
//! obstacle against a sphere or capsule link shape (point–segment distance, no dispatch), and
//! parry's generic contact query for every other pair. The tests hold the two against each other.

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use parry3d_f64::query;
use parry3d_f64::shape::Shape;

use crate::error::{ensure_non_negative, Result};
use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::obstacle::{Obstacle, ObstacleShape};

/// The closest pair between one link and one obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity {
    /// Link index in the model.
    pub link: usize,
    /// Obstacle index in the list given.
    pub obstacle: usize,
    /// Signed distance in m; negative when penetrating.
    pub distance: f64,
    /// `x0`: the closest point on the link, world frame.
    pub point_on_link: Point3<f64>,
    /// `x_obs`: the closest point on the obstacle, world frame.
    pub point_on_obstacle: Point3<f64>,
    /// `n`: unit normal from the obstacle towards the link, world frame (defined also when
    /// touching or penetrating).
    pub normal: Unit<Vector3<f64>>,
}

/// One narrow-phase answer, before it is tagged with its link and obstacle.
#[derive(Debug, Clone, Copy)]
struct Pair {
    distance: f64,
    point_on_link: Point3<f64>,
    point_on_obstacle: Point3<f64>,
    normal: Unit<Vector3<f64>>,
}

/// Finds, for every (link, obstacle) pair closer than `influence_distance`, its closest pair of
/// points, and writes them into `out` (cleared first), ordered by link then obstacle.
///
/// # Behavior
/// A bounding-sphere test culls far pairs before the exact query, so far obstacles cost little;
/// nothing is allocated once `out` has grown to its working size. For a link of several
/// shapes the closest shape wins. Touching and penetrating pairs are reported with a distance
/// of zero or less, witness points on each surface (when penetrating, `point_on_link` lies
/// inside the obstacle and `point_on_obstacle` inside the link) and a normal that points the
/// way the link must move to get out: away from the obstacle when apart, `n = (x0 - x_obs) /
/// |x0 - x_obs|`, and along the shortest way out when penetrating. Where that way is not
/// unique (a sphere obstacle centred on a capsule's axis), a fixed perpendicular is chosen.
/// Links without collision shapes are never reported.
///
/// # Arguments
/// * `data` — from [`RobotModel::forward_kinematics`] at the configuration of interest.
/// * `obstacles` — validated obstacles ([`Obstacle::validate`]).
/// * `influence_distance` — in m, finite and non-negative; pairs at or beyond it are left out.
///   [`link_obstacle_proximity_checked`] checks both.
///
/// # Example
/// ```
/// # use linkavoid::*;
/// # use nalgebra::Point3;
/// let urdf = r#"<robot name="r">
///   <link name="base"/>
///   <link name="arm"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
///   <joint name="j" type="continuous"><parent link="base"/><child link="arm"/>
///     <axis xyz="0 0 1"/></joint>
/// </robot>"#;
/// let model = RobotModel::from_urdf_str(urdf, std::path::Path::new("."), &UrdfOptions::default())?;
/// let mut data = KinematicsData::new(&model);
/// model.forward_kinematics(&[0.0], &mut data)?;
/// let obstacles = [Obstacle::sphere(Point3::new(0.5, 0.0, 0.0), 0.2)];
/// let mut found = Vec::new();
/// link_obstacle_proximity(&model, &data, &obstacles, 0.3, &mut found);
/// assert_eq!(found.len(), 1);
/// assert!((found[0].distance - 0.2).abs() < 1e-12);
/// assert!((found[0].normal.x + 1.0).abs() < 1e-12); // from the obstacle towards the link
/// # Ok::<(), linkavoid::Error>(())
/// ```
pub fn link_obstacle_proximity(
    model: &RobotModel,
    data: &KinematicsData,
    obstacles: &[Obstacle],
    influence_distance: f64,
    out: &mut Vec<Proximity>,
) {
    out.clear();
    // Obstacles outermost, so each bounding sphere is computed once without a scratch buffer;
    // the sort at the end restores the documented order (in place, no allocation).
    for (obstacle_index, obstacle) in obstacles.iter().enumerate() {
        let obstacle_pose = obstacle.shape_pose();
        let (obstacle_center, obstacle_radius) = match obstacle.shape {
            ObstacleShape::Sphere { radius } => {
                (Point3::from(obstacle_pose.translation.vector), radius)
            }
            _ => {
                let sphere = obstacle
                    .shape
                    .with_shape(|s| s.compute_bounding_sphere(&obstacle_pose));
                (*sphere.center(), sphere.radius())
            }
        };
        for (link_index, link) in model.links.iter().enumerate() {
            let Some(bound) = link.bounding_sphere else {
                continue;
            };
            let Some(link_pose) = data.link_poses.get(link_index) else {
                continue;
            };
            let link_center = link_pose * bound.center;
            let gap = (obstacle_center - link_center).norm() - obstacle_radius - bound.radius;
            if !(gap < influence_distance) {
                continue;
            }
            let mut best: Option<Pair> = None;
            for shape in &link.shapes {
                let shape_pose = link_pose * shape.pose;
                let pair = match obstacle.shape {
                    ObstacleShape::Sphere { radius } => sphere_fast_path(
                        shape.shape.as_ref(),
                        &shape_pose,
                        &obstacle_center,
                        radius,
                    ),
                    _ => None,
                };
                let pair = match pair {
                    Some(pair) => Some(pair),
                    None => obstacle.shape.with_shape(|obstacle_shape| {
                        generic_pair(
                            shape.shape.as_ref(),
                            &shape_pose,
                            obstacle_shape,
                            &obstacle_pose,
                            influence_distance,
                        )
                    }),
                };
                let Some(pair) = pair else {
                    continue;
                };
                if pair.distance < influence_distance
                    && best.is_none_or(|b| pair.distance < b.distance)
                {
                    best = Some(pair);
                }
            }
            if let Some(pair) = best {
                out.push(Proximity {
                    link: link_index,
                    obstacle: obstacle_index,
                    distance: pair.distance,
                    point_on_link: pair.point_on_link,
                    point_on_obstacle: pair.point_on_obstacle,
                    normal: pair.normal,
                });
            }
        }
    }
    out.sort_unstable_by_key(|p| (p.link, p.obstacle));
}

/// [`link_obstacle_proximity`] after checking its inputs.
///
/// # Errors
/// [`crate::Error::InvalidInput`] naming `influence_distance` when it is negative or not
/// finite, or the first bad field of an obstacle (`obstacles[i]...`, see
/// [`Obstacle::validate`]); `out` is then left as it was.
pub fn link_obstacle_proximity_checked(
    model: &RobotModel,
    data: &KinematicsData,
    obstacles: &[Obstacle],
    influence_distance: f64,
    out: &mut Vec<Proximity>,
) -> Result<()> {
    ensure_non_negative("influence_distance", influence_distance)?;
    for (index, obstacle) in obstacles.iter().enumerate() {
        obstacle.validate(index)?;
    }
    link_obstacle_proximity(model, data, obstacles, influence_distance, out);
    Ok(())
}

/// Below this length (m) a direction is taken as undefined.
const DEGENERATE: f64 = 1e-12;

/// The closed form for a sphere obstacle (centre `center`, `radius`) against a ball or capsule
/// link shape; `None` for any other link shape.
fn sphere_fast_path(
    link_shape: &dyn Shape,
    shape_pose: &Isometry3<f64>,
    center: &Point3<f64>,
    radius: f64,
) -> Option<Pair> {
    if let Some(ball) = link_shape.as_ball() {
        let link_center = Point3::from(shape_pose.translation.vector);
        return Some(sphere_segment(
            &link_center,
            &link_center,
            ball.radius,
            center,
            radius,
        ));
    }
    let capsule = link_shape.as_capsule()?;
    Some(sphere_segment(
        &(shape_pose * capsule.segment.a),
        &(shape_pose * capsule.segment.b),
        capsule.radius,
        center,
        radius,
    ))
}

/// The closest pair between the capsule of segment `a`–`b` and `link_radius` (a ball when
/// `a == b`) and the sphere of `center` and `obstacle_radius`.
fn sphere_segment(
    a: &Point3<f64>,
    b: &Point3<f64>,
    link_radius: f64,
    center: &Point3<f64>,
    obstacle_radius: f64,
) -> Pair {
    let ab = b - a;
    let length_squared = ab.norm_squared();
    let t = if length_squared > DEGENERATE * DEGENERATE {
        ((center - a).dot(&ab) / length_squared).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let on_axis = a + ab * t;
    let (normal, gap) = match Unit::try_new_and_get(on_axis - center, DEGENERATE) {
        Some((normal, gap)) => (normal, gap),
        // The centre lies on the axis: every direction perpendicular to it is as short a way
        // out as any other; take a fixed one so the answer is reproducible.
        None => (perpendicular(&ab), 0.0),
    };
    Pair {
        distance: gap - link_radius - obstacle_radius,
        point_on_link: on_axis - normal.into_inner() * link_radius,
        point_on_obstacle: center + normal.into_inner() * obstacle_radius,
        normal,
    }
}

/// A unit vector perpendicular to `v` (any unit vector when `v` is zero).
fn perpendicular(v: &Vector3<f64>) -> Unit<Vector3<f64>> {
    let helper = if v.x.abs() < 0.9 * v.norm() || v.norm() < DEGENERATE {
        Vector3::x()
    } else {
        Vector3::y()
    };
    Unit::try_new(v.cross(&helper), DEGENERATE).unwrap_or_else(Vector3::z_axis)
}

/// parry's contact query; `None` when the pair is farther apart than `prediction`.
fn generic_pair(
    link_shape: &dyn Shape,
    shape_pose: &Isometry3<f64>,
    obstacle_shape: &dyn Shape,
    obstacle_pose: &Isometry3<f64>,
    prediction: f64,
) -> Option<Pair> {
    match query::contact(
        shape_pose,
        link_shape,
        obstacle_pose,
        obstacle_shape,
        prediction,
    ) {
        Ok(Some(contact)) => Some(Pair {
            distance: contact.dist,
            point_on_link: contact.point1,
            point_on_obstacle: contact.point2,
            // normal1 points out of the link towards the obstacle.
            normal: -contact.normal1,
        }),
        // Every pair of convex shapes is supported; `Err` cannot happen for the shapes a model
        // and an obstacle can hold.
        Err(_) => None,
        // No contact within `prediction`, or parry's penetration solver (EPA) gave up on an
        // intersecting pair: tell the two apart so a penetration is never lost.
        Ok(None) => {
            match query::intersection_test(shape_pose, link_shape, obstacle_pose, obstacle_shape) {
                Ok(true) => Some(penetration_fallback(
                    link_shape,
                    shape_pose,
                    obstacle_shape,
                    obstacle_pose,
                )),
                _ => None,
            }
        }
    }
}

/// An estimate for an intersecting pair whose exact penetration parry could not find: the
/// link shape's centre against the obstacle's surface.
///
/// # Behavior
/// When the link shape's centre is inside the obstacle, the distance is minus its depth and
/// the normal the shortest way out for it; when outside, the pair is reported as touching at
/// the obstacle's surface point nearest to that centre. Either way the distance is at most 0
/// and the normal is a unit vector.
fn penetration_fallback(
    link_shape: &dyn Shape,
    shape_pose: &Isometry3<f64>,
    obstacle_shape: &dyn Shape,
    obstacle_pose: &Isometry3<f64>,
) -> Pair {
    let link_center = shape_pose * link_shape.compute_local_bounding_sphere().center;
    let projection = obstacle_shape.project_point(obstacle_pose, &link_center, false);
    let obstacle_center = Point3::from(obstacle_pose.translation.vector);
    let outward = |v: Vector3<f64>| {
        Unit::try_new(v, DEGENERATE)
            .or_else(|| Unit::try_new(link_center - obstacle_center, DEGENERATE))
            .unwrap_or_else(Vector3::z_axis)
    };
    if projection.is_inside {
        let to_surface = projection.point - link_center;
        Pair {
            distance: -to_surface.norm(),
            point_on_link: link_center,
            point_on_obstacle: projection.point,
            normal: outward(to_surface),
        }
    } else {
        Pair {
            distance: 0.0,
            point_on_link: projection.point,
            point_on_obstacle: projection.point,
            normal: outward(link_center - projection.point),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::shape::{Ball, Capsule, Cuboid};

    /// The closed form against parry's generic query, ball and capsule, apart and penetrating.
    #[test]
    fn sphere_fast_path_matches_parry() {
        let capsule = Capsule::new_z(0.2, 0.05);
        let ball = Ball::new(0.07);
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, -0.5, 0.2));
        let mut checked = 0;
        for i in 0..400 {
            let f = i as f64;
            let center = Point3::new(
                0.1 + 0.4 * (0.37 * f).sin(),
                -0.2 + 0.4 * (0.53 * f).cos(),
                0.3 + 0.5 * (0.71 * f).sin(),
            );
            let radius = 0.02 + 0.1 * (0.13 * f).sin().abs();
            for link_shape in [&capsule as &dyn Shape, &ball as &dyn Shape] {
                let fast = sphere_fast_path(link_shape, &pose, &center, radius).unwrap();
                let generic = generic_pair(
                    link_shape,
                    &pose,
                    &Ball::new(radius),
                    &Isometry3::translation(center.x, center.y, center.z),
                    10.0,
                )
                .unwrap();
                assert!((fast.distance - generic.distance).abs() < 1e-9, "{i}");
                assert!((fast.point_on_link - generic.point_on_link).norm() < 1e-9);
                assert!((fast.point_on_obstacle - generic.point_on_obstacle).norm() < 1e-9);
                assert!((fast.normal.into_inner() - generic.normal.into_inner()).norm() < 1e-9);
                checked += usize::from(fast.distance < 0.0);
            }
        }
        assert!(checked > 20, "too few penetrating samples: {checked}");
    }

    /// A sphere centred on a capsule's axis: the way out is perpendicular to the axis.
    #[test]
    fn sphere_on_capsule_axis_has_a_perpendicular_normal() {
        let capsule = Capsule::new_z(0.2, 0.05);
        let pair = sphere_fast_path(
            &capsule,
            &Isometry3::identity(),
            &Point3::new(0.0, 0.0, 0.1),
            0.03,
        )
        .unwrap();
        assert!((pair.distance + 0.08).abs() < 1e-12);
        assert!(pair.normal.z.abs() < 1e-12);
        assert!((pair.normal.norm() - 1.0).abs() < 1e-12);
    }

    /// The fallback for a failed penetration query: a ball whose centre is inside a box.
    #[test]
    fn penetration_fallback_points_the_shortest_way_out() {
        let ball = Ball::new(0.1);
        let cuboid = Cuboid::new(Vector3::new(1.0, 1.0, 1.0));
        let pair = penetration_fallback(
            &ball,
            &Isometry3::translation(0.0, 0.0, 0.7),
            &cuboid,
            &Isometry3::identity(),
        );
        assert!((pair.distance + 0.3).abs() < 1e-12);
        assert!((pair.normal.into_inner() - Vector3::z()).norm() < 1e-12);
        let outside = penetration_fallback(
            &ball,
            &Isometry3::translation(0.0, 0.0, 1.05),
            &cuboid,
            &Isometry3::identity(),
        );
        assert_eq!(outside.distance, 0.0);
        assert!((outside.normal.into_inner() - Vector3::z()).norm() < 1e-12);
    }
}
