//! Bytes no client library would send, straight onto HTTP/2 to the real server over a real
//! socket: undecodable protobuf, truncated gRPC frames, a call with no message. Every one is
//! `INVALID_ARGUMENT`, never `INTERNAL`; in a stream the undecodable message gets its error
//! answer and the stream goes on. Also the sizes checked before work starts and the long names
//! cut in messages.

mod common;

use linkavoid_proto::v1 as pb;
use prost::Message;

use common::{frame, raw_call, TestServer};

const STEP: &str = "/linkavoid.v1.LinkAvoidance/ComputeJointVelocities";
const STREAM: &str = "/linkavoid.v1.LinkAvoidance/StreamJointVelocities";

const INVALID_ARGUMENT: i32 = 3;
const NOT_FOUND: i32 = 5;

#[tokio::test]
async fn undecodable_protobuf_is_invalid_argument() {
    let server = TestServer::iiwa14().await;
    for (what, payload) in [
        // Field 1 (robot) with a length varint of 2^32 - 1 and one byte of it.
        (
            "a length past the end",
            vec![0x0a, 0xff, 0xff, 0xff, 0xff, 0x0f, 0x61],
        ),
        // Field 1 (robot), 2 bytes that are not UTF-8.
        (
            "a robot name that is not UTF-8",
            vec![0x0a, 0x02, 0xff, 0xfe],
        ),
        // Field 1 with wire type 7, which does not exist.
        ("an unknown wire type", vec![0x0f, 0x00]),
    ] {
        let answer = raw_call(server.address, STEP, Some(frame(&payload))).await;
        assert_eq!(answer.status, INVALID_ARGUMENT, "{what}: {answer:?}");
        assert!(answer.message.contains("decode"), "{what}: {answer:?}");
    }
}

#[tokio::test]
async fn broken_framing_is_invalid_argument() {
    let server = TestServer::iiwa14().await;
    // The frame's length says 10 bytes; 3 come, then END_STREAM.
    let mut truncated = vec![0u8, 0, 0, 0, 10];
    truncated.extend_from_slice(&[0x0a, 0x01, 0x61]);
    let answer = raw_call(server.address, STEP, Some(truncated)).await;
    assert_eq!(
        answer.status, INVALID_ARGUMENT,
        "truncated frame: {answer:?}"
    );
    // HEADERS with END_STREAM: a unary call with no request message.
    let answer = raw_call(server.address, STEP, None).await;
    assert_eq!(answer.status, INVALID_ARGUMENT, "no message: {answer:?}");
    assert!(answer.message.contains("request message"), "{answer:?}");
}

fn stream_message(sequence: u64) -> Vec<u8> {
    pb::StreamJointVelocitiesRequest {
        sequence,
        request: Some(common::request()),
    }
    .encode_to_vec()
}

#[tokio::test]
async fn a_stream_answers_an_undecodable_message_and_goes_on() {
    let server = TestServer::iiwa14().await;
    let mut body = frame(&stream_message(1));
    // Sequence 2 then a field with wire type 7: the sequence is read before the damage.
    body.extend(frame(&[0x08, 0x02, 0x0f, 0x00]));
    // Damage before any sequence number: answered with sequence 0.
    body.extend(frame(&[0x0f, 0x00]));
    body.extend(frame(&stream_message(3)));
    let answer = raw_call(server.address, STREAM, Some(body)).await;
    assert_eq!(answer.status, 0, "{answer:?}");
    let responses: Vec<pb::StreamJointVelocitiesResponse> = answer
        .messages
        .iter()
        .map(|m| pb::StreamJointVelocitiesResponse::decode(m.clone()).unwrap())
        .collect();
    use pb::stream_joint_velocities_response::Result as R;
    let summary: Vec<(u64, Option<i32>)> = responses
        .iter()
        .map(|r| match r.result.as_ref().unwrap() {
            R::Response(_) => (r.sequence, None),
            R::Error(e) => (r.sequence, Some(e.code)),
        })
        .collect();
    assert_eq!(
        summary,
        vec![
            (1, None),
            (2, Some(INVALID_ARGUMENT)),
            (0, Some(INVALID_ARGUMENT)),
            (3, None)
        ]
    );
    let R::Error(error) = responses[1].result.as_ref().unwrap() else {
        unreachable!()
    };
    assert!(error.message.contains("decode"), "{error:?}");
}

