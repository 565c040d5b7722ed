//! The median and 90th percentile of the step's time, hot (back to back) and cold (each step
//! after a [`Disturbance`]: caches evicted, branch predictors scrambled, as the service's
//! transport leaves them between two messages), in the service benchmark's requests
//! (`ring_16`; `ring_0`, no obstacles) and in the step bench's `obstacles/16`. The scenes and
//! modes take turns in short runs, so that a busy machine's slow spells fall on all of them.
//! `cargo run --release -p linkavoid --example step_cold -- [STEPS]` (per scene and mode,
//! default 2,000: about two seconds).

#[path = "../tests/common/cold_step.rs"]
mod cold_step;
#[path = "../tests/common/step_bench_scenes.rs"]
mod step_bench_scenes;

use cold_step::Disturbance;
use linkavoid::{step, Obstacle, Params, RobotModel, StepData, StepInput, Task, UrdfOptions};
use nalgebra::Point3;
use std::hint::black_box;
use std::time::Instant;
use step_bench_scenes::{obstacles, ring_obstacles, HOME, RING_Q, RING_TASK};

/// Steps of one scene and mode in a turn.
const TURN: usize = 50;

fn main() {
    let steps: usize = match std::env::args().nth(1).map(|a| a.parse()) {
        None => 2000,
        Some(Ok(steps)) if steps > 0 => steps,
        Some(_) => {
            eprintln!("usage: step_cold [STEPS] (a positive count per scene and mode)");
            std::process::exit(2);
        }
    };
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    let model = RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("iiwa14.urdf");
    let mut data = StepData::new(&model);
    let params = Params::default();
    let goal = Task::Goal(Point3::new(0.5, 0.2, 0.5));
    let scenes: [(&str, &[f64], Vec<Obstacle>, Task); 3] = [
        ("ring_16", &RING_Q, ring_obstacles(16), RING_TASK),
        ("ring_0", &RING_Q, Vec::new(), RING_TASK),
        ("obstacles/16", &HOME, obstacles(16), goal),
    ];
    let mut disturbance = Disturbance::new();
    // Microseconds per step: [scene][hot, cold].
    let mut times = vec![[Vec::new(), Vec::new()]; scenes.len()];
    while times[0][0].len() < steps {
        for ((_, q, obstacles, task), times) in scenes.iter().zip(&mut times) {
            let input = StepInput {
                q,
                obstacles,
                task: *task,
                params: &params,
                base_pose: None,
                joint_velocity_limits: &[],
            };
            for (cold, times) in [false, true].into_iter().zip(times.iter_mut()) {
                for _ in 0..TURN.min(steps - times.len()) {
                    if cold {
                        disturbance.run();
                    }
                    let start = Instant::now();
                    let out = step(&model, &mut data, black_box(&input)).expect("valid input");
                    times.push(start.elapsed().as_secs_f64() * 1e6);
                    black_box(out);
                }
            }
        }
    }
    for ((name, ..), times) in scenes.iter().zip(&mut times) {
        let [hot, cold] = times.each_mut().map(|t| {
            t.sort_by(f64::total_cmp);
            (t[t.len() / 2], t[t.len() * 9 / 10])
        });
        println!(
            "{name:>13}: hot p50 {:6.2} us p90 {:6.2} us   cold p50 {:6.2} us p90 {:6.2} us",
            hot.0, hot.1, cold.0, cold.1
        );
    }
}
