//! The holoplan gRPC server.
//!
//! [`run`] serves `holoplan.v1.HoloPlan` with server reflection (v1 and v1alpha, since grpcurl
//! 1.8.6 speaks only v1alpha), gRPC health and gRPC-Web with CORS on one port, until `shutdown`
//! resolves; in-flight calls are allowed to finish.
//!
//! # Layout
//! - [`config`]: flags and environment, validated with every error at once.
//! - [`limits`]: the request limits table.
//! - [`error`]: the one error -> `tonic::Status` table.
//! - [`session`]: sessions, their state machine and the session table.
//! - [`service`]: the RPC handlers.
//! - [`recording`] / [`replay`]: session recordings and their bit-for-bit replay.
#![forbid(unsafe_code)]

mod calibration_rpc;
pub mod config;
pub mod error;
pub mod frames;
pub mod limits;
pub mod recording;
pub mod replay;
pub mod service;
pub mod session;
mod sessions_rpc;
pub mod state;

use std::{future::Future, sync::Arc};

use holoplan_proto::pb::{self, holo_plan_server::HoloPlanServer};
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::transport::Server;
use tower_http::cors::CorsLayer;

pub use config::{Config, RawConfig, RobotSpec};
pub use service::HoloPlanService;
pub use state::ServerState;

/// Why the server could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// Building the reflection service failed (a broken descriptor: a bug).
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed.
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
}

/// Serves holoplan on `listener` until `shutdown` resolves.
pub async fn run(
    listener: TcpListener,
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let max_message_bytes = config.limits.max_message_bytes;
    let idle_timeout = config.session_idle_timeout;
    let sweep_period = config.idle_sweep_period;
    let state = Arc::new(ServerState::new(config));

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<HoloPlanServer<HoloPlanService>>()
        .await;

    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;

    let service = HoloPlanServer::new(HoloPlanService::new(state.clone()))
        .max_decoding_message_size(max_message_bytes)
        .max_encoding_message_size(max_message_bytes);

    // Idle sessions are closed in the background; the task ends with the server.
    let sweeper = tokio::spawn({
        let state = state.clone();
        async move {
            let mut tick = tokio::time::interval(sweep_period);
            loop {
                tick.tick().await;
                let Some(cutoff) = tokio::time::Instant::now().checked_sub(idle_timeout) else {
                    continue;
                };
                for session in state.sessions.take_idle(cutoff) {
                    let session = session.lock().await;
                    tracing::info!(session = %session.id, "closed idle session");
                }
            }
        }
    });

    tracing::info!(addr = ?listener.local_addr().ok(), "holoplan serving");
    let result = Server::builder()
        // gRPC-Web arrives over HTTP/1.1; tonic-web translates it, CORS lets browsers call.
        .accept_http1(true)
        .layer(CorsLayer::permissive())
        .layer(tonic_web::GrpcWebLayer::new())
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(service)
        .serve_with_incoming_shutdown(TcpListenerStream::new(listener), shutdown)
        .await;
    sweeper.abort();
    health_reporter
        .set_not_serving::<HoloPlanServer<HoloPlanService>>()
        .await;
    result.map_err(ServeError::from)
}
