//! The request's frame and limits (`docs/step.md`, sections 1, 2 and 7.1): a base pose puts
//! the robot's root in the world (the answers with the obstacles and task in the world frame
//! equal those with the same obstacles and task transformed into the root frame by hand), and
//! per-request joint velocity limits bound the command.

mod common;
mod step_support;

use linkavoid::{
    step, Obstacle, ObstacleShape, Params, StepData, StepInput, StepOutput, StepStatus, Task,
    TaskRows, Twist,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use common::Rng;

fn random_unit(rng: &mut Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        );
        if v.norm() > 0.1 && v.norm() <= 1.0 {
            return v.normalize();
        }
    }
}

/// A sphere, a box and a capsule around the arm, in the root frame. (Not a cylinder: parry's
/// cylinder queries iterate to a tolerance, and the same scene in two frames then differs by
/// up to 1e-5 in `qdot` whatever the step does with the frames.)
fn obstacles(rng: &mut Rng) -> Vec<Obstacle> {
    (0..3)
        .map(|i| {
            let shape = match i {
                0 => ObstacleShape::Sphere { radius: 0.05 },
                1 => ObstacleShape::Box {
                    half_extents: Vector3::new(0.04, 0.06, 0.03),
                },
                _ => ObstacleShape::Capsule {
                    half_length: 0.05,
                    radius: 0.03,
                },
            };
            let center = Point3::new(
                rng.uniform(0.2, 0.6),
                rng.uniform(-0.4, 0.4),
                rng.uniform(0.2, 1.0),
            );
            Obstacle {
                shape,
                pose: Isometry3::from_parts(
                    Translation3::from(center.coords),
                    UnitQuaternion::from_scaled_axis(random_unit(rng) * rng.uniform(0.0, 3.0)),
                ),
                velocity: random_unit(rng) * rng.uniform(0.0, 0.1),
            }
        })
        .collect()
}

/// `task` (root frame) in the world frame where the root is at `base`.
fn task_in_world(task: Task, base: &Isometry3<f64>) -> Task {
    let r = base.rotation;
    match task {
        Task::Velocity(v) => Task::Velocity(r * v),
        Task::Goal(g) => Task::Goal(base * g),
        Task::Twist { twist, rows } => Task::Twist {
            twist: Twist {
                linear: r * twist.linear,
                angular: r * twist.angular,
            },
            rows,
        },
        Task::Pose {
            position,
            orientation,
            rows,
        } => Task::Pose {
            position: base * position,
            orientation: r * orientation,
            rows,
        },
    }
}

#[test]
fn a_base_pose_equals_transforming_by_hand() {
    let model = step_support::iiwa();
    let (mut a, mut b) = (StepData::new(&model), StepData::new(&model));
    let params = Params::default();
    let mut rng = Rng::new(21);
    let (mut worst_qdot, mut worst_pose, mut cases) = (0.0_f64, 0.0_f64, 0);
    let (mut worst_infeasible, mut infeasible) = (0.0_f64, 0);
    for case in 0..400 {
        let q: Vec<f64> = step_support::HOME
            .iter()
            .map(|&h| h + rng.uniform(-0.5, 0.5))
            .collect();
        // Rotated by up to 176 degrees and offset, as the PR2's base is.
        let base = Isometry3::from_parts(
            Translation3::new(
                rng.uniform(-2.0, 2.0),
                rng.uniform(-2.0, 2.0),
                rng.uniform(-0.5, 0.5),
            ),
            UnitQuaternion::from_scaled_axis(random_unit(&mut rng) * rng.uniform(0.0, 3.07)),
        );
        let local = obstacles(&mut rng);
        let world: Vec<Obstacle> = local
            .iter()
            .map(|o| Obstacle {
                shape: o.shape.clone(),
                pose: base * o.pose,
                velocity: base.rotation * o.velocity,
            })
            .collect();
        let goal = Point3::new(
            rng.uniform(0.3, 0.6),
            rng.uniform(-0.3, 0.3),
            rng.uniform(0.3, 0.9),
        );
        let orientation = UnitQuaternion::from_scaled_axis(random_unit(&mut rng) * 2.0);
        let twist = Twist {
            linear: random_unit(&mut rng) * 0.1,
            angular: random_unit(&mut rng) * 0.2,
        };
        let task = match case % 4 {
            0 => Task::Velocity(twist.linear),
            1 => Task::Goal(goal),
            2 => Task::Twist {
                twist,
                rows: TaskRows::FULL,
            },
            _ => Task::Pose {
                position: goal,
                orientation,
                rows: TaskRows::FULL,
            },
        };
        let by_hand = step(
            &model,
            &mut a,
            &StepInput {
                q: &q,
                obstacles: &local,
                task,
                params: &params,
                base_pose: None,
                joint_velocity_limits: &[],
            },
        )
        .unwrap();
        let placed = step(
            &model,
            &mut b,
            &StepInput {
                q: &q,
                obstacles: &world,
                task: task_in_world(task, &base),
                params: &params,
                base_pose: Some(base),
                joint_velocity_limits: &[],
            },
        )
        .unwrap();
        assert_eq!(by_hand.status, placed.status, "case {case}");
        assert_eq!(by_hand.active_points.len(), placed.active_points.len());
        let difference = by_hand
            .qdot
            .iter()
            .zip(&placed.qdot)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        if by_hand.status == StepStatus::Infeasible {
            // The soft QP (weight 1e8) amplifies rounding: looser, and counted apart.
            worst_infeasible = worst_infeasible.max(difference);
            infeasible += 1;
        } else {
            worst_qdot = worst_qdot.max(difference);
        }
        let expected = base * by_hand.end_effector_pose;
        worst_pose = worst_pose
            .max((expected.translation.vector - placed.end_effector_pose.translation.vector).norm())
            .max(
                expected
                    .rotation
                    .angle_to(&placed.end_effector_pose.rotation),
            );
        if by_hand.status != StepStatus::Infeasible {
            let twist = base.rotation * by_hand.end_effector_twist.angular;
            worst_pose = worst_pose.max((twist - placed.end_effector_twist.angular).norm());
        }
        if let (Some(p), Some(w)) = (by_hand.min_distance, placed.min_distance) {
            worst_pose = worst_pose.max((base * p.point_on_link - w.point_on_link).norm());
        }
        cases += 1;
    }
    println!(
        "{cases} cases: |qdot difference| <= {worst_qdot:.1e} ({infeasible} infeasible ones: \
         {worst_infeasible:.1e}), poses, points and J qdot <= {worst_pose:.1e}"
    );
    // Rounding of the obstacles' poses (about 1e-16 m) reaches qdot through the steepest
    // slopes of the step: the hand-over's escape speed `omega^2 s` changes by up to ~110 m/s
    // per m of distance at the default p_c, and the pseudo-inverses amplify it again.
    assert!(worst_qdot <= 1e-11, "qdot differs by {worst_qdot}");
    assert!(
        worst_infeasible <= 1e-6,
        "infeasible qdot differs by {worst_infeasible}"
    );
    assert!(infeasible < cases / 4, "{infeasible} infeasible of {cases}");
    assert!(worst_pose <= 1e-11, "poses differ by {worst_pose}");
}

