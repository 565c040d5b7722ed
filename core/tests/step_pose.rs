//! The pose task (`docs/step.md`, sections 3.2-3.4): a twist is tracked on the selected rows
//! (checked against finite differences of the forward kinematics, not against the core's own
//! Jacobian), a goal pose is reached in a closed loop (position and orientation), the row mask
//! leaves the other rows free, and the linear tasks are the pose tasks' position rows bit for
//! bit.

mod common;
mod step_support;

use linkavoid::{
    step, Obstacle, Params, RobotModel, StepData, StepInput, StepStatus, Task, TaskRows, Twist,
};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use common::Rng;

/// `worldMee` at `q`.
fn pose(model: &RobotModel, q: &[f64]) -> Isometry3<f64> {
    let mut data = linkavoid::KinematicsData::new(model);
    model.forward_kinematics(q, &mut data).unwrap();
    data.end_effector_pose
}

/// The end effector's twist under `qdot` by central differences of the forward kinematics:
/// `(p(q + h qdot) - p(q - h qdot)) / 2h` and the rotation vector of
/// `R(q + h qdot) R(q - h qdot)^T` over `2h`.
fn finite_difference_twist(model: &RobotModel, q: &[f64], qdot: &[f64]) -> Twist {
    let h = 1e-6;
    let shifted = |sign: f64| -> Vec<f64> {
        q.iter()
            .zip(qdot)
            .map(|(qi, vi)| qi + sign * h * vi)
            .collect()
    };
    let (plus, minus) = (pose(model, &shifted(1.0)), pose(model, &shifted(-1.0)));
    Twist {
        linear: (plus.translation.vector - minus.translation.vector) / (2.0 * h),
        angular: (plus.rotation * minus.rotation.inverse()).scaled_axis() / (2.0 * h),
    }
}

fn twist_vector(t: &Twist) -> [f64; 6] {
    [
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    ]
}

fn random_twist(rng: &mut Rng) -> Twist {
    let mut v = || rng.uniform(-0.05, 0.05);
    Twist {
        linear: Vector3::new(v(), v(), v()),
        angular: Vector3::new(v(), v(), v()),
    }
}

/// A configuration near `HOME` (away from singularities and limits).
fn near_home(rng: &mut Rng) -> Vec<f64> {
    step_support::HOME
        .iter()
        .map(|&h| h + rng.uniform(-0.3, 0.3))
        .collect()
}

#[test]
fn twist_is_tracked_on_every_selected_row() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let mut rng = Rng::new(11);
    let masks = [
        TaskRows::FULL,
        TaskRows::POSITION,
        TaskRows::ORIENTATION,
        TaskRows {
            mask: [true, false, true, false, true, false],
        },
        TaskRows {
            mask: [false, false, false, false, false, true],
        },
    ];
    let (mut checked, mut worst) = (0, 0.0_f64);
    for case in 0..200 {
        let q = near_home(&mut rng);
        let twist = random_twist(&mut rng);
        let rows = masks[case % masks.len()];
        let input = StepInput {
            q: &q,
            obstacles: &[],
            task: Task::Twist { twist, rows },
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        let out = step(&model, &mut data, &input).unwrap();
        assert_eq!(out.status, StepStatus::Tracking);
        if out.task_damping > 0.0 || out.safety_active {
            continue;
        }
        checked += 1;
        let measured = twist_vector(&finite_difference_twist(&model, &q, &out.qdot));
        let reported = twist_vector(&out.end_effector_twist);
        let wanted = twist_vector(&twist);
        for i in rows.indices() {
            worst = worst.max((measured[i] - wanted[i]).abs());
            assert!(
                (measured[i] - wanted[i]).abs() < 1e-8,
                "case {case} row {i}: J qdot {} wanted {}",
                measured[i],
                wanted[i]
            );
        }
        // The reported J qdot is the finite-difference twist on every row, tracked or not.
        for i in 0..6 {
            assert!(
                (reported[i] - measured[i]).abs() < 1e-8,
                "case {case} row {i}: reported {} measured {}",
                reported[i],
                measured[i]
            );
        }
        assert!(out.task_residual < 1e-12, "residual {}", out.task_residual);
    }
    assert!(checked >= 180, "only {checked} of 200 cases were undamped");
    println!("{checked} twists tracked, worst |J qdot - twist| on a tracked row {worst:.2e}");
}

