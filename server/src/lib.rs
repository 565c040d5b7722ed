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
mod codec;
mod connection;
pub mod convert;
mod deadline;
mod echo;
mod service;
pub mod status;
pub mod wire;

use std::collections::BTreeMap;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use linkavoid::{Params, RobotModel, UrdfOptions};
use linkavoid_proto::v1::link_avoidance_server::LinkAvoidanceServer;
use tokio::net::TcpListener;
use tokio_stream::StreamExt;
use tonic::codegen::http;
use tonic::transport::server::TcpIncoming;
use tonic::transport::{Certificate, Identity, ServerTlsConfig};

pub use echo::EchoService;
pub use service::{LinkAvoidanceService, StreamBuffers};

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
    /// Most points of all convex obstacles of one request together (their hulls are built on
    /// the workers that answer steps). Default 1024.
    pub max_convex_points: usize,
    /// Most calls computing at once (unary calls, stream messages being answered), over all
    /// connections. Default 256.
    pub max_concurrent_requests: usize,
    /// Most calls computing at once from one connection: its share, so that one client cannot
    /// take every slot. Default 64.
    pub max_in_flight_per_connection: usize,
    /// Most connections open at once; one past it is closed as soon as it is accepted (its
    /// client sees the connection fail and may go to another replica). Default 512, within the
    /// usual limit of 1024 open files. Each connection may hold
    /// `max_unsent_answer_bytes_per_connection` and `max_in_flight_per_connection`.
    pub max_connections: usize,
    /// Most HTTP/2 streams (calls) open at once on one connection. Default 128.
    pub max_streams_per_connection: u32,
    /// Most bytes of answers computed and not yet taken by the transport, over all connections
    /// (a client that does not read its answers keeps them); past it a rollout is refused before
    /// it runs. Default 256 MiB.
    pub max_unsent_answer_bytes: usize,
    /// The same per connection, so that one client cannot take it all; at least
    /// `max_message_bytes`, or the largest answers are always refused. Default 16 MiB.
    pub max_unsent_answer_bytes_per_connection: usize,
    /// Most samples a DMP fit takes or a rollout produces. Default 100 000.
    pub max_dmp_samples: usize,
    /// Longest a DMP call may compute when the client sets no shorter deadline (a client's
    /// deadline is honoured by every call). Default 10 s.
    pub request_timeout: Duration,
    /// A stream with no message for this long is ended (`DEADLINE_EXCEEDED`). Default 30 s.
    pub stream_idle_timeout: Duration,
    /// A connection from which nothing arrives for this long is closed (a live client answers
    /// the server's keep-alive pings well within it). Default 60 s.
    pub connection_idle_timeout: Duration,
    /// How often the server pings each HTTP/2 connection; a peer that does not answer within
    /// the same time is dropped. Default 20 s.
    pub keepalive_interval: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_message_bytes: 4 * 1024 * 1024,
            max_obstacles: 256,
            max_convex_points: 1024,
            max_concurrent_requests: 256,
            max_in_flight_per_connection: 64,
            max_connections: 512,
            max_streams_per_connection: 128,
            max_unsent_answer_bytes: 256 << 20,
            max_unsent_answer_bytes_per_connection: 16 << 20,
            max_dmp_samples: 100_000,
            request_timeout: Duration::from_secs(10),
            stream_idle_timeout: Duration::from_secs(30),
            connection_idle_timeout: Duration::from_secs(60),
            keepalive_interval: Duration::from_secs(20),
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

/// Which part of the TLS material is bad.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TlsPart {
    /// [`TlsPem::cert`].
    Cert,
    /// [`TlsPem::key`].
    Key,
    /// [`TlsPem::client_ca`].
    ClientCa,
    /// The certificate and the key do not go together.
    Pair,
}

/// Why TLS material is refused, and which part.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{reason}")]
pub struct TlsProblem {
    /// The part at fault.
    pub part: TlsPart,
    /// What is wrong with it.
    pub reason: String,
}

