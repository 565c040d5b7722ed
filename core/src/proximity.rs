//! Link–obstacle proximity: the closest pair of points between each link and each obstacle
//! within the influence distance.

use nalgebra::{Point3, Unit, Vector3};
use parry3d_f64::query;

use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::obstacle::Obstacle;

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

/// Finds, for every (link, obstacle) pair closer than `influence_distance`, its closest pair of
/// points, and writes them into `out` (cleared first), ordered by link then obstacle.
///
/// # Behavior
/// A bounding-sphere test culls far pairs before the exact query, so far obstacles cost little.
/// Touching and penetrating pairs are reported with a distance of zero or less and a normal
/// that points out of the obstacle. Links without collision shapes are never reported.
///
/// # Arguments
/// * `data` — from [`RobotModel::forward_kinematics`] at the configuration of interest.
/// * `obstacles` — validated obstacles ([`Obstacle::validate`]).
/// * `influence_distance` — in m; pairs at or beyond it are left out.
pub fn link_obstacle_proximity(
    model: &RobotModel,
    data: &KinematicsData,
    obstacles: &[Obstacle],
    influence_distance: f64,
    out: &mut Vec<Proximity>,
) {
    out.clear();
    let obstacle_spheres: Vec<_> = obstacles
        .iter()
        .map(|o| {
            let pose = o.shape_pose();
            let sphere = o.shape.with_shape(|s| s.compute_bounding_sphere(&pose));
            (pose, sphere)
        })
        .collect();
    for (link_index, link) in model.links.iter().enumerate() {
        let Some(bound) = link.bounding_sphere else {
            continue;
        };
        let link_pose = data.link_poses[link_index];
        let link_center = link_pose * bound.center;
        for (obstacle_index, (obstacle, (obstacle_pose, sphere))) in
            obstacles.iter().zip(&obstacle_spheres).enumerate()
        {
            let gap = (sphere.center() - link_center).norm() - sphere.radius() - bound.radius;
            if gap >= influence_distance {
                continue;
            }
            let mut best: Option<Proximity> = None;
            for shape in &link.shapes {
                let shape_pose = link_pose * shape.pose;
                let contact = obstacle.shape.with_shape(|obstacle_shape| {
                    query::contact(
                        &shape_pose,
                        shape.shape.as_ref(),
                        obstacle_pose,
                        obstacle_shape,
                        influence_distance,
                    )
                });
                let Ok(Some(contact)) = contact else {
                    continue;
                };
                if contact.dist >= influence_distance
                    || best.is_some_and(|b| b.distance <= contact.dist)
                {
                    continue;
                }
                best = Some(Proximity {
                    link: link_index,
                    obstacle: obstacle_index,
                    distance: contact.dist,
                    point_on_link: contact.point1,
                    point_on_obstacle: contact.point2,
                    // normal1 points out of the link towards the obstacle.
                    normal: -contact.normal1,
                });
            }
            out.extend(best);
        }
    }
}
