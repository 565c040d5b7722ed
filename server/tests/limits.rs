//! Sizes refused before any work starts, on the real server over a real socket: a rollout
//! whose answer would not fit the message limit is `RESOURCE_EXHAUSTED` naming `steps` and the
//! most it may be, and one at that most is answered.

mod common;

use linkavoid_proto::v1 as pb;

use common::TestServer;

async fn fitted_dmp(
    client: &mut linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient<
        tonic::transport::Channel,
    >,
) -> pb::Dmp {
    let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    client
        .fit_dmp(pb::FitDmpRequest {
            demonstrations: vec![pb::Demonstration { times, positions }],
            params: None,
        })
        .await
        .unwrap()
        .into_inner()
        .dmp
        .unwrap()
}

fn rollout(dmp: &pb::Dmp, steps: u32) -> pb::RolloutDmpRequest {
    pb::RolloutDmpRequest {
        dmp: Some(dmp.clone()),
        movement: None,
        coupling: None,
        obstacles: vec![],
        dt: 1e-5,
        steps,
    }
}

#[tokio::test]
async fn a_rollout_too_large_to_send_is_refused_before_it_runs() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let dmp = fitted_dmp(&mut client).await;
    // 99 999 steps are under the 100 000 samples limit, but their answer (8.8 MB) is over
    // the 4 MiB message limit.
    let status = client.rollout_dmp(rollout(&dmp, 99_999)).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::ResourceExhausted, "{status:?}");
    assert!(
        status
            .message()
            .starts_with("steps: 99999 exceeds the limit of "),
        "{status:?}"
    );
    let most: u32 = status
        .message()
        .rsplit(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // 88 bytes a sample in 4 MiB.
    assert!((47_000..47_700).contains(&most), "{most}");
    let answer = client.rollout_dmp(rollout(&dmp, most)).await.unwrap();
    assert_eq!(answer.into_inner().times.len(), most as usize + 1);
    let status = client
        .rollout_dmp(rollout(&dmp, most + 1))
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::ResourceExhausted, "{status:?}");
    server.stop().await;
}

/// Issue 12 item 7: a size so large that the step's arithmetic overflows is refused naming the
/// field it was given in. The core's `Obstacle::validate` checks sizes for being finite and
/// positive only, so 1e308 passes and the overflow surfaces later as a NaN under another name;
/// the bound belongs to the core's validation (one copy of the rule), not here.
#[tokio::test]
async fn a_huge_capsule_is_refused_naming_its_half_length() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let mut request = common::request();
    request.obstacles = vec![pb::Obstacle {
        shape: Some(pb::obstacle::Shape::Capsule(pb::Capsule {
            half_length: 1e308,
            radius: 0.05,
        })),
        pose: None,
        velocity: vec![],
    }];
    let status = client.compute_joint_velocities(request).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
    assert!(
        status
            .message()
            .starts_with("obstacles[0].capsule.half_length"),
        "{status:?}"
    );
    assert!(status.message().len() < 200, "{status:?}");
}

/// Issue 12 item 7, the DMP: `alpha_z = 1e308` passes the core's `DmpParams::validate`
/// (finite, positive) and the fit's weights overflow; the error must name `params.alpha_z`.
#[tokio::test]
async fn a_huge_alpha_z_is_refused_naming_it() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    let status = client
        .fit_dmp(pb::FitDmpRequest {
            demonstrations: vec![pb::Demonstration { times, positions }],
            params: Some(pb::DmpParams {
                alpha_z: Some(1e308),
                ..Default::default()
            }),
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
    assert!(status.message().starts_with("params.alpha_z"), "{status:?}");
    assert!(status.message().len() < 200, "{status:?}");
}

#[tokio::test]
async fn huge_numbers_are_printed_short() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let mut request = common::request();
    request.obstacles[0].shape = Some(pb::obstacle::Shape::Box(pb::Box {
        half_extents: vec![0.1, -1e308, 0.1],
    }));
    let status = client.compute_joint_velocities(request).await.unwrap_err();
    assert_eq!(
        status.message(),
        "obstacles[0].box.half_extents[1]: must be positive, got -1e308"
    );
    let dmp = fitted_dmp(&mut client).await;
    let mut bad_dt = rollout(&dmp, 10);
    bad_dt.dt = -1e300;
    let status = client.rollout_dmp(bad_dt).await.unwrap_err();
    assert_eq!(status.message(), "dt: must be positive, got -1e300");
}

#[tokio::test]
async fn a_huge_convex_obstacle_is_refused_before_its_hull_is_built() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let mut request = common::request();
    // 170 000 points on a sphere: a hull of seconds.
    let points: Vec<f64> = (0..170_000)
        .flat_map(|i| {
            let (a, b) = (f64::from(i) * 0.618_034, f64::from(i) * 0.001);
            [
                0.5 + 0.1 * a.cos() * b.sin(),
                0.1 * a.sin() * b.sin(),
                0.5 + 0.1 * b.cos(),
            ]
        })
        .collect();
    request.obstacles = vec![pb::Obstacle {
        shape: Some(pb::obstacle::Shape::Convex(pb::ConvexPoints { points })),
        pose: None,
        velocity: vec![],
    }];
    let status = client.compute_joint_velocities(request).await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::ResourceExhausted, "{status:?}");
    assert_eq!(
        status.message(),
        "obstacles[].convex.points: 170000 exceeds the limit of 1024"
    );
}

/// A batch's answer counts against the unsent-answer budget as a rollout's does: one larger
/// than the connection's share is `RESOURCE_EXHAUSTED` naming the budget, a smaller one is
/// answered, and the budget comes back once it is sent (the same batch again is answered).
#[tokio::test]
async fn a_batch_answer_counts_against_the_unsent_answer_budget() {
    let mut config = common::iiwa14_config();
    config.limits.max_unsent_answer_bytes_per_connection = 64 * 1024;
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let batch = |count: usize| pb::ComputeJointVelocitiesBatchRequest {
        requests: vec![common::request(); count],
    };
    let small = client
        .compute_joint_velocities_batch(batch(8))
        .await
        .unwrap();
    let one = prost::Message::encoded_len(&small.get_ref().results[0]);
    // Enough requests for twice the budget.
    let count = 2 * 64 * 1024 / one + 1;
    let status = client
        .compute_joint_velocities_batch(batch(count))
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::ResourceExhausted, "{status:?}");
    assert!(
        status
            .message()
            .ends_with("bytes of answers not yet read by this connection; the limit is 65536"),
        "{status:?}"
    );
    for _ in 0..3 {
        let answer = client
            .compute_joint_velocities_batch(batch(8))
            .await
            .unwrap();
        assert_eq!(answer.get_ref().results.len(), 8);
    }
}