impl TlsPem {
    /// Checks every part before anything listens: each PEM holds what it should, and the
    /// certificate and key make an identity the TLS stack accepts.
    ///
    /// # Errors
    /// [`TlsProblem`] naming the bad part.
    pub fn check(&self) -> Result<(), TlsProblem> {
        use rustls_pki_types::pem::PemObject;
        use rustls_pki_types::{CertificateDer, PrivateKeyDer};
        let problem = |part, reason: String| TlsProblem { part, reason };
        let certificates = |part, pem: &[u8]| match CertificateDer::pem_slice_iter(pem)
            .collect::<Result<Vec<_>, _>>()
        {
            Ok(chain) if !chain.is_empty() => Ok(()),
            Ok(_) => Err(problem(part, "no PEM certificate in it".into())),
            Err(e) => Err(problem(part, format!("not a PEM certificate chain: {e}"))),
        };
        certificates(TlsPart::Cert, &self.cert)?;
        PrivateKeyDer::from_pem_slice(&self.key)
            .map_err(|e| problem(TlsPart::Key, format!("not a PEM private key: {e}")))?;
        if let Some(ca) = &self.client_ca {
            certificates(TlsPart::ClientCa, ca)?;
        }
        tonic::transport::Server::builder()
            .tls_config(self.server_config())
            .map(drop)
            .map_err(|e| problem(TlsPart::Pair, error_chain(&e)))
    }

    fn server_config(&self) -> ServerTlsConfig {
        let mut config = ServerTlsConfig::new()
            .identity(Identity::from_pem(&self.cert, &self.key))
            .timeout(HANDSHAKE_TIMEOUT);
        if let Some(ca) = &self.client_ca {
            config = config.client_ca_root(Certificate::from_pem(ca));
        }
        config
    }
}

/// An error and its sources, `: `-joined (tonic's own text is only "transport error").
fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        text.push_str(": ");
        text.push_str(&e.to_string());
        source = e.source();
    }
    text
}

/// HTTP/2 receive window of one stream, bytes (a few step requests).
const STREAM_WINDOW_BYTES: u32 = 1 << 20;
/// HTTP/2 receive window of one connection, bytes.
const CONNECTION_WINDOW_BYTES: u32 = 4 << 20;

