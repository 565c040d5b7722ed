//! The safety layer's constraints (`docs/step.md`, section 8) rebuilt from the public API
//! (proximity, corners and Jacobians), not taken from the step: the step_safety test judges the
//! step against them, the step benchmark times the layer's QP on them.
#![allow(dead_code)]

use linkavoid::{corner_proximities, link_obstacle_proximity, Obstacle, Params, RobotModel};
use nalgebra::Matrix3xX;

/// Rows `c` and bounds `d` of `c qdot >= d`: every damper, then every finite joint bound.
pub struct Constraints {
    pub rows: Vec<Vec<f64>>,
    pub lower: Vec<f64>,
    /// The first `dampers` rows are the dampers.
    pub dampers: usize,
}

/// The constraints of section 8, rebuilt from the public API.
pub fn constraints(
    model: &RobotModel,
    q: &[f64],
    obstacles: &[Obstacle],
    params: &Params,
) -> Constraints {
    let n = model.dof();
    let mut kinematics = linkavoid::KinematicsData::new(model);
    model.forward_kinematics(q, &mut kinematics).unwrap();
    let mut pairs = Vec::new();
    link_obstacle_proximity(
        model,
        &kinematics,
        obstacles,
        params.influence_distance,
        &mut pairs,
    );
    // The corners of polyhedral links near an obstacle are held back too, within the band
    // max(2 p_c, CORNER_BAND_FLOOR) (their own test: tests/proximity.rs).
    let mut corners = Vec::new();
    corner_proximities(
        model,
        &kinematics,
        obstacles,
        &pairs,
        (2.0 * params.critical_distance).max(linkavoid::proximity::CORNER_BAND_FLOOR),
        &mut corners,
    );
    let mut jacobian = Matrix3xX::zeros(n);
    let (mut rows, mut lower) = (Vec::new(), Vec::new());
    for pair in pairs.iter().chain(&corners).filter(|p| p.link >= 1) {
        model
            .linear_jacobian(&kinematics, pair.link, &pair.point_on_link, &mut jacobian)
            .unwrap();
        rows.push(
            (jacobian.transpose() * pair.normal.into_inner())
                .as_slice()
                .to_vec(),
        );
        let allowed = params.damper_gain * (pair.distance - params.stopping_distance)
            / (params.influence_distance - params.stopping_distance);
        lower.push(pair.normal.dot(&obstacles[pair.obstacle].velocity) - allowed);
    }
    let dampers = rows.len();
    for (j, joint) in model.joints.iter().enumerate() {
        let limit = params.velocity_limit_fraction * joint.limits.velocity;
        let speed = if limit.is_finite() { limit } else { 1.0 };
        let (lo, hi) = (joint.limits.lower, joint.limits.upper);
        let bound = |room: f64| {
            let factor = (room / params.position_limit_margin).clamp(0.0, 1.0);
            if factor < 1.0 {
                factor * speed
            } else {
                limit
            }
        };
        let (down, up) = if lo.is_finite() && hi.is_finite() {
            (bound(q[j] - lo), bound(hi - q[j]))
        } else {
            (limit, limit)
        };
        let mut unit = vec![0.0; n];
        if up.is_finite() {
            unit[j] = -1.0;
            rows.push(unit.clone());
            lower.push(-up);
        }
        if down.is_finite() {
            unit[j] = 1.0;
            rows.push(unit);
            lower.push(-down);
        }
    }
    Constraints {
        rows,
        lower,
        dampers,
    }
}
