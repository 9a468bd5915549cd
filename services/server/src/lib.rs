//! The holoplan gRPC server.
//!
//! [`run`] serves `holoplan.v1.HoloPlan` with server reflection (v1 and v1alpha, since grpcurl
//! 1.8.6 speaks only v1alpha), gRPC health and gRPC-Web with CORS on one port, until `shutdown`
//! resolves; in-flight calls are allowed to finish.
//!
//! # Layout
//! - [`config`]: flags and environment, validated with every error at once.
//! - [`limits`]: the request limits table.
//! - [`stack`]: the tower stack around every HoloPlan call (load shedding, deadlines, spans).
//! - [`error`]: the one error -> `tonic::Status` table.
//! - [`session`]: sessions, their state machine and the session table.
//! - `call`: one call from its start to its recorded answer (the shape every RPC shares).
//! - [`service`]: one short delegation per RPC.
//! - `robot_rpc`: the robot RPCs (Execute with its checks and watchdog, Heartbeat, Stop, state).
//! - [`executions`]: the running executions, reachable without a session lock.
//! - [`selection_rpc`]: SelectPath, hologram-motion selection, selection events.
//! - [`recording`] / [`replay`]: session recordings and their bit-for-bit replay.
#![forbid(unsafe_code)]

mod auth;
mod blocking;
mod calibration_rpc;
mod call;
pub mod config;
mod console;
mod error;
mod executions;
mod frames;
mod kinematics_rpc;
pub mod limits;
mod model_rpc;
mod planning_rpc;
mod preview_rpc;
mod recording;
pub mod replay;
mod robot_rpc;
mod robot_tape;
mod selection;
mod selection_rpc;
mod service;
mod session;
mod sessions_rpc;
pub mod stack;
pub mod state;
mod stored;
mod streams;
mod transport;
mod wire;

use std::{future::Future, sync::Arc};

use holoplan_proto::pb::{self, holo_plan_server::HoloPlanServer};
use tokio::net::TcpListener;
use tonic::transport::Server;
use tonic::transport::server::TcpIncoming;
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
    run_with_state(listener, Arc::new(ServerState::new(config)), shutdown).await
}

/// Serves holoplan over `state` (its robot injected by the caller: tests pass a simulated arm
/// with their own speed) on `listener` until `shutdown` resolves.
///
/// The robot is connected in the background: a robot that cannot be reached does not stop the
/// server; it is reported DISCONNECTED, robot RPCs answer UNAVAILABLE, and connecting is retried
/// every [`ROBOT_RECONNECT_PERIOD`]. At the end the robot is disconnected (Kortex: CloseSession).
pub async fn run_with_state(
    listener: TcpListener,
    state: Arc<ServerState>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let max_message_bytes = state.config.limits.max_message_bytes;
    let idle_timeout = state.config.session_idle_timeout;
    let sweep_period = state.config.idle_sweep_period;
    let robot_link = tokio::spawn(keep_robot_connected(
        state.robot.clone(),
        state.config.robot.to_uri(),
    ));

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
    let service = stack::CallStack::new(service, state.config.calls.clone());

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
                    state.streams.close_session(&session.id);
                    tracing::info!(session = %session.id, "closed idle session");
                }
            }
        }
    });

    // Keepalive pings notice a headset that dropped off the network without closing; the
    // stream cap bounds what one connection may hold open.
    let mut server = Server::builder()
        .http2_keepalive_interval(Some(state.config.keepalive.interval))
        .http2_keepalive_timeout(Some(state.config.keepalive.timeout))
        .max_concurrent_streams(Some(config::MAX_CONCURRENT_STREAMS));
    if let Some(tls) = &state.config.tls {
        server = server.tls_config(tls.server_config())?;
    }
    let addr = listener.local_addr().ok();
    tracing::info!(?addr, tls = state.config.tls.is_some(), "holoplan serving");
    if let Some(addr) = addr {
        let scheme = if state.config.tls.is_some() {
            "https"
        } else {
            "http"
        };
        tracing::info!("operator console at {scheme}://{addr}/");
    }
    let result = server
        // gRPC-Web arrives over HTTP/1.1; tonic-web translates it, CORS lets browsers call.
        .accept_http1(true)
        .layer(cors(&state.config))
        // The browser console's files (GETs) are answered before tonic-web, which refuses any
        // HTTP/1.1 request that is not gRPC-Web.
        .layer(console::ConsoleLayer::new(&state.config))
        // Before tonic-web rewrites the content type: Execute must know a gRPC-Web caller.
        .layer(transport::MarkTransportLayer)
        .layer(tonic_web::GrpcWebLayer::new())
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(service)
        .serve_with_incoming_shutdown(incoming(listener), {
            // Server streams end first, so graceful shutdown does not wait on them forever.
            let state = state.clone();
            async move {
                shutdown.await;
                // A moving arm is stopped first, and its execution's end recorded.
                if robot_rpc::stop_executions(&state, None).await {
                    tracing::info!("shutting down: the running execution was stopped");
                }
                let _ = state.stopping.send(true);
            }
        })
        .await;
    sweeper.abort();
    robot_link.abort();
    if let Err(e) = state.robot.disconnect().await {
        tracing::warn!("disconnecting the robot: {e}");
    }
    // Every open session's recording is finished (and synced to disk) before the process ends.
    for session in state.sessions.take_all() {
        let session = session.lock().await;
        if let Some(recording) = &session.recording
            && let Err(e) = recording.finish()
        {
            tracing::error!(session = %session.id, "{e}");
        }
    }
    health_reporter
        .set_not_serving::<HoloPlanServer<HoloPlanService>>()
        .await;
    result.map_err(ServeError::from)
}

