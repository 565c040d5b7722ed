//! The whole control step (kinematics, proximity, fields, solve, limits) for the iiwa14 with 1,
//! 4 and 16 sphere obstacles around the arm, seeded. Run with
//! `cargo bench -p linkavoid --bench step -- --warm-up-time 1 --measurement-time 3`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use linkavoid::{
    link_obstacle_proximity, step, Obstacle, Params, RobotModel, StepData, StepInput, Task,
    UrdfOptions,
};
use nalgebra::Point3;

const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];

/// Spheres placed around the arm at `HOME` by a seeded generator: the first one near the
/// forearm, so that even the single-obstacle case exercises the avoidance.
fn obstacles(count: usize) -> Vec<Obstacle> {
    let mut state: u64 = 0x5EED_0F57_E9E9;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = vec![Obstacle::sphere(Point3::new(0.45, 0.0, 0.5), 0.05)];
    while out.len() < count {
        let center = Point3::new(
            -0.2 + 1.0 * uniform(),
            -0.6 + 1.2 * uniform(),
            0.1 + 1.0 * uniform(),
        );
        out.push(Obstacle::sphere(center, 0.03 + 0.07 * uniform()));
    }
    out
}

fn bench_step(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    let model = RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("iiwa14.urdf");
    let params = Params::default();
    let mut data = StepData::new(&model);
    let mut group = c.benchmark_group("step_iiwa14");
    for count in [1usize, 4, 16] {
        let obstacles = obstacles(count);
        let input = StepInput {
            q: &HOME,
            obstacles: &obstacles,
            task: Task::Goal(Point3::new(0.5, 0.2, 0.5)),
            params: &params,
        };
        let out = step(&model, &mut data, &input).expect("valid input");
        eprintln!(
            "{count} obstacles: {} active points, status {:?}",
            out.active_points.len(),
            out.status
        );
        group.bench_with_input(BenchmarkId::new("obstacles", count), &input, |b, input| {
            b.iter(|| step(&model, &mut data, std::hint::black_box(input)).expect("valid input"))
        });
    }
    group.finish();

    // The parts, to see where the time goes.
    let mut parts = c.benchmark_group("step_parts_iiwa14");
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

criterion_group!(benches, bench_step);
criterion_main!(benches);
