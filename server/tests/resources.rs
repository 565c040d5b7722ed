//! What a server process spends, measured on the real binary over a real socket: CPU time left
//! running after its callers were answered or went away, memory under answers nobody reads,
//! and the connections it holds.

mod common;

use std::time::Duration;

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;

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

/// Opens `connections` HTTP/2 connections and on each sends `per_connection` rollouts whose
/// answers are `steps + 1` samples, then never reads them (the client's windows stay at their
/// initial 64 KiB and are never opened). Returns the connections' handles, to drop to leave.
async fn unread_rollouts(
    server: &ServerProcess,
    dmp: &pb::Dmp,
    connections: usize,
    per_connection: usize,
    steps: u32,
) -> Vec<Vec<h2::client::ResponseFuture>> {
    let request = pb::RolloutDmpRequest {
        dmp: Some(dmp.clone()),
        movement: None,
        coupling: None,
        obstacles: vec![],
        dt: 0.000_05,
        steps,
    };
    let body = common::frame(&prost::Message::encode_to_vec(&request));
    let mut held = Vec::new();
    for _ in 0..connections {
        let tcp = tokio::net::TcpStream::connect(server.socket_address())
            .await
            .unwrap();
        let (client, connection) = h2::client::handshake(tcp).await.unwrap();
        tokio::spawn(connection);
        let mut responses = Vec::new();
        for _ in 0..per_connection {
            let mut client = client.clone().ready().await.unwrap();
            let head = http::Request::post(format!(
                "http://{}/linkavoid.v1.LinkAvoidance/RolloutDmp",
                server.address
            ))
            .header("content-type", "application/grpc")
            .header("te", "trailers")
            .body(())
            .unwrap();
            let (response, mut send) = client.send_request(head, false).unwrap();
            send.send_data(body.clone().into(), true).unwrap();
            responses.push(response);
        }
        held.push(responses);
    }
    held
}

/// Samples of a rollout answer of about 3.5 MB (88 bytes a sample).
const ANSWER_STEPS: u32 = 39_700;

/// VmRSS before, at its highest while `per_connection` unread 3.5 MB answers are asked on each
/// of `connections` connections (for `hold`), and after the clients left, MiB.
async fn memory_under_unread_answers(
    connections: usize,
    per_connection: usize,
    hold: Duration,
) -> (f64, f64, f64) {
    let server = ServerProcess::spawn(&[]).unwrap();
    let dmp = {
        let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
        let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
        server
            .client()
            .await
            .fit_dmp(pb::FitDmpRequest {
                demonstrations: vec![pb::Demonstration { times, positions }],
                params: None,
            })
            .await
            .unwrap()
            .into_inner()
            .dmp
            .unwrap()
    };
    let mib = |kib: u64| kib as f64 / 1024.0;
    let before = mib(server.rss_kib());
    let held = unread_rollouts(&server, &dmp, connections, per_connection, ANSWER_STEPS).await;
    let mut highest = before;
    let until = std::time::Instant::now() + hold;
    while std::time::Instant::now() < until {
        highest = highest.max(mib(server.rss_kib()));
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    drop(held);
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let after = mib(server.rss_kib());
    // The server still serves.
    server
        .client()
        .await
        .list_robots(pb::ListRobotsRequest {})
        .await
        .unwrap();
    (before, highest, after)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unread_answers_take_bounded_memory() {
    // The symptom: 4 connections x 128 unread 3.5 MB rollouts took the server from 71 MB to
    // 2.0 GB, and 1.17 GB stayed after the clients left.
    // 64 unread answers of 3.5 MB took 20 -> 164 MiB; the unsent-answer budget (16 MiB a
    // connection) holds it near 100. What stays after the clients left is the allocator's
    // cache, not held by the server, so it is printed, not bounded: 22 -> 104-110 -> 49-110
    // MiB by default, 18 -> 75-78 -> 36-39 MiB with MIMALLOC_PURGE_DELAY=0 in the server's
    // environment (as the container image sets it): run this test with it set to see.
    let (before, highest, after) = memory_under_unread_answers(2, 32, Duration::from_secs(3)).await;
    eprintln!("VmRSS MiB: before {before:.0}, highest {highest:.0}, after {after:.0}");
    assert!(highest - before < 112.0, "{before:.0} -> {highest:.0} MiB");
}

/// The size: 4 connections x 128 unread answers of 3.5 MB, held 20 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a long run: cargo test --release -p linkavoid-server --test resources -- --ignored"]
async fn unread_answers_take_bounded_memory_at_the_reported_size() {
    let (before, highest, after) =
        memory_under_unread_answers(4, 128, Duration::from_secs(20)).await;
    eprintln!("VmRSS MiB: before {before:.0}, highest {highest:.0}, after {after:.0}");
    // 4 connections of 16 MiB of answers each, and their conversions on the way.
    assert!(highest - before < 256.0, "{before:.0} -> {highest:.0} MiB");
}

/// Whether a new connection is served: connects and lists the robots.
async fn served(server: &ServerProcess) -> Option<LinkAvoidanceClient<tonic::transport::Channel>> {
    let channel = tonic::transport::Channel::from_shared(server.url())
        .unwrap()
        .connect_timeout(Duration::from_secs(2))
        .timeout(Duration::from_secs(2))
        .connect()
        .await
        .ok()?;
    let mut client = LinkAvoidanceClient::new(channel);
    client
        .list_robots(pb::ListRobotsRequest {})
        .await
        .ok()
        .map(|_| client)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_past_the_limit_are_closed_and_places_come_back() {
    let server = ServerProcess::spawn(&["--max-connections", "4"]).unwrap();
    let mut open = Vec::new();
    for i in 0..4 {
        open.push(
            served(&server)
                .await
                .unwrap_or_else(|| panic!("connection {i}")),
        );
    }
    assert!(
        served(&server).await.is_none(),
        "a fifth connection was served"
    );
    // The open ones still are.
    for client in &mut open {
        client.list_robots(pb::ListRobotsRequest {}).await.unwrap();
    }
    // One leaves: its place is free again.
    drop(open.pop());
    let mut again = None;
    for _ in 0..50 {
        again = served(&server).await;
        if again.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(again.is_some(), "no place came back after a client left");
}
