//! What the integration tests share: a real server on a free loopback port, a real client, and
//! request builders.
#![allow(dead_code)]

use std::net::SocketAddr;

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;
use linkavoid_server::{Config, IIWA14_NAME};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::transport::Channel;

/// A server running in this process; dropping it does not stop it, [`TestServer::stop`] does.
pub struct TestServer {
    pub address: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<(), linkavoid_server::ServeError>>,
}

impl TestServer {
    /// Serves `config` on 127.0.0.1, port chosen by the system.
    pub async fn start(config: Config) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let address = listener.local_addr().unwrap();
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(linkavoid_server::serve(listener, config, async move {
            let _ = stopped.await;
        }));
        Self {
            address,
            stop: Some(stop),
            task,
        }
    }

    /// The iiwa14 with default limits.
    pub async fn iiwa14() -> Self {
        Self::start(iiwa14_config()).await
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.address)
    }

    pub async fn channel(&self) -> Channel {
        Channel::from_shared(self.url())
            .unwrap()
            .connect()
            .await
            .unwrap()
    }

    pub async fn client(&self) -> LinkAvoidanceClient<Channel> {
        LinkAvoidanceClient::new(self.channel().await)
    }

    /// Asks for shutdown and waits for the server to end.
    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        self.task.await.unwrap().unwrap();
    }
}

pub fn iiwa14_config() -> Config {
    Config::new().with_robot(IIWA14_NAME, linkavoid_server::iiwa14().unwrap())
}

/// A configuration of the iiwa14 away from its limits (rad).
pub const Q: [f64; 7] = [0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0];

pub fn sphere(center: [f64; 3], radius: f64) -> pb::Obstacle {
    pb::Obstacle {
        shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere { radius })),
        pose: Some(pb::Pose {
            position: center.to_vec(),
            orientation: vec![],
        }),
        velocity: vec![],
    }
}

pub fn velocity_task(v: [f64; 3]) -> pb::Task {
    pb::Task {
        kind: Some(pb::task::Kind::Velocity(pb::EndEffectorVelocity {
            linear: v.to_vec(),
        })),
    }
}

/// A valid request: the iiwa14 at [`Q`], one sphere near its elbow, a small velocity task.
pub fn request() -> pb::ComputeJointVelocitiesRequest {
    pb::ComputeJointVelocitiesRequest {
        robot: IIWA14_NAME.into(),
        q: Q.to_vec(),
        obstacles: vec![sphere([0.35, 0.1, 0.75], 0.08)],
        task: Some(velocity_task([0.05, 0.0, -0.02])),
        params: None,
    }
}

/// `n` obstacles of every kind, spread around the arm (seeded by their index).
pub fn obstacles(n: usize) -> Vec<pb::Obstacle> {
    (0..n)
        .map(|i| {
            let a = i as f64 * 0.7;
            let position = vec![0.45 * a.cos(), 0.45 * a.sin(), 0.3 + 0.05 * i as f64];
            let orientation = vec![0.0, 0.0, (a / 2.0).sin(), (a / 2.0).cos()];
            let shape = match i % 5 {
                0 => pb::obstacle::Shape::Sphere(pb::Sphere { radius: 0.05 }),
                1 => pb::obstacle::Shape::Box(pb::Box {
                    half_extents: vec![0.05, 0.08, 0.03],
                }),
                2 => pb::obstacle::Shape::Capsule(pb::Capsule {
                    half_length: 0.1,
                    radius: 0.03,
                }),
                3 => pb::obstacle::Shape::Cylinder(pb::Cylinder {
                    half_length: 0.1,
                    radius: 0.04,
                }),
                _ => pb::obstacle::Shape::Convex(pb::ConvexPoints {
                    points: vec![
                        0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.05, 0.05,
                        0.05,
                    ],
                }),
            };
            pb::Obstacle {
                shape: Some(shape),
                pose: Some(pb::Pose {
                    position,
                    orientation,
                }),
                velocity: if i % 2 == 0 {
                    vec![0.01, -0.02, 0.0]
                } else {
                    vec![]
                },
            }
        })
        .collect()
}

/// What came back from one [`raw_call`].
#[derive(Debug)]
pub struct RawAnswer {
    /// grpc-status (from the trailers, or the headers of a trailers-only answer).
    pub status: i32,
    pub message: String,
    /// The messages of the body, undecoded.
    pub messages: Vec<bytes::Bytes>,
}

/// A gRPC frame: uncompressed flag, big-endian length, payload.
pub fn frame(payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8];
    out.extend_from_slice(&(payload.len() as u32).to_be_bytes());
    out.extend_from_slice(payload);
    out
}

/// Posts `body` (already framed, possibly broken) to `path` straight onto HTTP/2; `None` body
/// sends HEADERS with END_STREAM and nothing else. No client library stands between: the
/// answer is what the server sent (a tonic client, for one, reports its own deadline's expiry
/// as `CANCELLED`, whatever the server answers).
pub async fn raw_call(address: SocketAddr, path: &str, body: Option<Vec<u8>>) -> RawAnswer {
    raw_call_with(address, path, &[], body, std::time::Duration::ZERO).await
}

