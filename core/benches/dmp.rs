//! DMP (eq. 1): fitting a demonstration, a 1000-step rollout with each coupling, one step.
//!
//! `cargo bench -p linkavoid --bench dmp -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use linkavoid::dmp::{Coupling, Demonstration, Dmp, DmpParams, DmpState, SphereObstacle};
use nalgebra::{Point3, Vector3};

const DURATION: f64 = 2.0;

/// A 2 s minimum-jerk path with a sideways bump, sampled at `rate` Hz (as in the tests).
fn demonstration(rate: f64) -> Demonstration {
    let start = Point3::new(0.4, -0.25, 0.3);
    let goal = Point3::new(0.4, 0.25, 0.5);
    let n = (DURATION * rate).round() as usize;
    let times: Vec<f64> = (0..=n).map(|i| i as f64 / rate).collect();
    let positions = times
        .iter()
        .map(|&t| {
            let u = t / DURATION;
            let s = 10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5);
            start
                + (goal - start) * s
                + Vector3::new(0.1, 0.0, 0.0) * (std::f64::consts::PI * s).sin()
        })
        .collect();
    Demonstration::new(times, positions)
}

fn bench_fit(c: &mut Criterion) {
    let params = DmpParams::default();
    for rate in [100.0, 1000.0] {
        let demo = demonstration(rate);
        let name = format!(
            "dmp/fit/{}_samples_{}_basis",
            demo.times.len(),
            params.n_basis
        );
        c.bench_function(&name, |b| {
            b.iter(|| Dmp::fit(black_box(&demo), black_box(&params)).unwrap())
        });
    }
}

fn bench_rollout(c: &mut Criterion) {
    let dmp = Dmp::fit(&demonstration(100.0), &DmpParams::default()).unwrap();
    let movement = *dmp.demonstration();
    let sphere = [SphereObstacle::new(Point3::new(0.5, 0.0, 0.4), 0.05)];
    for coupling in [
        Coupling::None,
        Coupling::dynamic_potential(),
        Coupling::steering_angle(),
    ] {
        let obstacles: &[SphereObstacle] = if coupling == Coupling::None {
            &[]
        } else {
            &sphere
        };
        c.bench_function(
            &format!("dmp/rollout_1000_steps/{}", coupling.kind()),
            |b| {
                b.iter(|| {
                    dmp.rollout(
                        black_box(&movement),
                        &coupling,
                        black_box(obstacles),
                        0.001,
                        1000,
                    )
                    .unwrap()
                })
            },
        );
    }
    let state = DmpState::start(&movement);
    let coupling = Coupling::dynamic_potential();
    c.bench_function("dmp/step/dynamic_potential", |b| {
        b.iter(|| {
            dmp.step(
                black_box(&movement),
                black_box(&state),
                &coupling,
                &sphere,
                0.001,
            )
            .unwrap()
        })
    });
}

criterion_group!(benches, bench_fit, bench_rollout);
criterion_main!(benches);
