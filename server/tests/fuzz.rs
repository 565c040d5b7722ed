//! Seeded byte-mutation fuzzing of request decoding and conversion: valid encoded requests
//! (a step with every obstacle kind and every parameter set, a DMP fit, a rollout) have bytes
//! flipped, inserted, deleted and overwritten with boundary values, then go through prost's
//! decoding and the service's handlers (conversion, validation, the core). No input may panic,
//! give `INTERNAL`, or answer with a non-finite number.
//!
//! The normal suite runs a few thousand cases per message; the long run is
//! `LINKAVOID_FUZZ_CASES=1000000 cargo test --release -p linkavoid-server --test fuzz -- --ignored`.

mod common;

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_server::LinkAvoidance;
use linkavoid_server::{LinkAvoidanceService, StreamBuffers};
use prost::Message;

/// xorshift64*: reproducible without a crate.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Bytes that hit edge cases of the wire format and of f64.
const SPECIAL: [&[u8]; 8] = [
    &[0xff, 0xff, 0xff, 0xff, 0x0f],
    &[0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x7f], // +inf
    &[0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf8, 0x7f], // NaN
    &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xef, 0x7f], // f64::MAX
    &[0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // subnormal
    &[0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x01],
    &[0x0f],
    &[0x00],
];

fn mutate(rng: &mut Rng, seed: &[u8]) -> Vec<u8> {
    let mut bytes = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(bytes.len() + 1);
        match rng.below(5) {
            0 if at < bytes.len() => bytes[at] ^= 1 << rng.below(8),
            1 if at < bytes.len() => bytes[at] = rng.next() as u8,
            2 => bytes.insert(at, rng.next() as u8),
            3 if at < bytes.len() => {
                let end = (at + 1 + rng.below(8)).min(bytes.len());
                bytes.drain(at..end);
            }
            _ => {
                let special = SPECIAL[rng.below(SPECIAL.len())];
                let end = (at + special.len()).min(bytes.len());
                bytes.splice(at..end, special.iter().copied());
            }
        }
    }
    bytes
}

fn step_seed() -> Vec<u8> {
    let mut request = common::request();
    request.obstacles = common::obstacles(5);
    request.params = Some(pb::Params {
        influence_distance: Some(0.3),
        link_gain: Some(2e-5),
        max_repulsion_speed: Some(0.5),
        ..Default::default()
    });
    request.encode_to_vec()
}

