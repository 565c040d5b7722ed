//! Why goals are missed on the clutter benchmark's problems: replays them as
//! `tests/closed_loop_clutter.rs` does (the model's distance as the truth, 10 ms steps, the
//! velocity task `K (g - x_e)` at most `v_e`), with the safety layer off and on, and sorts every
//! miss by what its last second did.
//!
//! ```text
//! cargo run --release -p linkavoid --example clutter_misses -- [ROBOT] [scenes=PATH] [FIELD=VALUE]...
//! ```
//!
//! The problems are the closed-loop test's (`tests/reference/clutter_scenes.json`, seeds 0-99),
//! or those of `scenes=PATH`, written by `tools/export_clutter_scenes.py --first F --n N --out
//! PATH` (other seeds, to check a choice made on the first 100 against problems it was not
//! made on).
//!
//! Each robot starts from its own defaults (`Params::for_robot`); `FIELD=VALUE` overrides a
//! default (`critical_distance`, `damper_gain`, `stopping_distance`, `damping`,
//! `singular_value_threshold`, `influence_distance`, `max_repulsion_speed`, `link_gain`,
//! `position_limit_margin`), for the sweeps of `docs/step.md`, section 0.
//!
//! One line per miss (the clearance of the configuration solved at the goal, the error left,
//! the end effector's net and travelled distance over the last second, how many of its 100
//! steps were `TaskSuspended`, changed by the layer (and of those by its QP), cut by a position
//! limit) and a summary per
//! robot and row: goals reached, runs with a link inside a box, and goals reached with no link
//! inside a box on the way (the benchmark's success). The classes, first that applies:
//! *timeout* (still closing in by more than 1 cm over the last second), *oscillating*
//! (travelled more than three times its net motion), *joint limit* (a joint within its margin
//! and cut in most steps), *held by the layer* (the layer's QP changed most steps: a step it
//! only scaled into the velocity limits is what eq. 26 alone does too), *suspended* (the
//! escape first in most steps), else *eq. 26 rest point*. Beside its class a miss says when its
//! goal is behind a box (the straight segment from where the hand ended to the goal crosses
//! one: the task's own local minimum), the summary counts the problems with a box across the
//! straight line from the start's hand to the goal (and those of them reached), and the summary of
//! the layer's row counts the steps the
//! layer changed, and those it changed by its QP rather than by the common scale alone.

#[path = "../tests/common/clutter_scenes.rs"]
mod clutter_scenes;

use std::collections::BTreeMap;

use linkavoid::{
    link_obstacle_proximity, step, Obstacle, ObstacleShape, Params, RobotModel, StepData,
    StepInput, StepStatus, Task,
};
use nalgebra::Point3;

const DT: f64 = 0.01;
const DURATION: f64 = 6.0;
const TOLERANCE: f64 = 0.01;
/// Steps in the last second.
const TAIL: usize = 100;

/// What the last second of a run did.
#[derive(Default)]
struct Tail {
    suspended: usize,
    changed_by_layer: usize,
    /// Of those, the steps the layer's QP changed (the rest it only scaled, as eq. 26 alone
    /// does).
    projected_by_layer: usize,
    limited: usize,
}

/// The smallest distance between a link that can move and a box (0.2 m when none is nearer).
fn clearance(model: &RobotModel, data: &mut StepData, q: &[f64], boxes: &[Obstacle]) -> f64 {
    model.forward_kinematics(q, &mut data.kinematics).unwrap();
    let mut found = Vec::new();
    link_obstacle_proximity(model, &data.kinematics, boxes, 0.2, &mut found);
    found
        .iter()
        .filter(|p| p.link >= 1)
        .map(|p| p.distance)
        .fold(0.2, f64::min)
}

