//! Forward kinematics with every link Jacobian, and proximity of the iiwa14 against 1, 4 and
//! 16 sphere obstacles (seeded, around the arm, influence distance 0.2 m as in the report).
//!
//! `cargo bench -p linkavoid --bench kinematics -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use linkavoid::{link_obstacle_proximity, KinematicsData, Obstacle, RobotModel, UrdfOptions};
use nalgebra::{Matrix6xX, Point3};

/// SplitMix64: seeded and dependency-free.
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// CPU time this thread has used, in s (Linux; `None` elsewhere). Criterion measures wall
/// time, which on a loaded machine counts other processes' turns; this does not.
fn thread_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the command name (which may hold spaces) start at field 3; utime and
    // stime are fields 14 and 15, in clock ticks (100 per second on Linux).
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Prints the CPU time per call of `f`, over about half a second of CPU time.
fn report_cpu_time(name: &str, mut f: impl FnMut()) {
    let Some(start) = thread_cpu_seconds() else {
        return;
    };
    let mut calls = 0u64;
    let mut used = 0.0;
    while used < 0.5 {
        for _ in 0..10_000 {
            f();
        }
        calls += 10_000;
        used = thread_cpu_seconds().unwrap_or(start) - start;
    }
    println!(
        "{name}: {:.0} ns CPU time per call ({calls} calls)",
        used / calls as f64 * 1e9
    );
}

fn iiwa14() -> RobotModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../urdf/iiwa14.urdf");
    RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("urdf/iiwa14.urdf loads")
}

/// A configuration inside the limits.
fn configuration(model: &RobotModel, rng: &mut Rng) -> Vec<f64> {
    model
        .joints
        .iter()
        .map(|j| 0.8 * rng.uniform(j.limits.lower, j.limits.upper))
        .collect()
}

fn kinematics(c: &mut Criterion) {
    let model = iiwa14();
    let mut rng = Rng(1);
    let q = configuration(&model, &mut rng);
    let mut data = KinematicsData::new(&model);
    let mut jacobians = vec![Matrix6xX::zeros(model.dof()); model.links.len()];
    report_cpu_time("forward_kinematics/iiwa14", || {
        model.forward_kinematics(black_box(&q), &mut data).unwrap()
    });
    report_cpu_time("forward_kinematics_and_all_link_jacobians/iiwa14", || {
        model.forward_kinematics(black_box(&q), &mut data).unwrap();
        for (link, jacobian) in jacobians.iter_mut().enumerate() {
            let origin = Point3::from(data.link_poses[link].translation.vector);
            model.jacobian(&data, link, &origin, jacobian).unwrap();
        }
        black_box(&jacobians);
    });
    c.bench_function("forward_kinematics/iiwa14", |b| {
        b.iter(|| model.forward_kinematics(black_box(&q), &mut data).unwrap())
    });
    c.bench_function("forward_kinematics_and_all_link_jacobians/iiwa14", |b| {
        b.iter(|| {
            model.forward_kinematics(black_box(&q), &mut data).unwrap();
            for (link, jacobian) in jacobians.iter_mut().enumerate() {
                let origin = Point3::from(data.link_poses[link].translation.vector);
                model.jacobian(&data, link, &origin, jacobian).unwrap();
            }
            black_box(&jacobians);
        })
    });
}

fn proximity(c: &mut Criterion) {
    let model = iiwa14();
    let mut rng = Rng(2);
    let q = configuration(&model, &mut rng);
    let mut data = KinematicsData::new(&model);
    model.forward_kinematics(&q, &mut data).unwrap();
    let mut group = c.benchmark_group("proximity_spheres/iiwa14");
    let mut out = Vec::new();
    for count in [1usize, 4, 16] {
        // Spheres in the arm's reach, so that some are within the influence distance of
        // some links and the rest are culled, as in a cluttered cell.
        let obstacles: Vec<Obstacle> = (0..count)
            .map(|_| {
                Obstacle::sphere(
                    Point3::new(
                        rng.uniform(-0.7, 0.7),
                        rng.uniform(-0.7, 0.7),
                        rng.uniform(0.0, 1.2),
                    ),
                    rng.uniform(0.03, 0.1),
                )
            })
            .collect();
        link_obstacle_proximity(&model, &data, &obstacles, 0.2, &mut out);
        println!(
            "{count} spheres: {} (link, obstacle) pairs within 0.2 m",
            out.len()
        );
        report_cpu_time(&format!("proximity_spheres/iiwa14/{count}"), || {
            link_obstacle_proximity(&model, &data, black_box(&obstacles), 0.2, &mut out)
        });
        group.bench_with_input(
            BenchmarkId::from_parameter(count),
            &obstacles,
            |b, obstacles| {
                b.iter(|| {
                    link_obstacle_proximity(&model, &data, black_box(obstacles), 0.2, &mut out)
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, kinematics, proximity);
criterion_main!(benches);
