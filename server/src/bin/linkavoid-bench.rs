//! `linkavoid-bench`: round-trip latency and throughput of the service on loopback, each beside
//! the no-op `linkavoid.v1.Echo` with messages of the same size, measured in the same run.
//!
//! The server runs in this process on its own runtime (2 worker threads) and the clients on
//! another (2 worker threads), each client on its own connection. The echo server answers every
//! call with the real step's response for the same request, so both directions carry the same
//! bytes and the difference is what the step and its conversions cost. The no-op does no more
//! than the transport needs to carry those bytes: it never decodes the request (of a stream
//! message it reads the `sequence`, skipping the request's bytes) and copies its answer, encoded
//! once at start, into each frame (`linkavoid_server::EchoService::with_response`).
//!
//! ```text
//! cargo run --release -p linkavoid-server --bin linkavoid-bench -- --duration 5
//! cargo run --release -p linkavoid-server --bin linkavoid-bench -- --only-1khz --khz-seconds 60
//! cargo run --release -p linkavoid-server --bin linkavoid-bench -- --only-paired
//! ```
//!
//! The host moves a stream's p50 by tens of µs from one run to the next, more than a step's
//! conversions cost; the paired figure (`--paired-repeats`) sends step and no-op messages in
//! turn on one connection and takes the p50 of their differences, which that drift cancels.

#[path = "../../../core/tests/common/cold_step.rs"]
mod cold_step;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use clap::Parser;
use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::echo_client::EchoClient;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;
use linkavoid_server::{Config, EchoService, IIWA14_NAME};
use tonic::transport::Channel;

/// The server's allocator (see `linkavoid-server`), so that the figures are the server's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Latency (p50, p99, p99.9) and throughput of ComputeJointVelocities and
/// StreamJointVelocities on loopback for the iiwa14, beside a no-op RPC with messages of the
/// same size; prints a markdown table.
///
/// The no-op (linkavoid.v1.Echo) answers with the step's real response to the same request,
/// encoded once at start and copied into each frame; it never decodes the request (of a stream
/// message it reads only the sequence number), so it costs what the transport needs to carry
/// the same bytes, and step minus no-op is the whole of the step's handling.
#[derive(Debug, Parser)]
struct Cli {
    /// Seconds measured per cell (after a warm-up of a fifth of it).
    #[arg(long, default_value_t = 3.0)]
    duration: f64,
    /// Concurrent clients (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
    clients: Vec<usize>,
    /// Obstacle counts (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,16")]
    obstacles: Vec<usize>,
    /// Seconds of the 1 kHz stream check (one stream, one message per millisecond); 0 skips it.
    #[arg(long, default_value_t = 0.0)]
    khz_seconds: f64,
    /// Run only the 1 kHz check.
    #[arg(long)]
    only_1khz: bool,
    /// Idle streams (that never send) another client holds open during the 1 kHz check.
    #[arg(long, default_value_t = 0)]
    idle_streams: usize,
    /// Run only the in-process figures (conversions and step, no transport).
    #[arg(long)]
    only_in_process: bool,
    /// Repeats of the paired stream figure (0 skips it): on one connection, a step stream and
    /// a no-op stream carrying the same bytes, one message on each in turn (which goes first
    /// alternates), so that both see the same moment of a noisy host; per repeat the p50 of
    /// each and of their paired differences (step minus the no-op sent beside it), then the
    /// median and the range of those over the repeats.
    #[arg(long, default_value_t = 5)]
    paired_repeats: usize,
    /// Pairs per repeat of the paired stream figure (after 200 unrecorded).
    #[arg(long, default_value_t = 2000)]
    paired_messages: usize,
    /// Run only the paired stream figure.
    #[arg(long)]
    only_paired: bool,
    /// Send both messages of every pair of the paired figure to this one stream, e.g. to count
    /// one side's system calls and context switches per message (`strace -f -c`, `perf stat`)
    /// against the other's in another run.
    #[arg(long, value_enum)]
    paired_one_side: Option<Target>,
    /// Keep the server's threads on the last CPU and every other thread of the bench (its
    /// clients, the in-process figures) on the others, as when the client runs in another
    /// process or on another machine: sharing the server's CPU, the client's code between two
    /// messages evicts more of the step's caches (Linux only; needs 2 CPUs or more).
    #[arg(long)]
    pin: bool,
    /// Run only the hand conversions of the first `--obstacles` request, in and out, this many
    /// times each and untimed: for counting their instructions, which a noisy machine does not
    /// change (`valgrind --tool=callgrind`; see `count_in` and `count_out` inclusive).
    #[arg(long)]
    count_rounds: Option<usize>,
}