#[test]
fn full_jacobian_matches_finite_differences() {
    let model = step_support::iiwa();
    let mut data = linkavoid::KinematicsData::new(&model);
    let mut jacobian = nalgebra::Matrix6xX::zeros(model.dof());
    let mut rng = Rng::new(5);
    let mut worst = 0.0_f64;
    for _ in 0..100 {
        let q = rng.configuration(&model);
        model.forward_kinematics(&q, &mut data).unwrap();
        let point = data.end_effector_position();
        model
            .jacobian(&data, model.end_effector.link, &point, &mut jacobian)
            .unwrap();
        for j in 0..model.dof() {
            let mut unit = vec![0.0; model.dof()];
            unit[j] = 1.0;
            let column = twist_vector(&finite_difference_twist(&model, &q, &unit));
            for (r, c) in column.iter().enumerate() {
                worst = worst.max((jacobian[(r, j)] - c).abs());
            }
        }
    }
    assert!(
        worst < 1e-8,
        "6 x n Jacobian vs finite differences: {worst}"
    );
}

/// The other rows are left to the avoidance: with an obstacle in range, a full twist keeps the
/// tracked rows exact (eq. 26's priority) and a position-only one lets the orientation move.
#[test]
fn avoidance_acts_in_the_null_space_of_the_selected_rows() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let q = step_support::HOME.to_vec();
    let elbow = {
        let mut k = linkavoid::KinematicsData::new(&model);
        model.forward_kinematics(&q, &mut k).unwrap();
        Point3::from(k.link_poses[4].translation.vector)
    };
    // A sphere beside the elbow (within p0, outside the hand-over band).
    let obstacles = [Obstacle::sphere(elbow + Vector3::new(0.0, 0.25, 0.0), 0.03)];
    let twist = Twist {
        linear: Vector3::new(0.02, 0.0, 0.0),
        angular: Vector3::new(0.0, 0.0, 0.05),
    };
    let run = |rows: TaskRows, data: &mut StepData| {
        let input = StepInput {
            q: &q,
            obstacles: &obstacles,
            task: Task::Twist { twist, rows },
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        step(&model, data, &input).unwrap()
    };
    let full = run(TaskRows::FULL, &mut data);
    let gap = full.min_distance.unwrap().distance;
    assert!((0.05..0.15).contains(&gap), "gap {gap}");
    assert_eq!(full.status, StepStatus::Avoiding);
    assert_eq!(full.task_damping, 0.0);
    assert!(!full.safety_active);
    assert!(full.task_residual < 1e-12, "{}", full.task_residual);
    let position = run(TaskRows::POSITION, &mut data);
    assert_eq!(position.status, StepStatus::Avoiding);
    assert!(position.task_residual < 1e-12);
    // Position only: the avoidance uses the orientation's freedom, so the angular velocity
    // departs from the one the full task holds.
    let departure = (position.end_effector_twist.angular - twist.angular).norm();
    assert!(departure > 1e-3, "angular departure {departure}");
    println!("position-only task: the angular velocity departs by {departure:.3e} rad/s");
}

