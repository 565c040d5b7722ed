//! The whole control step (kinematics, proximity, fields, solve, limits) for the iiwa14 with 1,
//! 4 and 16 sphere obstacles around the arm, seeded, with the safety layer on (the default) and
//! off in the same run (the difference is the layer's share); the same in a crowded scene where
//! the layer's QP runs; that QP by the step's own solver beside Clarabel on the same
//! problems; and the parts (kinematics, proximity, and the layer's QP of `obstacles/16`, its
//! own share of that step). Run with
//! `cargo bench -p linkavoid --bench step -- --warm-up-time 1 --measurement-time 3`.

#[path = "../tests/common/constraints.rs"]
mod constraints;
#[path = "../tests/common/step_bench_scenes.rs"]
mod step_bench_scenes;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use linkavoid::step::LeastDistanceQp;
use linkavoid::{
    link_obstacle_proximity, step, Obstacle, ObstacleShape, Params, RobotModel, StepData,
    StepInput, StepStatus, Task, UrdfOptions,
};
use nalgebra::{Isometry3, Point3, Vector3};

use step_bench_scenes::{obstacles, HOME};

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
                b.iter(|| {
                    step(&model, &mut data, std::hint::black_box(input)).expect("valid input")
                })
            });
        }
    }
    // A crowded scene where the layer's QP runs (safety active, feasible).
    let (q, crowd) = crowded_scene(&model);
    for (layer, params) in [("crowded_16", &params), ("crowded_16_safety_off", &off)] {
        let input = StepInput {
            q: &q,
            obstacles: &crowd,
            task: Task::Velocity(Vector3::new(0.1, 0.1, 0.0)),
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
            b.iter(|| step(&model, &mut data, std::hint::black_box(&input)).expect("valid input"))
        });
    }
    group.finish();

    // The layer's QP on the crowded scene's constraints: the step's solver beside Clarabel.
    let crowded_task = Task::Velocity(Vector3::new(0.1, 0.1, 0.0));
    let (rows, lower, x0) = layer_qp(&model, &q, &crowd, crowded_task);
    let mut qp_group = c.benchmark_group("safety_qp_iiwa14");
    let mut qp = LeastDistanceQp::default();
    let mut x = Vec::new();
    qp_group.bench_function("dual_active_set", |b| {
        b.iter(|| {
            qp.reset(x0.len());
            for (row, &d) in rows.iter().zip(&lower) {
                qp.push(row, d);
            }
            qp.solve(std::hint::black_box(&x0), &mut x)
        })
    });
    qp_group.bench_function("clarabel", |b| {
        b.iter(|| clarabel_solve(&rows, &lower, std::hint::black_box(&x0)))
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
            qp.solve(std::hint::black_box(&x0), &mut x)
        })
    });
    parts.bench_function("forward_kinematics", |b| {
        b.iter(|| model.forward_kinematics(std::hint::black_box(&HOME), &mut data.kinematics))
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

/// A seeded scene of 16 obstacles around the arm (spheres, boxes, capsules) at a seeded
/// configuration where the layer's QP runs and is feasible.
fn crowded_scene(model: &RobotModel) -> (Vec<f64>, Vec<Obstacle>) {
    let mut state: u64 = 0xC0_FFEE;
    let mut uniform = move |lo: f64, hi: f64| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut data = StepData::new(model);
    let params = Params::default();
    loop {
        let q: Vec<f64> = model
            .joints
            .iter()
            .map(|j| uniform(j.limits.lower.max(-3.0), j.limits.upper.min(3.0)))
            .collect();
        model.forward_kinematics(&q, &mut data.kinematics).unwrap();
        let obstacles: Vec<Obstacle> = (0..16)
            .map(|k| {
                let link = 1 + k % (model.links.len() - 1);
                let origin = data.kinematics.link_poses[link].translation.vector;
                let direction =
                    Vector3::new(uniform(-1.0, 1.0), uniform(-1.0, 1.0), uniform(-1.0, 1.0))
                        .normalize();
                let size = uniform(0.03, 0.08);
                let shape = match k % 3 {
                    0 => ObstacleShape::Sphere { radius: size },
                    1 => ObstacleShape::Box {
                        half_extents: Vector3::new(size, size, size),
                    },
                    _ => ObstacleShape::Capsule {
                        half_length: size,
                        radius: size,
                    },
                };
                Obstacle {
                    shape,
                    pose: Isometry3::from_parts(
                        (origin + direction * uniform(0.15, 0.3)).into(),
                        nalgebra::UnitQuaternion::identity(),
                    ),
                    velocity: Vector3::zeros(),
                }
            })
            .collect();
        let out = step(
            model,
            &mut data,
            &StepInput {
                q: &q,
                obstacles: &obstacles,
                task: Task::Velocity(Vector3::new(0.1, 0.1, 0.0)),
                params: &params,
                base_pose: None,
                joint_velocity_limits: &[],
            },
        )
        .unwrap();
        if out.safety_active && out.velocity_scale == 1.0 && out.status != StepStatus::Infeasible {
            return (q, obstacles);
        }
    }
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

criterion_group!(benches, bench_step);
criterion_main!(benches);