#[derive(Clone, Copy, PartialEq)]
enum Rpc {
    Unary,
    Stream,
}

#[derive(Clone, Copy, PartialEq, Debug, clap::ValueEnum)]
enum Target {
    Step,
    Echo,
}

/// A configuration of the iiwa14 away from its limits, and obstacles around the arm at
/// positions fixed by their index, of every kind.
fn request(obstacles: usize) -> pb::ComputeJointVelocitiesRequest {
    let shapes = |i: usize| match i % 4 {
        0 => pb::obstacle::Shape::Sphere(pb::Sphere { radius: 0.05 }),
        1 => pb::obstacle::Shape::Box(pb::Box {
            half_extents: vec![0.05, 0.08, 0.03],
        }),
        2 => pb::obstacle::Shape::Capsule(pb::Capsule {
            half_length: 0.1,
            radius: 0.03,
        }),
        _ => pb::obstacle::Shape::Cylinder(pb::Cylinder {
            half_length: 0.1,
            radius: 0.04,
        }),
    };
    pb::ComputeJointVelocitiesRequest {
        robot: IIWA14_NAME.into(),
        q: vec![0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0],
        obstacles: (0..obstacles)
            .map(|i| {
                let a = i as f64 * 0.7;
                pb::Obstacle {
                    shape: Some(shapes(i)),
                    pose: Some(pb::Pose {
                        position: vec![0.45 * a.cos(), 0.45 * a.sin(), 0.3 + 0.05 * i as f64],
                        orientation: vec![0.0, 0.0, (a / 2.0).sin(), (a / 2.0).cos()],
                    }),
                    velocity: vec![],
                }
            })
            .collect(),
        task: Some(pb::Task {
            kind: Some(pb::task::Kind::Velocity(pb::EndEffectorVelocity {
                linear: vec![0.05, 0.0, -0.02],
            })),
        }),
        params: None,
        ..Default::default()
    }
}

struct Servers {
    address: SocketAddr,
    _runtime: tokio::runtime::Runtime,
}

/// The service and the echo (answering with `response`) on one loopback port.
fn start_server(response: pb::ComputeJointVelocitiesResponse, pin: Option<Cpus>) -> Servers {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("server")
        .on_thread_start(move || {
            if let Some(cpus) = pin {
                cpus.server.pin_this_thread();
            }
        })
        .enable_all()
        .build()
        .expect("server runtime");
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .expect("bind");
    let address = listener.local_addr().expect("address");
    let mut config =
        Config::new().with_robot(IIWA14_NAME, linkavoid_server::iiwa14().expect("iiwa14"));
    config.echo = Some(EchoService::with_response(response));
    runtime.spawn(async move {
        if let Err(e) = linkavoid_server::serve(listener, config, std::future::pending()).await {
            eprintln!("server: {e}");
        }
    });
    Servers {
        address,
        _runtime: runtime,
    }
}

async fn channel(address: SocketAddr) -> Channel {
    Channel::from_shared(format!("http://{address}"))
        .expect("url")
        .tcp_nodelay(true)
        .connect()
        .await
        .expect("connect")
}

/// One client: calls until `until`, recording latencies (ns) after `record_from`.
async fn client(
    address: SocketAddr,
    rpc: Rpc,
    target: Target,
    request: pb::ComputeJointVelocitiesRequest,
    record_from: Instant,
    until: Instant,
) -> Vec<u64> {
    let channel = channel(address).await;
    let mut latencies = Vec::with_capacity(1 << 16);
    let record = |started: Instant, latencies: &mut Vec<u64>| {
        if started >= record_from {
            latencies.push(started.elapsed().as_nanos() as u64);
        }
    };
    match rpc {
        Rpc::Unary => {
            let mut step = LinkAvoidanceClient::new(channel.clone());
            let mut echo = EchoClient::new(channel);
            while Instant::now() < until {
                let started = Instant::now();
                let answer = match target {
                    Target::Step => step.compute_joint_velocities(request.clone()).await,
                    Target::Echo => echo.compute_joint_velocities(request.clone()).await,
                };
                answer.expect("call");
                record(started, &mut latencies);
            }
        }
        Rpc::Stream => {
            let (tx, rx) = tokio::sync::mpsc::channel(1);
            let outbound = tokio_stream::wrappers::ReceiverStream::new(rx);
            let mut inbound = match target {
                Target::Step => LinkAvoidanceClient::new(channel)
                    .stream_joint_velocities(outbound)
                    .await
                    .expect("stream")
                    .into_inner(),
                Target::Echo => EchoClient::new(channel)
                    .stream_joint_velocities(outbound)
                    .await
                    .expect("stream")
                    .into_inner(),
            };
            let mut sequence = 0;
            while Instant::now() < until {
                let started = Instant::now();
                tx.send(pb::StreamJointVelocitiesRequest {
                    sequence,
                    request: Some(request.clone()),
                })
                .await
                .expect("send");
                let answer = inbound.message().await.expect("answer").expect("open");
                assert_eq!(answer.sequence, sequence);
                record(started, &mut latencies);
                sequence += 1;
            }
        }
    }
    latencies
}

