//! The linkavoid gRPC service (`linkavoid.v1.LinkAvoidance`): the core's control step over the
//! network, stateless, one request at a time or as a stream for control loops.
//!
//! The service is thin: [`convert`] turns messages into the core's types (naming the field path
//! of any bad value), the core computes, [`convert`] turns the answer back, and [`status`] maps
//! every error to a gRPC status in one place. Robot models are loaded once and shared; each
//! unary call gets its own scratch data, each stream keeps one for its lifetime.
//!
//! [`serve`] runs the service on a listener until a shutdown future completes; the
//! `linkavoid-server` binary is a command line over it.

mod batch;
pub mod convert;
mod service;
pub mod status;

use std::collections::BTreeMap;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use linkavoid::{Params, RobotModel, UrdfOptions};
use linkavoid_proto::v1::echo_server::EchoServer;
use linkavoid_proto::v1::link_avoidance_server::LinkAvoidanceServer;
use tokio::net::TcpListener;
use tonic::codegen::http;
use tonic::transport::server::TcpIncoming;
use tonic::transport::{Certificate, Identity, ServerTlsConfig};

pub use service::{EchoService, LinkAvoidanceService};

/// The address the server listens on unless told otherwise: loopback only.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:50051";

/// The name the shipped KUKA LBR iiwa 14 is served under.
pub const IIWA14_NAME: &str = "iiwa14";

/// The shipped iiwa14 description (the core builds it in).
pub use linkavoid::IIWA14_URDF;

/// The shipped iiwa14 model.
///
/// # Errors
/// The core's error if the built-in description does not load (a build of a broken file).
pub fn iiwa14() -> linkavoid::Result<RobotModel> {
    RobotModel::iiwa14()
}

/// Limits that keep one client from taking the server down. Past any of them the request gets
/// `RESOURCE_EXHAUSTED`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest encoded request or response message, bytes. Default 4 MiB (gRPC's usual).
    pub max_message_bytes: usize,
    /// Most obstacles in one request. Default 256.
    pub max_obstacles: usize,
    /// Most unary calls in flight plus open streams, over all connections. Default 256.
    pub max_concurrent_requests: usize,
    /// Most HTTP/2 streams (calls) open at once on one connection. Default 128.
    pub max_streams_per_connection: u32,
    /// Most samples a DMP fit takes or a rollout produces. Default 100 000.
    pub max_dmp_samples: usize,
    /// Longest a DMP call may compute when the client sets no shorter deadline (a client's
    /// deadline is honoured by every call). Default 10 s.
    pub request_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_message_bytes: 4 * 1024 * 1024,
            max_obstacles: 256,
            max_concurrent_requests: 256,
            max_streams_per_connection: 128,
            max_dmp_samples: 100_000,
            request_timeout: Duration::from_secs(10),
        }
    }
}

/// TLS material, PEM encoded.
#[derive(Debug, Clone)]
pub struct TlsPem {
    /// The server's certificate chain.
    pub cert: Vec<u8>,
    /// The server's private key.
    pub key: Vec<u8>,
    /// With it, clients must present a certificate signed by this CA (mutual TLS).
    pub client_ca: Option<Vec<u8>>,
}

/// One robot the server serves.
#[derive(Debug)]
pub struct RobotEntry {
    /// The name requests use.
    pub name: String,
    /// The model, shared read-only by every request.
    pub model: RobotModel,
    /// The step parameters a request starts from.
    pub defaults: Params,
}

/// Everything [`serve`] needs.
#[derive(Debug, Clone)]
pub struct Config {
    /// The robots, by the name requests use.
    pub robots: BTreeMap<String, Arc<RobotEntry>>,
    /// Limits on requests.
    pub limits: Limits,
    /// TLS; `None` serves plaintext.
    pub tls: Option<TlsPem>,
    /// Also serve `linkavoid.v1.Echo` with this service (benchmarking only; `None`: off).
    pub echo: Option<EchoService>,
    /// How long open calls may go on after shutdown was asked before they are cut.
    pub shutdown_grace: Duration,
}

