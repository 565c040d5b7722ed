//! The rows of one step (`docs/step.md`, sections 2 and 4): `J_e`, the normal row of every
//! pair that can move, the avoidance stack `A, b` of eq. 26 and the escape stack of the
//! priority swap.

use nalgebra::Vector3;

use super::fields;
use super::pinv::{resize_zeros, Mat};
use super::qp::{with_count, Count};
use super::solve::SolveScratch;
use super::{ActivePoint, AvoidanceMode, Params, StepInput, TaskRows};
use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::proximity::Proximity;

/// The pairs of links that can move (link index >= 1) within the influence distance, each
/// with its normal row and repulsion speed.
#[derive(Debug, Clone, Default)]
pub(crate) struct Pairs {
    /// Index into the step's proximities.
    pub proximity: Vec<usize>,
    /// `g_k = n_k^T J_0k` (1×n per pair): the pair's distance rate per joint velocity,
    /// `pdot_k = g_k qdot - n_k . v_obs`.
    pub normal_rows: Mat,
    /// `s_k` of section 3.5: the speed along `n_k` the link field asks for.
    pub speed: Vec<f64>,
    /// The joints' lines of this step ([`RobotModel::joint_lines`]).
    pub lines: Vec<(Vector3<f64>, Vector3<f64>)>,
}

/// `J_e` (r × n): the tracked rows of the end effector's 6 × n Jacobian (linear x, y, z,
/// angular x, y, z; world frame's axes at the end-effector point, `LOCAL_WORLD_ALIGNED`).
/// With the position rows, the linear Jacobian of the end-effector position.
pub(crate) fn end_effector_jacobian(
    model: &RobotModel,
    kinematics: &KinematicsData,
    rows: &TaskRows,
    out: &mut Mat,
) {
    let point = kinematics.end_effector_position();
    let n = model.dof();
    // The tracked components once, not a pass over the row mask per column.
    let mut tracked = [0usize; 6];
    let mut count = 0;
    for i in rows.indices() {
        tracked[count] = i;
        count += 1;
    }
    let tracked = &tracked[..count];
    out.reset(count, n);
    for j in 0..model.end_effector.link.min(n) {
        let column = model.jacobian_column(kinematics, j, &point);
        for (r, &i) in tracked.iter().enumerate() {
            out.data[r * n + j] = column[i];
        }
    }
}

/// Fills `pairs` from the step's proximities, in (link, obstacle) order.
pub(crate) fn movable_pairs(
    model: &RobotModel,
    kinematics: &KinematicsData,
    proximities: &[Proximity],
    input: &StepInput,
    pairs: &mut Pairs,
) {
    with_count!(model.dof(), |count| movable_pairs_for(
        model,
        kinematics,
        proximities,
        input,
        pairs,
        count
    ))
}

/// [`movable_pairs`] for `model.dof() == count.get()`: with n a constant each normal row is
/// straight-line code (the same arithmetic).
#[inline(always)]
fn movable_pairs_for(
    model: &RobotModel,
    kinematics: &KinematicsData,
    proximities: &[Proximity],
    input: &StepInput,
    pairs: &mut Pairs,
    count: impl Count,
) {
    let n = count.get();
    pairs.proximity.clear();
    pairs.speed.clear();
    pairs
        .proximity
        .extend((0..proximities.len()).filter(|&k| proximities[k].link >= 1));
    pairs.normal_rows.reset(pairs.proximity.len(), n);
    model.joint_lines(kinematics, &mut pairs.lines);
    let speed = |proximity: &Proximity| {
        fields::link_repulsion_speed(
            proximity.distance,
            &proximity.normal,
            &input.obstacles[proximity.obstacle].velocity,
            input.params,
        )
    };
    // One pass over the rows as chunks (cheaper than indexing each); without joints there are
    // no rows to pass over, and the speeds come one per pair all the same.
    let rows = pairs.normal_rows.data.chunks_exact_mut(n.max(1));
    for (row, &k) in rows.zip(&pairs.proximity) {
        let proximity = &proximities[k];
        normal_row(&pairs.lines, proximity, row, count);
        pairs.speed.push(speed(proximity));
    }
    if n == 0 {
        let all = pairs.proximity.iter().map(|&k| speed(&proximities[k]));
        pairs.speed.extend(all);
    }
}

