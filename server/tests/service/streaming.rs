//! `StreamJointVelocities`: one response per request, in order, tagged with its sequence
//! number; a bad message gets an error response and the stream goes on.

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::stream_joint_velocities_response::Result as Answer;
use tokio_stream::StreamExt;

use crate::common::{self, TestServer};

const MESSAGES: u64 = 10_000;
const BAD: u64 = 5_000;

#[tokio::test]
async fn stream_keeps_order_over_10000_messages_and_survives_a_bad_one() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    // q varies with the sequence number, so a response out of place would not match.
    let request_for = |sequence: u64| {
        let mut request = common::request();
        request.q[0] = -1.0 + 2.0 * sequence as f64 / MESSAGES as f64;
        if sequence == BAD {
            request.q.pop();
        }
        pb::StreamJointVelocitiesRequest {
            // Sequence numbers need not start at zero nor be dense: the server echoes them.
            sequence: 1_000_000 + 3 * sequence,
            request: Some(request),
        }
    };
    let outbound = tokio_stream::iter((0..MESSAGES).map(request_for));
    let mut inbound = client
        .stream_joint_velocities(outbound)
        .await
        .unwrap()
        .into_inner();

    let mut received = 0u64;
    let mut checked = Vec::new();
    while let Some(message) = inbound.next().await {
        let message = message.unwrap();
        assert_eq!(message.sequence, 1_000_000 + 3 * received, "out of order");
        match message.result.unwrap() {
            Answer::Error(error) => {
                assert_eq!(received, BAD, "only the bad message fails");
                assert_eq!(error.code, tonic::Code::InvalidArgument as i32);
                assert_eq!(error.message, "q: robot iiwa14 has 7 joints, got 6");
            }
            Answer::Response(response) => {
                assert_ne!(received, BAD);
                assert_eq!(response.qdot.len(), 7);
                if received % 2_500 == 1 {
                    checked.push((received, response));
                }
            }
        }
        received += 1;
    }
    assert_eq!(received, MESSAGES);

    // The stream's answers are the unary call's for the same requests.
    for (sequence, streamed) in checked {
        let unary = client
            .compute_joint_velocities(request_for(sequence).request.unwrap())
            .await
            .unwrap()
            .into_inner();
        assert_eq!(streamed, unary);
    }
    server.stop().await;
}

#[tokio::test]
async fn a_message_without_a_request_is_answered_with_an_error_and_the_stream_goes_on() {
    let server = TestServer::iiwa14().await;
    let mut client = server.client().await;
    let mut unknown_robot = common::request();
    unknown_robot.robot = "ur5".into();
    let messages = vec![
        pb::StreamJointVelocitiesRequest {
            sequence: 0,
            request: None,
        },
        pb::StreamJointVelocitiesRequest {
            sequence: 1,
            request: Some(unknown_robot),
        },
        pb::StreamJointVelocitiesRequest {
            sequence: 2,
            request: Some(common::request()),
        },
    ];
    let answers: Vec<_> = client
        .stream_joint_velocities(tokio_stream::iter(messages))
        .await
        .unwrap()
        .into_inner()
        .collect::<Result<Vec<_>, _>>()
        .await
        .unwrap();
    assert_eq!(answers.len(), 3);
    match answers[0].result.as_ref().unwrap() {
        Answer::Error(e) => {
            assert_eq!(e.code, tonic::Code::InvalidArgument as i32);
            assert!(e.message.starts_with("request: "), "{}", e.message);
        }
        other => panic!("expected an error, got {other:?}"),
    }
    match answers[1].result.as_ref().unwrap() {
        Answer::Error(e) => {
            assert_eq!(e.code, tonic::Code::NotFound as i32);
            assert!(e.message.contains("iiwa14"), "{}", e.message);
        }
        other => panic!("expected an error, got {other:?}"),
    }
    assert!(matches!(answers[2].result, Some(Answer::Response(_))));
    server.stop().await;
}