fn demonstration() -> pb::Demonstration {
    let times: Vec<f64> = (0..=20).map(|i| f64::from(i) * 0.05).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    pb::Demonstration { times, positions }
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// `cases` mutations of each seed through the handlers; returns how many decoded.
async fn run(cases: usize, seed: u64) -> usize {
    let config = common::iiwa14_config();
    let service = LinkAvoidanceService::new(config.robots.clone(), config.limits);
    let step = step_seed();
    let fit = pb::FitDmpRequest {
        demonstrations: vec![demonstration()],
        params: Some(pb::DmpParams {
            n_basis: 10,
            ..Default::default()
        }),
    };
    let dmp = service
        .fit_dmp(tonic::Request::new(fit.clone()))
        .await
        .unwrap()
        .into_inner()
        .dmp;
    let rollout = pb::RolloutDmpRequest {
        dmp,
        movement: None,
        coupling: Some(pb::Coupling::default()),
        obstacles: vec![common::sphere([0.5, 0.15, 0.4], 0.05)],
        dt: 0.01,
        steps: 50,
    }
    .encode_to_vec();
    let fit = fit.encode_to_vec();

    let mut rng = Rng(seed);
    let mut decoded = 0;
    let check = |what: &str, bytes: &[u8], status: &tonic::Status| {
        assert_ne!(
            status.code(),
            tonic::Code::Internal,
            "{what} {bytes:02x?}: {status:?}"
        );
    };
    for _ in 0..cases {
        let bytes = mutate(&mut rng, &step);
        if let Ok(request) = pb::ComputeJointVelocitiesRequest::decode(bytes.as_slice()) {
            decoded += 1;
            match service
                .compute_joint_velocities(tonic::Request::new(request))
                .await
            {
                Ok(answer) => {
                    let answer = answer.into_inner();
                    assert!(all_finite(&answer.qdot), "step {bytes:02x?}: {answer:?}");
                }
                Err(status) => check("step", &bytes, &status),
            }
        }
        let bytes = mutate(&mut rng, &fit);
        if let Ok(request) = pb::FitDmpRequest::decode(bytes.as_slice()) {
            decoded += 1;
            match service.fit_dmp(tonic::Request::new(request)).await {
                Ok(answer) => {
                    let weights = answer.into_inner().dmp.unwrap().weights.unwrap();
                    for axis in [&weights.x, &weights.y, &weights.z] {
                        assert!(all_finite(axis), "fit {bytes:02x?}");
                    }
                }
                Err(status) => check("fit", &bytes, &status),
            }
        }
        let bytes = mutate(&mut rng, &rollout);
        if let Ok(request) = pb::RolloutDmpRequest::decode(bytes.as_slice()) {
            decoded += 1;
            match service.rollout_dmp(tonic::Request::new(request)).await {
                Ok(answer) => {
                    let answer = answer.into_inner();
                    assert!(all_finite(&answer.positions), "rollout {bytes:02x?}");
                }
                Err(status) => check("rollout", &bytes, &status),
            }
        }
    }
    decoded
}

#[tokio::test]
async fn mutated_requests_never_panic_nor_give_internal_nor_nan() {
    let cases = 8000;
    let decoded = run(cases, 0x5eed_1234_abcd_0001).await;
    // Many mutations still decode (to something wrong), so the handlers were exercised.
    assert!(decoded > cases / 2, "{decoded} of {} decoded", 3 * cases);
}

#[tokio::test]
#[ignore = "long run: LINKAVOID_FUZZ_CASES (default 200 000) cases per message"]
async fn long_fuzz_run() {
    let cases = std::env::var("LINKAVOID_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200_000);
    let seed = std::env::var("LINKAVOID_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x5eed_0000_0000_0002);
    let decoded = run(cases, seed).await;
    eprintln!("{cases} cases per message, {decoded} decoded, seed {seed}");
}

/// Stream messages the hand decoder (`linkavoid_server::wire`) must answer as prost does: every
/// task kind, rows as a set and as a mask, parameters, a base pose, velocity limits, obstacles
/// of the four shapes it decodes (4 obstacles, so that the 5th, convex, is in one seed only).
fn stream_seeds() -> Vec<Vec<u8>> {
    request_seeds()
        .into_iter()
        .enumerate()
        .map(|(i, request)| {
            pb::StreamJointVelocitiesRequest {
                sequence: 7 + i as u64,
                request: Some(request),
            }
            .encode_to_vec()
        })
        .collect()
}

/// The requests of [`stream_seeds`].
fn request_seeds() -> Vec<pb::ComputeJointVelocitiesRequest> {
    let twist = pb::Task {
        kind: Some(pb::task::Kind::Twist(pb::EndEffectorTwist {
            linear: vec![0.05, 0.0, -0.02],
            angular: vec![0.0, 0.1, 0.0],
            rows: Some(pb::TaskRows {
                set: 0,
                mask: vec![true, true, true, false, false, true],
            }),
        })),
    };
    let pose = pb::Task {
        kind: Some(pb::task::Kind::Pose(pb::GoalPose {
            position: vec![0.5, 0.1, 0.6],
            orientation: vec![0.0, 1.0, 0.0, 0.0],
            rows: Some(pb::TaskRows {
                set: pb::TaskRowSet::Position as i32,
                mask: vec![],
            }),
        })),
    };
    let goal = pb::Task {
        kind: Some(pb::task::Kind::Goal(pb::GoalPosition {
            position: vec![0.5, 0.1, 0.6],
        })),
    };
    let base = |mut r: pb::ComputeJointVelocitiesRequest| {
        r.obstacles = common::obstacles(4);
        r
    };
    let requests = [
        base(common::request()),
        pb::ComputeJointVelocitiesRequest {
            task: Some(twist),
            params: Some(pb::Params {
                influence_distance: Some(0.3),
                mode: pb::AvoidanceMode::ClosestPoint as i32,
                safety_layer: Some(false),
                damper_gain: Some(1.5),
                ..Default::default()
            }),
            base_pose: Some(pb::Pose {
                position: vec![0.1, 0.0, 0.05],
                orientation: vec![0.0, 0.0, 0.0998, 0.995],
            }),
            ..base(common::request())
        },
        pb::ComputeJointVelocitiesRequest {
            task: Some(pose),
            joint_velocity_limits: vec![1.0],
            ..base(common::request())
        },
        pb::ComputeJointVelocitiesRequest {
            task: Some(goal),
            joint_velocity_limits: vec![1.0, 1.0, 1.2, 1.0, 2.0, 2.0, 2.0],
            obstacles: common::obstacles(5),
            ..common::request()
        },
    ];
    requests.to_vec()
}

/// Encodings prost takes that no client library writes, and near misses it refuses: each must
/// be answered by the hand decoder exactly as prost's decoding answers it.
fn unusual_stream_messages() -> Vec<Vec<u8>> {
    let request = common::request().encode_to_vec();
    let message = |request: &[u8]| {
        let mut m = vec![0x08, 0x05, 0x12];
        prost::encoding::encode_varint(request.len() as u64, &mut m);
        m.extend_from_slice(request);
        m
    };
    let with = |extra: &[u8]| {
        let mut r = request.clone();
        r.extend_from_slice(extra);
        message(&r)
    };
    let sphere_at = |fields: &[u8]| {
        // obstacles (3) { sphere (1) { fields } }
        let mut obstacle = vec![0x0a, fields.len() as u8];
        obstacle.extend_from_slice(fields);
        let mut r = vec![0x1a, obstacle.len() as u8];
        r.extend_from_slice(&obstacle);
        r
    };
    let f64s = |v: f64| v.to_le_bytes().to_vec();
    let mut cases = vec![
        // The request twice: prost merges the second into the first (q has 14 values then).
        {
            let mut m = message(&request);
            let second = message(&request);
            m.extend_from_slice(&second[2..]);
            m
        },
        // q unpacked, one value per field, 7 times.
        {
            let mut r: Vec<u8> = Vec::new();
            pb::ComputeJointVelocitiesRequest {
                q: vec![],
                ..common::request()
            }
            .encode(&mut r)
            .unwrap();
            for q in common::Q {
                r.push(0x11);
                r.extend_from_slice(&q.to_le_bytes());
            }
            message(&r)
        },
        // The task again, as a goal: the oneof member is replaced.
        with(&[0x22, 0x1d, 0x12, 0x1b, 0x0a, 0x19, 24]),
        // An unknown field of every wire type, and an unknown field 2 in a sphere.
        with(&[
            0xf8, 0x01, 0x05, 0x81, 0x02, 0, 0, 0, 0, 0, 0, 0, 0, 0x8a, 0x02, 0x01, 0x00,
        ]),
        with(&sphere_at(&[
            0x09, 0, 0, 0, 0, 0, 0, 0xb8, 0x3f, 0x10, 0x01,
        ])),
        with(&sphere_at(&[0x15, 0, 0, 0, 0])),
        // A group (prost skips it; the hand decoder leaves it to prost).
        with(&[0xfb, 0x01, 0x08, 0x01, 0xfc, 0x01]),
        // An end group with no start.
        with(&[0xfc, 0x01]),
        // Wire types that do not match the field: q as a varint, the robot as fixed64.
        with(&[0x10, 0x01]),
        with(&[0x09, 0, 0, 0, 0, 0, 0, 0, 0]),
        // A sphere's radius as a varint; a radius then a NaN radius (the last wins).
        with(&sphere_at(&[0x08, 0x01])),
        with(&sphere_at(&{
            let mut f = vec![0x09];
            f.extend(f64s(0.1));
            f.push(0x09);
            f.extend(f64s(f64::NAN));
            f
        })),
        // A box of 4 half extents, a twist of 4 angular values, a pose of 5 orientation values.
        with(&[
            0x1a, 0x24, 0x12, 0x22, 0x0a, 0x20, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0, 0, 0, 0, 0, 0,
            0xf0, 0x3f, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f,
        ]),
        {
            let mut r = common::request();
            r.task = Some(pb::Task {
                kind: Some(pb::task::Kind::Twist(pb::EndEffectorTwist {
                    linear: vec![0.0; 3],
                    angular: vec![0.0; 4],
                    rows: None,
                })),
            });
            message(&r.encode_to_vec())
        },
        {
            let mut r = common::request();
            r.obstacles[0].pose.as_mut().unwrap().orientation = vec![0.0, 0.0, 0.0, 1.0, 0.0];
            message(&r.encode_to_vec())
        },
        // A packed field whose length is not a multiple of 8.
        with(&[0x12, 0x03, 0, 0, 0]),
        // More obstacles than the server takes.
        {
            let mut r = common::request();
            r.obstacles = vec![common::sphere([0.6, 0.0, 0.2], 0.01); 300];
            message(&r.encode_to_vec())
        },
        // No request; a request with no task; an empty message.
        vec![0x08, 0x09],
        message(
            &pb::ComputeJointVelocitiesRequest {
                task: None,
                ..common::request()
            }
            .encode_to_vec(),
        ),
        vec![],
        // The sequence as fixed64; a sequence of 10 bytes; a varint of 11 bytes.
        {
            let mut m = vec![0x09, 1, 0, 0, 0, 0, 0, 0, 0];
            m.extend(message(&request));
            m
        },
        {
            let mut m = vec![
                0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01,
            ];
            m.extend(&message(&request)[2..]);
            m
        },
        vec![
            0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01,
        ],
        // Field number 0; a key past u32.
        vec![0x00, 0x01],
        vec![0x80, 0x80, 0x80, 0x80, 0x80, 0x01, 0x00],
    ];
    // An unknown robot, and a name that is not UTF-8.
    let mut r = common::request();
    r.robot = "no-such-arm".into();
    cases.push(message(&r.encode_to_vec()));
    cases.push(with(&[0x0a, 0x02, 0xff, 0xfe]));
    cases
}

/// The hand decoder and encoder against prost on the same bytes, for the stream and the unary
/// call: identical answers, byte for byte, on the seeds, on unusual encodings, and on seeded mutations of the seeds (valid,
/// invalid and undecodable). Returns how many the hand decoder took, and how many prost
/// decoded.
fn hand_and_prost_agree(cases: usize, seed: u64) -> (usize, usize) {
    let config = common::iiwa14_config();
    let service = LinkAvoidanceService::new(config.robots.clone(), config.limits);
    let seeds = stream_seeds();
    let requests: Vec<Vec<u8>> = request_seeds().iter().map(Message::encode_to_vec).collect();
    let mut rng = Rng(seed);
    let fixed: Vec<Vec<u8>> = seeds
        .iter()
        .cloned()
        .chain(unusual_stream_messages())
        .collect();
    let (mut taken, mut decoded) = (0, 0);
    // Each side keeps its buffers from one message to the next, as a stream does, so that what
    // one message leaves in them (a robot's name, converted obstacles) meets the next.
    let (mut hand_stream, mut prost_stream) = (StreamBuffers::default(), StreamBuffers::default());
    for i in 0..fixed.len() + cases {
        let bytes = if i < fixed.len() {
            fixed[i].clone()
        } else {
            mutate(&mut rng, &seeds[i % seeds.len()])
        };
        let (hand, took) = service.answer_stream_payload(&bytes, true, &mut hand_stream);
        let (reference, _) = service.answer_stream_payload(&bytes, false, &mut prost_stream);
        assert!(
            hand == reference,
            "case {i} {bytes:02x?}:\nhand  {:?}\nprost {:?}",
            pb::StreamJointVelocitiesResponse::decode(hand.as_slice()),
            pb::StreamJointVelocitiesResponse::decode(reference.as_slice()),
        );
        taken += usize::from(took);
        // The same mutation of the request alone, through the unary call.
        if i >= fixed.len() {
            let request = mutate(&mut rng, &requests[i % requests.len()]);
            assert_eq!(
                service.answer_step_payload(&request, true),
                service.answer_step_payload(&request, false),
                "unary case {i} {request:02x?}"
            );
        }
        decoded += usize::from(pb::StreamJointVelocitiesRequest::decode(bytes.as_slice()).is_ok());
    }
    (taken, decoded)
}

#[test]
fn the_hand_decoder_answers_as_prost_does() {
    let (taken, decoded) = hand_and_prost_agree(6000, 0x5eed_1234_abcd_0003);
    eprintln!("of the messages prost decoded, the hand decoder took {taken} of {decoded}");
    // It declines the convex obstacles of one seed in four, and vectors longer than any valid
    // one; it must take the rest.
    assert!(taken > decoded / 2, "{taken} of {decoded}");
}

#[test]
#[ignore = "long run: LINKAVOID_FUZZ_CASES (default 200 000) stream messages"]
fn the_hand_decoder_answers_as_prost_does_long() {
    let cases = std::env::var("LINKAVOID_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200_000);
    let (taken, decoded) = hand_and_prost_agree(cases, 0x5eed_0000_0000_0004);
    eprintln!("of the messages prost decoded, the hand decoder took {taken} of {decoded}");
}
