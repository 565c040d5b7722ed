//! `ComputeJointVelocities` answers exactly what the core's `step` answers, and the robot
//! description lets a client build a valid request.

use linkavoid::{Obstacle, ObstacleShape, Params, StepData, StepInput, Task, TaskRows, Twist};
use linkavoid_proto::v1 as pb;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::common::{self, TestServer};

/// The core's obstacles for [`common::obstacles`], built here from the same numbers without the
/// service's conversion.
fn core_obstacles(messages: &[pb::Obstacle]) -> Vec<Obstacle> {
    messages
        .iter()
        .map(|m| {
            let pose = m.pose.as_ref().unwrap();
            let p = &pose.position;
            let o = &pose.orientation;
            let rotation = UnitQuaternion::from_quaternion(Quaternion::new(o[3], o[0], o[1], o[2]));
            let shape = match m.shape.as_ref().unwrap() {
                pb::obstacle::Shape::Sphere(s) => ObstacleShape::Sphere { radius: s.radius },
                pb::obstacle::Shape::Box(b) => ObstacleShape::Box {
                    half_extents: Vector3::from_column_slice(&b.half_extents),
                },
                pb::obstacle::Shape::Capsule(c) => ObstacleShape::Capsule {
                    half_length: c.half_length,
                    radius: c.radius,
                },
                pb::obstacle::Shape::Cylinder(c) => ObstacleShape::Cylinder {
                    half_length: c.half_length,
                    radius: c.radius,
                },
                pb::obstacle::Shape::Convex(c) => {
                    let points: Vec<_> = c
                        .points
                        .chunks(3)
                        .map(|p| Point3::new(p[0], p[1], p[2]))
                        .collect();
                    ObstacleShape::convex_hull("convex", &points).unwrap()
                }
            };
            Obstacle {
                shape,
                pose: Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation),
                velocity: if m.velocity.is_empty() {
                    Vector3::zeros()
                } else {
                    Vector3::from_column_slice(&m.velocity)
                },
            }
        })
        .collect()
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

