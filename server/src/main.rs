//! `linkavoid-server`: the linkavoid gRPC service on the command line.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use linkavoid_server::{Config, Limits, RobotSpec, TlsPart, TlsPem, DEFAULT_ADDRESS, IIWA14_NAME};

/// mimalloc rather than the system's: a step's answer is some fifty small vectors (prost gives
/// each 3-vector its own), which it allocates and frees in a third of the time (conversion back
/// of a 16-obstacle answer 1.6 -> 0.66 us, `linkavoid-bench --only-in-process`).
///
/// mimalloc keeps freed pages until the thread that freed them allocates again 10 ms later, so
/// an idle server holds what its last clients left: run it with `MIMALLOC_PURGE_DELAY=0` (the
/// container image and the Kubernetes manifest do) to give them back at once (after 64 unread
/// 3.5 MB answers: 110 MiB resident by default, 36-39 MiB with it; `tests/resources.rs`).
/// mimalloc reads it when the process starts, before `main`, so it is the environment's to set.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Serves linkavoid.v1.LinkAvoidance: the joint velocities of the null-space link avoidance
/// step (eq. 26) for a joint state, obstacles and an end-effector task, one call at a time or
/// as a bidirectional stream for control loops. Also serves the standard gRPC health service
/// and server reflection, so `grpcurl` works with no .proto at hand.
///
/// Logs go to stderr; set RUST_LOG (e.g. RUST_LOG=linkavoid_server=debug) for more. SIGINT or
/// SIGTERM stops the server after open calls finish (up to --shutdown-grace).
#[derive(Debug, Parser)]
#[command(name = "linkavoid-server", version, about, long_about)]
struct Cli {
    /// Address to listen on. The default is loopback only; listening on other interfaces
    /// (e.g. 0.0.0.0:50051) exposes the service to the network, use TLS then.
    #[arg(long, default_value = DEFAULT_ADDRESS)]
    listen: SocketAddr,