/// gRPC-Web CORS: permissive without an operator token (loopback, or `--insecure`); with one,
/// only the `--allow-origin` origins (none by default), so a web page elsewhere cannot drive
/// the arm through an operator's browser.
fn cors(config: &Config) -> CorsLayer {
    use tower_http::cors::{AllowHeaders, AllowOrigin};
    if config.operator_token.is_none() {
        return CorsLayer::permissive();
    }
    let origins: Vec<http::HeaderValue> = config
        .allowed_origins
        .iter()
        .filter_map(|o| http::HeaderValue::from_str(o).ok())
        .collect();
    CorsLayer::new()
        .allow_origin(AllowOrigin::list(origins))
        .allow_methods([http::Method::POST, http::Method::OPTIONS])
        .allow_headers(AllowHeaders::mirror_request())
        .expose_headers([
            http::HeaderName::from_static("grpc-status"),
            http::HeaderName::from_static("grpc-message"),
            http::HeaderName::from_static("grpc-status-details-bin"),
        ])
}

/// The accepted connections of `listener`, without Nagle's algorithm: a large answer (a plan's
/// waypoints) would otherwise end in a segment held back until the client's delayed ACK
/// (40 ms on Linux), more than two headset frames.
fn incoming(listener: TcpListener) -> TcpIncoming {
    TcpIncoming::from(listener).with_nodelay(Some(true))
}

/// How often connecting to an unreachable robot is retried.
pub const ROBOT_RECONNECT_PERIOD: std::time::Duration = std::time::Duration::from_secs(1);

/// Connects the robot, and reconnects it whenever its connection is lost, until aborted.
async fn keep_robot_connected(robot: Arc<dyn holoplan_kortex::RobotDriver>, uri: String) {
    use holoplan_kortex::ConnectionState;
    let mut watch = robot.watch_state();
    let mut failures = 0u64;
    loop {
        let connection = watch.borrow_and_update().connection.clone();
        if matches!(
            connection,
            ConnectionState::Connected | ConnectionState::Connecting
        ) {
            if watch.changed().await.is_err() {
                return;
            }
            continue;
        }
        match robot.connect().await {
            Ok(()) => {
                tracing::info!(robot = %uri, "robot connected");
                failures = 0;
            }
            Err(e) => {
                // The first failure of a streak is worth a warning; the retries are not.
                if failures == 0 {
                    tracing::warn!(robot = %uri, "robot unreachable, retrying every {ROBOT_RECONNECT_PERIOD:?}: {e}");
                } else {
                    tracing::debug!(robot = %uri, failures, "robot still unreachable: {e}");
                }
                failures += 1;
                tokio::time::sleep(ROBOT_RECONNECT_PERIOD).await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use tokio_stream::StreamExt;

    #[tokio::test]
    async fn accepted_connections_send_without_nagle() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let mut incoming = super::incoming(listener);
        let _client = tokio::net::TcpStream::connect(addr).await.unwrap();
        let accepted = incoming.next().await.unwrap().unwrap();
        assert!(accepted.nodelay().unwrap());
    }
}