struct Stats {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
    per_second: f64,
}

fn stats(mut latencies: Vec<u64>, seconds: f64) -> Stats {
    latencies.sort_unstable();
    let at = |q: f64| {
        let i = ((latencies.len() as f64 * q).ceil() as usize).clamp(1, latencies.len()) - 1;
        latencies[i] as f64 / 1000.0
    };
    Stats {
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: at(1.0),
        per_second: latencies.len() as f64 / seconds,
    }
}

fn measure(
    clients_runtime: &tokio::runtime::Runtime,
    address: SocketAddr,
    rpc: Rpc,
    target: Target,
    request: &pb::ComputeJointVelocitiesRequest,
    clients: usize,
    seconds: f64,
) -> Stats {
    let warm_up = Duration::from_secs_f64(seconds / 5.0);
    let measured = Duration::from_secs_f64(seconds);
    let latencies = clients_runtime.block_on(async {
        let record_from = Instant::now() + warm_up;
        let until = record_from + measured;
        let tasks: Vec<_> = (0..clients)
            .map(|_| {
                tokio::spawn(client(
                    address,
                    rpc,
                    target,
                    request.clone(),
                    record_from,
                    until,
                ))
            })
            .collect();
        let mut all = Vec::new();
        for task in tasks {
            all.extend(task.await.expect("client"));
        }
        all
    });
    stats(latencies, seconds)
}

