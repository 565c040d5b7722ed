//! `ComputeJointVelocitiesBatch` answers each request exactly as `ComputeJointVelocities` does,
//! in one handler thread for small batches and split over the cores for large ones.

use linkavoid_proto::v1 as pb;

use crate::common::{self, TestServer};

/// `count` valid requests, each with its own q, obstacles and task (seeded by the index).
fn requests(count: usize) -> Vec<pb::ComputeJointVelocitiesRequest> {
    (0..count)
        .map(|i| {
            let mut request = common::request();
            let t = i as f64;
            request.q = common::Q
                .iter()
                .map(|q| q + 0.03 * (t * 0.37).sin())
                .collect();
            request.obstacles = common::obstacles(1 + i % 6);
            request.task = Some(common::velocity_task([
                0.05,
                0.01 * (t * 0.11).cos(),
                -0.02,
            ]));
            request
        })
        .collect()
}

#[tokio::test]
async fn a_batch_answers_as_single_calls_small_and_large() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    for count in [1, 64, 200] {
        let batch = requests(count);
        let response = client
            .compute_joint_velocities_batch(pb::ComputeJointVelocitiesBatchRequest {
                requests: batch.clone(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(response.results.len(), count);
        for (request, result) in batch.into_iter().zip(response.results) {
            let single = client
                .compute_joint_velocities(request)
                .await
                .unwrap()
                .into_inner();
            match result.result {
                Some(pb::batch_step_result::Result::Response(r)) => assert_eq!(r, single),
                other => panic!("expected a response, got {other:?}"),
            }
        }
    }
    server.stop().await;
}

#[tokio::test]
async fn a_refused_request_has_its_error_and_the_others_are_served() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let mut batch = requests(50);
    batch[3].q.pop();
    batch[40].robot = "nonesuch".into();
    let response = client
        .compute_joint_velocities_batch(pb::ComputeJointVelocitiesBatchRequest { requests: batch })
        .await
        .unwrap()
        .into_inner();
    for (i, result) in response.results.iter().enumerate() {
        match (&result.result, i) {
            (Some(pb::batch_step_result::Result::Error(e)), 3) => {
                assert_eq!(e.code, tonic::Code::InvalidArgument as i32);
                assert_eq!(e.message, "q: robot iiwa14 has 7 joints, got 6");
            }
            (Some(pb::batch_step_result::Result::Error(e)), 40) => {
                assert_eq!(e.code, tonic::Code::NotFound as i32);
                assert!(e.message.contains("nonesuch"), "{}", e.message);
            }
            (Some(pb::batch_step_result::Result::Response(r)), _) => {
                assert!(i != 3 && i != 40);
                assert_eq!(r.qdot.len(), 7);
            }
            (other, _) => panic!("request {i}: {other:?}"),
        }
    }
    server.stop().await;
}
