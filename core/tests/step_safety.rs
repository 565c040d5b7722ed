//! The safety layer as a property (`docs/step.md`, section 8), over thousands of seeded cases
//! of 1-16 obstacles crowding the arm (spheres, boxes, capsules; several on one link; some
//! already inside the stopping distance; some moving; the corners of polyhedral links held
//! back beside each pair's closest points) for the iiwa14, PyBullet's panda (with
//! its hand) and PyBullet's 6-DOF xarm6.
//!
//! The constraints are rebuilt here from the public API (proximity and Jacobians), not taken
//! from the step, and Clarabel, an interior-point solver, is the independent judge of which
//! constraint sets are feasible.

mod common;
#[path = "common/constraints.rs"]
mod constraints;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use constraints::{constraints, Constraints};
use linkavoid::step::TASK_METRIC_LENGTH;
use linkavoid::{
    step, Obstacle, ObstacleShape, Params, RobotModel, StepData, StepInput, StepOutput, StepStatus,
    Task, UrdfOptions,
};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3xX, UnitQuaternion, Vector3};

/// A damper or bound may be short by this much (m/s, rad/s) and still count as held.
const TOLERANCE: f64 = 1e-9;
const CASES_PER_ROBOT: usize = 10_000;

fn robots() -> Vec<(&'static str, RobotModel)> {
    let data = common::pybullet_data();
    let load = |file: &str, base: &str, tip: &str| {
        RobotModel::from_urdf_file(
            data.join(file),
            &UrdfOptions {
                base_link: Some(base.into()),
                tip_link: Some(tip.into()),
                ..UrdfOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("{file}: {e}"))
    };
    vec![
        ("iiwa14", common::iiwa14()),
        (
            "panda",
            load("franka_panda/panda.urdf", "panda_link0", "panda_hand"),
        ),
        ("xarm6", load("xarm/xarm6_robot.urdf", "world", "link6")),
    ]
}

/// A random obstacle near the origin of a random movable link.
fn obstacle_near(rng: &mut common::Rng, data: &StepData, links: usize) -> Obstacle {
    let link = 1 + (rng.next_u64() as usize) % (links - 1);
    let origin = data.kinematics.link_poses[link].translation.vector;
    let direction = Vector3::new(
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
    )
    .normalize();
    let size = rng.uniform(0.02, 0.1);
    // Mostly within the influence distance of the link's surface; now and then reaching into it.
    let reach = if rng.unit() < 0.03 {
        rng.uniform(-0.02, 0.08)
    } else {
        rng.uniform(0.1, 0.45)
    };
    let center = origin + direction * reach;
    let rotation = UnitQuaternion::from_euler_angles(
        rng.uniform(-3.0, 3.0),
        rng.uniform(-3.0, 3.0),
        rng.uniform(-3.0, 3.0),
    );
    let shape = match rng.next_u64() % 3 {
        0 => ObstacleShape::Sphere { radius: size },
        1 => ObstacleShape::Box {
            half_extents: Vector3::new(size, rng.uniform(0.02, 0.1), rng.uniform(0.02, 0.1)),
        },
        _ => ObstacleShape::Capsule {
            half_length: rng.uniform(0.02, 0.15),
            radius: size,
        },
    };
    let velocity = if rng.unit() < 0.2 {
        Vector3::new(
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.3, 0.3),
        )
    } else {
        Vector3::zeros()
    };
    Obstacle {
        shape,
        pose: Isometry3::from_parts(center.into(), rotation),
        velocity,
    }
}

fn shortfall(c: &Constraints, i: usize, qdot: &[f64]) -> f64 {
    c.lower[i] - c.rows[i].iter().zip(qdot).map(|(a, b)| a * b).sum::<f64>()
}

/// Clarabel's verdict on whether `c qdot >= d` has a solution.
fn clarabel_feasible(c: &Constraints, n: usize) -> bool {
    clarabel_nearest(c, &DMatrix::identity(n, n), &vec![0.0; n]).is_some()
}

/// Clarabel's `argmin (x - x0)^T W (x - x0)` under `c x >= d`, None if infeasible.
fn clarabel_nearest(c: &Constraints, weight: &DMatrix<f64>, x0: &[f64]) -> Option<Vec<f64>> {
    let n = x0.len();
    let upper: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if j >= i { weight[(i, j)] } else { 0.0 })
                .collect()
        })
        .collect();
    let p = CscMatrix::from(&upper);
    let linear = -(weight * DVector::from_column_slice(x0));
    let a: Vec<Vec<f64>> = c
        .rows
        .iter()
        .map(|r| r.iter().map(|v| -v).collect())
        .collect();
    let a = CscMatrix::from(&a);
    let b: Vec<f64> = c.lower.iter().map(|d| -d).collect();
    let cones = [NonnegativeConeT(c.rows.len())];
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let mut solver =
        DefaultSolver::new(&p, linear.as_slice(), &a, &b, &cones, settings).expect("a valid QP");
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Some(solver.solution.x.clone()),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => None,
        other => panic!("clarabel: {other:?}"),
    }
}

