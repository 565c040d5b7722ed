//! The safety layer after the solve (`docs/step.md`, section 8): the smallest change of the
//! command that keeps every pair within its velocity damper and every joint within its
//! velocity and position bounds.

use super::qp::{LeastDistanceQp, QpOutcome, FEASIBILITY_TOLERANCE};
use super::rows::Dampers;
use super::{limits, Params};
use crate::model::RobotModel;
use crate::obstacle::Obstacle;

/// Speed (rad/s, m/s) that stands in for the velocity limit of a joint that has none, in the
/// bound that slows it near a position limit.
pub const UNLIMITED_JOINT_SPEED: f64 = 1.0;

/// Weight of a damper's squared violation against the squared change of the command when the
/// dampers cannot all hold (`1 / r` of the QP's soft rows): the least-violating command wins
/// by far, and among those the closest to the nominal one.
pub const VIOLATION_WEIGHT: f64 = 1e8;

/// What the layer did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Report {
    /// The command was changed (scaled or projected).
    pub active: bool,
    /// The common factor applied when scaling was enough, else 1.
    pub scale: f64,
    /// A joint's position-limit bound cut the nominal command.
    pub position_limited: bool,
    /// The dampers could not all hold with the bounds.
    pub infeasible: bool,
    /// The largest remaining damper violation, m/s (0 when feasible).
    pub violation: f64,
}

/// Scratch of the layer, reused across steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct SafetyScratch {
    lower: Vec<f64>,
    upper: Vec<f64>,
    damper_bound: Vec<f64>,
    qp: LeastDistanceQp,
    solution: Vec<f64>,
}

/// Replaces `qdot` (the nominal command) by the safe one and says how.
///
/// Bounds of joint j: `-f_lo V_j <= qdot_j <= f_hi V_j` with `V_j = f_v * velocity limit`
/// and `f = clamp(room / margin, 0, 1)` towards each finite position limit. Damper of point k
/// (every pair of a link that can move, and the corners near obstacles: [`Dampers`]): `g_k qdot >= n_k . v_obs - xi (p_k - p_s) / (p0 - p_s)`.
/// In order: the nominal command if it satisfies everything (unchanged, bit for bit); else the
/// nominal command scaled by one common factor into the velocity limits (section 8 of the
/// report-only path), if that meets the position bounds and the dampers (the direction
/// kept); else the QP `min |qdot - scaled|^2` under both; and if that is infeasible, the
/// same QP with the dampers soft ([`VIOLATION_WEIGHT`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn enforce(
    model: &RobotModel,
    q: &[f64],
    velocity_limits: &[f64],
    obstacles: &[Obstacle],
    dampers: &Dampers,
    params: &Params,
    scratch: &mut SafetyScratch,
    qdot: &mut [f64],
) -> Report {
    joint_bounds(model, q, velocity_limits, params, scratch);
    let s = scratch;
    s.damper_bound.clear();
    s.damper_bound
        .extend(dampers.proximity.iter().map(|proximity| {
            let approach = proximity
                .normal
                .dot(&obstacles[proximity.obstacle].velocity);
            approach - damper_speed(proximity.distance, params)
        }));
    let position_limited = qdot.iter().enumerate().any(|(j, &v)| {
        let limit = velocity_limits[j];
        (v > s.upper[j] && s.upper[j] < limit) || (v < s.lower[j] && -s.lower[j] < limit)
    });
    let mut report = Report {
        active: false,
        scale: 1.0,
        position_limited,
        infeasible: false,
        violation: 0.0,
    };
    let within_bounds = |v: &[f64], s: &SafetyScratch| {
        v.iter()
            .enumerate()
            .all(|(j, &x)| s.lower[j] <= x && x <= s.upper[j])
    };
    let dampers_hold = |v: &[f64], s: &SafetyScratch| {
        (0..s.damper_bound.len())
            .all(|k| super::pinv::dot(dampers.rows.row(k), v) >= s.damper_bound[k])
    };
    if within_bounds(qdot, s) && dampers_hold(qdot, s) {
        return report;
    }
    report.active = true;
    // The velocity limits by one common factor (the direction kept); if that meets the
    // position bounds and the dampers too, it is the answer, else the QP's target.
    report.scale = limits::scale_to_velocity_limits(velocity_limits, qdot);
    if within_bounds(qdot, s) && dampers_hold(qdot, s) {
        return report;
    }
    let n = qdot.len();
    s.qp.reset(n);
    for j in 0..n {
        if s.upper[j].is_finite() {
            s.qp.push_bound(j, -1.0, -s.upper[j]);
        }
        if s.lower[j].is_finite() {
            s.qp.push_bound(j, 1.0, s.lower[j]);
        }
    }
    let first_damper = s.qp.len();
    for k in 0..s.damper_bound.len() {
        s.qp.push(dampers.rows.row(k), s.damper_bound[k]);
    }
    if s.qp.solve(qdot, &mut s.solution) == QpOutcome::Infeasible {
        report.infeasible = true;
        for i in first_damper..s.qp.len() {
            s.qp.soften(i, 1.0 / VIOLATION_WEIGHT);
        }
        s.qp.solve(qdot, &mut s.solution);
    }
    // The bounds are hard in both solves; clamp away the last rounding so they hold exactly.
    for (j, (out, &x)) in qdot.iter_mut().zip(&s.solution).enumerate() {
        *out = x.clamp(s.lower[j], s.upper[j]);
    }
    report.violation = (first_damper..s.qp.len())
        .map(|i| s.qp.shortfall(i, qdot))
        .fold(0.0, f64::max);
    if !report.infeasible && report.violation <= FEASIBILITY_TOLERANCE {
        report.violation = 0.0;
    }
    report
}

/// `xi (p - p_s) / (p0 - p_s)`: how fast a pair at distance `p` may approach (negative: it
/// must separate).
pub(crate) fn damper_speed(distance: f64, params: &Params) -> f64 {
    params.damper_gain * (distance - params.stopping_distance)
        / (params.influence_distance - params.stopping_distance)
}

/// The joint bounds of section 8 into `s.lower`, `s.upper`.
fn joint_bounds(
    model: &RobotModel,
    q: &[f64],
    velocity_limits: &[f64],
    params: &Params,
    s: &mut SafetyScratch,
) {
    s.lower.clear();
    s.upper.clear();
    for ((joint, &qj), &limit) in model.joints.iter().zip(q).zip(velocity_limits) {
        let (lower, upper) = (joint.limits.lower, joint.limits.upper);
        if !(lower.is_finite() && upper.is_finite()) {
            s.lower.push(-limit);
            s.upper.push(limit);
            continue;
        }
        let speed = if limit.is_finite() {
            limit
        } else {
            UNLIMITED_JOINT_SPEED
        };
        let margin = params.position_limit_margin;
        let bound = |room: f64| {
            let factor = (room / margin).clamp(0.0, 1.0);
            if factor < 1.0 {
                factor * speed
            } else {
                limit
            }
        };
        s.lower.push(-bound(qj - lower));
        s.upper.push(bound(upper - qj));
    }
}
