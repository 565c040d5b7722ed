//! Deadlines: a call not answered by its client's deadline gets `DEADLINE_EXCEEDED`, never the
//! `CANCELLED` tonic's own timer gives. The calls go straight onto HTTP/2, so that what is
//! checked is what the server sent (a tonic client reports its own timer's expiry as
//! `CANCELLED` before any answer arrives).

use std::time::Duration;

use prost::Message;

use crate::common::{self, frame, raw_call_with, TestServer};

const STEP: &str = "/linkavoid.v1.LinkAvoidance/ComputeJointVelocities";
const OK: i32 = 0;
const DEADLINE_EXCEEDED: i32 = 4;

fn step_body() -> Vec<u8> {
    frame(&common::request().encode_to_vec())
}

#[tokio::test]
async fn a_step_whose_message_arrives_after_its_deadline_is_deadline_exceeded() {
    // The symptom: tonic's server timer answered CANCELLED ("Timeout expired") while the
    // handler still waited for the request's message.
    let server = TestServer::iiwa14().await;
    let answer = raw_call_with(
        server.address,
        STEP,
        &[("grpc-timeout", "5m")],
        Some(step_body()),
        Duration::from_millis(100),
    )
    .await;
    assert_eq!(answer.status, DEADLINE_EXCEEDED, "{answer:?}");
    assert!(answer.message.contains("deadline"), "{answer:?}");
    server.stop().await;
}

#[tokio::test]
async fn a_step_whose_deadline_passed_on_arrival_is_deadline_exceeded() {
    let server = TestServer::iiwa14().await;
    for timeout in ["0n", "1n", "1u"] {
        let answer = raw_call_with(
            server.address,
            STEP,
            &[("grpc-timeout", timeout)],
            Some(step_body()),
            Duration::ZERO,
        )
        .await;
        assert_eq!(answer.status, DEADLINE_EXCEEDED, "{timeout}: {answer:?}");
    }
    server.stop().await;
}

#[tokio::test]
async fn a_step_within_its_deadline_is_answered() {
    let server = TestServer::iiwa14().await;
    let answer = raw_call_with(
        server.address,
        STEP,
        &[("grpc-timeout", "10S")],
        Some(step_body()),
        Duration::from_millis(20),
    )
    .await;
    assert_eq!(answer.status, OK, "{answer:?}");
    assert_eq!(answer.messages.len(), 1, "{answer:?}");
    // And through a tonic client with a deadline, the same.
    let mut client = server.client().await;
    let mut request = tonic::Request::new(common::request());
    request.set_timeout(Duration::from_secs(10));
    client.compute_joint_velocities(request).await.unwrap();
    server.stop().await;
}