/// For 0, 1 and 16 obstacles, a velocity task and a goal task, and a parameter override, every
/// number of the answer is the core's, bit for bit.
#[tokio::test]
async fn unary_answer_is_the_cores_step_bit_for_bit() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let model = linkavoid_server::iiwa14().unwrap();
    let mut cases = Vec::new();
    for n in [0, 1, 16] {
        for kind in 0..4 {
            let mut request = common::request();
            request.obstacles = common::obstacles(n);
            if kind == 2 {
                // A goal pose on a rotated, offset base with tight joint speed limits.
                request.task = Some(pb::Task {
                    kind: Some(pb::task::Kind::Pose(pb::GoalPose {
                        position: vec![1.2, -0.3, 0.7],
                        orientation: vec![0.0, 0.6, 0.0, 0.8],
                        rows: None,
                    })),
                });
                request.base_pose = Some(pb::Pose {
                    position: vec![1.0, -0.5, 0.1],
                    orientation: vec![0.0, 0.0, 0.28, 0.96],
                });
                request.joint_velocity_limits = vec![0.3];
            }
            if kind == 3 {
                request.task = Some(pb::Task {
                    kind: Some(pb::task::Kind::Twist(pb::EndEffectorTwist {
                        linear: vec![0.05, 0.0, -0.02],
                        angular: vec![0.0, 0.1, 0.2],
                        rows: Some(pb::TaskRows {
                            set: 0,
                            mask: vec![true, true, false, false, true, true],
                        }),
                    })),
                });
            }
            if kind == 1 {
                request.task = Some(pb::Task {
                    kind: Some(pb::task::Kind::Goal(pb::GoalPosition {
                        position: vec![0.4, 0.2, 0.6],
                    })),
                });
                request.params = Some(pb::Params {
                    influence_distance: Some(0.3),
                    mode: pb::AvoidanceMode::ClosestPoint as i32,
                    ..Default::default()
                });
            }
            cases.push(request);
        }
    }
    let mut statuses = std::collections::BTreeSet::new();
    for request in cases {
        let answer = client
            .compute_joint_velocities(request.clone())
            .await
            .unwrap()
            .into_inner();

        let obstacles = core_obstacles(&request.obstacles);
        let mut params = Params::default();
        let task = match request.task.as_ref().unwrap().kind.as_ref().unwrap() {
            pb::task::Kind::Velocity(v) => Task::Velocity(Vector3::from_column_slice(&v.linear)),
            pb::task::Kind::Goal(g) => {
                params.influence_distance = 0.3;
                params.mode = linkavoid::AvoidanceMode::ClosestPoint;
                Task::Goal(Point3::new(g.position[0], g.position[1], g.position[2]))
            }
            pb::task::Kind::Pose(p) => Task::Pose {
                position: Point3::from_slice(&p.position),
                orientation: UnitQuaternion::new_unchecked(Quaternion::new(
                    p.orientation[3],
                    p.orientation[0],
                    p.orientation[1],
                    p.orientation[2],
                )),
                rows: TaskRows::FULL,
            },
            pb::task::Kind::Twist(t) => Task::Twist {
                twist: Twist {
                    linear: Vector3::from_column_slice(&t.linear),
                    angular: Vector3::from_column_slice(&t.angular),
                },
                rows: TaskRows {
                    mask: [true, true, false, false, true, true],
                },
            },
        };
        let base_pose = request.base_pose.as_ref().map(|b| {
            Isometry3::from_parts(
                Translation3::new(b.position[0], b.position[1], b.position[2]),
                UnitQuaternion::from_quaternion(Quaternion::new(
                    b.orientation[3],
                    b.orientation[0],
                    b.orientation[1],
                    b.orientation[2],
                )),
            )
        });
        let mut data = StepData::new(&model);
        let expected = linkavoid::step(
            &model,
            &mut data,
            &StepInput {
                q: &request.q,
                obstacles: &obstacles,
                task,
                params: &params,
                base_pose,
                joint_velocity_limits: &request.joint_velocity_limits,
            },
        )
        .unwrap();

        assert_eq!(bits(&answer.qdot), bits(&expected.qdot));
        assert_eq!(
            bits(&answer.end_effector_angular_velocity),
            bits(expected.end_effector_angular_velocity.as_slice())
        );
        let twist = expected.end_effector_twist;
        assert_eq!(
            bits(&answer.end_effector_twist),
            bits(&[twist.linear.as_slice(), twist.angular.as_slice()].concat())
        );
        let pose = answer.end_effector_pose.as_ref().unwrap();
        let e = expected.end_effector_pose;
        assert_eq!(bits(&pose.position), bits(e.translation.vector.as_slice()));
        let r = e.rotation.quaternion();
        assert_eq!(bits(&pose.orientation), bits(&[r.i, r.j, r.k, r.w]));
        assert_eq!(answer.qdot.len(), 7);
        assert_eq!(
            bits(&answer.end_effector_velocity),
            bits(expected.end_effector_velocity.as_slice())
        );
        assert_eq!(
            answer.task_residual.to_bits(),
            expected.task_residual.to_bits()
        );
        assert_eq!(
            answer.velocity_scale.to_bits(),
            expected.velocity_scale.to_bits()
        );
        assert_eq!(
            answer.task_damping.to_bits(),
            expected.task_damping.to_bits()
        );
        assert_eq!(
            answer.avoidance_damping.to_bits(),
            expected.avoidance_damping.to_bits()
        );
        assert_eq!(answer.position_limited, expected.position_limited);
        let status = match expected.status {
            linkavoid::StepStatus::Tracking => pb::StepStatus::Tracking,
            linkavoid::StepStatus::Avoiding => pb::StepStatus::Avoiding,
            linkavoid::StepStatus::TaskSuspended => pb::StepStatus::TaskSuspended,
            linkavoid::StepStatus::Stuck => pb::StepStatus::Stuck,
            linkavoid::StepStatus::Infeasible => pb::StepStatus::Infeasible,
        };
        assert_eq!(answer.status, status as i32);
        statuses.insert(answer.status);
        match (&answer.min_distance, &expected.min_distance) {
            (None, None) => {}
            (Some(a), Some(e)) => {
                assert_eq!(a.link as usize, e.link);
                assert_eq!(a.link_name, model.links[e.link].name);
                assert_eq!(a.obstacle as usize, e.obstacle);
                assert_eq!(a.distance.to_bits(), e.distance.to_bits());
                assert_eq!(
                    bits(&a.point_on_link),
                    bits(e.point_on_link.coords.as_slice())
                );
                assert_eq!(
                    bits(&a.point_on_obstacle),
                    bits(e.point_on_obstacle.coords.as_slice())
                );
                assert_eq!(bits(&a.normal), bits(e.normal.as_slice()));
            }
            (a, e) => panic!("min_distance differs: {a:?} vs {e:?}"),
        }
        assert_eq!(answer.active_points.len(), expected.active_points.len());
        for (a, e) in answer.active_points.iter().zip(&expected.active_points) {
            let p = a.proximity.as_ref().unwrap();
            assert_eq!(p.link as usize, e.proximity.link);
            assert_eq!(p.obstacle as usize, e.proximity.obstacle);
            assert_eq!(p.distance.to_bits(), e.proximity.distance.to_bits());
            assert_eq!(
                bits(&a.desired_velocity),
                bits(e.desired_velocity.as_slice())
            );
            assert_eq!(a.weight.to_bits(), e.weight.to_bits());
        }
    }
    // The cases reach more than the obstacle-free status, so diagnostics were compared.
    assert!(statuses.len() >= 2, "statuses seen: {statuses:?}");
    server.stop().await;
}

#[tokio::test]
async fn robot_description_is_enough_to_build_a_request() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let list = client
        .list_robots(pb::ListRobotsRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(list.robots.len(), 1);
    let robot = client
        .get_robot(pb::GetRobotRequest {
            name: "iiwa14".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(robot, list.robots[0]);
    let model = linkavoid_server::iiwa14().unwrap();
    assert_eq!(robot.joints.len(), model.dof());
    for (info, joint) in robot.joints.iter().zip(&model.joints) {
        assert_eq!(info.name, joint.name);
        assert_eq!(info.lower, joint.limits.lower);
        assert_eq!(info.upper, joint.limits.upper);
        assert_eq!(info.velocity, joint.limits.velocity);
        assert!(info.lower < info.upper && info.velocity > 0.0);
    }
    assert_eq!(robot.links.len(), model.links.len());
    let ee = robot.end_effector.as_ref().unwrap();
    assert_eq!(ee.name, model.end_effector.name);
    let defaults = robot.default_params.as_ref().unwrap();
    assert_eq!(
        defaults.influence_distance,
        Some(Params::default().influence_distance)
    );
    assert_eq!(robot.max_obstacles, 256);

    // A request built from the description alone (mid-range q) is served.
    let q: Vec<f64> = robot
        .joints
        .iter()
        .map(|j| 0.5 * (j.lower + j.upper))
        .collect();
    let answer = client
        .compute_joint_velocities(pb::ComputeJointVelocitiesRequest {
            robot: robot.name.clone(),
            q,
            obstacles: vec![],
            task: Some(common::velocity_task([0.0, 0.0, 0.05])),
            params: robot.default_params,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(answer.qdot.len(), 7);
    assert_eq!(answer.status, pb::StepStatus::Tracking as i32);
    server.stop().await;
}
