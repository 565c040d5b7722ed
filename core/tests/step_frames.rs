//! The request's frame and limits (`docs/step.md`, sections 1, 2 and 7.1): a base pose puts
//! the robot's root in the world (the answers with the obstacles and task in the world frame
//! equal those with the same obstacles and task transformed into the root frame by hand), and
//! per-request joint velocity limits bound the command.

mod common;
#[path = "common/step_scenes.rs"]
mod step_scenes;
mod step_support;

use linkavoid::{
    step, Obstacle, Params, StepData, StepInput, StepOutput, StepStatus, Task, TaskRows, Twist,
};
use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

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

/// A rigid transform as a 4x4 homogeneous matrix `[R t; 0 1]`, built from Rodrigues' formula
/// and composed by hand: the oracle for the frame changes that the step makes with
/// nalgebra's isometries and quaternions.
#[derive(Debug, Clone, Copy)]
struct Homogeneous([[f64; 4]; 4]);

impl Homogeneous {
    /// The rotation by the rotation vector `axis_angle` (Rodrigues:
    /// `R = cos(a) I + sin(a) [k]x + (1 - cos(a)) k k^T`, `a = |axis_angle|`,
    /// `k = axis_angle / a`), then the translation `t`.
    fn new(axis_angle: Vector3<f64>, t: Vector3<f64>) -> Self {
        let angle = axis_angle.norm();
        let k = if angle == 0.0 {
            [0.0; 3]
        } else {
            [
                axis_angle.x / angle,
                axis_angle.y / angle,
                axis_angle.z / angle,
            ]
        };
        let (s, c) = angle.sin_cos();
        let cross = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
        let mut m = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                let identity = if i == j { 1.0 } else { 0.0 };
                m[i][j] = c * identity + s * cross[i][j] + (1.0 - c) * k[i] * k[j];
            }
            m[i][3] = t[i];
        }
        m[3][3] = 1.0;
        Self(m)
    }

    /// The matrix of a pose the step returns (a conversion, no composition).
    fn of(pose: &Isometry3<f64>) -> Self {
        let h = pose.to_homogeneous();
        Self(std::array::from_fn(|i| std::array::from_fn(|j| h[(i, j)])))
    }

    /// `self * other`.
    fn compose(&self, other: &Self) -> Self {
        let (a, b) = (&self.0, &other.0);
        Self(std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..4).map(|k| a[i][k] * b[k][j]).sum())
        }))
    }

    /// `R p + t`.
    fn point(&self, p: &Point3<f64>) -> Point3<f64> {
        let m = &self.0;
        Point3::from(std::array::from_fn(|i| {
            m[i][0] * p.x + m[i][1] * p.y + m[i][2] * p.z + m[i][3]
        }))
    }

    /// `R v`.
    fn vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let m = &self.0;
        Vector3::from(std::array::from_fn(|i| {
            m[i][0] * v.x + m[i][1] * v.y + m[i][2] * v.z
        }))
    }

    /// `R q`, a rotation composed by hand and returned as a quaternion.
    fn rotation(&self, q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
        self.compose(&Self::of(&Isometry3::from_parts(
            Translation3::identity(),
            *q,
        )))
        .isometry()
        .rotation
    }

    /// The same transform as an isometry (a conversion, no composition).
    fn isometry(&self) -> Isometry3<f64> {
        let h = Matrix4::from_fn(|i, j| self.0[i][j]);
        let r = Matrix3::from_fn(|i, j| h[(i, j)]);
        Isometry3::from_parts(
            Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        )
    }
}

/// A sphere, a box or a capsule around the arm, in the root frame: the shape, the centre, the
/// rotation vector and the velocity. (Not a cylinder: parry's cylinder queries iterate to a
/// tolerance, and the same scene in two frames then differs by up to 1e-5 in `qdot` whatever
/// the step does with the frames.)
struct Drawn {
    obstacle: Obstacle,
    center: Point3<f64>,
    axis_angle: Vector3<f64>,
}

