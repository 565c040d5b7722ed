//! Joint position and velocity limits (`docs/step.md`, sections 7 and 8).

use crate::model::RobotModel;

/// Speed (rad/s, m/s) of the null-space push away from a joint position limit, reached at the
/// limit itself.
pub const LIMIT_PUSH_SPEED: f64 = 0.5;

/// Fills `out` with the push away from the position limits: `LIMIT_PUSH_SPEED (r_lo - r_hi)`,
/// where `r` grows linearly from 0 at `margin` from a limit to 1 at it.
pub(crate) fn position_limit_push(model: &RobotModel, q: &[f64], margin: f64, out: &mut [f64]) {
    for ((o, joint), &qj) in out.iter_mut().zip(&model.joints).zip(q) {
        let (lower, upper) = (joint.limits.lower, joint.limits.upper);
        *o = if lower.is_finite() && upper.is_finite() {
            let r_lo = (1.0 - (qj - lower) / margin).clamp(0.0, 1.0);
            let r_hi = (1.0 - (upper - qj) / margin).clamp(0.0, 1.0);
            LIMIT_PUSH_SPEED * (r_lo - r_hi)
        } else {
            0.0
        };
    }
}

/// Slows each joint's motion towards its nearer position limit by `clamp(d / margin, 0, 1)`;
/// returns whether any moving joint was slowed.
pub(crate) fn slow_near_position_limits(
    model: &RobotModel,
    q: &[f64],
    margin: f64,
    qdot: &mut [f64],
) -> bool {
    let mut limited = false;
    for ((v, joint), &qj) in qdot.iter_mut().zip(&model.joints).zip(q) {
        let (lower, upper) = (joint.limits.lower, joint.limits.upper);
        if !(lower.is_finite() && upper.is_finite()) || *v == 0.0 {
            continue;
        }
        let room = if *v < 0.0 { qj - lower } else { upper - qj };
        let factor = (room / margin).clamp(0.0, 1.0);
        if factor < 1.0 {
            *v *= factor;
            limited = true;
        }
    }
    limited
}

/// The velocity limits in force (section 7.1) into `out`: `v_j = f_v limits.velocity_j`, or
/// `f_v min(limits.velocity_j, requested_j)` when the request gives limits (one value for every
/// joint, or one per joint; checked by [`super::StepInput::validate`]).
pub(crate) fn joint_speed_limits(
    model: &RobotModel,
    fraction: f64,
    requested: &[f64],
    out: &mut Vec<f64>,
) {
    out.clear();
    out.extend(
        model
            .joints
            .iter()
            .enumerate()
            .map(|(j, joint)| match requested {
                [] => fraction * joint.limits.velocity,
                [all] => fraction * joint.limits.velocity.min(*all),
                each => fraction * joint.limits.velocity.min(each[j]),
            }),
    );
}

/// Scales `qdot` by the one common factor in (0, 1] that brings every joint within its limit
/// `limits[j]` (from [`joint_speed_limits`]), and returns it.
///
/// Once a step, so out of line, and its loops kept loops: the joint count is hidden from the
/// optimiser (`black_box`), which otherwise unrolled them for the arms' constant counts into
/// 800 bytes of code, fetched again where the step runs cold, to save a few dozen
/// instructions. The same comparisons and products in the same order.
#[inline(never)]
pub(crate) fn scale_to_velocity_limits(limits: &[f64], qdot: &mut [f64]) -> f64 {
    let mut scale: f64 = 1.0;
    let len = std::hint::black_box(qdot.len().min(limits.len()));
    for (v, &limit) in qdot[..len].iter().zip(&limits[..len]) {
        if *v != 0.0 && limit.is_finite() {
            scale = scale.min(limit / v.abs());
        }
    }
    if scale < 1.0 {
        for v in qdot.iter_mut() {
            *v *= scale;
        }
    }
    scale
}
