//! Seeds and random streams.
//!
//! A request that consumes randomness either carries a seed or gets one derived from the session
//! seed and the request's sequence number in the session ([`derive_request_seed`], a fixed
//! SplitMix64 mixer, so the derivation never changes between versions). Every consumer then
//! builds its own `ChaCha8Rng::seed_from_u64(seed)` on its own stream ([`rng`]): RRT* candidate
//! `i` uses stream `i`; the other consumers use the fixed, far-away stream numbers below. Results
//! therefore never depend on thread count or scheduling.

use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

/// A uniform draw in [0, 1) from the top 53 bits of one `next_u64` (every consumer of a stream
/// draws this way, so a stream's values never depend on who reads it).
pub(crate) fn unit_f64(rng: &mut ChaCha8Rng) -> f64 {
    use rand_core::Rng;
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Stream of RRT* candidate `i` is `RRT_CANDIDATE_BASE + i`.
pub const RRT_CANDIDATE_BASE: u64 = 0;
/// Stream for replacement runs of candidates (reruns after no path, arm repairs, diversity
/// reruns share one try counter); replacement `k` of candidate `i` uses
/// `CANDIDATE_REPLACEMENT_BASE + i * 1024 + k`.
pub const CANDIDATE_REPLACEMENT_BASE: u64 = 1 << 32;
/// Stream for IK random restarts.
pub const IK_RESTARTS: u64 = 1 << 40;
/// Stream for calibration RANSAC.
pub const CALIBRATION_RANSAC: u64 = 1 << 41;
/// Stream for shortcut pruning of smoothed paths; shortcut of candidate `i` uses
/// `SHORTCUT_BASE + i`.
pub const SHORTCUT_BASE: u64 = 1 << 42;
/// Stream of the endpoint reachability restarts (the arm's configurations at the start, vias
/// and goal): waypoint `k` of a request uses `ENDPOINT_IK_BASE + k`.
pub const ENDPOINT_IK_BASE: u64 = 1 << 43;

/// One SplitMix64 step: a bijective mixer of 64-bit values (Steele, Lea and Flood, 2014).
pub const fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of request number `sequence` (1-based, counted per session) in a session seeded with
/// `session_seed`.
pub const fn derive_request_seed(session_seed: u64, sequence: u64) -> u64 {
    splitmix64(session_seed ^ splitmix64(sequence))
}

/// A ChaCha8 generator on `stream` of `seed`.
pub fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::Rng;

    /// The recorded ChaCha8 stream: if rand_chacha ever changed `seed_from_u64`, every recording
    /// would stop replaying, so pin it.
    #[test]
    fn chacha8_stream_is_the_recorded_one() {
        let mut r = ChaCha8Rng::seed_from_u64(42);
        let first: Vec<u64> = (0..4).map(|_| r.next_u64()).collect();
        assert_eq!(
            first,
            [
                12578764544318200737,
                17529487244874322312,
                7886285670807131020,
                11572758976476374866
            ]
        );
    }

    #[test]
    fn streams_differ_and_repeat() {
        let a: Vec<u64> = {
            let mut r = rng(7, 0);
            (0..3).map(|_| r.next_u64()).collect()
        };
        let b: Vec<u64> = {
            let mut r = rng(7, 1);
            (0..3).map(|_| r.next_u64()).collect()
        };
        let a2: Vec<u64> = {
            let mut r = rng(7, 0);
            (0..3).map(|_| r.next_u64()).collect()
        };
        assert_ne!(a, b);
        assert_eq!(a, a2);
    }

    #[test]
    fn request_seed_derivation_is_pinned() {
        // A fixed value: changing the mixer would break every recording.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_ne!(derive_request_seed(1, 1), derive_request_seed(1, 2));
        assert_ne!(derive_request_seed(1, 1), derive_request_seed(2, 1));
    }
}
