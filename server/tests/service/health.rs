//! Standard gRPC health and server reflection, as a generic tool would use them.

use tokio_stream::StreamExt;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;
use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
use tonic_reflection::pb::v1::ServerReflectionRequest;

use crate::common::TestServer;

#[tokio::test]
async fn health_reports_serving_for_the_server_and_the_service() {
    let server = TestServer::iiwa14().await;
    let mut health = HealthClient::new(server.channel().await);
    for service in ["", "linkavoid.v1.LinkAvoidance"] {
        let status = health
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner()
            .status;
        assert_eq!(status, ServingStatus::Serving as i32, "service '{service}'");
    }
    let unknown = health
        .check(HealthCheckRequest {
            service: "no.such.Service".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(unknown.code(), tonic::Code::NotFound);
    server.stop().await;
}

async fn reflect(server: &TestServer, request: MessageRequest) -> MessageResponse {
    let mut client = ServerReflectionClient::new(server.channel().await);
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(request),
    };
    let mut answers = client
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    answers
        .next()
        .await
        .unwrap()
        .unwrap()
        .message_response
        .unwrap()
}

#[tokio::test]
async fn reflection_lists_the_service_and_describes_it() {
    let server = TestServer::iiwa14().await;
    let MessageResponse::ListServicesResponse(list) =
        reflect(&server, MessageRequest::ListServices(String::new())).await
    else {
        panic!("expected a service list");
    };
    let names: Vec<_> = list.service.iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&"linkavoid.v1.LinkAvoidance"), "{names:?}");
    assert!(names.contains(&"grpc.health.v1.Health"), "{names:?}");
    let MessageResponse::FileDescriptorResponse(files) = reflect(
        &server,
        MessageRequest::FileContainingSymbol("linkavoid.v1.LinkAvoidance".into()),
    )
    .await
    else {
        panic!("expected a file descriptor");
    };
    assert!(!files.file_descriptor_proto.is_empty());
    server.stop().await;
}

/// Echo is in the descriptor set (so reflection describes it) but served only when enabled.
#[tokio::test]
async fn echo_is_served_only_when_enabled() {
    use linkavoid_proto::v1::echo_client::EchoClient;
    let server = TestServer::iiwa14().await;
    let status = EchoClient::new(server.channel().await)
        .compute_joint_velocities(crate::common::request())
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::Unimplemented);
    server.stop().await;

    let mut config = crate::common::iiwa14_config();
    config.echo = Some(linkavoid_server::EchoService::default());
    let server = TestServer::start(config).await;
    let answer = EchoClient::new(server.channel().await)
        .compute_joint_velocities(crate::common::request())
        .await
        .unwrap()
        .into_inner();
    assert_eq!(answer.qdot, vec![0.0; 7]);
    server.stop().await;
}
