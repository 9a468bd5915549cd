//! The transports a headset and an operator use: gRPC-Web over HTTP/1.1 (with CORS), server
//! reflection (v1 and v1alpha), gRPC health, and the console's pages on the same port.

mod support;

use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use http::{Method, Request, header};
use hyper_util::{client::legacy::Client, rt::TokioExecutor};
use support::{TestServer, answer, refusal};
use tokio_stream::StreamExt;
use tonic_health::pb::{
    HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
};

#[tokio::test]
async fn grpc_web_unary_over_http1() {
    let server = TestServer::start().await;
    // hyper's legacy client built with `build_http` speaks HTTP/1.1, as a browser's fetch does.
    let http1 = Client::builder(TokioExecutor::new()).build_http();
    let web = tower::ServiceBuilder::new()
        .layer(tonic_web::GrpcWebClientLayer::new())
        .service(http1);
    let mut client = HoloPlanClient::with_origin(web, server.url().parse().unwrap());
    let session = answer(client.create_session(pb::CreateSessionRequest {
        label: "headset".into(),
        handedness: pb::Handedness::UnityLeftHanded as i32,
        ..Default::default()
    }))
    .await
    .session
    .unwrap();
    assert_eq!(session.label, "headset");
    assert_eq!(session.handedness, pb::Handedness::UnityLeftHanded as i32);
    // Errors travel in gRPC-Web trailers too.
    let status = refusal(client.get_session(pb::GetSessionRequest {
        session_id: "nope".into(),
    }))
    .await;
    assert_eq!(status.code(), tonic::Code::NotFound);
}

#[tokio::test]
async fn the_console_is_served_on_the_grpc_port_beside_grpc_web_and_grpc() {
    use http_body_util::BodyExt;
    let server = TestServer::start().await;
    let http1 =
        Client::builder(TokioExecutor::new()).build_http::<http_body_util::Empty<bytes::Bytes>>();
    let get = |path: &str| {
        http1.request(
            Request::builder()
                .method(Method::GET)
                .uri(format!("{}{path}", server.url()))
                .body(http_body_util::Empty::new())
                .unwrap(),
        )
    };
    let page = get("/").await.unwrap();
    assert_eq!(page.status(), http::StatusCode::OK);
    assert_eq!(
        page.headers()[header::CONTENT_TYPE],
        "text/html; charset=utf-8"
    );
    assert_eq!(page.headers()[header::X_FRAME_OPTIONS], "DENY");
    let html = page.into_body().collect().await.unwrap().to_bytes();
    assert!(String::from_utf8_lossy(&html).contains("/console/app.js"));
    let info = get("/console/info.json").await.unwrap();
    let info: serde_json::Value =
        serde_json::from_slice(&info.into_body().collect().await.unwrap().to_bytes()).unwrap();
    assert_eq!(info["service"], "holoplan.v1.HoloPlan");
    assert_eq!(
        get("/nowhere").await.unwrap().status(),
        http::StatusCode::NOT_FOUND
    );

    // The same port still answers gRPC-Web (HTTP/1.1) and gRPC (HTTP/2).
    let web = tower::ServiceBuilder::new()
        .layer(tonic_web::GrpcWebClientLayer::new())
        .service(Client::builder(TokioExecutor::new()).build_http());
    let mut web = HoloPlanClient::with_origin(web, server.url().parse().unwrap());
    web.create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap();
    let mut grpc = server.client().await;
    grpc.create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap();
    server.shutdown().await;
}

#[tokio::test]
async fn cors_preflight_allows_browser_grpc_web() {
    let server = TestServer::start().await;
    let http1: Client<_, http_body_util::Empty<bytes::Bytes>> =
        Client::builder(TokioExecutor::new()).build_http();
    let preflight = Request::builder()
        .method(Method::OPTIONS)
        .uri(format!(
            "{}/holoplan.v1.HoloPlan/CreateSession",
            server.url()
        ))
        .header(header::ORIGIN, "https://headset.example")
        .header(header::ACCESS_CONTROL_REQUEST_METHOD, "POST")
        .header(
            header::ACCESS_CONTROL_REQUEST_HEADERS,
            "content-type,x-grpc-web",
        )
        .body(http_body_util::Empty::new())
        .unwrap();
    let response = http1.request(preflight).await.unwrap();
    assert!(response.status().is_success(), "{:?}", response.status());
    assert!(
        response
            .headers()
            .contains_key(header::ACCESS_CONTROL_ALLOW_ORIGIN)
    );
}

#[tokio::test]
async fn reflection_lists_the_service_in_both_versions() {
    let server = TestServer::start().await;
    let channel = server.channel().await;

    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let mut v1 = ServerReflectionClient::new(channel.clone());
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut responses = answer(v1.server_reflection_info(tokio_stream::iter([request]))).await;
    let response = responses.next().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = response.message_response else {
        panic!("unexpected reflection answer {response:?}");
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    assert!(
        names.contains(&holoplan_proto::SERVICE_NAME.to_owned()),
        "{names:?}"
    );
    assert!(
        names.contains(&"grpc.health.v1.Health".to_owned()),
        "{names:?}"
    );

    // grpcurl 1.8.6 only speaks v1alpha.
    use tonic_reflection::pb::v1alpha::{
        ServerReflectionRequest as AlphaRequest,
        server_reflection_client::ServerReflectionClient as AlphaClient,
        server_reflection_request::MessageRequest as AlphaMessage,
        server_reflection_response::MessageResponse as AlphaResponse,
    };
    let mut alpha = AlphaClient::new(channel);
    let request = AlphaRequest {
        host: String::new(),
        message_request: Some(AlphaMessage::FileContainingSymbol(
            "holoplan.v1.HoloPlan".into(),
        )),
    };
    let mut responses = answer(alpha.server_reflection_info(tokio_stream::iter([request]))).await;
    let response = responses.next().await.unwrap().unwrap();
    assert!(
        matches!(
            response.message_response,
            Some(AlphaResponse::FileDescriptorResponse(ref f)) if !f.file_descriptor_proto.is_empty()
        ),
        "{response:?}"
    );
}

#[tokio::test]
async fn health_reports_serving() {
    let server = TestServer::start().await;
    let mut health = HealthClient::new(server.channel().await);
    for service in ["", holoplan_proto::SERVICE_NAME] {
        let status = answer(health.check(HealthCheckRequest {
            service: service.into(),
        }))
        .await
        .status;
        assert_eq!(status, ServingStatus::Serving as i32, "service {service:?}");
    }
}

#[tokio::test]
async fn graceful_shutdown_completes() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    client
        .create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap();
    drop(client);
    server.shutdown().await;
}
