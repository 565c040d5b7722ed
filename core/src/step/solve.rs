//! The solve of eq. 26 and its priority swap (`docs/step.md`, section 6).

use super::pinv::{dot, Dls, Mat};

/// Scratch of the solve, reused across steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct SolveScratch {
    /// `J_e`, 3×n.
    pub je: Mat,
    /// The stacked, weighted avoidance rows `A`, m×n.
    pub a: Mat,
    /// Their targets `b`, m.
    pub b: Vec<f64>,
    /// The joint-limit push `e_lim`, n.
    pub e_lim: Vec<f64>,
    /// The result, n.
    pub qdot: Vec<f64>,
    task: Dls,
    avoidance: Dls,
    product: Mat,
    projected: Mat,
    rhs: Vec<f64>,
    tmp_r: Vec<f64>,
}

/// The damping used by each pseudo-inverse.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Damping {
    pub task: f64,
    pub avoidance: f64,
}

/// Solves for `qdot` (into `s.qdot`) from `s.je`, `s.a`, `s.b`, `s.e_lim` and `xdot_e`.
///
/// Normal case (eq. 26): `qdot = Je+ xdot_e + N e_lim + dls(A N) (b - A qdot_1)`.
/// Swapped (`critical`): `qdot = A+ b + N_A e_lim + dls(J_e N_A) (xdot_e - J_e qdot_1)`.
pub(crate) fn solve(
    s: &mut SolveScratch,
    xdot_e: &[f64; 3],
    critical: bool,
    lambda_max: f64,
    eps: f64,
) -> Damping {
    let n = s.je.cols;
    s.qdot.clear();
    s.qdot.resize(n, 0.0);
    let m = s.a.rows;
    if critical && m > 0 {
        let lambda_a = s.avoidance.factor(&s.a, lambda_max, eps);
        // qdot_1 = A+ (b - A e_lim) + e_lim
        s.tmp_r.clear();
        s.tmp_r
            .extend((0..m).map(|i| s.b[i] - dot(s.a.row(i), &s.e_lim)));
        s.qdot.copy_from_slice(&s.e_lim);
        s.avoidance.apply(&s.a, &s.tmp_r, &mut s.qdot);
        // M = J_e N_A = J_e (I - A+ A)
        s.avoidance
            .null_space_left(&s.je, &s.a, &mut s.projected, &mut s.product);
        // c = xdot_e - J_e qdot_1
        s.rhs.clear();
        s.rhs
            .extend((0..3).map(|i| xdot_e[i] - dot(s.je.row(i), &s.qdot)));
        let lambda_e = s.task.factor(&s.projected, lambda_max, eps);
        s.task.apply(&s.projected, &s.rhs, &mut s.qdot);
        Damping {
            task: lambda_e,
            avoidance: lambda_a,
        }
    } else {
        let lambda_e = s.task.compute(&s.je, lambda_max, eps);
        primary_with_push(
            &s.task.pinv,
            &s.je,
            xdot_e,
            &s.e_lim,
            &mut s.tmp_r,
            &mut s.qdot,
        );
        if m == 0 {
            return Damping {
                task: lambda_e,
                avoidance: 0.0,
            };
        }
        // M = A N = A - (A Je+) J_e
        s.a.mul_to(&s.task.pinv, &mut s.product);
        s.projected.copy_from(&s.a);
        s.projected.sub_mul(&s.product, &s.je);
        // c = b - A qdot_1
        s.rhs.clear();
        s.rhs.resize(m, 0.0);
        s.a.mul_vec(&s.qdot, &mut s.rhs);
        for (c, &bi) in s.rhs.iter_mut().zip(&s.b) {
            *c = bi - *c;
        }
        // With an undamped rank-3 J_e, N projects onto n - 3 dimensions: A N has at most that
        // rank, and a taller stack has s_min = 0.
        let rank_bound = if lambda_e == 0.0 && s.je.rows == 3 {
            n.saturating_sub(3)
        } else {
            usize::MAX
        };
        let lambda_a =
            s.avoidance
                .factor_with_rank_bound(&s.projected, rank_bound, lambda_max, eps);
        s.avoidance.apply(&s.projected, &s.rhs, &mut s.qdot);
        Damping {
            task: lambda_e,
            avoidance: lambda_a,
        }
    }
}

/// `out = P t + e - P (T e)`: the primary task `T` solved with its pseudo-inverse `P`, plus the
/// push `e` projected into its null space `I - P T`.
fn primary_with_push(
    pinv: &Mat,
    task: &Mat,
    target: &[f64],
    push: &[f64],
    tmp: &mut Vec<f64>,
    out: &mut [f64],
) {
    // tmp = t - T e, so that P t - P T e = P tmp.
    tmp.clear();
    tmp.extend((0..task.rows).map(|i| target[i] - dot(task.row(i), push)));
    for (j, o) in out.iter_mut().enumerate() {
        *o = push[j] + dot(pinv.row(j), tmp);
    }
}