impl Config {
    /// No robots, default limits, plaintext, no echo.
    pub fn new() -> Self {
        Self {
            robots: BTreeMap::new(),
            limits: Limits::default(),
            tls: None,
            echo: None,
            shutdown_grace: Duration::from_secs(5),
        }
    }

    /// Adds (or replaces) a robot under `name`, with the core's default parameters.
    pub fn with_robot(mut self, name: impl Into<String>, model: RobotModel) -> Self {
        let name = name.into();
        self.robots.insert(
            name.clone(),
            Arc::new(RobotEntry {
                name,
                model,
                defaults: Params::default(),
            }),
        );
        self
    }
}

impl Default for Config {
    fn default() -> Self {
        Self::new()
    }
}

/// Why the server could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// No robot to serve.
    #[error("no robot to serve")]
    NoRobots,
    /// Bad TLS material.
    #[error("TLS: {0}")]
    Tls(String),
    /// The reflection service could not be built from the descriptors.
    #[error("reflection: {0}")]
    Reflection(String),
    /// The transport failed.
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
}

/// Serves the configured robots on `listener` until `shutdown` completes, then lets open calls
/// finish for up to [`Config::shutdown_grace`].
///
/// Besides `linkavoid.v1.LinkAvoidance` it serves the standard gRPC health service (`SERVING`
/// for the empty name and for `linkavoid.v1.LinkAvoidance` while running, `NOT_SERVING` once
/// shutdown begins) and server reflection (v1 and v1alpha).
///
/// # Errors
/// [`ServeError`] when there is no robot, the TLS material is bad, or the transport fails.
pub async fn serve(
    listener: TcpListener,
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    if config.robots.is_empty() {
        return Err(ServeError::NoRobots);
    }
    let limits = config.limits;
    let service = LinkAvoidanceService::new(config.robots.clone(), limits);
    let avoidance = LinkAvoidanceServer::new(service)
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);
    let echo = config.echo.clone().map(|echo| {
        EchoServer::new(echo)
            .max_decoding_message_size(limits.max_message_bytes)
            .max_encoding_message_size(limits.max_message_bytes)
    });

    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<LinkAvoidanceServer<LinkAvoidanceService>>()
        .await;
    health
        .set_service_status("", tonic_health::ServingStatus::Serving)
        .await;

    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(linkavoid_proto::v1::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServeError::Reflection(e.to_string()))?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(linkavoid_proto::v1::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()
        .map_err(|e| ServeError::Reflection(e.to_string()))?;

    let mut builder = tonic::transport::Server::builder()
        .max_concurrent_streams(limits.max_streams_per_connection)
        .tcp_nodelay(true);
    if let Some(tls) = &config.tls {
        let mut tls_config =
            ServerTlsConfig::new().identity(Identity::from_pem(&tls.cert, &tls.key));
        if let Some(ca) = &tls.client_ca {
            tls_config = tls_config.client_ca_root(Certificate::from_pem(ca));
        }
        builder = builder
            .tls_config(tls_config)
            .map_err(|e| ServeError::Tls(e.to_string()))?;
    }
    let router = builder
        .layer(tower::util::MapRequestLayer::new(
            record_deadline as fn(http::Request<_>) -> _,
        ))
        .layer(tower::util::MapResponseLayer::new(
            too_large_is_resource_exhausted as fn(_) -> _,
        ))
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(avoidance)
        .add_optional_service(echo);

    let local = listener.local_addr().ok();
    tracing::info!(
        address = ?local,
        robots = ?config.robots.keys().collect::<Vec<_>>(),
        tls = config.tls.is_some(),
        mutual_tls = config.tls.as_ref().is_some_and(|t| t.client_ca.is_some()),
        echo = config.echo.is_some(),
        "serving linkavoid.v1.LinkAvoidance"
    );

    let (begun_tx, begun_rx) = tokio::sync::oneshot::channel::<()>();
    let signal = async move {
        shutdown.await;
        tracing::info!("shutdown asked: finishing open calls");
        health
            .set_not_serving::<LinkAvoidanceServer<LinkAvoidanceService>>()
            .await;
        health
            .set_service_status("", tonic_health::ServingStatus::NotServing)
            .await;
        let _ = begun_tx.send(());
    };
    let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
    let server = router.serve_with_incoming_shutdown(incoming, signal);
    let grace = config.shutdown_grace;
    let grace_expired = async move {
        if begun_rx.await.is_ok() {
            tokio::time::sleep(grace).await;
        } else {
            std::future::pending::<()>().await;
        }
    };
    tokio::select! {
        result = server => result?,
        () = grace_expired => tracing::warn!(?grace, "open calls cut after the shutdown grace"),
    }
    tracing::info!("stopped");
    Ok(())
}