/// The stream's error for a message that does not decode said "failed to decode Protobuf
/// message: " twice (prost's text already starts with it) and was cut at 64 characters, so that
/// little of the reason was left; it now reads as the unary call's, once.
#[tokio::test]
async fn an_undecodable_message_reads_the_same_in_a_stream_and_a_unary_call() {
    const PREFIX: &str = "failed to decode Protobuf message: ";
    let server = TestServer::iiwa14().await;
    // Wire type 7, then a request whose robot name is not UTF-8: the second's reason names the
    // field within its message.
    for (unary_payload, stream_payload) in [
        (vec![0x0f, 0x00], vec![0x0f, 0x00]),
        (
            vec![0x0a, 0x02, 0xff, 0xfe],
            vec![0x12, 0x04, 0x0a, 0x02, 0xff, 0xfe],
        ),
    ] {
        let unary = raw_call(server.address, STEP, Some(frame(&unary_payload))).await;
        assert_eq!(unary.status, INVALID_ARGUMENT, "{unary:?}");
        let stream = raw_call(server.address, STREAM, Some(frame(&stream_payload))).await;
        assert_eq!(stream.status, 0, "{stream:?}");
        let response =
            pb::StreamJointVelocitiesResponse::decode(stream.messages[0].clone()).unwrap();
        let Some(pb::stream_joint_velocities_response::Result::Error(error)) = response.result
        else {
            panic!("{response:?}")
        };
        assert_eq!(error.code, INVALID_ARGUMENT, "{error:?}");
        for text in [&unary.message, &error.message] {
            assert!(text.starts_with(PREFIX), "{text}");
            assert_eq!(text.matches(PREFIX).count(), 1, "{text}");
        }
        // The stream's reason ends as the unary one does; its field path may start one message
        // further out (the stream message around the request).
        let reason = |text: &str| text.rsplit(": ").next().unwrap().to_string();
        assert_eq!(reason(&error.message), reason(&unary.message));
        assert!(error.message.len() > PREFIX.len() + 10, "{}", error.message);
    }
}

#[tokio::test]
async fn a_truncated_frame_ends_a_stream_with_invalid_argument() {
    let server = TestServer::iiwa14().await;
    let mut body = frame(&stream_message(1));
    body.extend_from_slice(&[0u8, 0, 0, 0, 50, 0x08]);
    let answer = raw_call(server.address, STREAM, Some(body)).await;
    assert_eq!(answer.messages.len(), 1, "{answer:?}");
    assert_eq!(answer.status, INVALID_ARGUMENT, "{answer:?}");
}

#[tokio::test]
async fn a_long_unknown_robot_name_is_not_found_and_cut_in_the_message() {
    let server = TestServer::iiwa14().await;
    let mut request = common::request();
    request.robot = "r".repeat(17_000);
    let answer = raw_call(server.address, STEP, Some(frame(&request.encode_to_vec()))).await;
    assert_eq!(answer.status, NOT_FOUND, "{answer:?}");
    assert!(answer.message.len() < 300, "{}", answer.message);
    assert!(answer.message.contains("17000 bytes"), "{}", answer.message);
    assert!(answer.message.contains("iiwa14"), "{}", answer.message);
}

/// Every malformed message above, and the unary ones as a stream's request, answered by the
/// hand decoder of the stream (`linkavoid_server::wire`) exactly as by prost's decoding.
#[test]
fn malformed_messages_are_answered_as_prost_answers_them() {
    let config = common::iiwa14_config();
    let service = linkavoid_server::LinkAvoidanceService::new(config.robots.clone(), config.limits);
    let as_request = |payload: &[u8]| {
        let mut m = vec![0x08, 0x04, 0x12, payload.len() as u8];
        m.extend_from_slice(payload);
        m
    };
    let mut long_name = common::request();
    long_name.robot = "r".repeat(17_000);
    let cases = [
        vec![0x08, 0x02, 0x0f, 0x00],
        vec![0x0f, 0x00],
        as_request(&[0x0a, 0xff, 0xff, 0xff, 0xff, 0x0f, 0x61]),
        as_request(&[0x0a, 0x02, 0xff, 0xfe]),
        as_request(&[0x0f, 0x00]),
        pb::StreamJointVelocitiesRequest {
            sequence: 9,
            request: Some(long_name),
        }
        .encode_to_vec(),
        stream_message(3),
    ];
    let mut hand_stream = linkavoid_server::StreamBuffers::default();
    let mut prost_stream = linkavoid_server::StreamBuffers::default();
    for payload in cases {
        let (hand, _) = service.answer_stream_payload(&payload, true, &mut hand_stream);
        let (prost, _) = service.answer_stream_payload(&payload, false, &mut prost_stream);
        assert_eq!(hand, prost, "{payload:02x?}");
    }
}
