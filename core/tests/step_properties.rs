//! Properties of `step` over seeded random configurations, obstacles and tasks (proptest with a
//! fixed ChaCha seed and no failure persistence, so every run sees the same cases):
//! outputs are finite; velocity limits hold; with no obstacle in range the task is tracked;
//! where the null space has room the task is kept and every active point moves away at the
//! speed the field asked; eq. 25 and eq. 26, built here independently with SVD pseudo-inverses,
//! agree with each other and with `step` where the damped pseudo-inverses are exact.

#[path = "common/step_scenes.rs"]
mod step_scenes;
mod step_support;

use linkavoid::{
    step, ActivePoint, AvoidanceMode, Obstacle, Params, RobotModel, StepData, StepOutput,
    StepStatus, Task,
};
use nalgebra::{DMatrix, DVector, Matrix3xX, Point3, Vector3};
use std::cell::{Cell, RefCell};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

const CASES: u32 = 400;

fn runner(seed: u8) -> TestRunner {
    runner_with(seed, CASES)
}

fn runner_with(seed: u8, cases: u32) -> TestRunner {
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(
        config,
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    )
}

/// One random obstacle near the arm: which link point it is placed around, offset, size,
/// shape kind, orientation and velocity.
#[derive(Debug, Clone)]
struct RawObstacle {
    link: usize,
    offset: [f64; 3],
    size: [f64; 3],
    kind: u8,
    axis_angle: [f64; 3],
    velocity: [f64; 3],
}

#[derive(Debug, Clone)]
struct Case {
    /// Joint positions as fractions of each joint's range.
    q: Vec<f64>,
    obstacles: Vec<RawObstacle>,
    goal: bool,
    task: [f64; 3],
    closest_point: bool,
}

fn raw_obstacle(links: std::ops::Range<usize>) -> impl Strategy<Value = RawObstacle> {
    (
        links,
        prop::array::uniform3(-0.35..0.35f64),
        prop::array::uniform3(0.02..0.12f64),
        0u8..4,
        prop::array::uniform3(-3.0..3.0f64),
        prop::array::uniform3(-0.3..0.3f64),
    )
        .prop_map(
            |(link, offset, size, kind, axis_angle, velocity)| RawObstacle {
                link,
                offset,
                size,
                kind,
                axis_angle,
                velocity,
            },
        )
}

/// `q_range` is the fraction of each joint's range sampled (0.5..=1 keeps away from limits).
fn case(
    q_low: f64,
    q_high: f64,
    obstacles: std::ops::Range<usize>,
    links: std::ops::Range<usize>,
) -> impl Strategy<Value = Case> {
    (
        prop::collection::vec(q_low..q_high, 7),
        prop::collection::vec(raw_obstacle(links), obstacles),
        any::<bool>(),
        prop::array::uniform3(-0.4..0.4f64),
        any::<bool>(),
    )
        .prop_map(|(q, obstacles, goal, task, closest_point)| Case {
            q,
            obstacles,
            goal,
            task,
            closest_point,
        })
}

struct World {
    q: Vec<f64>,
    obstacles: Vec<Obstacle>,
    task: Task,
    params: Params,
}

fn build(model: &RobotModel, case: &Case) -> World {
    let q: Vec<f64> = model
        .joints
        .iter()
        .zip(&case.q)
        .map(|(j, f)| j.limits.lower + f * (j.limits.upper - j.limits.lower))
        .collect();
    let mut kin = linkavoid::KinematicsData::new(model);
    model.forward_kinematics(&q, &mut kin).unwrap();
    let obstacles = case
        .obstacles
        .iter()
        .map(|o| {
            let around = kin.link_poses[o.link].translation.vector;
            step_scenes::obstacle(
                step_scenes::obstacle_shape(o.kind, o.size),
                Point3::from(around + Vector3::from(o.offset)),
                Vector3::from(o.axis_angle),
                Vector3::from(o.velocity),
            )
        })
        .collect();
    let task = if case.goal {
        let ee = kin.end_effector_position();
        Task::Goal(ee + Vector3::from(case.task))
    } else {
        Task::Velocity(Vector3::from(case.task))
    };
    let params = Params {
        mode: if case.closest_point {
            AvoidanceMode::ClosestPoint
        } else {
            AvoidanceMode::AllLinks
        },
        ..Params::default()
    };
    World {
        q,
        obstacles,
        task,
        params,
    }
}

fn run(model: &RobotModel, data: &mut StepData, world: &World) -> StepOutput {
    let input = step_scenes::request(&world.q, &world.obstacles, world.task, &world.params);
    step(model, data, &input).expect("valid input is accepted")
}