/// The 1 kHz check: one stream of requests with `obstacles` obstacles, one message at the start
/// of each 1 ms period, each answer measured from the start of its own period (late when that
/// is over 1 ms). Periods are absolute (t0 + k ms), each reached by a sleep of the thread to
/// just before it and a spin to it, so the tick itself is not late (tokio's timer wakes up to a
/// millisecond late, which is what an interval would measure). With `idle_streams`, another
/// client first opens that many streams that never send.
fn one_khz(
    clients_runtime: &tokio::runtime::Runtime,
    address: SocketAddr,
    obstacles: usize,
    seconds: f64,
    idle_streams: usize,
) {
    const PERIOD: Duration = Duration::from_millis(1);
    let request = request(obstacles);
    let (latencies, late, missed, tick_late_max) = clients_runtime.block_on(async {
        let mut idle = Vec::new();
        let mut idle_client = LinkAvoidanceClient::new(channel(address).await);
        for i in 0..idle_streams {
            // One connection per 100 streams (a connection carries at most 128 at once).
            if i > 0 && i % 100 == 0 {
                idle_client = LinkAvoidanceClient::new(channel(address).await);
            }
            let mut client = idle_client.clone();
            idle.push(
                client
                    .stream_joint_velocities(tokio_stream::pending::<
                        pb::StreamJointVelocitiesRequest,
                    >())
                    .await
                    .expect("idle stream"),
            );
        }
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        let mut inbound = LinkAvoidanceClient::new(channel(address).await)
            .stream_joint_velocities(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .expect("stream")
            .into_inner();
        let start = Instant::now() + Duration::from_millis(10);
        let periods = (seconds * 1000.0) as u32;
        let mut latencies = Vec::new();
        let (mut late, mut missed) = (0u64, 0u64);
        let mut tick_late_max = Duration::ZERO;
        let mut period = 0u32;
        let mut sequence = 0;
        while period < periods {
            let due = start + PERIOD * period;
            // Sleep to 200 µs before the period, then spin to it. The sleep is the thread's
            // own (the kernel's high-resolution timer wakes within tens of µs): tokio's timer
            // has a 1 ms grain and woke up to a whole period late, which made the tick late.
            // It blocks one of the client runtime's two workers; the other drives the
            // connections meanwhile.
            if let Some(wait) = due
                .checked_sub(Duration::from_micros(200))
                .and_then(|early| early.checked_duration_since(Instant::now()))
            {
                tokio::task::block_in_place(|| std::thread::sleep(wait));
            }
            while Instant::now() < due {
                std::hint::spin_loop();
            }
            let sent = Instant::now();
            tick_late_max = tick_late_max.max(sent - due);
            tx.send(pb::StreamJointVelocitiesRequest {
                sequence,
                request: Some(request.clone()),
            })
            .await
            .expect("send");
            let answer = inbound.message().await.expect("answer").expect("open");
            assert_eq!(answer.sequence, sequence);
            let answered = Instant::now();
            // From the start of its period: over 1 ms, the answer missed its period.
            let latency = answered - due;
            latencies.push(latency.as_nanos() as u64);
            if latency > PERIOD {
                late += 1;
            }
            sequence += 1;
            // A control loop skips the periods that passed while it waited.
            let next = ((answered - start).as_nanos() / PERIOD.as_nanos()) as u32 + 1;
            missed += u64::from(next.saturating_sub(period + 1));
            period = next.max(period + 1);
        }
        drop(idle);
        (latencies, late, missed, tick_late_max)
    });
    let count = latencies.len();
    let s = stats(latencies, seconds);
    println!(
        "\n1 kHz stream, iiwa14, {obstacles} obstacles, {seconds} s, {idle_streams} idle streams from another client: {count} answers; from the start of its period p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs; answers after their own 1 ms period: {late}; periods skipped: {missed}; latest tick {:.1} µs",
        s.p50, s.p99, s.p999, s.max, tick_late_max.as_secs_f64() * 1e6
    );
}

/// One stream message to `tx` and its answer from `inbound`: the time between, ns.
async fn round_trip(
    tx: &tokio::sync::mpsc::Sender<pb::StreamJointVelocitiesRequest>,
    inbound: &mut tonic::Streaming<pb::StreamJointVelocitiesResponse>,
    message: pb::StreamJointVelocitiesRequest,
) -> u64 {
    let sequence = message.sequence;
    let started = Instant::now();
    tx.send(message).await.expect("send");
    let answer = inbound.message().await.expect("answer").expect("open");
    let elapsed = started.elapsed().as_nanos() as u64;
    assert_eq!(answer.sequence, sequence);
    elapsed
}

/// The median of `values` (sorted in place).
fn p50(values: &mut [i64]) -> i64 {
    values.sort_unstable();
    values[values.len() / 2]
}

/// The paired stream figure (`--paired-repeats`): per repeat, the p50 (µs) of the step
/// stream's round trips, of the no-op's, and of their paired differences.
fn paired_stream(
    clients_runtime: &tokio::runtime::Runtime,
    address: SocketAddr,
    request: &pb::ComputeJointVelocitiesRequest,
    repeats: usize,
    pairs: usize,
    one_side: Option<Target>,
) -> Vec<[f64; 3]> {
    clients_runtime.block_on(async {
        let channel = channel(address).await;
        let (step_tx, step_rx) = tokio::sync::mpsc::channel(1);
        let mut step = LinkAvoidanceClient::new(channel.clone())
            .stream_joint_velocities(tokio_stream::wrappers::ReceiverStream::new(step_rx))
            .await
            .expect("step stream")
            .into_inner();
        let (echo_tx, echo_rx) = tokio::sync::mpsc::channel(1);
        let mut echo = EchoClient::new(channel)
            .stream_joint_velocities(tokio_stream::wrappers::ReceiverStream::new(echo_rx))
            .await
            .expect("no-op stream")
            .into_inner();
        let message = |sequence| pb::StreamJointVelocitiesRequest {
            sequence,
            request: Some(request.clone()),
        };
        let mut sequence = 0;
        let mut rows = Vec::with_capacity(repeats);
        for repeat in 0..=repeats {
            // The first pass warms both streams up and is not recorded.
            let count = if repeat == 0 { 200 } else { pairs };
            let (mut steps, mut echoes, mut differences) = (
                Vec::with_capacity(count),
                Vec::with_capacity(count),
                Vec::with_capacity(count),
            );
            for i in 0..count {
                // Which goes first alternates, so neither always follows the other's wake-up.
                let (step_ns, echo_ns) = if let Some(side) = one_side {
                    let (tx, inbound) = match side {
                        Target::Step => (&step_tx, &mut step),
                        Target::Echo => (&echo_tx, &mut echo),
                    };
                    let first = round_trip(tx, inbound, message(sequence)).await;
                    (first, round_trip(tx, inbound, message(sequence)).await)
                } else if i % 2 == 0 {
                    let s = round_trip(&step_tx, &mut step, message(sequence)).await;
                    (s, round_trip(&echo_tx, &mut echo, message(sequence)).await)
                } else {
                    let e = round_trip(&echo_tx, &mut echo, message(sequence)).await;
                    (round_trip(&step_tx, &mut step, message(sequence)).await, e)
                };
                sequence += 1;
                steps.push(step_ns as i64);
                echoes.push(echo_ns as i64);
                differences.push(step_ns as i64 - echo_ns as i64);
            }
            if repeat > 0 {
                rows.push([&mut steps, &mut echoes, &mut differences].map(|v| p50(v) as f64 / 1e3));
            }
        }
        rows
    })
}

fn print_paired_stream(
    clients_runtime: &tokio::runtime::Runtime,
    model: &linkavoid::RobotModel,
    servers: &[(usize, pb::ComputeJointVelocitiesRequest, Servers)],
    repeats: usize,
    pairs: usize,
    one_side: Option<Target>,
) {
    println!(
        "\nstream, paired: one connection, a step stream and a no-op stream with the same bytes, one message on each in turn; {repeats} repeats of {pairs} pairs; p50 per repeat, µs\n"
    );
    if let Some(side) = one_side {
        println!(
            "(--paired-one-side: both messages of each pair to the {side:?} stream; the step and no-op columns are its first and second)\n"
        );
    }
    println!(
        "| obstacles | step p50 | no-op p50 | p50 of (step − no-op) | core step in process, p50 | the same, cold (caches and branch predictors) |"
    );
    println!("|---|---|---|---|---|---|");
    for (n, request, server) in servers {
        // The core's step alone, in this process and just before, for scale: the no-op does
        // no step, so the paired difference holds the step's whole cost. Between two messages
        // the transport evicts the step's memory from the core's own caches and retrains its
        // branch predictors, so the step in the server costs at least what it costs cold here.
        let core = in_process(model, request);
        let rows = paired_stream(
            clients_runtime,
            server.address,
            request,
            repeats,
            pairs,
            one_side,
        );
        let cell = |column: usize| {
            let mut values: Vec<f64> = rows.iter().map(|r| r[column]).collect();
            values.sort_by(f64::total_cmp);
            format!(
                "{:.1} ({:.1} to {:.1})",
                values[values.len() / 2],
                values[0],
                values[values.len() - 1]
            )
        };
        println!(
            "| {n} | {} | {} | {} | {:.1} | {:.1} |",
            cell(0),
            cell(1),
            cell(2),
            core.step,
            core.step_cold
        );
    }
    println!("\n(median over the repeats, their range in brackets)");
}

/// Median costs (µs), in this process, of the service's handling of `request` as a stream
/// message without the transport, each on the buffers kept from the message before (as a stream
/// keeps them): the request in (its bytes decoded and converted to the core's types) and the
/// answer out (the step's output into the response's bytes), each by prost and by hand
/// (`linkavoid_server::wire`, which the stream uses), and the core's step beside them.
struct InProcess {
    prost_in: f64,
    hand_in: f64,
    prost_out: f64,
    hand_out: f64,
    step: f64,
    /// The step after the core's cold-step disturbance (its caches evicted and its branch
    /// predictors retrained, as in the server between two messages: core/tests/common/cold_step.rs,
    /// the same as `cargo run -p linkavoid --example step_cold`).
    step_cold: f64,
}

fn in_process(
    model: &linkavoid::RobotModel,
    request: &pb::ComputeJointVelocitiesRequest,
) -> InProcess {
    use linkavoid::{Obstacle, Params, StepData, StepInput, Task};
    use linkavoid_server::{convert, wire};
    use prost::Message;
    const ROUNDS: usize = 5000;
    // The median of `ROUNDS` timings of `measured`, each given what `setup` made untimed.
    fn median<S>(setup: impl FnMut() -> S, measured: impl FnMut(S)) -> f64 {
        median_of(ROUNDS, setup, measured)
    }
    fn median_of<S>(
        rounds: usize,
        mut setup: impl FnMut() -> S,
        mut measured: impl FnMut(S),
    ) -> f64 {
        let mut times: Vec<f64> = (0..rounds)
            .map(|_| {
                let input = setup();
                let started = Instant::now();
                measured(input);
                started.elapsed().as_nanos() as f64 / 1000.0
            })
            .collect();
        times.sort_by(f64::total_cmp);
        times[times.len() / 2]
    }
    let payload = pb::StreamJointVelocitiesRequest {
        sequence: 1,
        request: Some(request.clone()),
    }
    .encode_to_vec();
    let defaults = Params::default();
    let prost_in = |bytes: &[u8], obstacles: &mut Vec<Obstacle>| {
        let message = pb::StreamJointVelocitiesRequest::decode(bytes).expect("decode");
        let r = message.request.expect("request");
        convert::joint_positions(IIWA14_NAME, model, &r.q).expect("q");
        let task = convert::task_from_proto(r.task.as_ref()).expect("task");
        let params = convert::params_from_proto(r.params.as_ref(), &defaults).expect("params");
        convert::obstacles_from_proto(&r.obstacles, obstacles).expect("obstacles");
        (task, params)
    };
    // The hand decoder converts each obstacle as it decodes it.
    let hand_in = |bytes: &[u8], fields: &mut wire::StepFields| {
        fields
            .decode_stream_message(bytes, usize::MAX)
            .expect("the hand decoder takes it");
        convert::joint_positions(IIWA14_NAME, model, fields.q()).expect("q");
        let task = convert::task_from_view(fields.task()).expect("task");
        let params = convert::params_from_proto(fields.params(), &defaults).expect("params");
        fields.obstacles().expect("obstacles");
        (task, params)
    };
    let mut obstacles = Vec::new();
    let mut data = StepData::new(model);
    let mut step_once = |task: Task, params: &Params, obstacles: &[Obstacle]| {
        let input = StepInput {
            q: &request.q,
            obstacles,
            task,
            params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        linkavoid::step(model, &mut data, &input).expect("step")
    };
    let (task, params) = prost_in(&payload, &mut obstacles);
    let output = step_once(task, &params, &obstacles);
    let mut kept = Vec::new();
    let mut fields = wire::StepFields::default();
    let prost_in_time = median(
        || (),
        |()| {
            std::hint::black_box(prost_in(std::hint::black_box(&payload), &mut kept));
        },
    );
    let hand_in_time = median(
        || (),
        |()| {
            std::hint::black_box(hand_in(std::hint::black_box(&payload), &mut fields));
        },
    );
    let step = median(
        || (),
        |()| {
            std::hint::black_box(step_once(task, &params, &obstacles));
        },
    );
    let mut disturbance = cold_step::Disturbance::new();
    // Fewer rounds: each disturbance takes about a millisecond.
    let step_cold = median_of(
        500,
        || disturbance.run(),
        |()| {
            std::hint::black_box(step_once(task, &params, &obstacles));
        },
    );
    // The transport's buffer, kept (tonic keeps one per stream); the message is dropped after.
    let mut buffer = Vec::with_capacity(1 << 14);
    let prost_out = median(
        || output.clone(),
        |output| {
            buffer.clear();
            let response = pb::StreamJointVelocitiesResponse {
                sequence: 1,
                result: Some(pb::stream_joint_velocities_response::Result::Response(
                    convert::step_output_to_proto(output, model),
                )),
            };
            response.encode(&mut buffer).expect("encode");
            std::hint::black_box(&buffer);
        },
    );
    let mut hand_buffer = Vec::with_capacity(1 << 14);
    // The hand encoder borrows the step's output, as the service's does: nothing to clone.
    let hand_out = median(
        || (),
        |()| {
            hand_buffer.clear();
            wire::encode_stream_response(1, &output, model, &mut hand_buffer);
            std::hint::black_box(&hand_buffer);
        },
    );
    assert_eq!(buffer, hand_buffer, "the hand encoder writes prost's bytes");
    InProcess {
        prost_in: prost_in_time,
        hand_in: hand_in_time,
        prost_out,
        hand_out,
        step,
        step_cold,
    }
}

/// `rounds` hand decodings and conversions of `request` as a stream message.
#[inline(never)]
fn count_in(model: &linkavoid::RobotModel, payload: &[u8], rounds: usize) {
    use linkavoid_server::{convert, wire};
    let defaults = linkavoid::Params::default();
    let mut fields = wire::StepFields::default();
    for _ in 0..rounds {
        fields
            .decode_stream_message(std::hint::black_box(payload), usize::MAX)
            .expect("the hand decoder takes it");
        convert::joint_positions(IIWA14_NAME, model, fields.q()).expect("q");
        let task = convert::task_from_view(fields.task()).expect("task");
        let params = convert::params_from_proto(fields.params(), &defaults).expect("params");
        let obstacles = fields.obstacles().expect("obstacles");
        std::hint::black_box((task, params, obstacles));
    }
}

/// `rounds` hand encodings of `output` as a stream answer into a kept buffer.
#[inline(never)]
fn count_out(model: &linkavoid::RobotModel, output: &linkavoid::StepOutput, rounds: usize) {
    let mut buffer = Vec::with_capacity(1 << 14);
    for _ in 0..rounds {
        buffer.clear();
        linkavoid_server::wire::encode_stream_response(1, output, model, &mut buffer);
        std::hint::black_box(&buffer);
    }
}

/// The hand conversions of `request` in and out, `rounds` times each (`--count-rounds`).
fn count_conversions(
    model: &linkavoid::RobotModel,
    request: &pb::ComputeJointVelocitiesRequest,
    rounds: usize,
) {
    use prost::Message;
    let payload = pb::StreamJointVelocitiesRequest {
        sequence: 1,
        request: Some(request.clone()),
    }
    .encode_to_vec();
    let mut obstacles = Vec::new();
    linkavoid_server::convert::obstacles_from_proto(&request.obstacles, &mut obstacles)
        .expect("obstacles");
    let task = linkavoid_server::convert::task_from_proto(request.task.as_ref()).expect("task");
    let params = linkavoid::Params::default();
    let input = linkavoid::StepInput {
        q: &request.q,
        obstacles: &obstacles,
        task,
        params: &params,
        base_pose: None,
        joint_velocity_limits: &[],
    };
    let mut data = linkavoid::StepData::new(model);
    let output = linkavoid::step(model, &mut data, &input).expect("step");
    count_in(model, &payload, rounds);
    count_out(model, &output, rounds);
    println!(
        "{rounds} rounds of the hand conversions in and out, {} obstacles, {} active points",
        request.obstacles.len(),
        output.active_points.len()
    );
}

fn print_in_process(
    model: &linkavoid::RobotModel,
    obstacles: usize,
    request: &pb::ComputeJointVelocitiesRequest,
) {
    let t = in_process(model, request);
    println!(
        "in process, {obstacles} obstacles: request in (decode + conversion) prost {:.2} µs, by hand {:.2} µs; answer out (conversion + encode) prost {:.2} µs, by hand {:.2} µs; in + out prost {:.2} µs, by hand {:.2} µs ({:.1}x); core step {:.1} µs, cold (caches and branch predictors) {:.1} µs",
        t.prost_in,
        t.hand_in,
        t.prost_out,
        t.hand_out,
        t.prost_in + t.prost_out,
        t.hand_in + t.hand_out,
        (t.prost_in + t.prost_out) / (t.hand_in + t.hand_out),
        t.step,
        t.step_cold
    );
}

/// A set of CPUs, for `--pin`.
#[derive(Clone, Copy)]
struct CpuSet(libc::cpu_set_t);

impl CpuSet {
    /// The CPUs this thread may run on.
    fn of_this_thread() -> Self {
        // SAFETY: `sched_getaffinity` writes at most `size_of::<cpu_set_t>()` bytes into the
        // zeroed set.
        let (result, set) = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            let result =
                libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set);
            (result, set)
        };
        check_affinity_call("sched_getaffinity", result);
        Self(set)
    }

    fn cpus(&self) -> Vec<usize> {
        let capacity = 8 * std::mem::size_of::<libc::cpu_set_t>();
        // SAFETY: every index is below the set's capacity.
        (0..capacity)
            .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &self.0) })
            .collect()
    }

    fn of(cpus: &[usize]) -> Self {
        // SAFETY: a zeroed `cpu_set_t` is the empty set; the indices come from `cpus()`, below
        // its capacity.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &cpu in cpus {
                libc::CPU_SET(cpu, &mut set);
            }
            Self(set)
        }
    }

    /// Binds the calling thread to these CPUs; a thread it starts inherits them.
    fn pin_this_thread(&self) {
        // SAFETY: `sched_setaffinity` reads `size_of::<cpu_set_t>()` bytes of the set.
        let result =
            unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.0) };
        check_affinity_call("sched_setaffinity", result);
    }
}