    /// A robot to serve (repeatable), as NAME=path/to/robot.urdf with options after commas:
    /// tip=LINK the end effector (needed when the tree has several leaves, e.g. an arm with a
    /// gripper), base=LINK the link fixed to the world (default: the root), package=DIR a folder
    /// searched for package://NAME/... meshes (repeatable; the URDF's folder and its parents are
    /// searched after them). Example: --robot panda=panda.urdf,tip=panda_hand. The shipped KUKA
    /// LBR iiwa 14 is always served as "iiwa14" (its description is built in) unless a --robot
    /// gives that name another file.
    #[arg(
        long = "robot",
        value_name = "NAME=URDF[,tip=LINK][,base=LINK][,package=DIR]"
    )]
    robots: Vec<RobotSpec>,

    /// Do not serve the built-in iiwa14 (then at least one --robot is needed).
    #[arg(long)]
    no_default_robot: bool,

    /// Server certificate chain (PEM) to serve TLS; needs --tls-key.
    #[arg(long, value_name = "PEM", requires = "tls_key")]
    tls_cert: Option<PathBuf>,

    /// Server private key (PEM); needs --tls-cert.
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    tls_key: Option<PathBuf>,

    /// CA certificate (PEM) for mutual TLS: clients must present a certificate it signed.
    /// Needs --tls-cert and --tls-key.
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    tls_client_ca: Option<PathBuf>,

    /// Largest request or response message, bytes; larger ones get RESOURCE_EXHAUSTED.
    #[arg(long, default_value_t = Limits::default().max_message_bytes)]
    max_message_bytes: usize,

    /// Most obstacles in one request; more get RESOURCE_EXHAUSTED.
    #[arg(long, default_value_t = Limits::default().max_obstacles)]
    max_obstacles: usize,

    /// Most points of all convex obstacles of one request together; more get
    /// RESOURCE_EXHAUSTED before any hull is built.
    #[arg(long, default_value_t = Limits::default().max_convex_points)]
    max_convex_points: usize,

    /// Most calls computing at once (unary calls, stream messages being answered), over all
    /// clients; past it calls get RESOURCE_EXHAUSTED. Idle streams hold none.
    #[arg(long, default_value_t = Limits::default().max_concurrent_requests)]
    max_concurrent_requests: usize,

    /// Most calls computing at once from one connection (its fair share); past it its calls
    /// get RESOURCE_EXHAUSTED while other clients are still served.
    #[arg(long, default_value_t = Limits::default().max_in_flight_per_connection)]
    max_in_flight_per_connection: usize,

    /// Most connections open at once; one past it is closed as soon as it is accepted.
    #[arg(long, default_value_t = Limits::default().max_connections)]
    max_connections: usize,

    /// Most calls open at once on one HTTP/2 connection (further ones wait).
    #[arg(long, default_value_t = Limits::default().max_streams_per_connection)]
    max_streams_per_connection: u32,

    /// Most bytes of answers computed and not yet sent, over all clients (a client that does
    /// not read its answers keeps them in the server); past it a rollout gets
    /// RESOURCE_EXHAUSTED before it runs.
    #[arg(long, default_value_t = Limits::default().max_unsent_answer_bytes)]
    max_unsent_answer_bytes: usize,

    /// The same per connection (its share); at least --max-message-bytes.
    #[arg(long, default_value_t = Limits::default().max_unsent_answer_bytes_per_connection)]
    max_unsent_answer_bytes_per_connection: usize,

    /// Most samples in a DMP fit or rollout; more get RESOURCE_EXHAUSTED.
    #[arg(long, default_value_t = Limits::default().max_dmp_samples)]
    max_dmp_samples: usize,

    /// Longest a call may run, seconds, when the client sets no shorter deadline
    /// (DEADLINE_EXCEEDED past it). A client's deadline (grpc-timeout) is always honoured.
    #[arg(long, default_value_t = Limits::default().request_timeout.as_secs_f64())]
    request_timeout: f64,

    /// Seconds a stream may go without a message before it is ended (DEADLINE_EXCEEDED).
    #[arg(long, default_value_t = Limits::default().stream_idle_timeout.as_secs_f64())]
    stream_idle_timeout: f64,

    /// Seconds a connection may send nothing before it is closed (live clients answer the
    /// server's keep-alive pings within it; silent sockets and stalled handshakes do not).
    #[arg(long, default_value_t = Limits::default().connection_idle_timeout.as_secs_f64())]
    connection_idle_timeout: f64,

    /// Seconds between the server's HTTP/2 pings of each connection; a peer that does not
    /// answer within as long is dropped.
    #[arg(long, default_value_t = Limits::default().keepalive_interval.as_secs_f64())]
    keepalive_interval: f64,

    /// Seconds open calls (streams) may go on after SIGINT/SIGTERM before they are cut.
    #[arg(long, default_value_t = 5.0)]
    shutdown_grace: f64,

    /// Also serve linkavoid.v1.Echo, a no-op with the same messages (for benchmarks only).
    #[arg(long)]
    enable_echo: bool,
}

fn seconds(name: &str, value: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(value).map_err(|_| format!("--{name}: not a duration: {value}"))
}

fn read(path: &PathBuf, what: &str) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{what} {}: {e}", path.display()))
}