fn jacobian_at(
    model: &RobotModel,
    data: &StepData,
    link: usize,
    point: &Point3<f64>,
) -> DMatrix<f64> {
    let mut j = Matrix3xX::zeros(model.dof());
    model
        .linear_jacobian(&data.kinematics, link, point, &mut j)
        .unwrap();
    DMatrix::from_iterator(3, model.dof(), j.iter().copied())
}

fn je(model: &RobotModel, data: &StepData) -> DMatrix<f64> {
    let mut j = Matrix3xX::zeros(model.dof());
    model
        .end_effector_linear_jacobian(&data.kinematics, &mut j)
        .unwrap();
    DMatrix::from_iterator(3, model.dof(), j.iter().copied())
}

/// True when nothing but the exact eq. 26 shaped the command: no damping, no limit.
fn exact(out: &StepOutput) -> bool {
    out.task_damping == 0.0
        && out.avoidance_damping == 0.0
        && out.velocity_scale == 1.0
        && !out.position_limited
        && out.status != StepStatus::Stuck
}

/// Checks that the active point `p` moves out along its normal at least at the speed the
/// field asked, `omega^5 s` with the hand-over's smoothstep `omega` of the distance
/// (`docs/step.md`, section 6; 1 at or below p_c, 0 from 2 p_c), and returns its velocity
/// `J_0 qdot`.
fn escapes_as_asked(
    model: &RobotModel,
    data: &StepData,
    params: &Params,
    p: &ActivePoint,
    qdot: &DVector<f64>,
) -> Result<DVector<f64>, TestCaseError> {
    let pr = &p.proximity;
    let v = jacobian_at(model, data, pr.link, &pr.point_on_link) * qdot;
    let along = v.dot(&DVector::from_column_slice(pr.normal.as_slice()));
    let p_c = params.critical_distance;
    let t = ((2.0 * p_c - pr.distance) / p_c).clamp(0.0, 1.0);
    let omega = t * t * (3.0 - 2.0 * t);
    let asked = omega.powi(5) * p.desired_velocity.dot(&pr.normal);
    check(
        along >= asked - 1e-9,
        format!("link {} moves out at {along}, asked {asked}", pr.link),
    )?;
    Ok(v)
}

fn check(condition: bool, message: String) -> Result<(), TestCaseError> {
    if condition {
        Ok(())
    } else {
        Err(TestCaseError::fail(message))
    }
}

