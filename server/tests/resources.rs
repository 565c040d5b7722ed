//! What a server process spends, measured on the real binary over a real socket: CPU time left
//! running after its callers were answered or went away, memory under answers nobody reads,
//! and the connections it holds.

mod common;

use std::time::Duration;

use linkavoid_proto::v1 as pb;

use common::ServerProcess;

/// A DMP with the most basis functions, fitted to a short demonstration (quick).
async fn heavy_dmp(server: &ServerProcess) -> pb::Dmp {
    let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    server
        .client()
        .await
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
        .dmp
        .unwrap()
}

/// A rollout of about a second of CPU: 99 999 steps of 1000 basis functions.
fn long_rollout(dmp: &pb::Dmp) -> pb::RolloutDmpRequest {
    pb::RolloutDmpRequest {
        dmp: Some(dmp.clone()),
        movement: None,
        coupling: None,
        obstacles: vec![],
        dt: 0.000_01,
        steps: 99_999,
    }
}

/// A fit of about a second of CPU: 100 000 samples, 1000 basis functions.
fn long_fit() -> pb::FitDmpRequest {
    let times: Vec<f64> = (0..100_000).map(|i| f64::from(i) * 1e-4).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    pb::FitDmpRequest {
        demonstrations: vec![pb::Demonstration { times, positions }],
        params: Some(pb::DmpParams {
            n_basis: 1000,
            ..Default::default()
        }),
    }
}

/// The CPU time the server uses over `window` from now, s.
async fn cpu_over(server: &ServerProcess, window: Duration) -> f64 {
    let before = server.cpu_seconds();
    tokio::time::sleep(window).await;
    server.cpu_seconds() - before
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dmp_work_stops_at_its_callers_deadline() {
    // The symptom: 5.1 CPU-seconds spent after 24 calls with 50 ms deadlines were answered (a
    // started fit or rollout ran to its end). Now the core asks every 64 samples or steps
    // whether to go on.
    let server = ServerProcess::spawn(&["--max-message-bytes", "16777216"]).unwrap();
    let dmp = heavy_dmp(&server).await;
    let client = server.client().await;
    let calls: Vec<_> = (0..24)
        .map(|i| {
            let mut client = client.clone();
            let dmp = dmp.clone();
            tokio::spawn(async move {
                let code = if i % 6 == 0 {
                    let mut request = tonic::Request::new(long_fit());
                    request.set_timeout(Duration::from_millis(50));
                    client.fit_dmp(request).await.map(drop)
                } else {
                    let mut request = tonic::Request::new(long_rollout(&dmp));
                    request.set_timeout(Duration::from_millis(50));
                    client.rollout_dmp(request).await.map(drop)
                };
                code.expect_err("a second of work cannot finish in 50 ms")
                    .code()
            })
        })
        .collect();
    for call in calls {
        // DEADLINE_EXCEEDED from the server, or CANCELLED from the tonic client's own timer
        // when the server's answer is a little late (tests/service/deadline.rs checks what the
        // server sends).
        let code = call.await.unwrap();
        assert!(
            matches!(code, tonic::Code::DeadlineExceeded | tonic::Code::Cancelled),
            "{code:?}"
        );
    }
    let cpu = cpu_over(&server, Duration::from_millis(1000)).await;
    assert!(
        cpu < 0.15,
        "{cpu} CPU-s used in the second after every call was answered"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dmp_work_stops_when_its_caller_goes_away() {
    let server = ServerProcess::spawn(&[]).unwrap();
    let dmp = heavy_dmp(&server).await;
    let mut client = server.client().await;
    // No deadline: the client gives up after 200 ms by dropping the call (its stream is reset).
    let rollout = long_rollout(&dmp);
    let request = pb::RolloutDmpRequest {
        // Within the default 4 MiB answer.
        steps: 40_000,
        dt: 0.000_02,
        ..rollout
    };
    let gave_up = tokio::time::timeout(Duration::from_millis(200), client.rollout_dmp(request))
        .await
        .is_err();
    assert!(
        gave_up,
        "the rollout finished within 200 ms: make it longer"
    );
    let cpu = cpu_over(&server, Duration::from_millis(1000)).await;
    assert!(
        cpu < 0.15,
        "{cpu} CPU-s used in the second after the caller went away"
    );
}