fn obstacles(rng: &mut Rng) -> Vec<Drawn> {
    const SIZES: [[f64; 3]; 3] = [[0.05, 0.0, 0.0], [0.04, 0.06, 0.03], [0.03, 0.05, 0.0]];
    (0..3u8)
        .map(|kind| {
            let center = Point3::new(
                rng.uniform(0.2, 0.6),
                rng.uniform(-0.4, 0.4),
                rng.uniform(0.2, 1.0),
            );
            let axis_angle = random_unit(rng) * rng.uniform(0.0, 3.0);
            let velocity = random_unit(rng) * rng.uniform(0.0, 0.1);
            let shape = step_scenes::obstacle_shape(kind, SIZES[kind as usize]);
            Drawn {
                obstacle: step_scenes::obstacle(shape, center, axis_angle, velocity),
                center,
                axis_angle,
            }
        })
        .collect()
}

/// `drawn` (root frame) in the world frame where the root is at `base`.
fn obstacle_in_world(drawn: &Drawn, base: &Homogeneous) -> Obstacle {
    let local = Homogeneous::new(drawn.axis_angle, drawn.center.coords);
    Obstacle {
        shape: drawn.obstacle.shape.clone(),
        pose: base.compose(&local).isometry(),
        velocity: base.vector(&drawn.obstacle.velocity),
    }
}

/// `task` (root frame) in the world frame where the root is at `base`.
fn task_in_world(task: Task, base: &Homogeneous) -> Task {
    match task {
        Task::Velocity(v) => Task::Velocity(base.vector(&v)),
        Task::Goal(g) => Task::Goal(base.point(&g)),
        Task::Twist { twist, rows } => Task::Twist {
            twist: Twist {
                linear: base.vector(&twist.linear),
                angular: base.vector(&twist.angular),
            },
            rows,
        },
        Task::Pose {
            position,
            orientation,
            rows,
        } => Task::Pose {
            position: base.point(&position),
            orientation: base.rotation(&orientation),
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
        let offset = Vector3::new(
            rng.uniform(-2.0, 2.0),
            rng.uniform(-2.0, 2.0),
            rng.uniform(-0.5, 0.5),
        );
        let turn = random_unit(&mut rng) * rng.uniform(0.0, 3.07);
        let base = Isometry3::from_parts(
            Translation3::from(offset),
            UnitQuaternion::from_scaled_axis(turn),
        );
        let base_matrix = Homogeneous::new(turn, offset);
        let drawn = obstacles(&mut rng);
        let local: Vec<Obstacle> = drawn.iter().map(|d| d.obstacle.clone()).collect();
        let world: Vec<Obstacle> = drawn
            .iter()
            .map(|d| obstacle_in_world(d, &base_matrix))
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
            &step_scenes::request(&q, &local, task, &params),
        )
        .unwrap();
        let placed = step(
            &model,
            &mut b,
            &StepInput {
                base_pose: Some(base),
                ..step_scenes::request(&q, &world, task_in_world(task, &base_matrix), &params)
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
        let expected = base_matrix
            .compose(&Homogeneous::of(&by_hand.end_effector_pose))
            .isometry();
        worst_pose = worst_pose
            .max((expected.translation.vector - placed.end_effector_pose.translation.vector).norm())
            .max(
                expected
                    .rotation
                    .angle_to(&placed.end_effector_pose.rotation),
            );
        if by_hand.status != StepStatus::Infeasible {
            let twist = base_matrix.vector(&by_hand.end_effector_twist.angular);
            worst_pose = worst_pose.max((twist - placed.end_effector_twist.angular).norm());
        }
        if let (Some(p), Some(w)) = (by_hand.min_distance, placed.min_distance) {
            worst_pose =
                worst_pose.max((base_matrix.point(&p.point_on_link) - w.point_on_link).norm());
        }
        cases += 1;
    }
    println!(
        "{cases} cases: |qdot difference| <= {worst_qdot:.1e} ({infeasible} infeasible ones: \
         {worst_infeasible:.1e}), poses, points and J qdot <= {worst_pose:.1e}"
    );
    // Rounding of the obstacles' poses (about 1e-16 m) reaches qdot through the steepest
    // slopes of the step: the hand-over's escape speed `omega^5 s` changes by up to ~80 m/s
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
                joint_velocity_limits: limits,
                ..step_scenes::request(&q, &[], task, &params)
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
                base_pose: Some(base),
                ..step_scenes::request(&q, &[], Task::Velocity(Vector3::zeros()), &params)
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
