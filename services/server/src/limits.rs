//! The request limits of DESIGN.md's limits table, in one place.
//!
//! Every count and size a client controls has a limit here, enforced before any work starts,
//! and tested at the limit and one past it. The defaults are the table's; a deployment may change
//! them through [`crate::Config`].

use serde::{Deserialize, Serialize};

/// Limits on what clients may ask for.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Open sessions at once.
    pub max_sessions: usize,
    /// Candidates per plan.
    pub max_candidates: u32,
    /// Candidates per plan when the request says 0.
    pub default_candidates: u32,
    /// RRT* iterations per candidate.
    pub max_iterations: u32,
    /// RRT* iterations per candidate when the request says 0.
    pub default_iterations: u32,
    /// Obstacles plus protection zones in a scene.
    pub max_scene_objects: usize,
    /// Via poses per plan.
    pub max_vias: usize,
    /// Samples per path, poses per SolveIK, preview samples.
    pub max_samples: usize,
    /// Hologram frames per ReportHologramMotion batch.
    pub max_frames_per_batch: usize,
    /// Holograms per path in one frame.
    pub max_holograms_per_path: usize,
    /// Calibration pairs (points plus poses) and accuracy samples.
    pub max_calibration_pairs: usize,
    /// Encoded message size, bytes (requests and responses).
    pub max_message_bytes: usize,
    /// Length of labels and ids, bytes.
    pub max_label_bytes: usize,
    /// Size of an inline URDF, bytes.
    pub max_urdf_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_sessions: 64,
            max_candidates: 32,
            default_candidates: 4,
            max_iterations: 100_000,
            default_iterations: 4_000,
            max_scene_objects: 256,
            max_vias: 16,
            max_samples: 5_000,
            max_frames_per_batch: 600,
            max_holograms_per_path: 64,
            max_calibration_pairs: 1_000,
            max_message_bytes: 4 * 1024 * 1024,
            max_label_bytes: 256,
            max_urdf_bytes: 1024 * 1024,
        }
    }
}
