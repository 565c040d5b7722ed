//! The safety layer after the solve (`docs/step.md`, section 8): the smallest change of the
//! command that keeps every pair within its velocity damper and every joint within its
//! velocity and position bounds.

use super::pinv::{extend_copy, resize_zeros, Mat};
use super::qp::{
    dot, with_count, Count, DeferredRows, LeastDistanceQp, QpOutcome, FEASIBILITY_TOLERANCE,
    SKIP_ROUNDING,
};
use super::rows::Dampers;
use super::{limits, Params, TaskRows};
use crate::model::RobotModel;
use crate::obstacle::Obstacle;

/// Speed (rad/s, m/s) that stands in for the velocity limit of a joint that has none, in the
/// bound that slows it near a position limit.
pub const UNLIMITED_JOINT_SPEED: f64 = 1.0;

/// `l`, m: the length that makes the task's linear rows comparable with joint speeds in the
/// layer's metric. A change of the end effector's velocity by `l` m/s costs as much as a
/// change of one joint's velocity by 1 rad/s (`docs/step.md`, section 8, with the sweep).
pub const TASK_METRIC_LENGTH: f64 = 0.3;

/// `theta`, rad: the same for the task's angular rows. A change of the end effector's angular
/// velocity by `theta` rad/s costs as much as one joint's change by 1 rad/s.
pub const TASK_METRIC_ANGLE: f64 = 0.3;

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
    /// `g_k . qdot` of each damper at the command the QP starts from.
    damper_rate: Vec<f64>,
    /// `|g_k|` of each damper, for the QP's skip tests.
    damper_size: Vec<f64>,
    /// The QP's leading rows, the joint bounds: (joint, sign) of each.
    bound_rows: Vec<(usize, f64)>,
    /// `L^-T y` at the QP's current point.
    change: Vec<f64>,
    qp: LeastDistanceQp,
    solution: Vec<f64>,
    metric: TaskMetric,
    row: Vec<f64>,
    origin: Vec<f64>,
}

/// `L^-1` (lower triangular, row-major n×n, zeros above the diagonal) of the layer's metric
/// `W = I + J_e^T S J_e = L L^T` (`docs/step.md`, section 8): a row `c` maps to `L^-1 c`,
/// one full-length dot product per entry (fixed-length loops, cheaper than a substitution's
/// short ones), and a joint bound's row `L^-1 e_j` is its column `j`.
#[derive(Debug, Clone, Default)]
struct TaskMetric {
    n: usize,
    factor: Vec<f64>,
    inverse: Vec<f64>,
}

impl TaskMetric {
    /// `W = I + sum_r s_r J_r^T J_r` over the task's rows `J_r`, with `s_r = 1 / l^2` for a
    /// linear row and `1 / theta^2` for an angular one, factored, and `L^-T`.
    /// For `je.cols == count.get()`.
    #[inline(always)]
    fn build(&mut self, je: &Mat, rows: &TaskRows, count: impl Count) {
        // Entries by index on slices of length n * n: with n a constant the loops unroll and
        // the checks fold away. Each entry's sums run in the order of the formulas.
        let n = count.get();
        self.n = n;
        let w = &mut self.factor;
        w.clear();
        resize_zeros(w, n * n);
        let w = &mut w[..n * n];
        for i in 0..n {
            w[i * n + i] = 1.0;
        }
        for (r, component) in rows.indices().enumerate() {
            let scale = if component < 3 {
                TASK_METRIC_LENGTH
            } else {
                TASK_METRIC_ANGLE
            };
            let weight = 1.0 / (scale * scale);
            let row = &je.row(r)[..n];
            for i in 0..n {
                let wi = weight * row[i];
                for j in 0..=i {
                    w[i * n + j] += wi * row[j];
                }
            }
        }
        // Cholesky in place (lower triangle): W is I plus a positive semi-definite matrix, so
        // every pivot is at least 1.
        for i in 0..n {
            for j in 0..i {
                let mut sum = w[i * n + j];
                for k in 0..j {
                    sum -= w[i * n + k] * w[j * n + k];
                }
                w[i * n + j] = sum / w[j * n + j];
            }
            let mut sum = w[i * n + i];
            for k in 0..i {
                sum -= w[i * n + k] * w[i * n + k];
            }
            w[i * n + i] = sum.sqrt();
        }
        // L^-1 by forward substitution, row by row: entry (i, j) from the rows k < i.
        let inverse = &mut self.inverse;
        inverse.clear();
        resize_zeros(inverse, n * n);
        let inverse = &mut inverse[..n * n];
        for i in 0..n {
            for j in 0..i {
                let mut sum = 0.0;
                for k in j..i {
                    sum += w[i * n + k] * inverse[k * n + j];
                }
                inverse[i * n + j] = -sum / w[i * n + i];
            }
            inverse[i * n + i] = 1.0 / w[i * n + i];
        }
    }

