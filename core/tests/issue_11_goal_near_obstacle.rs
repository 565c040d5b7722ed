//! Issue 11: the goal task reached none of 30 goals a few centimetres from a box. The
//! end-effector repulsion of eq. 8-10 does not know the goal: near a box it outweighs the
//! attraction `K_att |g - x_e|`, which vanishes at the goal, so the end effector settled several
//! centimetres short (the "goals non-reachable with obstacles nearby" problem of plain Khatib
//! fields). The fix scales the repulsion by `min(1, |x_e - g| / p0)^n_g` (after Ge & Cui's
//! potential), which leaves the field unchanged from `p0` away from the goal.
//!
//! The arm carries a 15 cm probe past the flange with no collision shape, so that only the
//! end-effector field decides whether the point reaches a goal this close to the box (the
//! links' own avoidance keeps them off it in the null space).

mod common;
mod step_support;

use linkavoid::{step, Obstacle, ObstacleShape, Params, RobotModel, StepData, StepInput, Task};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};

use common::Rng;

const DT: f64 = 0.01;

fn iiwa_with_probe() -> RobotModel {
    let mut model = step_support::iiwa();
    model.end_effector.offset *= Translation3::new(0.0, 0.0, 0.15);
    model
}

fn end_effector(model: &RobotModel, q: &[f64]) -> Point3<f64> {
    let mut data = linkavoid::KinematicsData::new(model);
    model.forward_kinematics(q, &mut data).unwrap();
    data.end_effector_position()
}

/// A wall beside the arm: x from 0.4 to 0.8 m, y from 0.3 to 0.4 m, z from 0.2 to 0.7 m (the
/// end effector starts 0.3 m from its face y = 0.3, beyond the influence distance).
fn wall() -> Obstacle {
    Obstacle {
        shape: ObstacleShape::Box {
            half_extents: Vector3::new(0.2, 0.05, 0.25),
        },
        pose: Isometry3::translation(0.6, 0.35, 0.45),
        velocity: Vector3::zeros(),
    }
}

/// Runs the goal task for `seconds`; returns the final distance to the goal and the smallest
/// link-obstacle distance on the way.
fn reach(model: &RobotModel, goal: Point3<f64>, params: &Params, seconds: f64) -> (f64, f64) {
    let mut data = StepData::new(model);
    let obstacles = [wall()];
    let mut q = step_support::HOME.to_vec();
    let mut clearance = f64::INFINITY;
    for _ in 0..(seconds / DT) as usize {
        let input = StepInput {
            q: &q,
            obstacles: &obstacles,
            task: Task::Goal(goal),
            params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        let out = step(model, &mut data, &input).unwrap();
        if let Some(p) = out.min_distance {
            clearance = clearance.min(p.distance);
        }
        q.iter_mut()
            .zip(&out.qdot)
            .for_each(|(qi, v)| *qi += v * DT);
    }
    ((end_effector(model, &q) - goal).norm(), clearance)
}

#[test]
fn goals_a_few_centimetres_from_a_box_are_reached() {
    let model = iiwa_with_probe();
    let mut rng = Rng::new(17);
    let fixed = Params::default();
    let plain = Params {
        goal_repulsion_exponent: 0.0,
        ..Params::default()
    };
    let (mut reached_fixed, mut reached_plain) = (0, 0);
    let cases = 10;
    for case in 0..cases {
        // 2-5 cm in front of the wall's face y = 0.3.
        let gap = rng.uniform(0.02, 0.05);
        let goal = Point3::new(rng.uniform(0.5, 0.7), 0.3 - gap, rng.uniform(0.3, 0.6));
        let (e_fixed, clearance) = reach(&model, goal, &fixed, 6.0);
        let (e_plain, _) = reach(&model, goal, &plain, 6.0);
        println!(
            "case {case}: gap {gap:.3} m: left {e_fixed:.1e} m, links >= {clearance:.3} m from \
             the wall (plain field: left {e_plain:.3} m)"
        );
        assert!(clearance > 0.0, "case {case}: a link touched the wall");
        reached_fixed += usize::from(e_fixed < 0.01);
        reached_plain += usize::from(e_plain < 0.01);
    }
    println!("reached within 1 cm: {reached_fixed}/{cases} (plain field {reached_plain}/{cases})");
    assert_eq!(reached_fixed, cases);
    assert!(
        reached_plain < cases / 2,
        "the plain field reached {reached_plain}"
    );
}

/// From `p0` away from the goal the field is the report's, bit for bit; nearer, the repulsion
/// is scaled by `sigma` but still pushes away from the box.
#[test]
fn the_field_still_repels_away_from_the_goal() {
    let model = iiwa_with_probe();
    let mut data = StepData::new(&model);
    let q = step_support::HOME.to_vec();
    let x_e = end_effector(&model, &q);
    // A box 5 cm from the end effector along -z.
    let obstacles = [Obstacle {
        shape: ObstacleShape::Box {
            half_extents: Vector3::new(0.1, 0.1, 0.05),
        },
        pose: Isometry3::translation(x_e.x, x_e.y, x_e.z - 0.1),
        velocity: Vector3::zeros(),
    }];
    let fixed = Params::default();
    let plain = Params {
        goal_repulsion_exponent: 0.0,
        // Unsaturated, so that the sums can be compared.
        max_end_effector_speed: 10.0,
        ..Params::default()
    };
    let fixed_unsaturated = Params {
        max_end_effector_speed: 10.0,
        ..fixed
    };
    let mut velocity = |goal: Point3<f64>, params: &Params| {
        let input = StepInput {
            q: &q,
            obstacles: &obstacles,
            task: Task::Goal(goal),
            params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        step(&model, &mut data, &input)
            .unwrap()
            .end_effector_velocity
    };
    // A goal 0.3 m away sideways: the report's field exactly.
    let far = x_e + Vector3::new(0.0, 0.3, 0.0);
    let plain_far = Params {
        goal_repulsion_exponent: 0.0,
        ..fixed
    };
    assert_eq!(velocity(far, &fixed), velocity(far, &plain_far));
    // A goal 5 cm away sideways: the repulsion (along +z, away from the box) is scaled by
    // sigma = (0.05 / 0.2)^2, and still pushes up.
    let near = x_e + Vector3::new(0.0, 0.05, 0.0);
    let attraction = fixed.attractive_gain * (near - x_e);
    let repulsion_plain = velocity(near, &plain) - attraction;
    let repulsion_fixed = velocity(near, &fixed_unsaturated) - attraction;
    let sigma = (0.05_f64 / 0.2).powi(2);
    assert!(repulsion_plain.z > 0.1, "{repulsion_plain}");
    assert!(
        (repulsion_fixed - sigma * repulsion_plain).norm() < 1e-12,
        "{repulsion_fixed} vs {sigma} x {repulsion_plain}"
    );
    assert!(repulsion_fixed.z > 0.0);
}
