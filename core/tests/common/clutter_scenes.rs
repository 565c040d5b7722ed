//! The clutter benchmark's problems (`tests/reference/clutter_scenes.json`, written by
//! `tools/export_clutter_scenes.py`) read back: the robots as the benchmark loads them, and each
//! problem's start, goal (point and a configuration there) and boxes. Shared by the closed-loop test and the clutter bench.
#![allow(dead_code)]

use linkavoid::{Obstacle, ObstacleShape, RobotModel, UrdfOptions};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;

const WORKSPACE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// One problem: start configuration, goal point, boxes (world frame).
pub struct Problem {
    pub seed: u64,
    pub start_q: Vec<f64>,
    pub goal: Point3<f64>,
    /// A configuration with the end effector at the goal, clear of the boxes by PyBullet's
    /// meshes (`GOAL_CLEARANCE` of the benchmark): the goal is reachable.
    pub goal_q: Vec<f64>,
    pub boxes: Vec<Obstacle>,
}

/// Every robot of the file with its model and problems, in the file's order.
pub fn robots() -> Vec<(String, RobotModel, Vec<Problem>)> {
    robots_in(&format!("{WORKSPACE}/tests/reference/clutter_scenes.json"))
}

/// The same from another file the script wrote (`--first`, `--n`, `--out`: other seeds).
pub fn robots_in(path: &str) -> Vec<(String, RobotModel, Vec<Problem>)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let scenes: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"));
    scenes["robots"]
        .as_object()
        .expect("robots")
        .iter()
        .map(|(name, robot)| {
            let problems = robot["problems"]
                .as_array()
                .expect("problems")
                .iter()
                .map(problem)
                .collect();
            (name.clone(), model(robot), problems)
        })
        .collect()
}

fn floats(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect()
}

/// The built-in iiwa14 when the file names no URDF, else PyBullet's file with its tip.
fn model(robot: &Value) -> RobotModel {
    let (path, tip) = match robot["urdf"].as_str() {
        Some(urdf) => (
            format!("{WORKSPACE}/tests/reference/pybullet_data/{urdf}"),
            robot["tip"].as_str().map(String::from),
        ),
        None => (format!("{WORKSPACE}/urdf/iiwa14.urdf"), None),
    };
    RobotModel::from_urdf_file(
        &path,
        &UrdfOptions {
            tip_link: tip,
            ..UrdfOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn problem(problem: &Value) -> Problem {
    let goal = floats(&problem["goal"]);
    let boxes = problem["boxes"]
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
        .collect();
    Problem {
        seed: problem["seed"].as_u64().expect("seed"),
        start_q: floats(&problem["start_q"]),
        goal_q: floats(&problem["goal_q"]),
        goal: Point3::new(goal[0], goal[1], goal[2]),
        boxes,
    }
}