    /// `L^-1 e_j` scaled by `sign` into `out`: the row of a bound on joint `j` in
    /// `y = L^T (x - x0)`.
    /// For `self.n == count.get()`.
    #[inline(always)]
    fn unit_row(&self, j: usize, sign: f64, out: &mut [f64], count: impl Count) {
        let n = count.get();
        let (out, inverse) = (&mut out[..n], &self.inverse[..n * n]);
        for i in 0..n {
            out[i] = sign * inverse[i * n + j];
        }
    }

    /// `L^-1 c` into `out`: the row of `c . x >= d` in `y = L^T (x - x0)`. For `self.n ==
    /// count.get()`.
    #[inline(always)]
    fn row_in_metric(&self, c: &[f64], out: &mut [f64], count: impl Count) {
        let n = count.get();
        let (out, c, inverse) = (&mut out[..n], &c[..n], &self.inverse[..n * n]);
        for i in 0..n {
            out[i] = dot(&inverse[i * n..(i + 1) * n], c);
        }
    }

    /// `L^-T y` into `out` (the change of the command at `y`), by the lower triangle. For
    /// `self.n == count.get()`.
    #[inline(always)]
    fn change_at(&self, y: &[f64], out: &mut Vec<f64>, count: impl Count) {
        let n = count.get();
        out.clear();
        out.resize(n, 0.0);
        let (out, y, inverse) = (&mut out[..n], &y[..n], &self.inverse[..n * n]);
        for i in 0..n {
            for j in 0..=i {
                out[j] += inverse[i * n + j] * y[i];
            }
        }
    }

    /// `x = x0 + L^-T y` into `y` (`work` is scratch). For `self.n == count.get()`.
    #[inline(always)]
    fn back_from_metric(&self, x0: &[f64], y: &mut [f64], work: &mut Vec<f64>, count: impl Count) {
        let n = count.get();
        work.clear();
        extend_copy(work, &x0[..n]);
        let (x, y, inverse) = (&mut work[..n], &mut y[..n], &self.inverse[..n * n]);
        // Every entry of each row, the zeros above the diagonal too (`-0 + 0` is `+0`).
        for i in 0..n {
            for j in 0..n {
                x[j] += inverse[i * n + j] * y[i];
            }
        }
        y.copy_from_slice(x);
    }
}

/// Replaces `qdot` (the nominal command) by the safe one and says how.
///
/// Bounds of joint j: `-f_lo V_j <= qdot_j <= f_hi V_j` with `V_j = f_v * velocity limit`
/// and `f = clamp(room / margin, 0, 1)` towards each finite position limit. Damper of point k
/// (every pair of a link that can move, and the corners near obstacles: [`Dampers`]): `g_k qdot >= n_k . v_obs - xi (p_k - p_s) / (p0 - p_s)`.
/// In order: the nominal command if it satisfies everything (unchanged, bit for bit); else the
/// nominal command scaled by one common factor into the velocity limits (section 8 of the
/// report-only path), if that meets the position bounds and the dampers (the direction
/// kept); else the QP `min (qdot - scaled)^T W (qdot - scaled)` under both, in the
/// task-weighted metric `W = I + J_e^T S J_e` of the tracked rows `task_jacobian` (S from
/// [`TASK_METRIC_LENGTH`], [`TASK_METRIC_ANGLE`]: the hand keeps its motion where the null
/// space can pay for safety); and if that is infeasible, the same QP with the dampers soft
/// ([`VIOLATION_WEIGHT`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn enforce(
    model: &RobotModel,
    q: &[f64],
    velocity_limits: &[f64],
    obstacles: &[Obstacle],
    dampers: &Dampers,
    task_jacobian: &Mat,
    task_rows: &TaskRows,
    params: &Params,
    scratch: &mut SafetyScratch,
    qdot: &mut [f64],
) -> Report {
    // The arms' joint counts as constants, so that the products over a row unroll without
    // the loops' branches (which cost most where the step runs cold); the same arithmetic.
    with_count!(qdot.len(), |count| enforce_for(
        model,
        q,
        velocity_limits,
        obstacles,
        dampers,
        task_jacobian,
        task_rows,
        params,
        scratch,
        qdot,
        count
    ))
}

