//! The step on the clutter benchmark's problems (`tests/reference/clutter_scenes.json`, from
//! `tools/export_clutter_scenes.py`): for each robot, the states of the first problems' closed
//! loops (10 ms, the velocity task of `linkavoid experiment clutter`) are recorded once, then
//! stepped through in turn, with the safety layer on (the default) and off in the same run.
//! The panda's hand and the xarm6's links are convex hulls, so the layer's corner dampers are
//! in its share. Each arm runs with its own defaults ([`Params::for_robot`]). Run with
//! `cargo bench -p linkavoid --bench clutter -- --warm-up-time 1 --measurement-time 3`.

#[path = "../tests/common/clutter_scenes.rs"]
mod clutter_scenes;

use criterion::{criterion_group, criterion_main, Criterion};
use linkavoid::{step, Obstacle, Params, RobotModel, StepData, StepInput, Task};
use nalgebra::{Point3, Vector3};

const PROBLEMS: usize = 10;
const STEPS: usize = 300;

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
    let mut group = c.benchmark_group("step_clutter");
    for (name, model, problems) in clutter_scenes::robots() {
        // Each arm with its own defaults, as the service and the benchmark's command give them.
        let on = Params::for_robot(&model);
        let off = Params {
            safety_layer: false,
            ..on
        };
        let problems: Vec<_> = problems
            .into_iter()
            .take(PROBLEMS)
            .map(|p| (p.start_q, p.goal, p.boxes))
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
