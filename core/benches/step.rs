//! The whole control step (kinematics, proximity, fields, solve, limits) for the iiwa14 with 1,
//! 4 and 16 sphere obstacles around the arm, seeded, with the safety layer on (the default) and
//! off in the same run (the difference is the layer's share); the same in a crowded scene where
//! the layer's QP runs and in the service benchmark's request (`ring_16`: spheres, boxes,
//! capsules and cylinders, the soft QP running); the crowded scene's QP by the step's own solver beside Clarabel on the same
//! problems; and the parts (kinematics, proximity, and the layer's QP of `obstacles/16`, its
//! own share of that step). Run with
//! `cargo bench -p linkavoid --bench step -- --warm-up-time 1 --measurement-time 3`.
//!
//! `step_iiwa14_cold` times the same steps as the service pays for them: between two messages
//! its transport (sockets, HTTP/2, protobuf, the async runtime) runs through megabytes of data
//! and thousands of branches of its own, so each step starts with cold caches and branch
//! predictors, which the steps above, run back to back, never do. Each of its steps follows a
//! write sweep through 8 MB (eight L2 caches of this class of machine, the L1 caches many
//! times over) and 65,536 data-dependent branches of random outcome, and only the step is
//! timed (the disturbance is not). Alone, in seconds:
//! `cargo bench -p linkavoid --bench step -- step_iiwa14_cold`.

#[path = "../tests/common/cold_step.rs"]
mod cold_step;
#[path = "../tests/common/constraints.rs"]
mod constraints;
#[path = "../tests/common/step_bench_scenes.rs"]
mod step_bench_scenes;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use linkavoid::step::LeastDistanceQp;
use linkavoid::{
    link_obstacle_proximity, step, Obstacle, Params, RobotModel, StepData, StepInput, Task,
    UrdfOptions,
};
use nalgebra::Point3;
use std::hint::black_box;
use std::time::{Duration, Instant};

use cold_step::Disturbance;
use step_bench_scenes::{
    crowded_scene, obstacles, ring_obstacles, CROWDED_TASK, HOME, RING_Q, RING_TASK,
};

