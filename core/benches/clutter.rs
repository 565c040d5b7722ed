//! The step on the clutter benchmark's problems (`tests/reference/clutter_scenes.json`, from
//! `tools/export_clutter_scenes.py`): for each robot, the states of the first problems' closed
//! loops (10 ms, the velocity task of `linkavoid experiment clutter`) are recorded once, then
//! stepped through in turn, with the safety layer on (the default) and off in the same run.
//! The panda's hand and the xarm6's links are convex hulls, so the layer's corner dampers are
//! in its share. Run with
//! `cargo bench -p linkavoid --bench clutter -- --warm-up-time 1 --measurement-time 3`.

use criterion::{criterion_group, criterion_main, Criterion};
use linkavoid::{
    step, Obstacle, ObstacleShape, Params, RobotModel, StepData, StepInput, Task, UrdfOptions,
};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;

const PROBLEMS: usize = 10;
const STEPS: usize = 300;

fn floats(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect()
}

fn model(robot: &Value) -> RobotModel {
    let workspace = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let (path, tip) = match robot["urdf"].as_str() {
        Some(urdf) => (
            format!("{workspace}/tests/reference/pybullet_data/{urdf}"),
            robot["tip"].as_str().map(String::from),
        ),
        None => (format!("{workspace}/urdf/iiwa14.urdf"), None),
    };
    RobotModel::from_urdf_file(
        &path,
        &UrdfOptions {
            tip_link: tip,
            ..UrdfOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn boxes(problem: &Value) -> Vec<Obstacle> {
    problem["boxes"]
        .as_array()
        .expect("boxes")
        .iter()
        .map(|b| {
            let (c, h, o) = (
                floats(&b["center"]),
                floats(&b["half_extents"]),
                floats(&b["orientation"]),
            );
            Obstacle {
                shape: ObstacleShape::Box {
                    half_extents: Vector3::new(h[0], h[1], h[2]),
                },
                pose: Isometry3::from_parts(
                    Translation3::new(c[0], c[1], c[2]),
                    UnitQuaternion::from_quaternion(Quaternion::new(o[3], o[0], o[1], o[2])),
                ),
                velocity: Vector3::zeros(),
            }
        })
        .collect()
}

/// One recorded state: the configuration, the boxes of its problem and the task.
struct State {
    q: Vec<f64>,
    problem: usize,
    velocity: Vector3<f64>,
}

/// Runs the first problems in closed loop with `params` and records every state.
fn record(
    model: &RobotModel,
    problems: &[(Vec<f64>, Point3<f64>, Vec<Obstacle>)],
    params: &Params,
) -> Vec<State> {
    let mut data = StepData::new(model);
    let mut states = Vec::new();
    for (index, (start, goal, obstacles)) in problems.iter().enumerate() {
        let mut q = start.clone();
        for _ in 0..STEPS {
            model.forward_kinematics(&q, &mut data.kinematics).unwrap();
            let force = (goal - data.kinematics.end_effector_position()) * params.attractive_gain;
            if force.norm() < 1e-3 {
                break;
            }
            let velocity = force * 1f64.min(params.max_end_effector_speed / force.norm());
            let input = StepInput {
                q: &q,
                obstacles,
                task: Task::Velocity(velocity),
                params,
                base_pose: None,
                joint_velocity_limits: &[],
            };
            let qdot = step(model, &mut data, &input).unwrap().qdot;
            states.push(State {
                q: q.clone(),
                problem: index,
                velocity,
            });
            for (qj, v) in q.iter_mut().zip(&qdot) {
                *qj += v * 0.01;
            }
        }
    }
    states
}

fn bench_clutter(c: &mut Criterion) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/reference/clutter_scenes.json"
    );
    let scenes: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("clutter_scenes.json"))
            .expect("json");
    let on = Params::default();
    let off = Params {
        safety_layer: false,
        ..Params::default()
    };
    let mut group = c.benchmark_group("step_clutter");
    for (name, robot) in scenes["robots"].as_object().expect("robots") {
        let model = model(robot);
        let problems: Vec<_> = robot["problems"]
            .as_array()
            .expect("problems")
            .iter()
            .take(PROBLEMS)
            .map(|p| {
                let goal = floats(&p["goal"]);
                (
                    floats(&p["start_q"]),
                    Point3::new(goal[0], goal[1], goal[2]),
                    boxes(p),
                )
            })
            .collect();
        let states = record(&model, &problems, &on);
        let mut data = StepData::new(&model);
        for (layer, params) in [("layer_on", &on), ("layer_off", &off)] {
            let mut next = 0;
            group.bench_function(format!("{name}/{layer}"), |b| {
                b.iter(|| {
                    let state = &states[next];
                    next = (next + 1) % states.len();
                    let input = StepInput {
                        q: &state.q,
                        obstacles: &problems[state.problem].2,
                        task: Task::Velocity(state.velocity),
                        params,
                        base_pose: None,
                        joint_velocity_limits: &[],
                    };
                    step(&model, &mut data, &input).unwrap().qdot[0]
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_clutter);
criterion_main!(benches);
