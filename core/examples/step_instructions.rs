//! Runs the step of the criterion bench's scenes (`benches/step.rs`: iiwa14 at its home
//! posture among 1 / 4 / 16 seeded spheres with a goal task; `crowded_16`, where the layer's
//! QP runs; `ring_N`, the service benchmark's request of N mixed obstacles), or the
//! kinematics bench's calls
//! (`benches/kinematics.rs`: forward kinematics, alone or with the Jacobian of every link at
//! its origin), a given number of times, for counting instructions per call under callgrind,
//! which a busy or shared machine does not distort (wall-clock figures there move by ±30% from
//! run to run). `scripts/count-instructions` runs it; by hand:
//! `cargo run --release -p linkavoid --example step_instructions -- SCENE STEPS [off]`
//! (SCENE: a count of spheres, `crowded_16` or `ring_N`; `off`: the safety layer off, the
//! report's eq. 26 alone), or
//! `... -- kinematics CALLS [jacobians]`.

#[path = "../tests/common/step_bench_scenes.rs"]
mod step_bench_scenes;

use linkavoid::{step, KinematicsData, Params, RobotModel, StepData, StepInput, Task, UrdfOptions};
use nalgebra::{Matrix6xX, Point3};
use std::hint::black_box;
use step_bench_scenes::{
    crowded_scene, obstacles, ring_obstacles, CROWDED_TASK, HOME, RING_Q, RING_TASK,
};

/// The configuration of the kinematics counts, fixed so that counts compare across commits (the
/// bench draws its own): inside the iiwa14's limits, every joint away from zero, where the
/// forward kinematics' sines and cosines would take a shortcut.
const KINEMATICS_Q: [f64; 7] = [0.3, -0.4, 0.5, -1.1, 0.2, 0.8, -0.3];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    let calls = arg(1).and_then(|a| a.parse::<usize>().ok());
    match (arg(0), calls) {
        (Some("kinematics"), Some(calls)) => kinematics(calls, arg(2) == Some("jacobians")),
        (Some(scene), Some(steps)) => steps_of_scene(scene, steps, arg(2) != Some("off")),
        _ => usage(),
    }
}

fn usage() -> ! {
    eprintln!(
        "usage: step_instructions SCENE STEPS [off] | kinematics CALLS [jacobians] \
         (SCENE: a count of spheres, crowded_16 or ring_N)"
    );
    std::process::exit(2);
}

/// `steps` steps of the bench's scene `scene`.
fn steps_of_scene(scene: &str, steps: usize, safety_layer: bool) {
    let params = Params {
        safety_layer,
        ..Params::default()
    };
    let model = iiwa14();
    let mut data = StepData::new(&model);
    let (q, scene, task) = if scene == "crowded_16" {
        let (q, crowd) = crowded_scene(&model);
        (q, crowd, CROWDED_TASK)
    } else if let Some(count) = scene.strip_prefix("ring_").and_then(|n| n.parse().ok()) {
        (RING_Q.to_vec(), ring_obstacles(count), RING_TASK)
    } else if let Ok(count) = scene.parse() {
        let goal = Task::Goal(Point3::new(0.5, 0.2, 0.5));
        (HOME.to_vec(), obstacles(count), goal)
    } else {
        usage()
    };
    let input = StepInput {
        q: &q,
        obstacles: &scene,
        task,
        params: &params,
        base_pose: None,
        joint_velocity_limits: &[],
    };
    // One step first, outside the count: the scratch grows to its size there, as it does at a
    // stream's first message, so the code footprint counts what every later step runs.
    step(&model, &mut data, &input).expect("valid input");
    counted_steps(&model, &mut data, &input, steps);
}

/// The steps themselves, apart: `scripts/count-instructions` counts inside this function alone
/// (the crowded scene's seeded search for its configuration runs thousands of steps first).
#[inline(never)]
fn counted_steps(model: &RobotModel, data: &mut StepData, input: &StepInput, steps: usize) {
    for _ in 0..steps {
        black_box(step(model, data, black_box(input)).expect("valid input"));
    }
}

/// The kinematics bench's calls: forward kinematics, then (with `jacobians`) the Jacobian of
/// every link at its origin.
fn kinematics(calls: usize, jacobians: bool) {
    let model = iiwa14();
    let mut data = KinematicsData::new(&model);
    let mut link_jacobians = vec![Matrix6xX::zeros(model.dof()); model.links.len()];
    for _ in 0..calls {
        model
            .forward_kinematics(black_box(&KINEMATICS_Q), &mut data)
            .expect("valid q");
        if jacobians {
            for (link, jacobian) in link_jacobians.iter_mut().enumerate() {
                let origin = Point3::from(data.link_poses[link].translation.vector);
                model
                    .jacobian(&data, link, &origin, jacobian)
                    .expect("valid link");
            }
        }
        black_box(&link_jacobians);
    }
}

fn iiwa14() -> RobotModel {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../urdf/iiwa14.urdf");
    RobotModel::from_urdf_file(path, &UrdfOptions::default()).expect("iiwa14.urdf")
}
