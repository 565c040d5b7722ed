//! The iiwa14 scenes of the step benchmark (`benches/step.rs`), shared with
//! `examples/step_instructions.rs`, which counts the same steps' instructions.

// Each of the two users takes what it needs of these scenes.
#![allow(dead_code)]

use linkavoid::{
    step, Obstacle, ObstacleShape, Params, RobotModel, StepData, StepInput, StepStatus, Task,
};
use nalgebra::{Isometry3, Point3, Quaternion, UnitQuaternion, Vector3};

/// The iiwa14's posture in every scene.
pub const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];

/// Spheres placed around the arm at `HOME` by a seeded generator: the first one near the
/// forearm, so that even the single-obstacle case exercises the avoidance.
pub fn obstacles(count: usize) -> Vec<Obstacle> {
    let mut state: u64 = 0x5EED_0F57_E9E9;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = vec![Obstacle::sphere(Point3::new(0.45, 0.0, 0.5), 0.05)];
    while out.len() < count {
        let center = Point3::new(
            -0.2 + 1.0 * uniform(),
            -0.6 + 1.2 * uniform(),
            0.1 + 1.0 * uniform(),
        );
        out.push(Obstacle::sphere(center, 0.03 + 0.07 * uniform()));
    }
    out
}

/// The posture of the ring scene (the service benchmark's request, `linkavoid-bench`).
pub const RING_Q: [f64; 7] = [0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0];

/// The task of the ring scene: an end-effector velocity, m/s.
pub const RING_TASK: Task = Task::Velocity(Vector3::new(0.05, 0.0, -0.02));

/// The obstacles of the service benchmark's request (`server/src/bin/linkavoid-bench.rs`,
/// `fn request`): spheres, boxes, capsules and cylinders in turn on a rising ring of radius
/// 0.45 m around the arm, each turned about z by its angle on the ring, the orientation
/// converted as the service converts it.
pub fn ring_obstacles(count: usize) -> Vec<Obstacle> {
    (0..count)
        .map(|i| {
            let a = i as f64 * 0.7;
            let shape = match i % 4 {
                0 => ObstacleShape::Sphere { radius: 0.05 },
                1 => ObstacleShape::Box {
                    half_extents: Vector3::new(0.05, 0.08, 0.03),
                },
                2 => ObstacleShape::Capsule {
                    half_length: 0.1,
                    radius: 0.03,
                },
                _ => ObstacleShape::Cylinder {
                    half_length: 0.1,
                    radius: 0.04,
                },
            };
            let q = Quaternion::new((a / 2.0).cos(), 0.0, 0.0, (a / 2.0).sin());
            let norm_squared = q.norm_squared();
            let rotation = if norm_squared == 1.0 {
                UnitQuaternion::new_unchecked(q)
            } else {
                UnitQuaternion::new_unchecked(q / norm_squared.sqrt())
            };
            let position = Vector3::new(0.45 * a.cos(), 0.45 * a.sin(), 0.3 + 0.05 * i as f64);
            Obstacle {
                shape,
                pose: Isometry3::from_parts(position.into(), rotation),
                velocity: Vector3::zeros(),
            }
        })
        .collect()
}

/// The task of the crowded scene: an end-effector velocity, m/s.
pub const CROWDED_TASK: Task = Task::Velocity(Vector3::new(0.1, 0.1, 0.0));

/// The first draw of [`crowded_scene`]'s search that fits: the ones before it were tried (a
/// search from the first draw stopped here) and are drawn but not stepped, which would cost
/// seconds, and minutes under callgrind. It also keeps the scene where it is when the step
/// changes.
const CROWDED_FIRST_FIT: usize = 40192;

/// A seeded scene of 16 obstacles around the arm (spheres, boxes, capsules) at a seeded
/// configuration where the layer's QP runs and is feasible.
pub fn crowded_scene(model: &RobotModel) -> (Vec<f64>, Vec<Obstacle>) {
    let mut state: u64 = 0xC0_FFEE;
    let mut uniform = move |lo: f64, hi: f64| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut data = StepData::new(model);
    let params = Params::default();
    for attempt in 0.. {
        let q: Vec<f64> = model
            .joints
            .iter()
            .map(|j| uniform(j.limits.lower.max(-3.0), j.limits.upper.min(3.0)))
            .collect();
        model.forward_kinematics(&q, &mut data.kinematics).unwrap();
        let obstacles: Vec<Obstacle> = (0..16)
            .map(|k| {
                let link = 1 + k % (model.links.len() - 1);
                let origin = data.kinematics.link_poses[link].translation.vector;
                let direction =
                    Vector3::new(uniform(-1.0, 1.0), uniform(-1.0, 1.0), uniform(-1.0, 1.0))
                        .normalize();
                let size = uniform(0.03, 0.08);
                let shape = match k % 3 {
                    0 => ObstacleShape::Sphere { radius: size },
                    1 => ObstacleShape::Box {
                        half_extents: Vector3::new(size, size, size),
                    },
                    _ => ObstacleShape::Capsule {
                        half_length: size,
                        radius: size,
                    },
                };
                Obstacle {
                    shape,
                    pose: Isometry3::from_parts(
                        (origin + direction * uniform(0.15, 0.3)).into(),
                        UnitQuaternion::identity(),
                    ),
                    velocity: Vector3::zeros(),
                }
            })
            .collect();
        if attempt < CROWDED_FIRST_FIT {
            continue;
        }
        let out = step(
            model,
            &mut data,
            &StepInput {
                q: &q,
                obstacles: &obstacles,
                task: CROWDED_TASK,
                params: &params,
                base_pose: None,
                joint_velocity_limits: &[],
            },
        )
        .unwrap();
        if out.safety_active && out.velocity_scale == 1.0 && out.status != StepStatus::Infeasible {
            return (q, obstacles);
        }
    }
    unreachable!()
}