/// When the client's deadline falls (from its `grpc-timeout` header, which tonic keeps out of
/// the handlers' metadata), kept in the request's extensions for the handlers.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Deadline(pub(crate) std::time::Instant);

fn record_deadline<B>(mut request: http::Request<B>) -> http::Request<B> {
    if let Some(timeout) = request
        .headers()
        .get("grpc-timeout")
        .and_then(|v| v.to_str().ok())
        .and_then(parse_grpc_timeout)
    {
        if let Some(at) = std::time::Instant::now().checked_add(timeout) {
            request.extensions_mut().insert(Deadline(at));
        }
    }
    request
}

/// The `grpc-timeout` header (`<digits><unit>`, unit one of H M S m u n), as a duration.
fn parse_grpc_timeout(value: &str) -> Option<Duration> {
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    let amount: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(amount.saturating_mul(3600)),
        "M" => Duration::from_secs(amount.saturating_mul(60)),
        "S" => Duration::from_secs(amount),
        "m" => Duration::from_millis(amount),
        "u" => Duration::from_micros(amount),
        "n" => Duration::from_nanos(amount),
        _ => return None,
    })
}

/// tonic answers a request over the decoding limit with `OUT_OF_RANGE` before any handler runs;
/// this rewrites it to `RESOURCE_EXHAUSTED` (see [`status::map_transport_status`]).
fn too_large_is_resource_exhausted<B>(mut response: http::Response<B>) -> http::Response<B> {
    let headers = response.headers_mut();
    let too_large = headers.get("grpc-status").is_some_and(|v| v == "11")
        && headers.get("grpc-message").is_some_and(|m| {
            let m = String::from_utf8_lossy(m.as_bytes()).replace("%20", " ");
            status::is_message_too_large(tonic::Code::OutOfRange, &m)
        });
    if too_large {
        headers.insert(
            "grpc-status",
            http::HeaderValue::from(tonic::Code::ResourceExhausted as i32),
        );
    }
    response
}

/// Loads the robots named on a command line: each `(name, path)` a URDF file.
///
/// # Errors
/// The core's error for the first file that does not load, with its path.
pub fn load_robots(
    specs: &[(String, std::path::PathBuf)],
) -> linkavoid::Result<Vec<(String, RobotModel)>> {
    specs
        .iter()
        .map(|(name, path)| {
            RobotModel::from_urdf_file(path, &UrdfOptions::default()).map(|m| (name.clone(), m))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeouts_parse_in_every_unit() {
        assert_eq!(parse_grpc_timeout("20m"), Some(Duration::from_millis(20)));
        assert_eq!(parse_grpc_timeout("3S"), Some(Duration::from_secs(3)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("7u"), Some(Duration::from_micros(7)));
        assert_eq!(parse_grpc_timeout("9n"), Some(Duration::from_nanos(9)));
        assert_eq!(parse_grpc_timeout("5x"), None);
        assert_eq!(parse_grpc_timeout(""), None);
        assert_eq!(parse_grpc_timeout("m"), None);
    }
}