/// A goal pose (position and orientation) is reached in a closed loop from seeded starts.
#[test]
fn goal_pose_is_reached_in_a_closed_loop() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let mut rng = Rng::new(3);
    let dt = 0.01;
    let mut worst = (0.0_f64, 0.0_f64);
    for case in 0..10 {
        let goal = pose(&model, &near_home(&mut rng));
        let mut q = near_home(&mut rng);
        let task = Task::Pose {
            position: Point3::from(goal.translation.vector),
            orientation: goal.rotation,
            rows: TaskRows::FULL,
        };
        let start_error = (pose(&model, &q).rotation * goal.rotation.inverse()).angle();
        for _ in 0..800 {
            let input = StepInput {
                q: &q,
                obstacles: &[],
                task,
                params: &params,
                base_pose: None,
                joint_velocity_limits: &[],
            };
            let out = step(&model, &mut data, &input).unwrap();
            assert!(out.end_effector_angular_velocity.norm() <= 1.0 + 1e-12);
            q.iter_mut()
                .zip(&out.qdot)
                .for_each(|(qi, v)| *qi += v * dt);
        }
        let reached = pose(&model, &q);
        let position_error = (reached.translation.vector - goal.translation.vector).norm();
        let angle_error = (reached.rotation * goal.rotation.inverse()).angle();
        assert!(
            position_error < 1e-4 && angle_error < 1e-4,
            "case {case}: from {start_error:.3} rad, left {position_error:.2e} m, \
             {angle_error:.2e} rad"
        );
        worst = (worst.0.max(position_error), worst.1.max(angle_error));
    }
    println!(
        "10 goal poses after 8 s: worst {:.2e} m, {:.2e} rad",
        worst.0, worst.1
    );
}

/// With the position rows only the orientation is free: a goal pose then moves like the goal
/// position, bit for bit, and the velocity task like a twist on the position rows.
#[test]
fn linear_tasks_are_the_position_rows_bit_for_bit() {
    let model = step_support::iiwa();
    let (mut a, mut b) = (StepData::new(&model), StepData::new(&model));
    let params = Params::default();
    let mut rng = Rng::new(8);
    for _ in 0..50 {
        let q = near_home(&mut rng);
        let here = pose(&model, &q);
        let obstacles = [Obstacle::sphere(
            Point3::from(here.translation.vector) + Vector3::new(0.0, 0.1, 0.05),
            0.04,
        )];
        let goal = Point3::from(here.translation.vector) + Vector3::new(0.1, -0.05, 0.02);
        let twist = random_twist(&mut rng);
        let pairs = [
            (
                Task::Goal(goal),
                Task::Pose {
                    position: goal,
                    orientation: UnitQuaternion::from_euler_angles(0.4, 0.1, -0.3),
                    rows: TaskRows::POSITION,
                },
            ),
            (
                Task::Velocity(twist.linear),
                Task::Twist {
                    twist,
                    rows: TaskRows::POSITION,
                },
            ),
        ];
        for (linear, six) in pairs {
            let run = |task: Task, data: &mut StepData| {
                let input = StepInput {
                    q: &q,
                    obstacles: &obstacles,
                    task,
                    params: &params,
                    base_pose: None,
                    joint_velocity_limits: &[],
                };
                step(&model, data, &input).unwrap()
            };
            let (x, y) = (run(linear, &mut a), run(six, &mut b));
            assert_eq!(x.qdot, y.qdot);
            assert_eq!(x.end_effector_velocity, y.end_effector_velocity);
            assert_eq!(x.task_residual, y.task_residual);
            assert_eq!(x.status, y.status);
        }
    }
}

#[test]
fn bad_pose_tasks_name_their_field() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let q = step_support::HOME.to_vec();
    let mut field = |task: Task| {
        let input = StepInput {
            q: &q,
            obstacles: &[],
            task,
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        step(&model, &mut data, &input)
            .unwrap_err()
            .field()
            .map(|f| f.to_string())
    };
    let not_unit = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.1, 0.0, 0.0));
    let pose = |orientation, rows| Task::Pose {
        position: Point3::origin(),
        orientation,
        rows,
    };
    assert_eq!(
        field(pose(not_unit, TaskRows::FULL)).as_deref(),
        Some("task.pose.orientation")
    );
    let nan = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert_eq!(
        field(pose(nan, TaskRows::FULL)).as_deref(),
        Some("task.pose.orientation")
    );
    let none = TaskRows { mask: [false; 6] };
    assert_eq!(
        field(pose(UnitQuaternion::identity(), none)).as_deref(),
        Some("task.rows")
    );
    let twist = Twist {
        linear: Vector3::zeros(),
        angular: Vector3::new(0.0, f64::INFINITY, 0.0),
    };
    assert_eq!(
        field(Task::Twist {
            twist,
            rows: TaskRows::FULL
        })
        .as_deref(),
        Some("task.twist.angular")
    );
}
