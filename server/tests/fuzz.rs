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
use linkavoid_server::LinkAvoidanceService;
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
