//! The potential fields of one step (`docs/step.md`, sections 3 and 4): the end-effector
//! velocity from a goal (eq. 5-10), the angular attraction to a goal orientation, the link
//! repulsion (eq. 20-22) and the fade-in weight.

use nalgebra::{Point3, UnitQuaternion, Vector3};

use super::Params;
use crate::obstacle::Obstacle;
use crate::proximity::point_distance;

/// The outer fraction of the influence distance over which a point fades in.
pub const FADE_FRACTION: f64 = 0.5;

/// `min(gain (1/d - 1/d0) / d^2, cap)` for `0 < d < d0`, `cap` at or below contact, 0 beyond
/// `d0`: the gradient magnitude of eq. 9 / eq. 20-22, bounded as `d -> 0`.
pub(crate) fn bounded_repulsion(d: f64, d0: f64, gain: f64, cap: f64) -> f64 {
    if d >= d0 {
        0.0
    } else if d <= 0.0 {
        cap
    } else {
        (gain * (1.0 / d - 1.0 / d0) / (d * d)).min(cap)
    }
}

/// Speed `s` of an active point (eq. 21-22, bounded) plus the feed-forward of the obstacle's
/// approach along the normal: `xdot_0 = s n`.
pub(crate) fn link_repulsion_speed(
    distance: f64,
    normal: &Vector3<f64>,
    obstacle_velocity: &Vector3<f64>,
    params: &Params,
) -> f64 {
    bounded_repulsion(
        distance,
        params.influence_distance,
        params.link_rate * params.link_gain,
        params.max_repulsion_speed,
    ) + normal.dot(obstacle_velocity).max(0.0)
}