/// Whether the straight segment from `from` to `to` passes through one of the boxes (the slab
/// test in each box's frame). A miss whose hand rests with its goal behind a box is a local
/// minimum of the straight-line task itself: the hand came round the wrong side of a board on
/// its way, and no safe command that follows the task's direction reaches the goal from there.
fn behind_a_box(from: Point3<f64>, to: Point3<f64>, boxes: &[Obstacle]) -> bool {
    boxes.iter().any(|obstacle| {
        let ObstacleShape::Box { half_extents } = &obstacle.shape else {
            return false;
        };
        let (a, b) = (
            obstacle.pose.inverse_transform_point(&from),
            obstacle.pose.inverse_transform_point(&to),
        );
        let (mut enter, mut leave) = (0.0f64, 1.0f64);
        for axis in 0..3 {
            let (start, change, half) = (a[axis], b[axis] - a[axis], half_extents[axis]);
            if change == 0.0 {
                if start.abs() > half {
                    return false;
                }
                continue;
            }
            let (t0, t1) = ((-half - start) / change, (half - start) / change);
            enter = enter.max(t0.min(t1));
            leave = leave.min(t0.max(t1));
        }
        enter <= leave
    })
}

/// The robot to run (all when none is named), the problems file (`scenes=PATH`; the test's
/// when none is given) and the `FIELD=VALUE` overrides of the command line.
fn arguments() -> (Option<String>, Option<String>, Vec<(String, f64)>) {
    let mut overrides = Vec::new();
    let (mut only, mut scenes) = (None, None);
    for argument in std::env::args().skip(1) {
        let Some((field, value)) = argument.split_once('=') else {
            only = Some(argument);
            continue;
        };
        if field == "scenes" {
            scenes = Some(value.to_string());
            continue;
        }
        let value: f64 = value
            .parse()
            .unwrap_or_else(|e| panic!("{field}: {value:?} is not a number: {e}"));
        overrides.push((field.to_string(), value));
    }
    (only, scenes, overrides)
}

/// `model`'s defaults (`Params::for_robot`) with `overrides` applied.
fn params_for(model: &RobotModel, overrides: &[(String, f64)]) -> Params {
    let mut params = Params::for_robot(model);
    for (field, value) in overrides {
        *match field.as_str() {
            "critical_distance" => &mut params.critical_distance,
            "damper_gain" => &mut params.damper_gain,
            "stopping_distance" => &mut params.stopping_distance,
            "damping" => &mut params.max_damping,
            "singular_value_threshold" => &mut params.singular_value_threshold,
            "influence_distance" => &mut params.influence_distance,
            "max_repulsion_speed" => &mut params.max_repulsion_speed,
            "link_gain" => &mut params.link_gain,
            "position_limit_margin" => &mut params.position_limit_margin,
            _ => panic!(
                "unknown field {field:?}; fields are: critical_distance, damper_gain, \
                 stopping_distance, damping, singular_value_threshold, influence_distance, \
                 max_repulsion_speed, link_gain, position_limit_margin"
            ),
        } = *value;
    }
    params.validate().unwrap_or_else(|e| panic!("{e}"));
    params
}

