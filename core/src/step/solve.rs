//! The solve of eq. 26 and its priority swap (`docs/step.md`, section 6).

use super::pinv::{dot, extend_copy, resize_zeros, Dls, Mat, OrthogonalRows};
use super::qp::{with_count, Count};

/// Scratch of the solve, reused across steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct SolveScratch {
    /// `J_e`, r×n (the task's tracked rows).
    pub je: Mat,
    /// The stacked, weighted avoidance rows `A`, m×n.
    pub a: Mat,
    /// Their targets `b`, m.
    pub b: Vec<f64>,
    /// The joint-limit push `e_lim`, n.
    pub e_lim: Vec<f64>,
    /// The result of eq. 26, n.
    pub qdot: Vec<f64>,
    /// The escape stack of the priority swap `E` (k×n) and its targets `t` (k).
    pub escape: Mat,
    pub escape_target: Vec<f64>,
    /// The result of the priority swap, n.
    pub qdot_escape: Vec<f64>,
    task: Dls,
    avoidance: Dls,
    projected: Mat,
    rhs: Vec<f64>,
    tmp_r: Vec<f64>,
    /// The escape stack's SVD, `U^T E` and `U^T t`.
    escape_rows: OrthogonalRows,
}

/// The damping used by each pseudo-inverse.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Damping {
    pub task: f64,
    pub avoidance: f64,
}

/// Eq. 26 with the limit push: `qdot = Je+ xdot_e + N e_lim + dls(A N) (b - A qdot_1)` into
/// `s.qdot`, from `s.je`, `s.a`, `s.b`, `s.e_lim` and `xdot_e` (section 6, normal case).
pub(crate) fn solve(s: &mut SolveScratch, xdot_e: &[f64], lambda_max: f64, eps: f64) -> Damping {
    let n = s.je.cols;
    s.qdot.clear();
    resize_zeros(&mut s.qdot, n);
    let m = s.a.rows;
    {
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
        s.task.null_space_left(&s.a, &s.je, &mut s.projected);
        // c = b - A qdot_1
        s.rhs.clear();
        resize_zeros(&mut s.rhs, m);
        s.a.mul_vec(&s.qdot, &mut s.rhs);
        for (c, &bi) in s.rhs.iter_mut().zip(&s.b) {
            *c = bi - *c;
        }
        // With an undamped J_e of r rows (full rank r, or n if it is tall), N projects onto
        // n - r dimensions: A N has at most that rank, and a taller stack has s_min = 0.
        let rank_bound = if lambda_e == 0.0 {
            n.saturating_sub(s.je.rows)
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

/// Singular values below this fraction of the largest are numerically zero: the escape
/// stack's rank is the count of the others.
const RANK_TOLERANCE: f64 = 1e-12;

/// The priority swap (section 6) into `s.qdot_escape`: the escape stack `E` first, the task in
/// its null space,
///
/// ```text
/// qdot_1 = E# t + N_E e_lim,   qdot = qdot_1 + dls(J_e N_E) (xdot_e - J_e qdot_1)
/// ```
///
/// with `E = sum_i sigma_i u_i v_i^T` (SVD by one-sided Jacobi, rank-revealing), `E# = sum_i f_i v_i u_i^T`,
/// `N_E = I - sum_i g_i v_i v_i^T`, `f_i = sigma_i / (sigma_i^2 + lambda_i^2)`,
/// `g_i = sigma_i^2 / (sigma_i^2 + lambda_i^2)` and `lambda_i` the damping schedule of
/// section 5 applied to each `sigma_i` on its own. Every singular direction with
/// `sigma_i >= eps` is undamped and `N_E` projects it out exactly, so `E dls(J_e N_E) = 0`
/// there: no task term reduces a well-conditioned escape. Weaker directions are damped
/// smoothly (no switch as a row fades in). Returns the dampings (the avoidance one is the
/// largest `lambda_i`).
pub(crate) fn escape_first(
    s: &mut SolveScratch,
    xdot_e: &[f64],
    lambda_max: f64,
    eps: f64,
) -> Damping {
    with_count!(s.je.cols, |count| escape_first_for(
        s, xdot_e, lambda_max, eps, count
    ))
}

/// [`escape_first`] for `s.je.cols == count.get()`: with n a constant the loops over a row
/// unroll (the same arithmetic).
#[inline(always)]
fn escape_first_for(
    s: &mut SolveScratch,
    xdot_e: &[f64],
    lambda_max: f64,
    eps: f64,
    count: impl Count,
) -> Damping {
    let n = count.get();
    if !s.escape_rows.compute(&s.escape, &s.escape_target) {
        // Only non-finite input makes the decomposition fail: the step turns NaN into Stuck.
        s.qdot_escape.clear();
        s.qdot_escape.resize(n, f64::NAN);
        return Damping {
            task: f64::NAN,
            avoidance: f64::NAN,
        };
    }
    // With `w_i = sigma_i v_i` and `(U^T t)_i = u_i^T t`: `f_i v_i u_i^T t = w_i (U^T t)_i /
    // (sigma_i^2 + lambda_i^2)` and `g_i v_i v_i^T = w_i w_i^T / (sigma_i^2 + lambda_i^2)`.
    let w = &s.escape_rows;
    let sigma_max2 = w.squared_norms.iter().fold(0.0_f64, |a, &b| a.max(b));
    s.qdot_escape.clear();
    extend_copy(&mut s.qdot_escape, &s.e_lim);
    // M = J_e N_E, built as J_e - sum_i (J_e w_i) w_i^T / (sigma_i^2 + lambda_i^2).
    s.projected.copy_from(&s.je);
    let mut lambda_escape: f64 = 0.0;
    for (i, &sigma2) in w.squared_norms.iter().enumerate() {
        // sigma_i <= RANK_TOLERANCE sigma_max, squared.
        if sigma2.is_nan() || sigma2 <= RANK_TOLERANCE * RANK_TOLERANCE * sigma_max2 {
            continue;
        }
        let sigma = sigma2.sqrt();
        let lambda2 = if sigma < eps {
            (1.0 - (sigma / eps).powi(2)) * lambda_max * lambda_max
        } else {
            0.0
        };
        lambda_escape = lambda_escape.max(lambda2.sqrt());
        let denominator = sigma2 + lambda2;
        let row = &w.rows.row(i)[..n];
        let coefficient = (w.target[i] - dot(row, &s.e_lim[..n])) / denominator;
        for (q, &x) in s.qdot_escape[..n].iter_mut().zip(row) {
            *q += coefficient * x;
        }
        for r in 0..s.projected.rows {
            let jw = dot(&s.je.row(r)[..n], row) / denominator;
            for (m, &x) in s.projected.row_mut(r)[..n].iter_mut().zip(row) {
                *m -= jw * x;
            }
        }
    }
    s.rhs.clear();
    s.rhs
        .extend((0..s.je.rows).map(|i| xdot_e[i] - dot(s.je.row(i), &s.qdot_escape)));
    let lambda_task = s.task.factor(&s.projected, lambda_max, eps);
    s.task.apply(&s.projected, &s.rhs, &mut s.qdot_escape);
    Damping {
        task: lambda_task,
        avoidance: lambda_escape,
    }
}