fn config(cli: &Cli) -> Result<Config, String> {
    let mut config = Config::new();
    if !cli.no_default_robot {
        let model = linkavoid_server::iiwa14().map_err(|e| format!("built-in iiwa14: {e}"))?;
        config = config.with_robot(IIWA14_NAME, model);
    }
    for (name, model) in linkavoid_server::load_robots(&cli.robots).map_err(|e| e.to_string())? {
        config = config.with_robot(name, model);
    }
    if config.robots.is_empty() {
        return Err("no robot to serve: give --robot NAME=file.urdf".into());
    }
    config.limits = Limits {
        max_message_bytes: cli.max_message_bytes,
        max_obstacles: cli.max_obstacles,
        max_convex_points: cli.max_convex_points,
        max_concurrent_requests: cli.max_concurrent_requests,
        max_in_flight_per_connection: cli.max_in_flight_per_connection,
        max_connections: cli.max_connections,
        max_streams_per_connection: cli.max_streams_per_connection,
        max_unsent_answer_bytes: cli.max_unsent_answer_bytes,
        max_unsent_answer_bytes_per_connection: cli.max_unsent_answer_bytes_per_connection,
        max_dmp_samples: cli.max_dmp_samples,
        request_timeout: seconds("request-timeout", cli.request_timeout)?,
        stream_idle_timeout: seconds("stream-idle-timeout", cli.stream_idle_timeout)?,
        connection_idle_timeout: seconds("connection-idle-timeout", cli.connection_idle_timeout)?,
        keepalive_interval: seconds("keepalive-interval", cli.keepalive_interval)?,
    };
    config.shutdown_grace = seconds("shutdown-grace", cli.shutdown_grace)?;
    config.echo = cli.enable_echo.then(linkavoid_server::EchoService::default);
    if let (Some(cert), Some(key)) = (&cli.tls_cert, &cli.tls_key) {
        let tls = TlsPem {
            cert: read(cert, "--tls-cert")?,
            key: read(key, "--tls-key")?,
            client_ca: cli
                .tls_client_ca
                .as_ref()
                .map(|ca| read(ca, "--tls-client-ca"))
                .transpose()?,
        };
        // Checked here, so that a bad file stops the server before it says it listens.
        tls.check().map_err(|e| {
            let file = |option: &str, path: &PathBuf| format!("{option} {}", path.display());
            let which = match (e.part, &cli.tls_client_ca) {
                (TlsPart::Cert, _) => file("--tls-cert", cert),
                (TlsPart::Key, _) => file("--tls-key", key),
                (TlsPart::ClientCa, Some(ca)) => file("--tls-client-ca", ca),
                _ => format!(
                    "{} and {}",
                    file("--tls-cert", cert),
                    file("--tls-key", key)
                ),
            };
            format!("{which}: {e}")
        })?;
        config.tls = Some(tls);
    }
    Ok(config)
}

/// A future that completes on SIGINT or SIGTERM. The handlers are installed when this is
/// called, not when the future is first polled: a signal that comes right after
/// `listening on` is printed must stop the server cleanly, not kill it by the default action.
fn shutdown_signal() -> std::io::Result<impl std::future::Future<Output = ()> + Send + 'static> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut interrupt = signal(SignalKind::interrupt())?;
        let mut terminate = signal(SignalKind::terminate())?;
        Ok(async move {
            tokio::select! {
                _ = interrupt.recv() => tracing::info!("SIGINT"),
                _ = terminate.recv() => tracing::info!("SIGTERM"),
            }
        })
    }
    #[cfg(not(unix))]
    {
        Ok(async {
            let _ = tokio::signal::ctrl_c().await;
        })
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let config = match config(&cli) {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(2);
        }
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            tracing::error!("cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        let shutdown =
            shutdown_signal().map_err(|e| format!("cannot listen for SIGINT/SIGTERM: {e}"))?;
        let listener = tokio::net::TcpListener::bind(cli.listen)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", cli.listen))?;
        let address = listener.local_addr().map_err(|e| e.to_string())?;
        if !address.ip().is_loopback() && config.tls.is_none() {
            tracing::warn!(
                %address,
                "listening beyond loopback without TLS: anyone who can reach this address can \
                 command the robots; give --tls-cert and --tls-key (and --tls-client-ca)"
            );
        }
        // One line on stdout with the bound address, so a parent process (a test, a script)
        // that asked for port 0 learns the port.
        println!("listening on {address}");
        linkavoid_server::serve(listener, config, shutdown)
            .await
            .map_err(|e| e.to_string())
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::FAILURE
        }
    }
}