/// [`enforce`] for `qdot.len() == count.get()`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn enforce_for(
    model: &RobotModel,
    q: &[f64],
    velocity_limits: &[f64],
    obstacles: &[Obstacle],
    dampers: &Dampers,
    task_jacobian: &Mat,
    task_rows: &TaskRows,
    params: &Params,
    scratch: &mut SafetyScratch,
    qdot: &mut [f64],
    count: impl Count,
) -> Report {
    let n = count.get();
    let qdot = &mut qdot[..n];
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
    // Every damper's rate `g_k . qdot` at the command of the test, kept for the QP's rows.
    let rates_at = |v: &[f64], s: &mut SafetyScratch| {
        s.damper_rate.clear();
        s.damper_rate
            .extend((0..s.damper_bound.len()).map(|k| dot(&dampers.rows.row(k)[..n], &v[..n])));
    };
    let dampers_hold = |s: &SafetyScratch| {
        s.damper_rate
            .iter()
            .zip(&s.damper_bound)
            .all(|(r, b)| r >= b)
    };
    let nominal_within_bounds = within_bounds(qdot, s);
    if nominal_within_bounds {
        rates_at(qdot, s);
        if dampers_hold(s) {
            return report;
        }
    }
    report.active = true;
    // The velocity limits by one common factor (the direction kept); if that meets the
    // position bounds and the dampers too, it is the answer, else the QP's target. A factor
    // of 1 leaves the command as it was, and the rates with it.
    report.scale = limits::scale_to_velocity_limits(velocity_limits, qdot);
    if !(nominal_within_bounds && report.scale == 1.0) {
        rates_at(qdot, s);
    }
    if within_bounds(qdot, s) && dampers_hold(s) {
        return report;
    }
    // The QP in `y = L^T (qdot - qdot_s)`: `|y|^2` is the metric's distance from `qdot_s`,
    // and a row `c . qdot >= d` becomes `(L^-1 c) . y >= d - c . qdot_s`. The rows are
    // mapped only when the QP needs them ([`MetricRows`]).
    s.metric.build(task_jacobian, task_rows, count);
    s.qp.reset(n);
    s.bound_rows.clear();
    for (j, &target) in qdot.iter().enumerate() {
        for (sign, bound) in [(-1.0, -s.upper[j]), (1.0, s.lower[j])] {
            if bound.is_finite() {
                s.bound_rows.push((j, sign));
                s.qp.push_deferred(bound - sign * target, 1.0);
            }
        }
    }
    s.damper_size.clear();
    for k in 0..s.damper_bound.len() {
        // Over the whole row (of constant length: unrolled), though it is zero past its
        // link's joints: the zeros' terms add nothing.
        let c = &dampers.rows.row(k)[..n];
        let size = dot(c, c).sqrt();
        s.damper_size.push(size);
        s.qp.push_deferred(s.damper_bound[k] - s.damper_rate[k], size);
    }
    let first_damper = s.bound_rows.len();
    s.origin.clear();
    resize_zeros(&mut s.origin, n);
    let mut rows = MetricRows {
        metric: &s.metric,
        bound_rows: &s.bound_rows,
        dampers,
        damper_size: &s.damper_size,
        change: &mut s.change,
        norms: 0.0,
        count,
    };
    if s.qp.solve_with_rows(&s.origin, &mut s.solution, &mut rows) == QpOutcome::Infeasible {
        report.infeasible = true;
        for i in first_damper..s.qp.len() {
            s.qp.soften(i, 1.0 / VIOLATION_WEIGHT);
        }
        s.qp.resolve_with_rows(&s.origin, &mut s.solution, &mut rows);
    }
    s.metric
        .back_from_metric(qdot, &mut s.solution, &mut s.row, count);
    // The bounds are hard in both solves; clamp away the last rounding so they hold exactly.
    // `|qdot_s|`, `|qdot|` and `|qdot - qdot_s|` on the way, for the violation's skip test.
    let (mut start_norm2, mut end_norm2, mut change_norm2) = (0.0, 0.0, 0.0);
    for (j, (out, &x)) in qdot.iter_mut().zip(&s.solution).enumerate() {
        let clamped = x.clamp(s.lower[j], s.upper[j]);
        let change = clamped - *out;
        start_norm2 += *out * *out;
        end_norm2 += clamped * clamped;
        change_norm2 += change * change;
        *out = clamped;
    }
    let norms = start_norm2.sqrt() + end_norm2.sqrt() + change_norm2.sqrt();
    let change_norm = change_norm2.sqrt();
    // A damper whose shortfall at `qdot_s` plus `|g_k| |qdot - qdot_s|` (rounding allowed
    // for) is negative holds at `qdot` with a margin: its term cannot raise the maximum.
    let holds_with_margin = |k: usize| {
        let (bound, rate) = (s.damper_bound[k], s.damper_rate[k]);
        let size = s.damper_size[k];
        let allowance = SKIP_ROUNDING * (bound.abs() + rate.abs() + size * norms);
        bound - rate + size * change_norm + allowance < 0.0
    };
    report.violation = (0..s.damper_bound.len())
        .filter(|&k| !holds_with_margin(k))
        .map(|k| s.damper_bound[k] - dot(&dampers.rows.row(k)[..n], &qdot[..n]))
        .fold(0.0, f64::max);
    if !report.infeasible && report.violation <= FEASIBILITY_TOLERANCE {
        report.violation = 0.0;
    }
    report
}

