//! `linkavoid-health [ADDRESS] [SERVICE]`: asks a server's standard gRPC health service
//! (`grpc.health.v1.Health/Check`) and exits 0 if the answer is SERVING, 1 otherwise. The
//! container image's HEALTHCHECK uses it, so no external probe is needed.
//!
//! ADDRESS defaults to 127.0.0.1:50051, SERVICE to "" (the whole server); the check gives up
//! after 2 s.

use std::process::ExitCode;
use std::time::Duration;

use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::{health_check_response::ServingStatus, HealthCheckRequest};

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let address = args.next().unwrap_or_else(|| "127.0.0.1:50051".into());
    let service = args.next().unwrap_or_default();
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("linkavoid-health: {e}");
            return ExitCode::FAILURE;
        }
    };
    let answer = runtime.block_on(async {
        let channel = tonic::transport::Channel::from_shared(format!("http://{address}"))
            .map_err(|e| e.to_string())?
            .connect_timeout(Duration::from_secs(2))
            .timeout(Duration::from_secs(2))
            .connect()
            .await
            .map_err(|e| format!("{address}: {e}"))?;
        HealthClient::new(channel)
            .check(HealthCheckRequest { service })
            .await
            .map(|r| r.into_inner().status)
            .map_err(|s| format!("{address}: {}", s.message()))
    });
    match answer {
        Ok(status) if status == ServingStatus::Serving as i32 => ExitCode::SUCCESS,
        Ok(status) => {
            let name = ServingStatus::try_from(status).map_or("UNKNOWN", |s| s.as_str_name());
            eprintln!("linkavoid-health: {address}: {name}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("linkavoid-health: {e}");
            ExitCode::FAILURE
        }
    }
}
