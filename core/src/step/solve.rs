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
        // qdot_1 = Je+ xdot_e + N e_lim = e_lim + Je+ (xdot_e - J_e e_lim), applied with the
        // factor of J_e J_e^T + lambda^2 I: Je+ is never formed.
        let lambda_e = s.task.factor(&s.je, lambda_max, eps);
        s.tmp_r.clear();
        s.tmp_r
            .extend((0..s.je.rows).map(|i| xdot_e[i] - dot(s.je.row(i), &s.e_lim)));
        s.qdot.copy_from_slice(&s.e_lim);
        s.task.apply(&s.je, &s.tmp_r, &mut s.qdot);
        if m == 0 {
            return Damping {
                task: lambda_e,
                avoidance: 0.0,
            };
        }
        // M = A N = A - (A Je+) J_e
        s.task
            .null_space_left(&s.a, &s.je, &mut s.projected, &mut s.product);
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