fn check_affinity_call(name: &str, result: libc::c_int) {
    if result != 0 {
        eprintln!("--pin: {name} failed: {}", std::io::Error::last_os_error());
        std::process::exit(2);
    }
}

/// `--pin`'s placement: the server's threads on `server`, the rest on `others`.
#[derive(Clone, Copy)]
struct Cpus {
    server: CpuSet,
    others: CpuSet,
}

impl Cpus {
    /// The last of the CPUs this process may use for the server, the others for the rest.
    fn split() -> Self {
        let cpus = CpuSet::of_this_thread().cpus();
        let Some((&last, others)) = cpus.split_last().filter(|(_, others)| !others.is_empty())
        else {
            eprintln!("--pin needs at least 2 CPUs, this process may use {cpus:?}");
            std::process::exit(2);
        };
        Self {
            server: CpuSet::of(&[last]),
            others: CpuSet::of(others),
        }
    }
}

fn main() {
    let cli = Cli::parse();
    // Before any other thread starts, so that all of them inherit it but the server's.
    let pin = cli.pin.then(Cpus::split);
    if let Some(cpus) = pin {
        cpus.others.pin_this_thread();
    }
    let clients_runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("client")
        .enable_all()
        .build()
        .expect("client runtime");
    let model = linkavoid_server::iiwa14().expect("iiwa14");
    if let Some(rounds) = cli.count_rounds {
        let n = cli.obstacles.first().copied().unwrap_or(16);
        count_conversions(&model, &request(n), rounds);
        return;
    }
    if cli.only_in_process {
        for &n in &cli.obstacles {
            print_in_process(&model, n, &request(n));
        }
        return;
    }
    let mut servers = Vec::new();
    for &n in &cli.obstacles {
        // The echo answers with the real response to the same request.
        let request = request(n);
        let probe = start_server(pb::ComputeJointVelocitiesResponse::default(), pin);
        let response = clients_runtime.block_on(async {
            LinkAvoidanceClient::new(channel(probe.address).await)
                .compute_joint_velocities(request.clone())
                .await
                .expect("probe")
                .into_inner()
        });
        drop(probe);
        servers.push((n, request, start_server(response, pin)));
    }
    if cli.only_paired {
        print_paired_stream(
            &clients_runtime,
            &model,
            &servers,
            cli.paired_repeats.max(1),
            cli.paired_messages.max(1),
            cli.paired_one_side,
        );
        return;
    }
    if !cli.only_1khz {
        // Each unary call makes its own scratch; what that costs decides whether a pool pays.
        let rounds = 100_000;
        let started = Instant::now();
        for _ in 0..rounds {
            std::hint::black_box(linkavoid::StepData::new(std::hint::black_box(&model)));
        }
        println!(
            "StepData::new (the scratch each unary call makes): {:.0} ns",
            started.elapsed().as_nanos() as f64 / rounds as f64
        );
        for (n, request, _) in &servers {
            print_in_process(&model, *n, request);
        }
        println!();
        println!(
            "iiwa14 ({} joints), {} s per cell; latencies in µs; no-op = linkavoid.v1.Echo with the same request and response bytes\n",
            model.dof(),
            cli.duration
        );
        println!("| rpc | obstacles | clients | p50 | p99 | p99.9 | calls/s | no-op p50 | no-op p99 | no-op p99.9 | no-op calls/s | p50 − no-op p50 |");
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
        for rpc in [Rpc::Unary, Rpc::Stream] {
            for (n, request, server) in &servers {
                for &clients in &cli.clients {
                    let step = measure(
                        &clients_runtime,
                        server.address,
                        rpc,
                        Target::Step,
                        request,
                        clients,
                        cli.duration,
                    );
                    let echo = measure(
                        &clients_runtime,
                        server.address,
                        rpc,
                        Target::Echo,
                        request,
                        clients,
                        cli.duration,
                    );
                    println!(
                        "| {} | {n} | {clients} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1} |",
                        if rpc == Rpc::Unary { "unary" } else { "stream" },
                        step.p50, step.p99, step.p999, step.per_second,
                        echo.p50, echo.p99, echo.p999, echo.per_second,
                        step.p50 - echo.p50
                    );
                }
            }
        }
        if cli.paired_repeats > 0 {
            print_paired_stream(
                &clients_runtime,
                &model,
                &servers,
                cli.paired_repeats,
                cli.paired_messages.max(1),
                cli.paired_one_side,
            );
        }
    }
    if cli.khz_seconds > 0.0 || cli.only_1khz {
        let seconds = if cli.khz_seconds > 0.0 {
            cli.khz_seconds
        } else {
            60.0
        };
        // The 16-obstacle server where measured, else the largest.
        let Some((obstacles, _, server)) = servers
            .iter()
            .find(|(n, _, _)| *n == 16)
            .or_else(|| servers.iter().max_by_key(|(n, _, _)| *n))
        else {
            eprintln!("no obstacle count given");
            return;
        };
        let address = server.address;
        one_khz(
            &clients_runtime,
            address,
            *obstacles,
            seconds,
            cli.idle_streams,
        );
    }
}