/// The layer's metric for a position task, `W = I + J_e^T J_e / l^2` (`docs/step.md`,
/// section 8), and `J_e / l`.
fn task_metric(model: &RobotModel, q: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut kinematics = linkavoid::KinematicsData::new(model);
    model.forward_kinematics(q, &mut kinematics).unwrap();
    let mut je = Matrix3xX::zeros(model.dof());
    model
        .end_effector_linear_jacobian(&kinematics, &mut je)
        .unwrap();
    let scaled = DMatrix::from_column_slice(3, model.dof(), je.as_slice()) / TASK_METRIC_LENGTH;
    let n = model.dof();
    (
        DMatrix::identity(n, n) + scaled.transpose() * &scaled,
        scaled,
    )
}

/// Checks a corrected, feasible answer against Clarabel: it is the nearest safe command to
/// `qdot_s` in the metric `W`, and it changes the end effector's motion no more than the
/// nearest one in plain joint space does (which follows from the two optimalities:
/// `|d_W|^2 + |J d_W|^2 / l^2 <= |d_I|^2 + |J d_I|^2 / l^2` and `|d_I| <= |d_W|`). Returns
/// `|J d_W| / |J d_I|` (task change kept over task change of the plain metric), when defined.
fn check_metric(
    context: &str,
    model: &RobotModel,
    q: &[f64],
    c: &Constraints,
    qdot_s: &[f64],
    qdot: &[f64],
) -> Option<f64> {
    let (weight, scaled_je) = task_metric(model, q);
    let n = qdot.len();
    let nearest = clarabel_nearest(c, &weight, qdot_s)?;
    let plain = clarabel_nearest(c, &DMatrix::identity(n, n), qdot_s)?;
    let change = |x: &[f64]| DVector::from_iterator(n, x.iter().zip(qdot_s).map(|(a, b)| a - b));
    let cost = |x: &[f64]| {
        let d = change(x);
        (d.transpose() * &weight * &d)[(0, 0)]
    };
    // Clarabel stops at a relative accuracy of about 1e-8.
    assert!(
        cost(qdot) <= cost(&nearest) * (1.0 + 1e-6) + 1e-10,
        "{context}: the layer's answer costs {} in W, Clarabel's {}",
        cost(qdot),
        cost(&nearest)
    );
    let task_change = |x: &[f64]| (&scaled_je * change(x)).norm();
    let (kept, plain_change) = (task_change(qdot), task_change(&plain));
    assert!(
        kept <= plain_change * (1.0 + 1e-4) + 1e-6,
        "{context}: the task changes by {kept} (scaled), the plain metric's answer by {plain_change}"
    );
    (plain_change > 1e-6).then(|| kept / plain_change)
}

#[derive(Default, Debug)]
struct Tally {
    cases: usize,
    untouched_equal_to_eq26: usize,
    corrected: usize,
    infeasible: usize,
    inside_stopping_distance: usize,
    clarabel_checked: usize,
    metric_checked: usize,
    /// `|J d_W| / |J d_I|` of [`check_metric`].
    task_change_ratios: Vec<f64>,
}