/// `n^T J_0` at the proximity's point on its link into `row` (n = `count.get()` entries, the
/// joints' lines of [`RobotModel::joint_lines`], one per joint): the distance rate per joint
/// velocity. Joints past the link do not move it: their entries are zero.
#[inline(always)]
fn normal_row(
    lines: &[(Vector3<f64>, Vector3<f64>)],
    proximity: &Proximity,
    row: &mut [f64],
    count: impl Count,
) {
    let n = count.get();
    let (row, lines) = (&mut row[..n], &lines[..n]);
    let normal = proximity.normal.into_inner();
    let moment = proximity.point_on_link.coords.cross(&normal);
    let moving = proximity.link.min(n);
    // Every entry computed and the ones past the link replaced by zero: with n a constant,
    // straight-line code without a loop over the link's joints.
    for (j, (out, (direction, line_moment))) in row.iter_mut().zip(lines).enumerate() {
        let rate = direction.dot(&moment) + line_moment.dot(&normal);
        *out = if j < moving { rate } else { 0.0 };
    }
}

/// The points the safety layer holds back (section 8): every movable pair's witness point,
/// then the corners of polyhedral link shapes near an obstacle
/// ([`crate::proximity::corner_proximities`]), each with its normal row.
#[derive(Debug, Clone, Default)]
pub(crate) struct Dampers {
    /// The pairs' proximities (in the order of [`Pairs`]) and then the corners'.
    pub proximity: Vec<Proximity>,
    /// `n^T J_0` of each, one row each.
    pub rows: Mat,
}

/// Fills `dampers` with the movable pairs (their rows copied from `pairs`) and the corners of
/// links that can move.
pub(crate) fn dampers(
    model: &RobotModel,
    proximities: &[Proximity],
    pairs: &Pairs,
    corners: &[Proximity],
    dampers: &mut Dampers,
) {
    let n = model.dof();
    dampers.proximity.clear();
    dampers
        .proximity
        .extend(pairs.proximity.iter().map(|&k| proximities[k]));
    dampers
        .proximity
        .extend(corners.iter().filter(|c| c.link >= 1));
    dampers.rows.reset(dampers.proximity.len(), n);
    dampers.rows.data[..pairs.normal_rows.data.len()].copy_from_slice(&pairs.normal_rows.data);
    let corner_rows = &mut dampers.rows.data[pairs.normal_rows.data.len()..];
    let corners = &dampers.proximity[pairs.proximity.len()..];
    with_count!(n, |count| corner_normal_rows(
        &pairs.lines,
        corners,
        corner_rows,
        count
    ))
}

/// The corners' [`normal_row`]s into `rows` (n = `count.get()` entries each).
#[inline(always)]
fn corner_normal_rows(
    lines: &[(Vector3<f64>, Vector3<f64>)],
    corners: &[Proximity],
    rows: &mut [f64],
    count: impl Count,
) {
    // Without joints there are no rows (nor entries) to fill.
    for (row, corner) in rows.chunks_exact_mut(count.get().max(1)).zip(corners) {
        normal_row(lines, corner, row, count);
    }
}

/// Section 4: the active points of the mode and their stacked rows `a` and targets `b`.
pub(crate) fn avoidance_rows(
    model: &RobotModel,
    kinematics: &KinematicsData,
    proximities: &[Proximity],
    pairs: &Pairs,
    params: &Params,
    active: &mut Vec<ActivePoint>,
    solve: &mut SolveScratch,
) {
    let (a, b) = (&mut solve.a, &mut solve.b);
    active.clear();
    b.clear();
    let point = |row: usize| {
        let proximity = proximities[pairs.proximity[row]];
        ActivePoint {
            proximity,
            desired_velocity: pairs.speed[row] * proximity.normal.into_inner(),
            weight: fields::fade_weight(proximity.distance, params.influence_distance),
        }
    };
    let n = model.dof();
    match params.mode {
        AvoidanceMode::AllLinks => {
            with_count!(n, |count| weighted_rows(pairs, active, a, b, point, count))
        }
        AvoidanceMode::ClosestPoint => {
            // The first pair of smallest distance.
            let closest = (0..pairs.proximity.len()).reduce(|best, row| {
                if proximities[pairs.proximity[row]].distance
                    < proximities[pairs.proximity[best]].distance
                {
                    row
                } else {
                    best
                }
            });
            a.reset(3 * usize::from(closest.is_some()), n);
            if let Some(row) = closest {
                let p = point(row);
                let proximity = &p.proximity;
                for j in 0..proximity.link.min(n) {
                    let column =
                        model.linear_jacobian_column(kinematics, j, &proximity.point_on_link);
                    for r in 0..3 {
                        a.set(r, j, p.weight * column[r]);
                    }
                }
                b.extend((0..3).map(|r| p.weight * p.desired_velocity[r]));
                active.push(p);
            }
        }
    }
}

