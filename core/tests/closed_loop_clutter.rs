//! No link enters an obstacle in closed loop: the clutter benchmark's 300 problems (shelves, a
//! tunnel, boxes on a table; goals a few cm from a box) replayed for the iiwa14 and for two
//! arms we did not build for, PyBullet's panda with its hand and fingers and its xarm6, both
//! loaded as shipped.
//!
//! The problems come from `tools/export_clutter_scenes.py` (`tests/reference/clutter_scenes.json`),
//! the same draws as `linkavoid experiment clutter`. Each run integrates the step's command at
//! the benchmark's 10 ms with its velocity task (`K (g - x_e)`, at most `v_e`, the defaults),
//! with the model's own distance (every shape of every link that can move) as the truth; the
//! Python benchmark keeps PyBullet's meshes as its truth. A link may only end inside a box after
//! a step that said so (`Infeasible`: the limits forbade the escape).

mod common;

use linkavoid::{
    link_obstacle_proximity, step, Obstacle, ObstacleShape, Params, RobotModel, StepData,
    StepInput, StepStatus, Task, UrdfOptions,
};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;

const DT: f64 = 0.01;
const DURATION: f64 = 6.0;
const TOLERANCE: f64 = 0.01;

fn floats(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect()
}

fn model(robot: &Value) -> RobotModel {
    let Some(urdf) = robot["urdf"].as_str() else {
        return common::iiwa14();
    };
    RobotModel::from_urdf_file(
        common::pybullet_data().join(urdf),
        &UrdfOptions {
            tip_link: robot["tip"].as_str().map(String::from),
            ..UrdfOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{urdf}: {e}"))
}

fn boxes(problem: &Value) -> Vec<Obstacle> {
    problem["boxes"]
        .as_array()
        .expect("boxes")
        .iter()
        .map(|b| {
            let (c, h, o) = (
                floats(&b["center"]),
                floats(&b["half_extents"]),
                floats(&b["orientation"]),
            );
            Obstacle {
                shape: ObstacleShape::Box {
                    half_extents: Vector3::new(h[0], h[1], h[2]),
                },
                pose: Isometry3::from_parts(
                    Translation3::new(c[0], c[1], c[2]),
                    UnitQuaternion::from_quaternion(Quaternion::new(o[3], o[0], o[1], o[2])),
                ),
                velocity: Vector3::zeros(),
            }
        })
        .collect()
}

/// The smallest distance between a link that can move and a box (the influence distance when
/// none is nearer).
fn clearance(model: &RobotModel, data: &mut StepData, q: &[f64], obstacles: &[Obstacle]) -> f64 {
    model.forward_kinematics(q, &mut data.kinematics).unwrap();
    let mut found = Vec::new();
    link_obstacle_proximity(model, &data.kinematics, obstacles, 0.2, &mut found);
    found
        .iter()
        .filter(|p| p.link >= 1)
        .map(|p| p.distance)
        .fold(0.2, f64::min)
}

#[test]
fn no_link_enters_a_box_on_the_clutter_benchmark_problems() {
    let scenes = common::reference("clutter_scenes.json");
    let params = Params::default();
    for (name, robot) in scenes["robots"].as_object().expect("robots") {
        let model = model(robot);
        let mut data = StepData::new(&model);
        let (mut runs, mut infeasible_runs, mut reached) = (0, 0, 0);
        let mut worst = f64::INFINITY;
        for problem in robot["problems"].as_array().expect("problems") {
            let (mut q, goal, obstacles) = (
                floats(&problem["start_q"]),
                floats(&problem["goal"]),
                boxes(problem),
            );
            let goal = Point3::new(goal[0], goal[1], goal[2]);
            let seed = &problem["seed"];
            runs += 1;
            let mut infeasible = false;
            for k in 0..=(DURATION / DT).round() as usize {
                let distance = clearance(&model, &mut data, &q, &obstacles);
                worst = worst.min(distance);
                assert!(
                    distance > 0.0 || infeasible,
                    "{name} seed {seed} step {k}: a link {:.2} mm inside a box with no Infeasible \
                     step before",
                    -distance * 1e3
                );
                let error = goal - data.kinematics.end_effector_position();
                if error.norm() < TOLERANCE {
                    reached += 1;
                    break;
                }
                let force = error * params.attractive_gain;
                let velocity = force * 1f64.min(params.max_end_effector_speed / force.norm());
                let out = step(
                    &model,
                    &mut data,
                    &StepInput {
                        q: &q,
                        obstacles: &obstacles,
                        task: Task::Velocity(velocity),
                        params: &params,
                        base_pose: None,
                        joint_velocity_limits: &[],
                    },
                )
                .unwrap();
                infeasible |= out.status == StepStatus::Infeasible;
                for (qj, v) in q.iter_mut().zip(&out.qdot) {
                    *qj += v * DT;
                }
            }
            infeasible_runs += usize::from(infeasible);
        }
        println!(
            "{name}: {runs} problems, reached {reached}, with an Infeasible step {infeasible_runs}, \
             smallest distance {:.2} mm",
            worst * 1e3
        );
        assert!(runs >= 100, "{name}: {runs} problems");
    }
}