#[test]
fn outputs_are_finite_and_within_velocity_limits() {
    let model = step_support::iiwa();
    let data = RefCell::new(StepData::new(&model));
    // Anywhere in (and a little beyond) the joint ranges, up to 6 obstacles, some penetrating.
    runner(1)
        .run(&case(-0.05, 1.05, 0..7, 0..8), |case| {
            let mut data = data.borrow_mut();
            let data = &mut *data;
            let world = build(&model, &case);
            let out = run(&model, data, &world);
            check(
                out.qdot.iter().all(|v| v.is_finite())
                    && out.task_residual.is_finite()
                    && out.velocity_scale > 0.0
                    && out.velocity_scale <= 1.0
                    && out.task_damping.is_finite()
                    && out.avoidance_damping.is_finite()
                    && out.end_effector_velocity.iter().all(|v| v.is_finite())
                    && out
                        .active_points
                        .iter()
                        .all(|p| p.desired_velocity.iter().all(|v| v.is_finite())),
                format!("non-finite output {out:?}"),
            )?;
            for (v, joint) in out.qdot.iter().zip(&model.joints) {
                let limit = world.params.velocity_limit_fraction * joint.limits.velocity;
                check(
                    v.abs() <= limit * (1.0 + 1e-12),
                    format!("{} at {v} beyond {limit}", joint.name),
                )?;
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn with_no_obstacle_in_range_the_task_is_tracked() {
    let model = step_support::iiwa();
    let data = RefCell::new(StepData::new(&model));
    let exact_cases = Cell::new(0u32);
    runner(2)
        .run(&case(0.1, 0.9, 0..1, 0..8), |case| {
            let mut data = data.borrow_mut();
            let data = &mut *data;
            let mut world = build(&model, &case);
            // Far away: 3 m from the base.
            world.obstacles = vec![Obstacle::sphere(Point3::new(3.0, 0.0, 0.0), 0.2)];
            let out = run(&model, data, &world);
            check(
                out.status == StepStatus::Tracking,
                format!("{:?}", out.status),
            )?;
            check(out.active_points.is_empty(), "active points".into())?;
            let xdot = DVector::from_column_slice(out.end_effector_velocity.as_slice());
            let residual =
                (je(&model, data) * DVector::from_column_slice(&out.qdot) - &xdot).norm();
            check(
                (residual - out.task_residual).abs() < 1e-12,
                format!("reported residual {} vs {residual}", out.task_residual),
            )?;
            if exact(&out) {
                exact_cases.set(exact_cases.get() + 1);
                check(
                    residual < 1e-9,
                    format!("J_e qdot misses xdot_e by {residual}"),
                )?;
            } else if out.velocity_scale == 1.0 && !out.position_limited {
                // Damped only: DLS loses at most a fraction of the task, never more than all.
                check(
                    residual <= xdot.norm() + 1e-12,
                    format!("residual {residual}"),
                )?;
            }
            Ok(())
        })
        .unwrap();
    let exact_cases = exact_cases.get();
    println!("{exact_cases} undamped cases");
    assert!(exact_cases > CASES / 2, "only {exact_cases} undamped cases");
}

#[test]
fn where_the_null_space_has_room_the_task_is_kept_and_points_escape() {
    let model = step_support::iiwa();
    let data = RefCell::new(StepData::new(&model));
    let (checked, three_rows) = (Cell::new(0u32), Cell::new(0u32));
    runner_with(3, 4 * CASES)
        .run(&case(0.1, 0.9, 1..2, 2..5), |case| {
            let mut data = data.borrow_mut();
            let data = &mut *data;
            let mut world = build(&model, &case);
            // Slow tasks, so that the velocity limits leave room.
            world.task = match world.task {
                Task::Velocity(v) => Task::Velocity(v * 0.2),
                goal => goal,
            };
            world.params.max_end_effector_speed = 0.1;
            world.params.max_repulsion_speed = 0.1;
            // Damping only where a singular value is really small: these are properties of the
            // exact solve.
            world.params.singular_value_threshold = 0.002;
            let out = run(&model, data, &world);
            if !exact(&out) || out.active_points.is_empty() || out.status != StepStatus::Avoiding {
                return Ok(());
            }
            checked.set(checked.get() + 1);
            let qdot = DVector::from_column_slice(&out.qdot);
            check(
                out.task_residual < 1e-9,
                format!("task lost: {}", out.task_residual),
            )?;
            for p in &out.active_points {
                let v = escapes_as_asked(&model, data, &world.params, p, &qdot)?;
                if world.params.mode == AvoidanceMode::ClosestPoint {
                    three_rows.set(three_rows.get() + 1);
                    let miss =
                        (v - DVector::from_column_slice(p.desired_velocity.as_slice())).norm();
                    check(miss < 1e-9, format!("x0 velocity misses xdot_0 by {miss}"))?;
                }
            }
            Ok(())
        })
        .unwrap();
    let (checked, three_rows) = (checked.get(), three_rows.get());
    println!("{checked} cases with room, {three_rows} closest-point points");
    assert!(checked > 30, "only {checked} cases had room");
    assert!(three_rows > 10, "only {three_rows} closest-point cases");
}

#[test]
fn eq_25_and_eq_26_agree_with_step_where_the_pseudo_inverses_are_exact() {
    let model = step_support::iiwa();
    let data = RefCell::new(StepData::new(&model));
    let n = model.dof();
    let checked = Cell::new(0u32);
    runner_with(4, 4 * CASES)
        .run(&case(0.1, 0.9, 1..3, 2..5), |case| {
            let mut data = data.borrow_mut();
            let data = &mut *data;
            let mut world = build(&model, &case);
            world.params.max_end_effector_speed = 0.1;
            world.params.max_repulsion_speed = 0.1;
            world.params.singular_value_threshold = 0.002;
            world.task = match world.task {
                Task::Velocity(v) => Task::Velocity(v * 0.2),
                goal => goal,
            };
            let out = run(&model, data, &world);
            if !exact(&out) || out.status != StepStatus::Avoiding {
                return Ok(());
            }
            checked.set(checked.get() + 1);
            // Rows and targets of docs/step.md, section 4, rebuilt from the diagnostics.
            let rows_per_point = if world.params.mode == AvoidanceMode::AllLinks {
                1
            } else {
                3
            };
            let m = rows_per_point * out.active_points.len();
            let mut a = DMatrix::zeros(m, n);
            let mut b = DVector::zeros(m);
            for (k, p) in out.active_points.iter().enumerate() {
                let j0 = jacobian_at(&model, data, p.proximity.link, &p.proximity.point_on_link);
                if rows_per_point == 1 {
                    let normal = DVector::from_column_slice(p.proximity.normal.as_slice());
                    a.set_row(k, &(normal.transpose() * &j0 * p.weight));
                    b[k] = p.weight * p.desired_velocity.dot(&p.proximity.normal);
                } else {
                    for r in 0..3 {
                        a.set_row(3 * k + r, &(j0.row(r) * p.weight));
                        b[3 * k + r] = p.weight * p.desired_velocity[r];
                    }
                }
            }
            let je = je(&model, data);
            let xdot = DVector::from_column_slice(out.end_effector_velocity.as_slice());
            let je_pinv = je.clone().pseudo_inverse(1e-12).unwrap();
            let null = DMatrix::identity(n, n) - &je_pinv * &je;
            let an_pinv = (&a * &null).pseudo_inverse(1e-12).unwrap();
            let rhs = &b - &a * &je_pinv * &xdot;
            let eq26 = &je_pinv * &xdot + &an_pinv * &rhs;
            let eq25 = &je_pinv * &xdot + &null * &an_pinv * &rhs;
            let qdot = DVector::from_column_slice(&out.qdot);
            check(
                (&eq25 - &eq26).norm() < 1e-9,
                format!("eq. 25 {eq25} vs eq. 26 {eq26}"),
            )?;
            check(
                (&qdot - &eq26).norm() < 1e-8,
                format!("step {qdot} vs eq. 26 {eq26}"),
            )?;
            Ok(())
        })
        .unwrap();
    let checked = checked.get();
    println!("{checked} exact cases");
    assert!(checked > 25, "only {checked} exact cases");
}

#[test]
fn below_the_critical_distance_the_escape_outranks_the_task() {
    let model = step_support::iiwa();
    let data = RefCell::new(StepData::new(&model));
    let checked = Cell::new(0u32);
    // More cases than the others: the checked ones (undamped, untouched by the layer) are rarer.
    runner_with(5, 3 * CASES)
        .run(&case(0.1, 0.9, 1..2, 0..8), |case| {
            let mut data = data.borrow_mut();
            let data = &mut *data;
            let mut world = build(&model, &case);
            world.params.critical_distance = 0.1;
            world.params.max_repulsion_speed = 0.1;
            world.params.singular_value_threshold = 0.002;
            world.params.max_end_effector_speed = 0.1;
            let out = run(&model, data, &world);
            // The hand-over band is [p_c, 2 p_c] (docs/step.md, section 6).
            let band = 2.0 * world.params.critical_distance;
            let in_band = out
                .active_points
                .iter()
                .any(|p| p.proximity.distance < band);
            check(
                in_band == (out.status == StepStatus::TaskSuspended)
                    || matches!(out.status, StepStatus::Stuck | StepStatus::Infeasible),
                format!(
                    "status {:?} with a pair in the band = {in_band}",
                    out.status
                ),
            )?;
            if out.status != StepStatus::TaskSuspended
                || out.escape_weight != 1.0
                || out.avoidance_damping != 0.0
                || out.safety_active
                || out.velocity_scale != 1.0
                || out.position_limited
            {
                return Ok(());
            }
            checked.set(checked.get() + 1);
            let qdot = DVector::from_column_slice(&out.qdot);
            // Each link's closest pair within the band escapes at the speed asked, whatever
            // the task wants: the field's `s` at or below p_c, `omega^5 s` in the band
            // (docs/step.md, section 6).
            for p in &out.active_points {
                let pr = &p.proximity;
                let closest_of_link = out
                    .active_points
                    .iter()
                    .filter(|o| o.proximity.link == pr.link)
                    .all(|o| o.proximity.distance >= pr.distance);
                if pr.distance >= band || !closest_of_link {
                    continue;
                }
                escapes_as_asked(&model, data, &world.params, p, &qdot)?;
            }
            let xdot = DVector::from_column_slice(out.end_effector_velocity.as_slice());
            let residual = (je(&model, data) * &qdot - xdot).norm();
            check(
                (residual - out.task_residual).abs() < 1e-12,
                "reported residual".into(),
            )
        })
        .unwrap();
    let checked = checked.get();
    println!("{checked} suspended cases checked");
    assert!(checked > 20, "only {checked} suspended cases checked");
}

#[test]
fn the_command_is_continuous_as_a_point_enters_the_influence_distance() {
    // A sphere approaches the forearm along a line; the command must not jump where the pair
    // enters p0 (the fade-in weight) - compare successive steps 0.1 mm apart.
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let q = step_support::HOME;
    model.forward_kinematics(&q, &mut data.kinematics).unwrap();
    let forearm = data.kinematics.link_poses[5].translation.vector;
    let mut previous: Option<Vec<f64>> = None;
    let mut largest_jump: f64 = 0.0;
    let mut entered = false;
    for k in 0..1500 {
        let height = 0.45 - 1e-4 * k as f64;
        let center = Point3::from(forearm + Vector3::new(0.0, 0.0, height));
        let obstacles = [Obstacle::sphere(center, 0.05)];
        let task = Task::Velocity(Vector3::new(0.0, 0.1, 0.0));
        let input = step_scenes::request(&q, &obstacles, task, &params);
        let out = step(&model, &mut data, &input).unwrap();
        entered |= !out.active_points.is_empty();
        if let Some(p) = &previous {
            let jump = out
                .qdot
                .iter()
                .zip(p)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            largest_jump = largest_jump.max(jump);
        }
        previous = Some(out.qdot);
    }
    assert!(
        entered,
        "the sphere never came within the influence distance"
    );
    println!("largest change of qdot between steps 0.1 mm apart: {largest_jump:.2e} rad/s");
    assert!(largest_jump < 5e-3, "qdot jumps by {largest_jump}");
}

#[test]
fn a_step_that_cannot_move_says_so_and_nothing_is_latched() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let q = step_support::HOME;
    let task = Task::Velocity(Vector3::new(0.1, 0.0, 0.0));
    // A margin far wider than any range: every joint is slowed to < 1% of its motion. (The
    // report's path, where the slowing is a factor on each joint; with the safety layer the
    // margin makes a bound instead, tested in step_safety.)
    let blocked = Params {
        position_limit_margin: 1000.0,
        safety_layer: false,
        ..Params::default()
    };
    let stuck = step(
        &model,
        &mut data,
        &step_scenes::request(&q, &[], task, &blocked),
    )
    .unwrap();
    assert_eq!(stuck.status, StepStatus::Stuck);
    assert!(stuck.position_limited);
    assert!(stuck.qdot.iter().all(|v| v.is_finite()));
    let free = Params::default();
    let next = step(
        &model,
        &mut data,
        &step_scenes::request(&q, &[], task, &free),
    )
    .unwrap();
    assert_eq!(next.status, StepStatus::Tracking);
    assert!(next.task_residual < 1e-9, "residual {}", next.task_residual);
}

#[test]
fn a_joint_at_its_limit_is_not_driven_further() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let mut q = step_support::HOME;
    q[3] = model.joints[3].limits.lower; // the elbow at its lower limit
    for direction in [Vector3::x(), -Vector3::x(), Vector3::z(), -Vector3::z()] {
        let task = Task::Velocity(0.1 * direction);
        let out = step(
            &model,
            &mut data,
            &step_scenes::request(&q, &[], task, &params),
        )
        .unwrap();
        assert!(
            out.qdot[3] >= 0.0,
            "elbow driven below its limit: {}",
            out.qdot[3]
        );
    }
}

#[test]
fn extreme_but_finite_input_gives_finite_output() {
    // Values the validation accepts (finite) but that overflow the arithmetic: the step must
    // answer Stuck with a zero command, or a finite one, and never NaN.
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let q = step_support::HOME;
    model.forward_kinematics(&q, &mut data.kinematics).unwrap();
    let near = Point3::from(data.kinematics.link_poses[4].translation.vector + Vector3::x() * 0.15);
    let mut fast = Obstacle::sphere(near, 0.05);
    fast.velocity = Vector3::new(-1e300, -1e300, -1e300);
    let tasks = [
        Task::Velocity(Vector3::new(1e300, -1e300, 1e300)),
        Task::Goal(Point3::new(1e300, 1e300, -1e300)),
        Task::Velocity(Vector3::zeros()),
    ];
    for task in tasks {
        for obstacles in [vec![], vec![fast.clone()]] {
            let input = step_scenes::request(&q, &obstacles, task, &params);
            let out = step(&model, &mut data, &input).unwrap();
            assert!(out.qdot.iter().all(|v| v.is_finite()), "{out:?}");
            assert!(
                out.task_residual.is_finite() && out.velocity_scale.is_finite(),
                "{out:?}"
            );
            assert!(
                out.end_effector_velocity.iter().all(|v| v.is_finite()),
                "{out:?}"
            );
            if out.status == StepStatus::Stuck && !out.qdot.iter().all(|v| *v == 0.0) {
                // Stuck from the limits is allowed a finite command; from overflow it is zero.
                assert!(out.position_limited || out.velocity_scale < 1.0, "{out:?}");
            }
        }
    }
}