/// Longest a TLS handshake may take before the connection is closed.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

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

    /// Adds (or replaces) a robot under `name`, with the core's default parameters for it
    /// (`Params::for_robot`: by the description's robot name, not `name`).
    pub fn with_robot(mut self, name: impl Into<String>, model: RobotModel) -> Self {
        let name = name.into();
        self.robots.insert(
            name.clone(),
            Arc::new(RobotEntry {
                name,
                defaults: Params::for_robot(&model),
                model,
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
    let stopping = service.clone();
    let avoidance = codec::AvoidanceRoutes {
        generated: LinkAvoidanceServer::new(service.clone())
            .max_decoding_message_size(limits.max_message_bytes)
            .max_encoding_message_size(limits.max_message_bytes),
        service,
        max_message_bytes: limits.max_message_bytes,
    };
    let echo = config.echo.clone().map(|echo| echo::EchoRoutes {
        echo,
        max_message_bytes: limits.max_message_bytes,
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

    // Receive windows bound what a client may have in flight towards the server; the send
    // side is bounded by the same windows of the client, which the server never outruns (each
    // answer is produced when the transport asks for it).
    let mut builder = tonic::transport::Server::builder()
        .max_concurrent_streams(limits.max_streams_per_connection)
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
        .http2_keepalive_interval(Some(limits.keepalive_interval))
        .http2_keepalive_timeout(Some(limits.keepalive_interval))
        .tcp_nodelay(true);
    if let Some(tls) = &config.tls {
        tls.check().map_err(|e| ServeError::Tls(e.to_string()))?;
        builder = builder
            .tls_config(tls.server_config())
            .map_err(|e| ServeError::Tls(error_chain(&e)))?;
    }
    let router = builder
        .layer(deadline::DeadlineLayer)
        .layer(tower::util::MapResponseLayer::new(
            transport_statuses as fn(_) -> _,
        ))
        .layer(tower::util::MapResponseLayer::new(
            service::hold_until_sent as fn(_) -> _,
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
        stopping.stop();
        health
            .set_not_serving::<LinkAvoidanceServer<LinkAvoidanceService>>()
            .await;
        health
            .set_service_status("", tonic_health::ServingStatus::NotServing)
            .await;
        let _ = begun_tx.send(());
    };
    let idle = limits.connection_idle_timeout;
    let places = Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    let incoming = TcpIncoming::from(listener)
        .with_nodelay(Some(true))
        .filter_map(move |accepted| match accepted {
            Err(e) => Some(Err(e)),
            Ok(tcp) => match places.clone().try_acquire_owned() {
                Ok(place) => Some(Ok(connection::IdleTimeout::new(tcp, idle, place))),
                Err(_) => {
                    tracing::warn!(
                        limit = limits.max_connections,
                        peer = ?tcp.peer_addr().ok(),
                        "connection refused: the server has its most connections open"
                    );
                    None
                }
            },
        });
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

/// tonic answers some requests itself, before any handler runs or around it (a message over
/// the decoding limit, bytes that do not decode, a call with no message), with codes that are
/// not this service's; this gives them the codes [`status::transport_code`] says.
fn transport_statuses<B>(mut response: http::Response<B>) -> http::Response<B> {
    let headers = response.headers_mut();
    let Some(code) = headers
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<i32>().ok())
        .map(tonic::Code::from)
    else {
        return response;
    };
    let message = headers
        .get("grpc-message")
        .map(|m| String::from_utf8_lossy(m.as_bytes()).replace("%20", " "))
        .unwrap_or_default();
    let mapped = status::transport_code(code, &message);
    if mapped != code {
        headers.insert("grpc-status", http::HeaderValue::from(mapped as i32));
    }
    response
}

/// A robot as `--robot` gives it: `NAME=FILE.urdf` and options after commas,
/// `tip=LINK`, `base=LINK` and `package=DIR` (repeatable), e.g.
/// `panda=/data/panda.urdf,tip=panda_hand`. The options are the core's [`UrdfOptions`], so an
/// arm shipped with a gripper (several leaves) is served without editing its file.
#[derive(Debug, Clone)]
pub struct RobotSpec {
    /// The name requests use.
    pub name: String,
    /// The URDF file.
    pub path: std::path::PathBuf,
    /// The base, the tip and the package search paths.
    pub options: UrdfOptions,
}

impl std::str::FromStr for RobotSpec {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        const FORM: &str = "NAME=FILE.urdf[,tip=LINK][,base=LINK][,package=DIR]...";
        let mut parts = text.split(',');
        let head = parts.next().unwrap_or_default();
        let (name, path) = match head.split_once('=') {
            Some((name, path)) if !name.is_empty() && !path.is_empty() => (name, path),
            _ => return Err(format!("expected {FORM}, got '{}'", shortened(text))),
        };
        let mut options = UrdfOptions::default();
        for part in parts {
            let (key, value) = part
                .split_once('=')
                .filter(|(_, value)| !value.is_empty())
                .ok_or_else(|| {
                    format!(
                        "'{}': an option is KEY=VALUE with KEY one of tip, base, package",
                        shortened(part)
                    )
                })?;
            let once = |slot: &mut Option<String>| match slot {
                Some(_) => Err(format!("'{key}=' given twice")),
                None => {
                    *slot = Some(value.to_string());
                    Ok(())
                }
            };
            match key {
                "tip" => once(&mut options.tip_link)?,
                "base" => once(&mut options.base_link)?,
                "package" => options.package_paths.push(value.into()),
                _ => {
                    return Err(format!(
                        "unknown option '{}=' (expected tip=, base= or package=)",
                        shortened(key)
                    ))
                }
            }
        }
        Ok(Self {
            name: name.to_string(),
            path: path.into(),
            options,
        })
    }
}

/// Why a robot of the command line did not load.
#[derive(Debug, thiserror::Error)]
#[error("robot '{name}': {source}{hint}")]
pub struct RobotLoadError {
    /// The robot's name.
    pub name: String,
    /// Its file.
    pub path: std::path::PathBuf,
    /// What the core said.
    pub source: linkavoid::Error,
    hint: &'static str,
}

/// Loads the robots named on a command line.
///
/// # Errors
/// The first robot that does not load, with the core's reason; a tree with several leaves and
/// no tip chosen says how to choose it (`tip=` of `--robot`).
pub fn load_robots(specs: &[RobotSpec]) -> Result<Vec<(String, RobotModel)>, RobotLoadError> {
    specs
        .iter()
        .map(|spec| {
            RobotModel::from_urdf_file(&spec.path, &spec.options)
                .map(|model| (spec.name.clone(), model))
                .map_err(|source| {
                    let several_leaves = spec.options.tip_link.is_none()
                        && matches!(&source, linkavoid::Error::UrdfInvalid { reason, .. }
                            if reason.contains("choose the tip link"));
                    RobotLoadError {
                        name: spec.name.clone(),
                        path: spec.path.clone(),
                        source,
                        hint: if several_leaves {
                            " with tip= of --robot, e.g. --robot NAME=FILE.urdf,tip=LINK"
                        } else {
                            ""
                        },
                    }
                })
        })
        .collect()
}

/// `text` cut to a length fit for a message line (the rest counted, not printed).
pub(crate) fn shortened(text: &str) -> std::borrow::Cow<'_, str> {
    const MAX_CHARS: usize = 64;
    match text.char_indices().nth(MAX_CHARS) {
        None => text.into(),
        Some((end, _)) => format!("{}... ({} bytes)", &text[..end], text.len()).into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_specs_take_tip_base_and_package_paths() {
        let spec: RobotSpec = "arm=/a/arm.urdf,tip=hand,base=root,package=/p,package=/q"
            .parse()
            .unwrap();
        assert_eq!(spec.name, "arm");
        assert_eq!(spec.path, std::path::PathBuf::from("/a/arm.urdf"));
        assert_eq!(spec.options.tip_link.as_deref(), Some("hand"));
        assert_eq!(spec.options.base_link.as_deref(), Some("root"));
        assert_eq!(
            spec.options.package_paths,
            vec![std::path::PathBuf::from("/p"), "/q".into()]
        );
        let plain: RobotSpec = "arm=arm.urdf".parse().unwrap();
        assert!(plain.options.tip_link.is_none() && plain.options.base_link.is_none());
        assert!(plain.options.package_paths.is_empty());
    }

    #[test]
    fn bad_robot_specs_say_what_is_wrong() {
        for (text, expected) in [
            ("arm", "expected NAME=FILE.urdf"),
            ("=arm.urdf", "expected NAME=FILE.urdf"),
            ("arm=a.urdf,tip", "KEY=VALUE"),
            ("arm=a.urdf,tip=", "KEY=VALUE"),
            ("arm=a.urdf,tip=a,tip=b", "'tip=' given twice"),
            ("arm=a.urdf,colour=red", "unknown option 'colour='"),
        ] {
            let error = text.parse::<RobotSpec>().unwrap_err();
            assert!(error.contains(expected), "{text}: {error}");
        }
        let long = format!("arm=a.urdf,{}=1", "k".repeat(10_000));
        assert!(long.parse::<RobotSpec>().unwrap_err().len() < 200);
    }
}