/// The QP's rows in the metric (`L^-1 c` for `c . qdot >= d`: the joint bounds, then the
/// dampers), built only when the QP cannot rule them out: most dampers of a crowded scene
/// hold with a margin that no iterate uses up. The bound on a row's shortfall at `y` is the
/// same quantity in the joints' space, `lower - c . (L^-T y)`, where `c` is a unit vector
/// or a damper's row: one product or n instead of a mapped row's n^2. The two differ by
/// rounding alone, a few units of `1e-16 (|lower| + |c| (|y| + |L^-T y|))` for `|L^-1| <= 1`
/// (`W >= I`), which [`SKIP_ROUNDING`] covers many times.
struct MetricRows<'a, C> {
    metric: &'a TaskMetric,
    bound_rows: &'a [(usize, f64)],
    dampers: &'a Dampers,
    /// `|c|` of each damper's row (as computed: the allowance covers its rounding).
    damper_size: &'a [f64],
    /// `L^-T y` at the last point.
    change: &'a mut Vec<f64>,
    /// `|y| + |L^-T y|` there.
    norms: f64,
    /// The joint count `n`.
    count: C,
}

impl<C: Count> DeferredRows for MetricRows<'_, C> {
    fn moved_to(&mut self, y: &[f64]) -> f64 {
        let n = self.count.get();
        let y = &y[..n];
        if y.iter().all(|&v| v == 0.0) {
            // The search's start: no change, no product to form.
            self.change.clear();
            resize_zeros(self.change, n);
            self.norms = 0.0;
            return 0.0;
        }
        self.metric.change_at(y, self.change, self.count);
        let change = dot(&self.change[..n], &self.change[..n]).sqrt();
        self.norms = dot(y, y).sqrt() + change;
        change + SKIP_ROUNDING * self.norms
    }

    // Inlined into the search, which calls it for most rows of every iteration: a few
    // products, cheaper than the call around them.
    #[inline(always)]
    fn shortfall_bound(&self, i: usize, lower: f64) -> f64 {
        let (rate, size) = match self.bound_rows.get(i) {
            Some(&(j, sign)) => (sign * self.change[j], 1.0),
            None => {
                // Over the whole row, zeros past its link included: a sum of constant length
                // (unrolled), the same value (the zeros' terms add nothing).
                let n = self.count.get();
                let k = i - self.bound_rows.len();
                let row = &self.dampers.rows.row(k)[..n];
                (dot(row, &self.change[..n]), self.damper_size[k])
            }
        };
        lower - rate + SKIP_ROUNDING * (lower.abs() + size * self.norms)
    }

    fn build(&mut self, i: usize, out: &mut [f64]) {
        match self.bound_rows.get(i) {
            Some(&(j, sign)) => self.metric.unit_row(j, sign, out, self.count),
            None => {
                let k = i - self.bound_rows.len();
                let row = self.dampers.rows.row(k);
                self.metric.row_in_metric(row, out, self.count);
            }
        }
    }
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
