//! Runs the step of the criterion bench's scenes (`benches/step.rs`: iiwa14 at its home
//! posture, 1 / 4 / 16 seeded spheres, goal task) a given number of times, for counting
//! instructions per step under callgrind, which a busy or shared machine does not distort
//! (wall-clock figures there move by ±30% from run to run). `scripts/count-instructions`
//! runs it; by hand:
//! `cargo run --release -p linkavoid --example step_instructions -- OBSTACLES STEPS [off]`
//! (`off`: the safety layer off, the report's eq. 26 alone).

#[path = "../tests/common/step_bench_scenes.rs"]
mod step_bench_scenes;

use linkavoid::{step, Params, RobotModel, StepData, StepInput, Task, UrdfOptions};
use nalgebra::Point3;
use std::hint::black_box;
use step_bench_scenes::{obstacles, HOME};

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
