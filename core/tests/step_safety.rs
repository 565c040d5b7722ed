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
use linkavoid::{
    step, Obstacle, ObstacleShape, Params, RobotModel, StepData, StepInput, StepOutput, StepStatus,
    Task, UrdfOptions,
};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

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
    let p = CscMatrix::identity(n);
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
        DefaultSolver::new(&p, &vec![0.0; n], &a, &b, &cones, settings).expect("a valid QP");
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => true,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => false,
        other => panic!("clarabel: {other:?}"),
    }
}

#[derive(Default, Debug)]
struct Tally {
    cases: usize,
    untouched_equal_to_eq26: usize,
    corrected: usize,
    infeasible: usize,
    inside_stopping_distance: usize,
    clarabel_checked: usize,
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
        println!("{name}: {tally:?}");
        // The properties were exercised, not only vacuously true.
        assert!(tally.corrected > 500, "{name}: {tally:?}");
        assert!(tally.infeasible > 20, "{name}: {tally:?}");
        assert!(tally.untouched_equal_to_eq26 > 500, "{name}: {tally:?}");
        assert!(tally.inside_stopping_distance > 20, "{name}: {tally:?}");
    }
}
