//! Sustained load on the real `linkavoid-server` binary over loopback: 64 concurrent clients
//! (half unary, half closed-loop streams, each on its own connection) for a bounded time; zero
//! errors, and the server's resident memory (VmRSS) stays within a stated bound of what it was
//! once warm. Then SIGTERM stops it cleanly.
//!
//! The normal suite runs it for 3 s; the full 30 s run is
//! `cargo test -p linkavoid-server --release --test load -- --ignored`.

mod common;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;
use linkavoid_proto::v1::stream_joint_velocities_response::Result as Answer;
use tonic::transport::Channel;

const CLIENTS: usize = 64;
/// Growth of VmRSS allowed from the warm sample to the end, KiB. The service keeps no state per
/// request, so steady traffic must not grow it; 32 MiB leaves room for allocator and
/// connection-buffer noise.
const RSS_GROWTH_KIB: u64 = 32 * 1024;
/// Absolute bound on VmRSS, KiB, with 64 connections open.
const RSS_MAX_KIB: u64 = 256 * 1024;

async fn connect(address: &str) -> LinkAvoidanceClient<Channel> {
    let channel = Channel::from_shared(format!("http://{address}"))
        .unwrap()
        .timeout(Duration::from_secs(10))
        .connect()
        .await
        .unwrap();
    LinkAvoidanceClient::new(channel)
}

/// One client's loop until `until`: returns its (calls, errors).
async fn client(index: usize, address: String, until: Instant) -> (u64, u64) {
    let mut client = connect(&address).await;
    let mut request = common::request();
    request.obstacles = common::obstacles(1 + index % 16);
    let (mut calls, mut errors) = (0u64, 0u64);
    if index.is_multiple_of(2) {
        while Instant::now() < until {
            match client.compute_joint_velocities(request.clone()).await {
                Ok(answer) if answer.get_ref().qdot.len() == 7 => {}
                _ => errors += 1,
            }
            calls += 1;
        }
    } else {
        // A control loop: one message, wait for its answer, the next.
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        let mut inbound = client
            .stream_joint_velocities(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        let mut sequence = 0u64;
        while Instant::now() < until {
            let message = pb::StreamJointVelocitiesRequest {
                sequence,
                request: Some(request.clone()),
            };
            if tx.send(message).await.is_err() {
                errors += 1;
                break;
            }
            match inbound.message().await {
                Ok(Some(answer))
                    if answer.sequence == sequence
                        && matches!(answer.result, Some(Answer::Response(_))) => {}
                _ => errors += 1,
            }
            calls += 1;
            sequence += 1;
        }
        drop(tx);
        if !matches!(inbound.message().await, Ok(None)) {
            errors += 1;
        }
    }
    (calls, errors)
}

fn run(duration: Duration) {
    let server = common::ServerProcess::spawn(&[]).unwrap();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let warm_rss = Arc::new(AtomicU64::new(0));
    let (calls, errors) = runtime.block_on(async {
        let until = Instant::now() + duration;
        let tasks: Vec<_> = (0..CLIENTS)
            .map(|i| tokio::spawn(client(i, server.address.clone(), until)))
            .collect();
        // Warm: every connection open and a fifth of the time gone.
        tokio::time::sleep(duration / 5).await;
        warm_rss.store(server.rss_kib(), Ordering::SeqCst);
        let mut totals = (0, 0);
        for task in tasks {
            let (c, e) = task.await.unwrap();
            totals.0 += c;
            totals.1 += e;
        }
        totals
    });
    let end_rss = server.rss_kib();
    let warm = warm_rss.load(Ordering::SeqCst);
    eprintln!(
        "{CLIENTS} clients, {duration:?}: {calls} calls ({:.0}/s), {errors} errors, VmRSS warm {warm} KiB, end {end_rss} KiB",
        calls as f64 / duration.as_secs_f64()
    );
    assert_eq!(errors, 0);
    assert!(calls >= CLIENTS as u64, "every client got answers");
    assert!(
        end_rss <= warm + RSS_GROWTH_KIB,
        "VmRSS grew from {warm} KiB to {end_rss} KiB"
    );
    assert!(end_rss <= RSS_MAX_KIB, "VmRSS {end_rss} KiB");
    let status = server.terminate();
    assert!(status.success(), "exit after SIGTERM: {status:?}");
}

#[test]
fn sustained_load_short() {
    run(Duration::from_secs(3));
}

#[test]
#[ignore = "30 s; run with --release --test load -- --ignored"]
fn sustained_load_30s() {
    run(Duration::from_secs(30));
}
