//! TLS and mutual TLS with certificates made here: a TLS client is served, a plaintext one is
//! refused; with a client CA, a client without a certificate (or with one from another CA) is
//! refused.

mod common;

use std::time::Duration;

use common::TestServer;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;
use linkavoid_server::TlsPem;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Identity};

/// A CA, a server certificate for `localhost` and a client certificate, all PEM.
struct Pki {
    ca: String,
    server_cert: String,
    server_key: String,
    client_cert: String,
    client_key: String,
}

fn make_pki(name: &str) -> Pki {
    let ca_key = KeyPair::generate().unwrap();
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(DnType::CommonName, format!("{name} test CA"));
    let ca = ca_params.self_signed(&ca_key).unwrap();
    let issuer = Issuer::new(ca_params, ca_key);

    let server_key = KeyPair::generate().unwrap();
    let mut server_params = CertificateParams::new(vec!["localhost".to_string()]).unwrap();
    server_params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    let server_cert = server_params.signed_by(&server_key, &issuer).unwrap();

    let client_key = KeyPair::generate().unwrap();
    let mut client_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    client_params
        .distinguished_name
        .push(DnType::CommonName, format!("{name} controller"));
    client_params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
    let client_cert = client_params.signed_by(&client_key, &issuer).unwrap();

    Pki {
        ca: ca.pem(),
        server_cert: server_cert.pem(),
        server_key: server_key.serialize_pem(),
        client_cert: client_cert.pem(),
        client_key: client_key.serialize_pem(),
    }
}

async fn start(pki: &Pki, mutual: bool) -> TestServer {
    let mut config = common::iiwa14_config();
    config.tls = Some(TlsPem {
        cert: pki.server_cert.clone().into_bytes(),
        key: pki.server_key.clone().into_bytes(),
        client_ca: mutual.then(|| pki.ca.clone().into_bytes()),
    });
    TestServer::start(config).await
}

/// One step through a fresh connection; any failure (handshake, transport, status) is `Err`.
async fn call(url: String, tls: Option<ClientTlsConfig>) -> Result<(), String> {
    let mut endpoint = Channel::from_shared(url)
        .map_err(|e| e.to_string())?
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(5));
    if let Some(tls) = tls {
        endpoint = endpoint.tls_config(tls).map_err(|e| e.to_string())?;
    }
    let channel = endpoint
        .connect()
        .await
        .map_err(|e| format!("connect: {e:?}"))?;
    let answer = LinkAvoidanceClient::new(channel)
        .compute_joint_velocities(common::request())
        .await
        .map_err(|e| format!("call: {e:?}"))?
        .into_inner();
    if answer.qdot.len() == 7 {
        Ok(())
    } else {
        Err(format!("unexpected answer {answer:?}"))
    }
}

fn client_tls(pki: &Pki, with_identity: Option<&Pki>) -> ClientTlsConfig {
    let tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(&pki.ca))
        .domain_name("localhost");
    match with_identity {
        Some(id) => tls.identity(Identity::from_pem(&id.client_cert, &id.client_key)),
        None => tls,
    }
}

#[tokio::test]
async fn tls_client_is_served_and_plaintext_client_refused() {
    let pki = make_pki("tls");
    let server = start(&pki, false).await;
    let https = format!("https://localhost:{}", server.address.port());
    call(https.clone(), Some(client_tls(&pki, None)))
        .await
        .unwrap();
    let plaintext = call(server.url(), None).await;
    assert!(plaintext.is_err(), "plaintext was served: {plaintext:?}");
    // A client that does not trust the server's CA refuses it too.
    let stranger = make_pki("stranger");
    let untrusted = call(https, Some(client_tls(&stranger, None))).await;
    assert!(
        untrusted.is_err(),
        "untrusted server accepted: {untrusted:?}"
    );
    server.stop().await;
}

#[tokio::test]
async fn mutual_tls_refuses_clients_without_a_certificate_from_the_ca() {
    let pki = make_pki("mtls");
    let server = start(&pki, true).await;
    let https = format!("https://localhost:{}", server.address.port());
    call(https.clone(), Some(client_tls(&pki, Some(&pki))))
        .await
        .unwrap();
    let anonymous = call(https.clone(), Some(client_tls(&pki, None))).await;
    assert!(anonymous.is_err(), "client without certificate served");
    let stranger = make_pki("stranger");
    let foreign = call(https, Some(client_tls(&pki, Some(&stranger)))).await;
    assert!(foreign.is_err(), "client with a foreign certificate served");
    let plaintext = call(server.url(), None).await;
    assert!(plaintext.is_err(), "plaintext was served");
    server.stop().await;
}
