//! `FitDmp` / `RolloutDmp`: the core's DMP over the wire, stateless (the fitted DMP travels back
//! to the client and is sent with each rollout).

use linkavoid::dmp::{Coupling, Demonstration, Dmp, DmpParams, Movement};
use linkavoid_proto::v1 as pb;
use nalgebra::Point3;

use crate::common::{self, TestServer};

/// A minimum-jerk demonstration of 0.3 m along y in 1 s.
fn demonstration() -> (Vec<f64>, Vec<Point3<f64>>) {
    let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
    let positions = times
        .iter()
        .map(|&t| {
            let s = 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
            Point3::new(0.5, 0.3 * s, 0.4)
        })
        .collect();
    (times, positions)
}

#[tokio::test]
async fn fit_and_rollout_equal_the_cores() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let (times, positions) = demonstration();
    let fitted = client
        .fit_dmp(pb::FitDmpRequest {
            demonstrations: vec![pb::Demonstration {
                times: times.clone(),
                positions: positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect(),
            }],
            params: Some(pb::DmpParams {
                n_basis: 30,
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner()
        .dmp
        .unwrap();
    let params = DmpParams::with_basis(30);
    let dmp = Dmp::fit(&Demonstration::new(times, positions), &params).unwrap();
    let weights = fitted.weights.clone().unwrap();
    assert_eq!(weights.x, dmp.weights()[0]);
    assert_eq!(weights.y, dmp.weights()[1]);
    assert_eq!(weights.z, dmp.weights()[2]);

    let movement = Movement::new(Point3::new(0.5, 0.0, 0.4), Point3::new(0.5, -0.2, 0.6), 2.0);
    let rollout = client
        .rollout_dmp(pb::RolloutDmpRequest {
            dmp: Some(fitted),
            movement: Some(pb::Movement {
                start: vec![0.5, 0.0, 0.4],
                goal: vec![0.5, -0.2, 0.6],
                tau: 2.0,
            }),
            coupling: Some(pb::Coupling {
                kind: Some(pb::coupling::Kind::DynamicPotential(
                    pb::DynamicPotential::default(),
                )),
            }),
            obstacles: vec![common::sphere([0.5, -0.1, 0.5], 0.03)],
            dt: 0.002,
            steps: 1000,
        })
        .await
        .unwrap()
        .into_inner();
    let expected = dmp
        .rollout(
            &movement,
            &Coupling::dynamic_potential(),
            &[linkavoid::dmp::SphereObstacle::new(
                Point3::new(0.5, -0.1, 0.5),
                0.03,
            )],
            0.002,
            1000,
        )
        .unwrap();
    assert_eq!(rollout.times, expected.times);
    assert_eq!(rollout.times.len(), 1001);
    let flat: Vec<f64> = expected
        .positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    assert_eq!(rollout.positions, flat);
    assert_eq!(rollout.phase, expected.phase);
    let end = &rollout.positions[rollout.positions.len() - 3..];
    assert!(
        (end[1] + 0.2).abs() < 5e-3 && (end[2] - 0.6).abs() < 5e-3,
        "{end:?}"
    );
    server.stop().await;
}

#[tokio::test]
async fn a_rollout_past_the_deadline_is_deadline_exceeded() {
    // Room for the answer of 99 999 steps (8.8 MB), so that the deadline is what stops it.
    let mut config = common::iiwa14_config();
    config.limits.max_message_bytes = 16 << 20;
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let (times, positions) = demonstration();
    let fitted = client
        .fit_dmp(pb::FitDmpRequest {
            demonstrations: vec![pb::Demonstration {
                times,
                positions: positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect(),
            }],
            params: Some(pb::DmpParams {
                n_basis: 1000,
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner()
        .dmp;
    // 99 999 steps with 1000 basis functions cost seconds even in an optimised build, so a
    // 200 ms deadline always cuts the call, on a slow machine or a fast one. The rollout goes
    // straight onto HTTP/2: a tonic client's own timer reports CANCELLED when the server's
    // answer (sent at 90 % of the deadline) is a little late on a loaded machine, which is
    // why this test, through one, sometimes saw CANCELLED; what the server sends is checked.
    let request = pb::RolloutDmpRequest {
        dmp: fitted,
        movement: None,
        coupling: None,
        obstacles: vec![],
        dt: 0.000_01,
        steps: 99_999,
    };
    let started = std::time::Instant::now();
    let answer = common::raw_call_with(
        server.address,
        "/linkavoid.v1.LinkAvoidance/RolloutDmp",
        &[("grpc-timeout", "200m")],
        Some(common::frame(&prost::Message::encode_to_vec(&request))),
        std::time::Duration::ZERO,
    )
    .await;
    assert_eq!(
        answer.status,
        tonic::Code::DeadlineExceeded as i32,
        "{answer:?}"
    );
    // Answered at the deadline, not after the whole rollout.
    assert!(
        started.elapsed() < std::time::Duration::from_secs(2),
        "{:?}",
        started.elapsed()
    );
    server.stop().await;
}