fn check_case(
    name: &str,
    model: &RobotModel,
    data: &mut StepData,
    rng: &mut common::Rng,
    tally: &mut Tally,
) {
    let n = model.dof();
    let q = rng.configuration(model);
    model.forward_kinematics(&q, &mut data.kinematics).unwrap();
    let count = 1 + (rng.next_u64() as usize) % 16;
    let obstacles: Vec<Obstacle> = (0..count)
        .map(|_| obstacle_near(rng, data, model.links.len()))
        .collect();
    let task = if rng.unit() < 0.5 {
        Task::Velocity(Vector3::new(
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.3, 0.3),
        ))
    } else {
        let x_e = data.kinematics.end_effector_position();
        Task::Goal(x_e + Vector3::new(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0.0))
    };
    let params = Params {
        damper_gain: rng.uniform(0.1, 1.0),
        stopping_distance: rng.uniform(0.0, 0.015),
        critical_distance: rng.uniform(0.0, 0.04),
        ..Params::default()
    };
    let run = |params: &Params, data: &mut StepData| -> StepOutput {
        step(
            model,
            data,
            &StepInput {
                q: &q,
                obstacles: &obstacles,
                task,
                params,
                base_pose: None,
                joint_velocity_limits: &[],
            },
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let out = run(&params, data);
    let case = tally.cases;
    let context = || format!("{name} case {case}: {:?}", out.status);
    tally.cases += 1;
    assert!(
        out.qdot.iter().all(|v| v.is_finite())
            && out.constraint_violation.is_finite()
            && out.task_residual.is_finite(),
        "{}: non-finite output",
        context()
    );
    let c = constraints(model, &q, &obstacles, &params);
    let worst_damper = (0..c.dampers)
        .map(|i| shortfall(&c, i, &out.qdot))
        .fold(0.0, f64::max);
    for i in c.dampers..c.rows.len() {
        assert!(
            shortfall(&c, i, &out.qdot) <= 1e-12,
            "{}: joint bound {} broken by {}",
            context(),
            i - c.dampers,
            shortfall(&c, i, &out.qdot)
        );
    }
    if c.lower.iter().take(c.dampers).any(|&d| {
        d > 0.0
            && out
                .min_distance
                .is_some_and(|p| p.distance < params.stopping_distance)
    }) {
        tally.inside_stopping_distance += 1;
    }
    if out.status == StepStatus::Infeasible {
        tally.infeasible += 1;
        assert!(
            out.constraint_violation > 1e-12,
            "{}: infeasible with no violation",
            context()
        );
        assert!(
            (out.constraint_violation - worst_damper).abs() <= TOLERANCE,
            "{}: violation {} reported, {} found",
            context(),
            out.constraint_violation,
            worst_damper
        );
        // Every fourth infeasible case, Clarabel confirms no command meets them all.
        if tally.infeasible % 4 != 1 {
            return;
        }
        tally.clarabel_checked += 1;
        assert!(
            !clarabel_feasible(&c, n),
            "{}: Clarabel finds the constraints feasible",
            context()
        );
        return;
    }
    assert!(
        worst_damper <= TOLERANCE,
        "{}: a damper is broken by {worst_damper} m/s (safety active {}, scale {}, dampers {}, shortfalls {:?})",
        context(), out.safety_active, out.velocity_scale, c.dampers,
        (0..c.dampers).map(|i| shortfall(&c, i, &out.qdot)).collect::<Vec<_>>()
    );
    assert_eq!(out.constraint_violation, 0.0, "{}", context());
    if out.safety_active {
        tally.corrected += 1;
        // Every few corrected cases, the metric of the layer's QP (its target `qdot_s` is the
        // report path's answer where no position limit cut it).
        if tally.corrected % 4 == 2 {
            let off = run(
                &Params {
                    safety_layer: false,
                    ..params
                },
                data,
            );
            if !off.position_limited {
                tally.metric_checked += 1;
                if let Some(ratio) = check_metric(&context(), model, &q, &c, &off.qdot, &out.qdot) {
                    tally.task_change_ratios.push(ratio);
                }
            }
        }
        // Every few corrected cases, Clarabel confirms the constraints were feasible.
        if tally.corrected % 4 == 1 {
            tally.clarabel_checked += 1;
            assert!(
                clarabel_feasible(&c, n),
                "{}: Clarabel finds them infeasible",
                context()
            );
        }
        return;
    }
    // Untouched by the layer: the eq. 26 command itself, bit for bit. The report's path gives
    // it too wherever its own limits did not act.
    let off = run(
        &Params {
            safety_layer: false,
            ..params
        },
        data,
    );
    if off.velocity_scale == 1.0 && !off.position_limited {
        tally.untouched_equal_to_eq26 += 1;
        let same = off
            .qdot
            .iter()
            .zip(&out.qdot)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(
            same,
            "{}: {:?} != eq. 26 {:?}",
            context(),
            out.qdot,
            off.qdot
        );
    }
}

#[test]
fn dampers_and_bounds_hold_wherever_feasible_on_three_robots() {
    for (seed, (name, model)) in robots().into_iter().enumerate() {
        let mut data = StepData::new(&model);
        let mut rng = common::Rng::new(0x5AFE_7E57 + seed as u64);
        let mut tally = Tally::default();
        for _ in 0..CASES_PER_ROBOT {
            check_case(name, &model, &mut data, &mut rng, &mut tally);
        }
        let mut ratios = std::mem::take(&mut tally.task_change_ratios);
        ratios.sort_by(f64::total_cmp);
        let median_ratio = ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN);
        println!(
            "{name}: {tally:?}; task change in the layer's metric / in plain joint space: \
             median {median_ratio:.3} of {}",
            ratios.len()
        );
        // The properties were exercised, not only vacuously true.
        assert!(tally.corrected > 500, "{name}: {tally:?}");
        assert!(tally.infeasible > 20, "{name}: {tally:?}");
        assert!(tally.untouched_equal_to_eq26 > 500, "{name}: {tally:?}");
        assert!(tally.inside_stopping_distance > 20, "{name}: {tally:?}");
        assert!(tally.metric_checked > 100, "{name}: {tally:?}");
        // The metric keeps the task: typically well under the plain metric's change of it
        // (at most equal, case by case, in `check_metric`).
        assert!(median_ratio < 0.9, "{name}: median ratio {median_ratio}");
    }
}