/// The stack of [`AvoidanceMode::AllLinks`]: every pair's row `w_k g_k` and target `w_k s_k`,
/// for n = `count.get()` joints (a constant for 7 and 6: the loop over a row unrolls).
#[inline(always)]
fn weighted_rows(
    pairs: &Pairs,
    active: &mut Vec<ActivePoint>,
    a: &mut Mat,
    b: &mut Vec<f64>,
    point: impl Fn(usize) -> ActivePoint,
    count: impl Count,
) {
    let n = count.get();
    a.reset(pairs.proximity.len(), n);
    // Without joints there are no rows to fill, and the targets come one per pair all the same.
    let mut rows = a
        .data
        .chunks_exact_mut(n.max(1))
        .zip(pairs.normal_rows.data.chunks_exact(n.max(1)));
    for row in 0..pairs.proximity.len() {
        let p = point(row);
        if let Some((out, g)) = rows.next() {
            for (out, &g) in out[..n].iter_mut().zip(&g[..n]) {
                *out = p.weight * g;
            }
        }
        b.push(p.weight * pairs.speed[row]);
        active.push(p);
    }
}

/// Section 6: the escape stack of the priority swap, one row per link whose closest pair is
/// within the hand-over band `p < 2 p_c`: `omega_k g_k` with target `omega_k^6 s_k` (the
/// link asked to move away at `omega_k^5 s_k`), where
/// `omega_k` rises smoothly from 0 at `2 p_c` to 1 at `p_c`. Returns the hand-over weight
/// `beta = max_k omega_k` (0: eq. 26 alone; 1: the escape first alone).
pub(crate) fn escape_rows(
    proximities: &[Proximity],
    pairs: &Pairs,
    critical_distance: f64,
    e: &mut Mat,
    target: &mut Vec<f64>,
) -> f64 {
    with_count!(pairs.normal_rows.cols, |count| escape_rows_for(
        proximities,
        pairs,
        critical_distance,
        e,
        target,
        count
    ))
}

/// [`escape_rows`] for `pairs.normal_rows.cols == count.get()`: with n a constant the loop
/// over a row unrolls (the same arithmetic).
#[inline(always)]
fn escape_rows_for(
    proximities: &[Proximity],
    pairs: &Pairs,
    critical_distance: f64,
    e: &mut Mat,
    target: &mut Vec<f64>,
    count: impl Count,
) -> f64 {
    let n = count.get();
    target.clear();
    e.reset(0, n);
    let mut beta: f64 = 0.0;
    let mut row = 0;
    while row < pairs.proximity.len() {
        // Rows come in (link, obstacle) order: find this link's closest pair.
        let link = proximities[pairs.proximity[row]].link;
        let mut closest = row;
        let mut next = row + 1;
        while next < pairs.proximity.len() && proximities[pairs.proximity[next]].link == link {
            if proximities[pairs.proximity[next]].distance
                < proximities[pairs.proximity[closest]].distance
            {
                closest = next;
            }
            next += 1;
        }
        row = next;
        let omega = hand_over_weight(
            proximities[pairs.proximity[closest]].distance,
            critical_distance,
        );
        if omega > 0.0 {
            beta = beta.max(omega);
            let k = e.rows;
            e.rows += 1;
            resize_zeros(&mut e.data, e.rows * n);
            let g = &pairs.normal_rows.data[closest * n..(closest + 1) * n];
            for (out, &g) in e.data[k * n..(k + 1) * n].iter_mut().zip(g) {
                *out = omega * g;
            }
            // The escape's speed is handed over well after its priority: the row asks for
            // `omega^5 s_k`, so a link entering the band against a slow task (near its goal)
            // may come on towards p_c rather than rest far out in the band (section 6).
            let omega3 = omega * omega * omega;
            target.push(omega3 * omega3 * pairs.speed[closest]);
        }
    }
    beta
}

/// `omega(p)`: 1 at or below `p_c`, 0 at or beyond `2 p_c`, smoothstep between.
pub(crate) fn hand_over_weight(distance: f64, critical_distance: f64) -> f64 {
    if critical_distance <= 0.0 {
        return 0.0;
    }
    let t = ((2.0 * critical_distance - distance) / critical_distance).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}
