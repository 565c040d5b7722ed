//! The report's Figure 3 as a kinematic closed loop: the end effector goes from a start to a
//! target, both with x = 0.4 m, while a sphere stands where the forearm would sweep through it.
//! With the field off (the controller is not told about the obstacle: the plain pseudo-inverse
//! motion of the goal task) a link hits the sphere; with it on (influence distance 0.2 m) no
//! link touches it and the end effector still reaches the target.

mod step_support;

use linkavoid::{
    link_obstacle_proximity, step, AvoidanceMode, Obstacle, Params, StepData, StepInput, Task,
};
use nalgebra::Point3;

const DT: f64 = 0.01;

struct Run {
    initial_distance: f64,
    min_distance: f64,
    min_time: f64,
    min_link: usize,
    final_error: f64,
    max_residual: f64,
    suspended: usize,
}

/// Brings the arm from `HOME` to the end-effector position `start` without obstacles.
fn settle_at(model: &linkavoid::RobotModel, start: Point3<f64>) -> Vec<f64> {
    let mut data = StepData::new(model);
    let params = Params::default();
    let mut q = step_support::HOME.to_vec();
    for _ in 0..800 {
        let input = StepInput {
            q: &q,
            obstacles: &[],
            task: Task::Goal(start),
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        let out = step(model, &mut data, &input).unwrap();
        q.iter_mut()
            .zip(&out.qdot)
            .for_each(|(qi, v)| *qi += v * DT);
    }
    q
}

fn run(
    model: &linkavoid::RobotModel,
    q0: &[f64],
    target: Point3<f64>,
    sphere: &Obstacle,
    field_on: bool,
    mode: AvoidanceMode,
    seconds: f64,
) -> Run {
    let mut data = StepData::new(model);
    let params = Params {
        influence_distance: 0.2,
        mode,
        ..Params::default()
    };
    let mut q = q0.to_vec();
    let obstacles = std::slice::from_ref(sphere);
    let mut min_distance = f64::INFINITY;
    let mut min_link = usize::MAX;
    let mut min_time = 0.0;
    let mut initial_distance = f64::INFINITY;
    let mut max_residual: f64 = 0.0;
    let mut suspended = 0;
    let mut pairs = Vec::new();
    let steps = (seconds / DT).round() as usize;
    for k in 0..steps {
        let input = StepInput {
            q: &q,
            obstacles: if field_on { obstacles } else { &[] },
            task: Task::Goal(target),
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        let out = step(model, &mut data, &input).unwrap();
        max_residual = max_residual.max(out.task_residual);
        suspended += usize::from(out.status == linkavoid::StepStatus::TaskSuspended);
        // The true distance, whatever the controller was told.
        model.forward_kinematics(&q, &mut data.kinematics).unwrap();
        link_obstacle_proximity(model, &data.kinematics, obstacles, 1.0, &mut pairs);
        for p in &pairs {
            if k == 0 {
                initial_distance = initial_distance.min(p.distance);
            }
            if p.distance < min_distance {
                min_time = k as f64 * DT;
                min_distance = p.distance;
                min_link = p.link;
            }
        }
        q.iter_mut()
            .zip(&out.qdot)
            .for_each(|(qi, v)| *qi += v * DT);
    }
    model.forward_kinematics(&q, &mut data.kinematics).unwrap();
    let final_error = (data.kinematics.end_effector_position() - target).norm();
    Run {
        initial_distance,
        min_distance,
        min_time,
        min_link,
        final_error,
        max_residual,
        suspended,
    }
}

#[test]
fn figure_3_field_off_collides_field_on_avoids_and_reaches_the_target() {
    let model = step_support::iiwa();
    let start = Point3::new(0.4, -0.35, 0.45);
    let target = Point3::new(0.4, 0.35, 0.45);
    // Below the forearm (link 5) as it sweeps across, 8 cm above the end effector's path.
    let sphere = Obstacle::sphere(Point3::new(0.33, 0.0, 0.56), 0.05);
    let q0 = settle_at(&model, start);
    let off = run(
        &model,
        &q0,
        target,
        &sphere,
        false,
        AvoidanceMode::AllLinks,
        6.0,
    );
    let on = run(
        &model,
        &q0,
        target,
        &sphere,
        true,
        AvoidanceMode::AllLinks,
        6.0,
    );
    // The report's own variant: only the single closest point is pushed (three rows).
    let report = run(
        &model,
        &q0,
        target,
        &sphere,
        true,
        AvoidanceMode::ClosestPoint,
        6.0,
    );
    println!(
        "start: clearance {:.4} m; field off: min distance {:+.4} m (link {} at t = {:.2} s), final error {:.4} m",
        off.initial_distance, off.min_distance, off.min_link, off.min_time, off.final_error
    );
    println!(
        "field on:  min distance {:+.4} m (link {} at t = {:.2} s), final error {:.4} m, largest task residual {:.2e} m/s, {} steps suspended",
        on.min_distance, on.min_link, on.min_time, on.final_error, on.max_residual, on.suspended
    );
    println!(
        "closest point only: min distance {:+.4} m (link {} at t = {:.2} s), final error {:.4} m",
        report.min_distance, report.min_link, report.min_time, report.final_error
    );
    assert!(
        off.initial_distance > 0.05,
        "the start must be clear of the obstacle"
    );
    assert!(off.min_distance < 0.0, "field off must collide");
    assert!(
        off.min_link < model.dof(),
        "a link, not the end effector's, collides"
    );
    assert!(on.min_distance > 0.0, "field on must keep every link clear");
    assert!(on.final_error < 0.005, "field on must reach the target");
    assert!(
        report.min_distance > 0.0,
        "closest-point mode must keep every link clear"
    );
    assert!(
        report.final_error < 0.005,
        "closest-point mode must reach the target"
    );
}