/// Smoothstep fade-in: 0 at the influence distance, 1 from `(1 - FADE_FRACTION) p0` inwards.
pub(crate) fn fade_weight(distance: f64, influence_distance: f64) -> f64 {
    let t =
        ((influence_distance - distance) / (FADE_FRACTION * influence_distance)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Signed distance from `point` to the solid obstacle and the unit direction from the obstacle
/// towards the point (outward when inside); `None` exactly on the boundary, where there is no
/// direction.
pub(crate) fn point_obstacle_distance(
    obstacle: &Obstacle,
    point: &Point3<f64>,
) -> Option<(f64, Vector3<f64>)> {
    let pose = obstacle.shape_pose();
    let projection = obstacle
        .shape
        .with_shape(|shape| shape.project_point(&pose, point, false));
    let delta = point - projection.point;
    let length = delta.norm();
    if length.is_nan() || length <= 0.0 {
        return None;
    }
    if projection.is_inside {
        Some((-length, -delta / length))
    } else {
        Some((length, delta / length))
    }
}

/// `sigma = min(1, |x_e - g| / p0)^n_g`: the factor on the end-effector repulsion near the
/// goal (`docs/step.md`, section 3.1), after Ge & Cui's potential for goals non-reachable with
/// obstacles nearby. 1 from `p0` away (the report's field), 0 at the goal.
pub(crate) fn goal_repulsion_scale(distance_to_goal: f64, params: &Params) -> f64 {
    (distance_to_goal / params.influence_distance)
        .min(1.0)
        .powf(params.goal_repulsion_exponent)
}

/// `xdot_e` for a goal: attraction (eq. 7) plus the bounded end-effector repulsion from every
/// obstacle within the influence distance (eq. 8-10) scaled down near the goal, saturated to
/// `max_end_effector_speed`.
pub(crate) fn goal_velocity(
    end_effector: &Point3<f64>,
    goal: &Point3<f64>,
    obstacles: &[Obstacle],
    params: &Params,
) -> Vector3<f64> {
    let mut force = params.attractive_gain * (goal - end_effector);
    let sigma = goal_repulsion_scale((goal - end_effector).norm(), params);
    for obstacle in obstacles {
        // The repulsion is 0 from p0 on: a primitive's closed-form distance settles the far
        // ones without the projection.
        if point_distance(obstacle, end_effector).is_some_and(|d| d >= params.influence_distance) {
            continue;
        }
        if let Some((d, direction)) = point_obstacle_distance(obstacle, end_effector) {
            let magnitude = bounded_repulsion(
                d,
                params.influence_distance,
                params.end_effector_repulsive_gain,
                params.max_end_effector_speed,
            );
            force += (sigma * magnitude) * direction;
        }
    }
    let norm = force.norm();
    if norm > params.max_end_effector_speed {
        force * (params.max_end_effector_speed / norm)
    } else {
        force
    }
}

/// The orientation error `e_o` of section 3.2 (rad, world frame): the rotation vector of
/// `worldRgoal * worldRee^-1`, the shortest rotation (angle in [0, pi]) that takes the end
/// effector's orientation to the goal's.
pub(crate) fn orientation_error(
    current: &UnitQuaternion<f64>,
    goal: &UnitQuaternion<f64>,
) -> Vector3<f64> {
    let error = goal * current.inverse();
    let (w, v) = (error.scalar(), error.vector().into_owned());
    // q and -q are the same rotation: take the one with w >= 0 (the shorter way round).
    let (w, v) = if w < 0.0 { (-w, -v) } else { (w, v) };
    let s = v.norm();
    if s == 0.0 {
        Vector3::zeros()
    } else {
        v * (2.0 * s.atan2(w) / s)
    }
}

/// `omega_e` for a goal orientation (section 3.2): the angular attraction
/// `K_ori e_o`, saturated to `max_end_effector_angular_speed` (the analogue of eq. 5-7's
/// saturated linear attraction).
pub(crate) fn orientation_velocity(
    current: &UnitQuaternion<f64>,
    goal: &UnitQuaternion<f64>,
    params: &Params,
) -> Vector3<f64> {
    let omega = params.orientation_gain * orientation_error(current, goal);
    let norm = omega.norm();
    if norm > params.max_end_effector_angular_speed {
        omega * (params.max_end_effector_angular_speed / norm)
    } else {
        omega
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repulsion_is_continuous_and_bounded() {
        assert_eq!(bounded_repulsion(0.2, 0.2, 1.0, 0.5), 0.0);
        assert!(bounded_repulsion(0.199_999, 0.2, 0.001, 0.5) < 1e-6);
        assert_eq!(bounded_repulsion(1e-9, 0.2, 0.001, 0.5), 0.5);
        assert_eq!(bounded_repulsion(-0.1, 0.2, 0.001, 0.5), 0.5);
        // 0.001 (1/0.15 - 1/0.2) / 0.15^2 = 0.0740740...
        assert!((bounded_repulsion(0.15, 0.2, 0.001, 0.5) - 0.074_074_074_074).abs() < 1e-9);
    }

    #[test]
    fn fade_weight_ends() {
        assert_eq!(fade_weight(0.2, 0.2), 0.0);
        assert_eq!(fade_weight(0.1, 0.2), 1.0);
        assert!((fade_weight(0.15, 0.2) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn sphere_distance_inside_and_outside() {
        let sphere = Obstacle::sphere(Point3::new(1.0, 0.0, 0.0), 0.5);
        let (d, u) = point_obstacle_distance(&sphere, &Point3::origin()).unwrap();
        assert!((d - 0.5).abs() < 1e-12 && (u + Vector3::x()).norm() < 1e-12);
        let (d, u) = point_obstacle_distance(&sphere, &Point3::new(0.8, 0.0, 0.0)).unwrap();
        assert!((d + 0.3).abs() < 1e-12 && (u + Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn orientation_error_is_the_rotation_vector_the_short_way() {
        let current = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        for axis_angle in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1e-9, 0.0, 0.0),
            Vector3::new(0.4, -0.7, 0.2),
            Vector3::new(0.0, 3.0, 0.0),
        ] {
            let goal = UnitQuaternion::from_scaled_axis(axis_angle) * current;
            let e = orientation_error(&current, &goal);
            assert!((e - axis_angle).norm() < 1e-12, "{e} vs {axis_angle}");
            // The same goal given as -q.
            let flipped = UnitQuaternion::new_unchecked(-goal.into_inner());
            assert!((orientation_error(&current, &flipped) - axis_angle).norm() < 1e-12);
        }
        // 3.5 rad one way is 2 pi - 3.5 the other.
        let goal = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 3.5)) * current;
        let e = orientation_error(&current, &goal);
        assert!((e - Vector3::new(0.0, 0.0, 3.5 - 2.0 * std::f64::consts::PI)).norm() < 1e-12);
    }
}