/// [`raw_call`] with extra request `headers` (e.g. `grpc-timeout`), the body sent
/// `body_delay` after the headers.
pub async fn raw_call_with(
    address: SocketAddr,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<Vec<u8>>,
    body_delay: std::time::Duration,
) -> RawAnswer {
    use bytes::Buf;
    let tcp = tokio::net::TcpStream::connect(address).await.unwrap();
    let (client, connection) = h2::client::handshake(tcp).await.unwrap();
    tokio::spawn(connection);
    let mut client = client.ready().await.unwrap();
    let mut request = http::Request::post(format!("http://{address}{path}"))
        .header("content-type", "application/grpc")
        .header("te", "trailers");
    for (name, value) in headers {
        request = request.header(*name, *value);
    }
    let (response, mut send) = client
        .send_request(request.body(()).unwrap(), body.is_none())
        .unwrap();
    if let Some(body) = body {
        if !body_delay.is_zero() {
            tokio::time::sleep(body_delay).await;
        }
        // The server may have answered (and reset the stream) already.
        let _ = send.send_data(body.into(), true);
    }
    let response = response.await.unwrap();
    let (head, mut body) = response.into_parts();
    let mut data = Vec::new();
    while let Some(chunk) = body.data().await {
        let chunk = chunk.unwrap();
        let _ = body.flow_control().release_capacity(chunk.len());
        data.extend_from_slice(&chunk);
    }
    let trailers = body.trailers().await.unwrap();
    let headers = trailers.as_ref().unwrap_or(&head.headers);
    let status = headers
        .get("grpc-status")
        .map(|v| v.to_str().unwrap().parse().unwrap())
        .unwrap_or(-1);
    let message = headers
        .get("grpc-message")
        .map(|v| percent_decode(v.as_bytes()))
        .unwrap_or_default();
    let mut messages = Vec::new();
    let mut rest = bytes::Bytes::from(data);
    while rest.len() >= 5 {
        let _compressed = rest.get_u8();
        let len = rest.get_u32() as usize;
        messages.push(rest.split_to(len));
    }
    RawAnswer {
        status,
        message,
        messages,
    }
}

fn percent_decode(bytes: &[u8]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).unwrap();
            out.push(u8::from_str_radix(hex, 16).unwrap());
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The server binary, for the tests that need a process of its own (its CPU time, its memory,
/// its signals, its command line).
pub const SERVER_BINARY: &str = env!("CARGO_BIN_EXE_linkavoid-server");

/// A `linkavoid-server` process on a free loopback port; killed when dropped.
pub struct ServerProcess {
    pub child: std::process::Child,
    /// `host:port` as it printed `listening on`.
    pub address: String,
}

impl ServerProcess {
    /// Starts the server with `--listen 127.0.0.1:0` and `args`, and waits for its
    /// `listening on` line. `Err((stderr, exit code))` when it stops instead.
    pub fn spawn(args: &[&str]) -> Result<Self, (String, Option<i32>)> {
        use std::io::{BufRead, Read};
        let mut child = std::process::Command::new(SERVER_BINARY)
            .args(["--listen", "127.0.0.1:0"])
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        match line.trim().strip_prefix("listening on ") {
            Some(address) => {
                // Warnings keep flowing to the test's stderr.
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut { stderr }, &mut std::io::stderr());
                });
                Ok(Self {
                    address: address.to_string(),
                    child,
                })
            }
            None => {
                let mut text = String::new();
                let _ = { stderr }.read_to_string(&mut text);
                let status = child.wait().unwrap();
                Err((text, status.code()))
            }
        }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.address)
    }

    pub fn socket_address(&self) -> SocketAddr {
        self.address.parse().unwrap()
    }

    pub async fn client(&self) -> LinkAvoidanceClient<Channel> {
        LinkAvoidanceClient::new(
            Channel::from_shared(self.url())
                .unwrap()
                .connect()
                .await
                .unwrap(),
        )
    }

    fn proc(&self, file: &str) -> String {
        std::fs::read_to_string(format!("/proc/{}/{file}", self.child.id())).unwrap()
    }

    /// Resident memory, KiB (VmRSS).
    pub fn rss_kib(&self) -> u64 {
        self.proc("status")
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap()
    }

    /// CPU time used so far, user and system, all threads, s.
    pub fn cpu_seconds(&self) -> f64 {
        let stat = self.proc("stat");
        // After the command name in parentheses: state is field 3, utime 14 and stime 15.
        let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 1..]
            .split_whitespace()
            .collect();
        let ticks: u64 = fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap();
        // USER_HZ, 100 on Linux.
        ticks as f64 / 100.0
    }

    /// Sends `signal` (a name `kill` knows: TERM, INT, ...).
    pub fn signal(&self, signal: &str) {
        let status = std::process::Command::new("kill")
            .args([&format!("-{signal}"), &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
    }

    /// SIGTERM, then the exit status within 10 s.
    pub fn terminate(mut self) -> std::process::ExitStatus {
        self.signal("TERM");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "the server did not stop within 10 s of SIGTERM"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
