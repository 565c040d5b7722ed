//! One client cannot lock the others out (issue 12 item 2), on the real server over real
//! sockets: idle streams hold no slot, a connection gets its share of the slots and no more,
//! silent streams and silent sockets are closed.

mod common;

use std::time::Duration;

use linkavoid_proto::v1 as pb;
use tokio::io::AsyncReadExt;

use common::TestServer;

#[tokio::test]
async fn idle_streams_of_two_connections_do_not_lock_others_out() {
    let server = TestServer::iiwa14().await;
    // Two connections open 128 streams each and never send a message.
    let mut held = Vec::new();
    for _ in 0..2 {
        let client = server.client().await;
        for _ in 0..128 {
            let mut client = client.clone();
            let response =
                client
                    .stream_joint_velocities(tokio_stream::pending::<
                        pb::StreamJointVelocitiesRequest,
                    >())
                    .await
                    .unwrap();
            held.push(response);
        }
    }
    // Another client is served at once, unary and streaming.
    let mut other = server.client().await;
    other
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    let mut stream = other
        .stream_joint_velocities(tokio_stream::iter([pb::StreamJointVelocitiesRequest {
            sequence: 9,
            request: Some(common::request()),
        }]))
        .await
        .unwrap()
        .into_inner();
    let answer = stream.message().await.unwrap().unwrap();
    assert!(matches!(
        answer.result,
        Some(pb::stream_joint_velocities_response::Result::Response(_))
    ));
    drop(held);
    server.stop().await;
}

#[tokio::test]
async fn a_silent_stream_ends_with_deadline_exceeded() {
    let mut config = common::iiwa14_config();
    config.limits.stream_idle_timeout = Duration::from_millis(200);
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let mut stream = client
        .stream_joint_velocities(tokio_stream::pending::<pb::StreamJointVelocitiesRequest>())
        .await
        .unwrap()
        .into_inner();
    let status = stream.message().await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::DeadlineExceeded, "{status:?}");
    assert!(status.message().contains("idle"), "{status:?}");
    server.stop().await;
}

/// The idle timeout counts from the last message: a stream that keeps sending is kept across
/// many timeouts (the server's timer, set at the stream's opening, fires early and is pushed
/// on), and ended once it falls silent.
#[tokio::test]
async fn a_stream_that_keeps_sending_is_kept_past_the_idle_timeout() {
    let idle = Duration::from_millis(200);
    let mut config = common::iiwa14_config();
    config.limits.stream_idle_timeout = idle;
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    let mut stream = client
        .stream_joint_velocities(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let opened = std::time::Instant::now();
    let mut sequence = 0;
    let mut last_answer = opened;
    // A message every 50 ms for four idle timeouts, each answered.
    while opened.elapsed() < 4 * idle {
        tx.send(pb::StreamJointVelocitiesRequest {
            sequence,
            request: Some(common::request()),
        })
        .await
        .unwrap();
        let answer = stream.message().await.unwrap().expect("an answer");
        assert_eq!(answer.sequence, sequence);
        last_answer = std::time::Instant::now();
        sequence += 1;
        tokio::time::sleep(idle / 4).await;
    }
    let status = stream.message().await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::DeadlineExceeded, "{status:?}");
    assert!(status.message().contains("idle"), "{status:?}");
    // Counted from the last message: about a whole timeout after its answer (less the answer's
    // trip), not at once.
    assert!(
        last_answer.elapsed() >= idle / 2,
        "ended {:?} after the last answer",
        last_answer.elapsed()
    );
    drop(tx);
    server.stop().await;
}

#[tokio::test]
async fn silent_sockets_are_closed_and_live_clients_kept() {
    let mut config = common::iiwa14_config();
    config.limits.connection_idle_timeout = Duration::from_millis(300);
    config.limits.keepalive_interval = Duration::from_millis(100);
    let server = TestServer::start(config).await;
    // 50 TCP connections that never send a byte.
    let mut silent = Vec::new();
    for _ in 0..50 {
        silent.push(
            tokio::net::TcpStream::connect(server.address)
                .await
                .unwrap(),
        );
    }
    let mut client = server.client().await;
    for mut socket in silent {
        let mut buf = [0u8; 64];
        // The server closes it: reads end (EOF or reset) instead of waiting for ever.
        let closed = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                match socket.read(&mut buf).await {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
            }
        })
        .await;
        assert!(closed.is_ok(), "a silent socket was kept open");
    }
    // A client that stays connected answers the pings and is kept across many idle timeouts.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    client
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    server.stop().await;
}

#[tokio::test]
async fn one_connection_gets_its_share_and_others_are_served() {
    let mut config = common::iiwa14_config();
    config.limits.max_in_flight_per_connection = 1;
    let server = TestServer::start(config).await;
    let mut greedy = server.client().await;
    let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
    let positions = times.iter().flat_map(|&t| [0.5, 0.3 * t, 0.4]).collect();
    let dmp = greedy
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
        .dmp;
    let mut long = greedy.clone();
    let rollout = tokio::spawn(async move {
        long.rollout_dmp(pb::RolloutDmpRequest {
            dmp,
            movement: None,
            coupling: None,
            obstacles: vec![],
            dt: 1e-5,
            steps: 10_000,
        })
        .await
    });
    // The greedy connection's next call is refused once its one slot is taken...
    let status = loop {
        match greedy.compute_joint_velocities(common::request()).await {
            Ok(_) => tokio::time::sleep(Duration::from_millis(5)).await,
            Err(status) => break status,
        }
    };
    assert_eq!(status.code(), tonic::Code::ResourceExhausted);
    assert!(
        status.message().starts_with("connection busy"),
        "{status:?}"
    );
    // ... while another connection is served.
    let mut other = server.client().await;
    other
        .compute_joint_velocities(common::request())
        .await
        .unwrap();
    rollout.await.unwrap().unwrap();
    server.stop().await;
}

#[tokio::test]
async fn shutdown_ends_open_streams_with_unavailable_within_the_grace() {
    let mut config = common::iiwa14_config();
    config.shutdown_grace = Duration::from_secs(5);
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    let mut stream = client
        .stream_joint_velocities(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    tx.send(pb::StreamJointVelocitiesRequest {
        sequence: 1,
        request: Some(common::request()),
    })
    .await
    .unwrap();
    assert_eq!(stream.message().await.unwrap().unwrap().sequence, 1);
    // The client keeps its stream open (tx alive); the server stops.
    let started = tokio::time::Instant::now();
    let stopped = tokio::spawn(server.stop());
    let status = stream.message().await.unwrap_err();
    assert_eq!(status.code(), tonic::Code::Unavailable, "{status:?}");
    assert!(status.message().contains("shutting down"), "{status:?}");
    stopped.await.unwrap();
    // Well within the grace: the stream did not have to be cut.
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    drop(tx);
}