fn bench_step(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    let model = RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("iiwa14.urdf");
    let params = Params::default();
    let off = Params {
        safety_layer: false,
        ..Params::default()
    };
    let mut data = StepData::new(&model);
    let mut group = c.benchmark_group("step_iiwa14");
    for count in [1usize, 4, 16] {
        let obstacles = obstacles(count);
        for (layer, params) in [("obstacles", &params), ("obstacles_safety_off", &off)] {
            let input = StepInput {
                q: &HOME,
                obstacles: &obstacles,
                task: Task::Goal(Point3::new(0.5, 0.2, 0.5)),
                params,
                base_pose: None,
                joint_velocity_limits: &[],
            };
            let out = step(&model, &mut data, &input).expect("valid input");
            eprintln!(
                "{layer} {count}: {} active points, status {:?}, safety active {}",
                out.active_points.len(),
                out.status,
                out.safety_active
            );
            group.bench_with_input(BenchmarkId::new(layer, count), &input, |b, input| {
                b.iter(|| step(&model, &mut data, black_box(input)).expect("valid input"))
            });
        }
    }
    // A crowded scene where the layer's QP runs (safety active, feasible), and the service
    // benchmark's request (a ring of mixed obstacles, one of which the arm is inside: the
    // hard QP is infeasible and the soft one runs).
    let (q, crowd) = crowded_scene(&model);
    let ring = ring_obstacles(16);
    for (layer, q, obstacles, task, params) in [
        ("crowded_16", &q[..], &crowd, CROWDED_TASK, &params),
        ("crowded_16_safety_off", &q[..], &crowd, CROWDED_TASK, &off),
        ("ring_16", &RING_Q[..], &ring, RING_TASK, &params),
        ("ring_16_safety_off", &RING_Q[..], &ring, RING_TASK, &off),
    ] {
        let input = StepInput {
            q,
            obstacles,
            task,
            params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        let out = step(&model, &mut data, &input).expect("valid input");
        eprintln!(
            "{layer}: {} active points, status {:?}, safety active {}",
            out.active_points.len(),
            out.status,
            out.safety_active
        );
        group.bench_function(layer, |b| {
            b.iter(|| step(&model, &mut data, black_box(&input)).expect("valid input"))
        });
    }
    group.finish();

    // The layer's QP on the crowded scene's constraints: the step's solver beside Clarabel.
    let (rows, lower, x0) = layer_qp(&model, &q, &crowd, CROWDED_TASK);
    let mut qp_group = c.benchmark_group("safety_qp_iiwa14");
    let mut qp = LeastDistanceQp::default();
    let mut x = Vec::new();
    qp_group.bench_function("dual_active_set", |b| {
        b.iter(|| {
            qp.reset(x0.len());
            for (row, &d) in rows.iter().zip(&lower) {
                qp.push(row, d);
            }
            qp.solve(black_box(&x0), &mut x)
        })
    });
    qp_group.bench_function("clarabel", |b| {
        b.iter(|| clarabel_solve(&rows, &lower, black_box(&x0)))
    });
    qp_group.finish();

    // The parts, to see where the time goes; the layer's QP beside them (its own share of
    // `obstacles/16`, where it runs).
    let mut parts = c.benchmark_group("step_parts_iiwa14");
    let goal = Task::Goal(Point3::new(0.5, 0.2, 0.5));
    let (rows, lower, x0) = layer_qp(&model, &HOME, &obstacles(16), goal);
    parts.bench_function("safety_layer_qp/16", |b| {
        b.iter(|| {
            qp.reset(x0.len());
            for (row, &d) in rows.iter().zip(&lower) {
                qp.push(row, d);
            }
            qp.solve(black_box(&x0), &mut x)
        })
    });
    parts.bench_function("forward_kinematics", |b| {
        b.iter(|| model.forward_kinematics(black_box(&HOME), &mut data.kinematics))
    });
    for count in [1usize, 16] {
        let obstacles = obstacles(count);
        model
            .forward_kinematics(&HOME, &mut data.kinematics)
            .unwrap();
        let mut out = Vec::new();
        parts.bench_with_input(BenchmarkId::new("proximity", count), &obstacles, |b, o| {
            b.iter(|| {
                link_obstacle_proximity(
                    &model,
                    &data.kinematics,
                    o,
                    params.influence_distance,
                    &mut out,
                )
            })
        });
    }
    parts.finish();
}

/// The layer's constraints at `q` among `obstacles` (the default parameters; rebuilt from the
/// public API by the step_safety test's helper) and the step's command with the layer off as
/// the point to project.
fn layer_qp(
    model: &RobotModel,
    q: &[f64],
    obstacles: &[Obstacle],
    task: Task,
) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>) {
    let params = Params::default();
    let c = constraints::constraints(model, q, obstacles, &params);
    let mut data = StepData::new(model);
    let x0 = step(
        model,
        &mut data,
        &StepInput {
            q,
            obstacles,
            task,
            params: &Params {
                safety_layer: false,
                ..params
            },
            base_pose: None,
            joint_velocity_limits: &[],
        },
    )
    .unwrap()
    .qdot;
    eprintln!(
        "layer QP: {} rows ({} dampers), {} variables",
        c.rows.len(),
        c.dampers,
        x0.len()
    );
    (c.rows, c.lower, x0)
}

/// `min 1/2 |x - x0|^2` under `rows x >= lower` by Clarabel (set up and solved each call, as a
/// step would have to).
fn clarabel_solve(rows: &[Vec<f64>], lower: &[f64], x0: &[f64]) -> Vec<f64> {
    let n = x0.len();
    let p = CscMatrix::identity(n);
    let q: Vec<f64> = x0.iter().map(|v| -v).collect();
    let a: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r.iter().map(|v| -v).collect())
        .collect();
    let a = CscMatrix::from(&a);
    let b: Vec<f64> = lower.iter().map(|d| -d).collect();
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let cones = [NonnegativeConeT(rows.len())];
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).expect("a valid QP");
    solver.solve();
    solver.solution.x.clone()
}

/// The step of the service benchmark's requests (`ring_16`, `ring_0`: no obstacles) and of
/// `obstacles/16`, each after a [`Disturbance`], the step alone timed (their medians:
/// `examples/step_cold.rs`).
fn bench_step_cold(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    let model = RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("iiwa14.urdf");
    let params = Params::default();
    let mut data = StepData::new(&model);
    let mut disturbance = Disturbance::new();
    let mut group = c.benchmark_group("step_iiwa14_cold");
    // About 2 ms of disturbance per step: a few hundred steps a case.
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    let (ring, spheres) = (ring_obstacles(16), obstacles(16));
    let goal = Task::Goal(Point3::new(0.5, 0.2, 0.5));
    for (name, q, obstacles, task) in [
        ("ring_16", &RING_Q, &ring[..], RING_TASK),
        ("ring_0", &RING_Q, &[][..], RING_TASK),
        ("obstacles/16", &HOME, &spheres[..], goal),
    ] {
        let input = StepInput {
            q,
            obstacles,
            task,
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        group.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    disturbance.run();
                    let start = Instant::now();
                    let out = step(&model, &mut data, black_box(&input)).expect("valid input");
                    total += start.elapsed();
                    black_box(out);
                }
                total
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_step, bench_step_cold);
criterion_main!(benches);
