//! What the server's benches share: the end-to-end tests' wire values (poses, scenes, a seeded
//! session) and reading percentiles.

use std::time::Duration;

#[path = "../../../../tests/support/wire.rs"]
pub(crate) mod wire;

/// The `p` quantile (nearest rank) of ascending `sorted`, which must not be empty.
pub(crate) fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}
