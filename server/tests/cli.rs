//! The `linkavoid-server` command line: `--help` explains every option, `--robot` extends (or
//! replaces) the built-in iiwa14, bad input stops it with a message naming the problem.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;

mod common;

use common::ServerProcess;

const BINARY: &str = common::SERVER_BINARY;

fn iiwa14_path() -> String {
    format!("{}/../urdf/iiwa14.urdf", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn help_explains_every_option() {
    let output = Command::new(BINARY).arg("--help").output().unwrap();
    assert!(output.status.success());
    let help = String::from_utf8(output.stdout).unwrap();
    for option in [
        "--listen",
        "--robot",
        "--no-default-robot",
        "--tls-cert",
        "--tls-key",
        "--tls-client-ca",
        "--max-message-bytes",
        "--max-obstacles",
        "--max-concurrent-requests",
        "--max-streams-per-connection",
        "--max-connections",
        "--max-unsent-answer-bytes",
        "--max-dmp-samples",
        "--request-timeout",
        "--shutdown-grace",
        "--enable-echo",
        "RUST_LOG",
        "127.0.0.1:50051",
    ] {
        assert!(help.contains(option), "--help does not mention {option}");
    }
}

#[test]
fn a_missing_urdf_stops_the_server_with_its_path() {
    let output = Command::new(BINARY)
        .args([
            "--listen",
            "127.0.0.1:0",
            "--robot",
            "arm=/no/such/arm.urdf",
        ])
        .env("RUST_LOG", "error")
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("/no/such/arm.urdf"), "{stderr}");
}

#[test]
fn no_robot_at_all_is_refused() {
    let output = Command::new(BINARY)
        .args(["--listen", "127.0.0.1:0", "--no-default-robot"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("no robot to serve"));
}

#[test]
fn robots_from_the_command_line_join_the_built_in_one() {
    let server =
        ServerProcess::spawn(&["--robot", &format!("iiwa14_from_file={}", iiwa14_path())]).unwrap();
    let address = server.address.clone();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let names = runtime.block_on(async {
        let channel = tonic::transport::Channel::from_shared(format!("http://{address}"))
            .unwrap()
            .timeout(Duration::from_secs(10))
            .connect()
            .await
            .unwrap();
        LinkAvoidanceClient::new(channel)
            .list_robots(pb::ListRobotsRequest {})
            .await
            .unwrap()
            .into_inner()
            .robots
            .into_iter()
            .map(|r| (r.name, r.joints.len()))
            .collect::<Vec<_>>()
    });
    drop(server);
    assert_eq!(
        names,
        vec![
            ("iiwa14".to_string(), 7),
            ("iiwa14_from_file".to_string(), 7)
        ]
    );
}

/// Runs the server until it prints its first stdout line (or exits), then stops it; returns
/// (stdout, stderr, exit code if it exited by itself).
fn run_briefly(args: &[&str]) -> (String, String, Option<i32>) {
    use std::io::Read;
    let mut child = Command::new(BINARY)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let exited = child.try_wait().unwrap().map(|s| s.code());
    let code = match exited {
        Some(code) => code,
        None => {
            // Still serving: stop it (SIGKILL; the stderr so far is what we check).
            let _ = child.kill();
            let status = child.wait().unwrap();
            if line.is_empty() {
                status.code()
            } else {
                None
            }
        }
    };
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    (line, stderr, code)
}

#[test]
fn listening_beyond_loopback_without_tls_warns() {
    let (stdout, stderr, _) = run_briefly(&["--listen", "0.0.0.0:0"]);
    assert!(stdout.starts_with("listening on 0.0.0.0:"), "{stdout}");
    assert!(stderr.contains("beyond loopback without TLS"), "{stderr}");
    let (_, stderr, _) = run_briefly(&["--listen", "127.0.0.1:0"]);
    assert!(!stderr.contains("without TLS"), "{stderr}");
}

#[test]
fn a_bad_tls_file_is_named_before_anything_listens() {
    let dir = std::env::temp_dir().join(format!("linkavoid-cli-tls-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let garbage = dir.join("garbage.pem");
    std::fs::write(&garbage, "not a certificate\n").unwrap();
    let garbage = garbage.to_str().unwrap();
    let (stdout, stderr, code) = run_briefly(&[
        "--listen",
        "127.0.0.1:0",
        "--tls-cert",
        garbage,
        "--tls-key",
        garbage,
    ]);
    assert_eq!(stdout, "", "nothing may listen: {stdout}");
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("--tls-cert {garbage}: ")),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sigterm_right_after_listening_stops_cleanly() {
    for _ in 0..5 {
        let status = ServerProcess::spawn(&[]).unwrap().terminate();
        // Exit code 0: the handler ran (killed by the default action there is no code).
        assert_eq!(status.code(), Some(0), "{status:?}");
    }
}

#[test]
fn the_health_probe_says_whether_the_server_is_serving() {
    const PROBE: &str = env!("CARGO_BIN_EXE_linkavoid-health");
    let server = ServerProcess::spawn(&[]).unwrap();
    let address = server.address.clone();
    let probe = |service: &str| {
        Command::new(PROBE)
            .args([address.as_str(), service])
            .output()
            .unwrap()
            .status
            .code()
    };
    assert_eq!(probe(""), Some(0));
    assert_eq!(probe("linkavoid.v1.LinkAvoidance"), Some(0));
    assert_eq!(probe("no.such.Service"), Some(1));
    assert_eq!(server.terminate().code(), Some(0));
    assert_eq!(probe(""), Some(1), "nothing listens any more");
}

/// What `deploy/` ships must agree with the server it runs, though no container is built here:
/// the image's toolchain is the workspace's `rust-version`, one port throughout (the listen
/// address, `EXPOSE`, the health check, the pod's port and both probes, the Service), every
/// flag given to the server is one `--help` lists, the readiness probe asks the health service
/// for the service's own name, and the pod is given longer to stop than the server's grace.
#[test]
fn the_deployment_files_agree_with_the_server() {
    let root = format!("{}/..", env!("CARGO_MANIFEST_DIR"));
    let read = |path: &str| std::fs::read_to_string(format!("{root}/{path}")).unwrap();
    let (dockerfile, manifest, workspace) = (
        read("deploy/Dockerfile"),
        read("deploy/kubernetes/linkavoid.yaml"),
        read("Cargo.toml"),
    );
    let rust_version = workspace
        .lines()
        .find_map(|l| l.strip_prefix("rust-version = "))
        .unwrap()
        .trim_matches('"');
    assert!(
        dockerfile.contains(&format!("FROM rust:{rust_version}-")),
        "deploy/Dockerfile must build with rust {rust_version} (the workspace's rust-version)"
    );

    const PORT: &str = "50051";
    assert!(
        linkavoid_server::DEFAULT_ADDRESS.ends_with(&format!(":{PORT}")),
        "the default address's port is the deployment's"
    );
    for needle in [
        format!("\"--listen\", \"0.0.0.0:{PORT}\""),
        format!("EXPOSE {PORT}\n"),
        format!("\"127.0.0.1:{PORT}\"]"),
        "ENV MIMALLOC_PURGE_DELAY=0\n".to_string(),
    ] {
        assert!(dockerfile.contains(&needle), "Dockerfile lacks {needle}");
    }
    for needle in [
        format!("containerPort: {PORT}}}"),
        format!("grpc: {{port: {PORT}, service: {}}}", health_name()),
        format!("grpc: {{port: {PORT}}}"),
        format!("port: {PORT}, targetPort: grpc"),
        "clusterIP: None".to_string(),
        "{name: MIMALLOC_PURGE_DELAY, value: \"0\"}".to_string(),
    ] {
        assert!(manifest.contains(&needle), "linkavoid.yaml lacks {needle}");
    }

    let help =
        String::from_utf8(Command::new(BINARY).arg("--help").output().unwrap().stdout).unwrap();
    let flags = |text: &str| -> Vec<String> {
        text.split(|c: char| c == '"' || c.is_whitespace())
            .filter(|w| w.starts_with("--") && w.len() > 2)
            .map(str::to_string)
            .collect()
    };
    let entrypoint = dockerfile
        .lines()
        .find(|l| l.starts_with("ENTRYPOINT"))
        .unwrap();
    let args = manifest
        .lines()
        .find(|l| l.trim_start().starts_with("args:"))
        .unwrap();
    for flag in flags(entrypoint).into_iter().chain(flags(args)) {
        assert!(
            help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")),
            "{flag} (deploy/) is not a flag of linkavoid-server"
        );
    }

    let number_after = |text: &str, key: &str| -> f64 {
        let rest = &text[text.find(key).unwrap_or_else(|| panic!("no {key}")) + key.len()..];
        rest.trim_start_matches([' ', '"', ',', ':'])
            .split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let grace = number_after(args, "--shutdown-grace");
    let termination = number_after(&manifest, "terminationGracePeriodSeconds");
    assert!(
        termination > grace,
        "the pod's {termination} s to stop must exceed the server's {grace} s grace"
    );
}

/// The name the readiness probe must ask for: the service's own, which turns NOT_SERVING when
/// shutdown begins.
fn health_name() -> &'static str {
    linkavoid_proto::v1::link_avoidance_server::SERVICE_NAME
}
