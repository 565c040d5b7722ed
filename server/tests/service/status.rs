//! Bad requests get the right code and a message that starts with the field path; nothing a
//! client sends gives INTERNAL or stops the server.

use linkavoid_proto::v1 as pb;
use pb::obstacle::Shape;
use tonic::Code;

use crate::common::{self, TestServer};

type Mutation = Box<dyn Fn(&mut pb::ComputeJointVelocitiesRequest)>;

fn shape(request: &mut pb::ComputeJointVelocitiesRequest, shape: Shape) {
    request.obstacles[0].shape = Some(shape);
}

/// (what is wrong, how to make the request wrong, expected code, how the message must start)
fn table() -> Vec<(&'static str, Mutation, Code, &'static str)> {
    use Code::{InvalidArgument as Invalid, NotFound, ResourceExhausted};
    vec![
        (
            "short q",
            Box::new(|r| {
                r.q.pop();
            }),
            Invalid,
            "q: robot iiwa14 has 7 joints, got 6",
        ),
        (
            "long q",
            Box::new(|r| r.q.push(0.0)),
            Invalid,
            "q: robot iiwa14 has 7 joints, got 8",
        ),
        (
            "NaN in q",
            Box::new(|r| r.q[3] = f64::NAN),
            Invalid,
            "q[3]: must be finite",
        ),
        (
            "unknown robot",
            Box::new(|r| r.robot = "ur5".into()),
            NotFound,
            "robot: unknown robot 'ur5'; robots are: iiwa14",
        ),
        (
            "empty robot",
            Box::new(|r| r.robot.clear()),
            NotFound,
            "robot: unknown robot ''",
        ),
        (
            "no task",
            Box::new(|r| r.task = None),
            Invalid,
            "task: is required",
        ),
        (
            "empty task",
            Box::new(|r| r.task = Some(pb::Task { kind: None })),
            Invalid,
            "task: is required",
        ),
        (
            "2-vector task",
            Box::new(|r| {
                r.task = Some(common::velocity_task([0.0; 3])).map(|mut t| {
                    if let Some(pb::task::Kind::Velocity(v)) = &mut t.kind {
                        v.linear.pop();
                    }
                    t
                })
            }),
            Invalid,
            "task.velocity.linear: must have 3 values",
        ),
        (
            "infinite task speed",
            Box::new(|r| r.task = Some(common::velocity_task([f64::INFINITY, 0.0, 0.0]))),
            Invalid,
            "task.velocity.linear[0]: must be finite",
        ),
        (
            "NaN goal",
            Box::new(|r| {
                r.task = Some(pb::Task {
                    kind: Some(pb::task::Kind::Goal(pb::GoalPosition {
                        position: vec![0.3, 0.1, f64::NAN],
                    })),
                })
            }),
            Invalid,
            "task.goal.position[2]: must be finite",
        ),
        (
            "negative radius",
            Box::new(|r| {
                r.obstacles = common::obstacles(3);
                r.obstacles.push(common::sphere([0.0, 0.0, 1.0], -0.1));
            }),
            Invalid,
            "obstacles[3].sphere.radius: must be positive, got -0.1",
        ),
        (
            "no shape",
            Box::new(|r| r.obstacles[0].shape = None),
            Invalid,
            "obstacles[0].shape: is required",
        ),
        (
            "box with 2 sizes",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Box(pb::Box {
                        half_extents: vec![0.1, 0.1],
                    }),
                )
            }),
            Invalid,
            "obstacles[0].box.half_extents: must have 3 values",
        ),
        (
            "flat box",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Box(pb::Box {
                        half_extents: vec![0.1, 0.0, 0.1],
                    }),
                )
            }),
            Invalid,
            "obstacles[0].box.half_extents[1]: must be positive",
        ),
        (
            "negative capsule",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Capsule(pb::Capsule {
                        half_length: -0.1,
                        radius: 0.1,
                    }),
                )
            }),
            Invalid,
            "obstacles[0].capsule.half_length: must not be negative",
        ),
        (
            "zero cylinder radius",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Cylinder(pb::Cylinder {
                        half_length: 0.1,
                        radius: 0.0,
                    }),
                )
            }),
            Invalid,
            "obstacles[0].cylinder.radius: must be positive",
        ),
        (
            "3 convex points",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Convex(pb::ConvexPoints {
                        points: vec![0.0; 9],
                    }),
                )
            }),
            Invalid,
            "obstacles[0].convex.points: a convex hull needs at least 4 points",
        ),
        (
            "convex not in triples",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Convex(pb::ConvexPoints {
                        points: vec![0.0; 13],
                    }),
                )
            }),
            Invalid,
            "obstacles[0].convex.points: must hold [x, y, z] triples",
        ),
        (
            "flat convex",
            Box::new(|r| {
                shape(
                    r,
                    Shape::Convex(pb::ConvexPoints {
                        points: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0],
                    }),
                )
            }),
            Invalid,
            "obstacles[0].convex.points: ",
        ),
        (
            "2-vector position",
            Box::new(|r| r.obstacles[0].pose.as_mut().unwrap().position = vec![0.0, 1.0]),
            Invalid,
            "obstacles[0].pose.position: must have 3 values",
        ),
        (
            "zero quaternion",
            Box::new(|r| r.obstacles[0].pose.as_mut().unwrap().orientation = vec![0.0; 4]),
            Invalid,
            "obstacles[0].pose.orientation: must be a non-zero quaternion",
        ),
        (
            "3-value quaternion",
            Box::new(|r| r.obstacles[0].pose.as_mut().unwrap().orientation = vec![0.0, 0.0, 1.0]),
            Invalid,
            "obstacles[0].pose.orientation: must have 4 values",
        ),
        (
            "NaN velocity",
            Box::new(|r| r.obstacles[0].velocity = vec![0.0, f64::NAN, 0.0]),
            Invalid,
            "obstacles[0].velocity[1]: must be finite",
        ),
        (
            "negative influence distance",
            Box::new(|r| {
                r.params = Some(pb::Params {
                    influence_distance: Some(-1.0),
                    ..Default::default()
                })
            }),
            Invalid,
            "params.influence_distance: must be positive",
        ),
        (
            "critical beyond influence",
            Box::new(|r| {
                r.params = Some(pb::Params {
                    critical_distance: Some(0.5),
                    ..Default::default()
                })
            }),
            Invalid,
            "params.critical_distance: must be below",
        ),
        (
            "NaN damping",
            Box::new(|r| {
                r.params = Some(pb::Params {
                    damping: Some(f64::NAN),
                    ..Default::default()
                })
            }),
            Invalid,
            "params.damping: must be finite",
        ),
        (
            "unknown mode",
            Box::new(|r| {
                r.params = Some(pb::Params {
                    mode: 9,
                    ..Default::default()
                })
            }),
            Invalid,
            "params.mode: unknown value 9",
        ),
        (
            "too many obstacles",
            Box::new(|r| r.obstacles = common::obstacles(257)),
            ResourceExhausted,
            "obstacles: 257 obstacles, the limit is 256",
        ),
    ]
}

