//! Runs the step of the criterion bench's scenes (`benches/step.rs`: iiwa14 at its home
//! posture, 1 / 4 / 16 seeded spheres, goal task) a given number of times, for counting
//! instructions per step under callgrind, which a busy or shared machine does not distort
//! (wall-clock figures there move by ±30% from run to run). `scripts/count-instructions`
//! runs it; by hand:
//! `cargo run --release -p linkavoid --example step_instructions -- OBSTACLES STEPS [off]`
//! (`off`: the safety layer off, the report's eq. 26 alone).

use linkavoid::{step, Obstacle, Params, RobotModel, StepData, StepInput, Task, UrdfOptions};
use nalgebra::Point3;
use std::hint::black_box;

/// The bench's home posture.
const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];

/// The bench's obstacles: the same seeded generator as `benches/step.rs`.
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

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(count), Some(steps)) = (
        args.first().and_then(|a| a.parse::<usize>().ok()),
        args.get(1).and_then(|a| a.parse::<usize>().ok()),
    ) else {
        eprintln!("usage: step_instructions OBSTACLES STEPS [off]");
        std::process::exit(2);
    };
    let params = Params {
        safety_layer: args.get(2).map(String::as_str) != Some("off"),
        ..Params::default()
    };
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    let model = RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("iiwa14.urdf");
    let mut data = StepData::new(&model);
    let scene = obstacles(count);
    let input = StepInput {
        q: &HOME,
        obstacles: &scene,
        task: Task::Goal(Point3::new(0.5, 0.2, 0.5)),
        params: &params,
        base_pose: None,
        joint_velocity_limits: &[],
    };
    for _ in 0..steps {
        black_box(step(&model, &mut data, black_box(&input)).expect("valid input"));
    }
}