fn main() {
    let (only, scenes, overrides) = arguments();
    let robots = match &scenes {
        Some(path) => clutter_scenes::robots_in(path),
        None => clutter_scenes::robots(),
    };
    for (name, model, problems) in robots {
        if only.as_deref().is_some_and(|robot| robot != name) {
            continue;
        }
        let defaults = params_for(&model, &overrides);
        for layer in [false, true] {
            let params = Params {
                safety_layer: layer,
                ..defaults
            };
            let mut data = StepData::new(&model);
            let (mut reached, mut collided, mut reached_clear) = (0, 0, 0);
            // Over every step of every run: how often the layer changed the command at all, and
            // how often it had to solve its QP (the scale of 7.1 alone did not do).
            let (mut steps_run, mut steps_changed, mut steps_projected) = (0usize, 0usize, 0usize);
            let mut classes = BTreeMap::<&str, usize>::new();
            let mut goals_behind_a_box = 0;
            // Problems whose straight line from the start's hand to the goal crosses a box (the
            // task alone leads into it), and how many of those were reached all the same.
            let (mut blocked, mut blocked_reached) = (0, 0);
            for problem in &problems {
                let goal_clearance = clearance(&model, &mut data, &problem.goal_q, &problem.boxes);
                let mut q = problem.start_q.clone();
                let mut path: Vec<Point3<f64>> = Vec::new();
                let mut tail = Tail::default();
                let (mut at_goal, mut inside) = (false, false);
                let steps = (DURATION / DT).round() as usize;
                for k in 0..=steps {
                    inside |= clearance(&model, &mut data, &q, &problem.boxes) <= 0.0;
                    let x = data.kinematics.end_effector_position();
                    path.push(x);
                    let error = problem.goal - x;
                    if error.norm() < TOLERANCE {
                        at_goal = true;
                        break;
                    }
                    let force = error * params.attractive_gain;
                    let velocity = force * 1f64.min(params.max_end_effector_speed / force.norm());
                    let out = step(
                        &model,
                        &mut data,
                        &StepInput {
                            q: &q,
                            obstacles: &problem.boxes,
                            task: Task::Velocity(velocity),
                            params: &params,
                            base_pose: None,
                            joint_velocity_limits: &[],
                        },
                    )
                    .unwrap();
                    steps_run += 1;
                    steps_changed += usize::from(out.safety_active);
                    steps_projected += usize::from(out.safety_active && out.velocity_scale == 1.0);
                    if k + TAIL > steps {
                        tail.suspended += usize::from(out.status == StepStatus::TaskSuspended);
                        tail.changed_by_layer += usize::from(out.safety_active);
                        tail.projected_by_layer +=
                            usize::from(out.safety_active && out.velocity_scale == 1.0);
                        tail.limited += usize::from(out.position_limited);
                    }
                    for (qj, v) in q.iter_mut().zip(&out.qdot) {
                        *qj += v * DT;
                    }
                }
                collided += usize::from(inside);
                let blocked_from_start = behind_a_box(path[0], problem.goal, &problem.boxes);
                blocked += usize::from(blocked_from_start);
                blocked_reached += usize::from(blocked_from_start && at_goal && !inside);
                if at_goal {
                    reached += 1;
                    // Through a box is no success.
                    reached_clear += usize::from(!inside);
                    continue;
                }
                let n = path.len();
                let net = (path[n - 1] - path[n - 1 - TAIL]).norm();
                let travelled: f64 = (n - TAIL..n).map(|i| (path[i] - path[i - 1]).norm()).sum();
                let closing = (problem.goal - path[n - 1 - TAIL]).norm()
                    - (problem.goal - path[n - 1]).norm();
                let near_limit = model.joints.iter().zip(&q).any(|(joint, &qj)| {
                    let (lower, upper) = (joint.limits.lower, joint.limits.upper);
                    lower.is_finite() && (qj - lower).min(upper - qj) < params.position_limit_margin
                });
                let most = |count: usize| count > TAIL / 2;
                let class = if closing > 0.01 {
                    "timeout"
                } else if travelled > 3.0 * net + 0.01 {
                    "oscillating"
                } else if near_limit && most(tail.limited) {
                    "joint limit"
                } else if most(tail.projected_by_layer) {
                    "held by the layer"
                } else if most(tail.suspended) {
                    "suspended"
                } else {
                    "eq. 26 rest point"
                };
                *classes.entry(class).or_default() += 1;
                let behind = behind_a_box(path[n - 1], problem.goal, &problem.boxes);
                goals_behind_a_box += usize::from(behind);
                println!(
                    "{name} layer {layer} seed {:3}: goal clearance {:5.1} mm, error {:5.1} cm, \
                     last second: net {:5.1} mm, travelled {:5.1} mm, suspended {:3}, \
                     layer {:3} (QP {:3}), limited {:3} -> {class}{}",
                    problem.seed,
                    goal_clearance * 1e3,
                    (problem.goal - path[n - 1]).norm() * 1e2,
                    net * 1e3,
                    travelled * 1e3,
                    tail.suspended,
                    tail.changed_by_layer,
                    tail.projected_by_layer,
                    tail.limited,
                    if behind { ", goal behind a box" } else { "" },
                );
            }
            println!(
                "== {name}, layer {}: reached {reached} of {}, a link inside a box in {collided}, \
                 reached and collision-free {reached_clear}; misses {classes:?}, the goal behind \
                 a box in {goals_behind_a_box} of them; a box across the straight line from the \
                 start in {blocked} problems, {blocked_reached} of them reached and collision-free",
                if layer { "on" } else { "off" },
                problems.len()
            );
            if layer {
                println!(
                    "   the layer changed {steps_changed} of {steps_run} steps ({:.2}%), by its QP \
                     in {steps_projected}",
                    100.0 * steps_changed as f64 / steps_run.max(1) as f64
                );
            }
        }
    }
}
