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
        ..Default::default()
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