#[tokio::test]
async fn bad_requests_get_their_code_and_name_their_field() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let cases = table();
    assert!(cases.len() >= 15);
    for (what, mutate, code, start) in cases {
        let mut request = common::request();
        mutate(&mut request);
        let status = client
            .compute_joint_velocities(request)
            .await
            .expect_err(what);
        assert_eq!(status.code(), code, "{what}: {status:?}");
        assert!(
            status.message().starts_with(start),
            "{what}: message '{}' should start with '{start}'",
            status.message()
        );
    }
    // The server is still serving.
    client
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    server.stop().await;
}

#[tokio::test]
async fn other_calls_name_their_fields_too() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let status = client
        .get_robot(pb::GetRobotRequest { name: "ur5".into() })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::NotFound);
    assert_eq!(
        status.message(),
        "name: unknown robot 'ur5'; robots are: iiwa14"
    );

    let status = client
        .rollout_dmp(pb::RolloutDmpRequest {
            dt: 0.01,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status.message().starts_with("dmp: is required"),
        "{}",
        status.message()
    );

    let status = client
        .fit_dmp(pb::FitDmpRequest {
            demonstrations: vec![pb::Demonstration {
                times: vec![0.0, 1.0],
                positions: vec![0.0; 5],
            }],
            params: None,
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status
            .message()
            .starts_with("demonstrations[0].positions: "),
        "{}",
        status.message()
    );
    server.stop().await;
}

#[tokio::test]
async fn a_message_over_the_size_limit_is_resource_exhausted() {
    let mut config = common::iiwa14_config();
    config.limits.max_message_bytes = 4096;
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let mut request = common::request();
    request.obstacles = common::obstacles(100);
    let status = client.compute_joint_velocities(request).await.unwrap_err();
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    client
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    server.stop().await;
}

#[tokio::test]
async fn past_the_concurrency_limit_calls_are_resource_exhausted() {
    let mut config = common::iiwa14_config();
    config.limits.max_concurrent_requests = 1;
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    // A rollout of some 100 ms (10 000 steps, 1000 basis functions) holds the only slot.
    let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    let dmp = client
        .fit_dmp(pb::FitDmpRequest {
            demonstrations: vec![pb::Demonstration { times, positions }],
            params: Some(pb::DmpParams {
                n_basis: 1000,
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner()
        .dmp;
    let mut long = server.client().await;
    let rollout = tokio::spawn(async move {
        long.rollout_dmp(pb::RolloutDmpRequest {
            dmp,
            movement: None,
            coupling: None,
            obstacles: vec![],
            dt: 1e-5,
            steps: 10_000,
        })
        .await
    });
    // Until the rollout holds the slot, steps pass; then they are refused.
    let status = loop {
        match client.compute_joint_velocities(common::request()).await {
            Ok(_) => tokio::time::sleep(std::time::Duration::from_millis(5)).await,
            Err(status) => break status,
        }
    };
    assert_eq!(status.code(), Code::ResourceExhausted);
    assert!(
        status.message().starts_with("server busy"),
        "{}",
        status.message()
    );
    // The slot comes back when the rollout ends.
    rollout.await.unwrap().unwrap();
    client
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    server.stop().await;
}

/// A tiny seeded generator (xorshift64*), so the fuzz below is reproducible without a crate.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn value(&mut self) -> f64 {
        match self.next() % 8 {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => -1.0,
            3 => 0.0,
            4 => 1e300,
            _ => (self.next() % 2000) as f64 / 1000.0 - 1.0,
        }
    }
    fn values(&mut self, max: u64) -> Vec<f64> {
        (0..self.next() % max).map(|_| self.value()).collect()
    }
}

/// Seeded random requests, most of them bad in several ways at once: none gives INTERNAL or
/// an unknown code, and the server keeps serving.
#[tokio::test]
async fn random_bad_requests_never_give_internal() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let mut rng = Rng(0x5EED_1234_ABCD);
    let mut refused = 0;
    for _ in 0..300 {
        let mut request = common::request();
        request.q = rng.values(9);
        request.obstacles = (0..rng.next() % 4)
            .map(|i| {
                let shape = match rng.next() % 6 {
                    0 => Shape::Sphere(pb::Sphere {
                        radius: rng.value(),
                    }),
                    1 => Shape::Box(pb::Box {
                        half_extents: rng.values(5),
                    }),
                    2 => Shape::Capsule(pb::Capsule {
                        half_length: rng.value(),
                        radius: rng.value(),
                    }),
                    3 => Shape::Cylinder(pb::Cylinder {
                        half_length: rng.value(),
                        radius: rng.value(),
                    }),
                    4 => Shape::Convex(pb::ConvexPoints {
                        points: rng.values(20),
                    }),
                    _ => return common::sphere([0.3, 0.0, 0.5 + i as f64 * 0.1], 0.05),
                };
                pb::Obstacle {
                    shape: Some(shape),
                    pose: Some(pb::Pose {
                        position: rng.values(5),
                        orientation: rng.values(6),
                    }),
                    velocity: rng.values(5),
                }
            })
            .collect();
        if rng.next().is_multiple_of(2) {
            request.task = Some(pb::Task {
                kind: Some(pb::task::Kind::Goal(pb::GoalPosition {
                    position: rng.values(5),
                })),
            });
        }
        if rng.next().is_multiple_of(2) {
            request.params = Some(pb::Params {
                influence_distance: Some(rng.value()),
                damping: Some(rng.value()),
                mode: (rng.next() % 4) as i32,
                ..Default::default()
            });
        }
        match client.compute_joint_velocities(request).await {
            Ok(answer) => {
                let answer = answer.into_inner();
                assert!(answer.qdot.iter().all(|v| v.is_finite()));
            }
            Err(status) => {
                assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
                assert!(status.message().contains(": "), "{status:?}");
                refused += 1;
            }
        }
    }
    assert!(
        refused > 100,
        "the fuzz should mostly produce bad requests: {refused}"
    );
    client
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    server.stop().await;
}