#[test]
fn request_velocity_limits_bound_the_command() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let q = step_support::HOME.to_vec();
    // Fast enough that the description's limits already act.
    let task = Task::Twist {
        twist: Twist {
            linear: Vector3::new(0.8, -0.5, 0.4),
            angular: Vector3::new(0.0, 1.5, 0.5),
        },
        rows: TaskRows::FULL,
    };
    let mut run = |limits: &[f64]| {
        step(
            &model,
            &mut data,
            &StepInput {
                q: &q,
                obstacles: &[],
                task,
                params: &params,
                base_pose: None,
                joint_velocity_limits: limits,
            },
        )
    };
    let free = run(&[]).unwrap();
    // One value for every joint.
    let uniform = run(&[0.2]).unwrap();
    assert!(uniform.qdot.iter().all(|v| v.abs() <= 0.2 + 1e-15));
    assert!(
        uniform.qdot.iter().any(|v| v.abs() > 0.2 - 1e-9),
        "not at the limit"
    );
    // Per joint.
    let each = [0.5, 0.1, 0.5, 0.3, 0.5, 0.5, 0.05];
    let per_joint = run(&each).unwrap();
    for (v, limit) in per_joint.qdot.iter().zip(each) {
        assert!(v.abs() <= limit + 1e-15, "{v} beyond {limit}");
    }
    // Looser than the description: the description's limits, bit for bit.
    assert_eq!(run(&[100.0]).unwrap().qdot, free.qdot);
    // Refused, naming the field.
    let field = |r: linkavoid::Result<StepOutput>| r.unwrap_err().field().map(|f| f.to_string());
    assert_eq!(
        field(run(&[0.1, 0.2])).as_deref(),
        Some("joint_velocity_limits")
    );
    assert_eq!(
        field(run(&[0.5, 0.1, 0.5, -0.3, 0.5, 0.5, 0.05])).as_deref(),
        Some("joint_velocity_limits[3]")
    );
    assert_eq!(
        field(run(&[f64::NAN])).as_deref(),
        Some("joint_velocity_limits[0]")
    );
}

#[test]
fn a_bad_base_pose_names_its_field() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let q = step_support::HOME.to_vec();
    let mut field = |base: Isometry3<f64>| {
        step(
            &model,
            &mut data,
            &StepInput {
                q: &q,
                obstacles: &[],
                task: Task::Velocity(Vector3::zeros()),
                params: &params,
                base_pose: Some(base),
                joint_velocity_limits: &[],
            },
        )
        .unwrap_err()
        .field()
        .map(|f| f.to_string())
    };
    assert_eq!(
        field(Isometry3::translation(f64::INFINITY, 0.0, 0.0)).as_deref(),
        Some("base_pose.position")
    );
    let skewed = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(2.0, 0.0, 0.0, 0.0)),
    );
    assert_eq!(field(skewed).as_deref(), Some("base_pose.orientation"));
}
