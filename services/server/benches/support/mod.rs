//! What the server's benches share: opening a seeded session and reading percentiles.

use std::time::Duration;

use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use tonic::transport::Channel;

/// Opens a session with session seed `seed`; its id.
pub(crate) async fn open_session(client: &mut HoloPlanClient<Channel>, seed: u64) -> String {
    client
        .create_session(pb::CreateSessionRequest {
            seed: Some(seed),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id
}

/// The `p` quantile (nearest rank) of ascending `sorted`, which must not be empty.
pub(crate) fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}
