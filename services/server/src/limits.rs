//! The request limits table (ARCHITECTURE.md, "Limits"), in one place.
//!
//! Every count and size a client controls has a limit here, enforced before any work starts,
//! and tested at the limit and one past it. The defaults are the table's; a deployment may change
//! them through [`crate::Config`].

use std::time::Duration;

/// The longest motion the server plans, solves or executes (s): a PlanCandidates
/// `duration_s`, the span of SolveIK's explicit pose times, a solved trajectory. ARCHITECTURE.md's
/// "Limits"; a fixed bound rather than a [`Limits`] field so that recordings' metadata
/// stays as it was.
pub const MAX_MOTION_DURATION_S: f64 = 600.0;
/// The tool speed limit a PlanCandidates may ask for (`max_tool_speed_m_s`), m/s: at least
/// this slow bound keeps durations finite, at most the fast one keeps the arm tame.
pub const TOOL_SPEED_RANGE_M_S: (f64, f64) = (0.001, 1.0);
/// The most cycles an automatic-mode program may run.
pub const MAX_PROGRAM_CYCLES: u32 = 1_000;
/// The most movable joints of a custom URDF model (each IK solver holds n x n buffers).
pub const MAX_URDF_JOINTS: usize = 16;
/// The longest anytime planning budget (`time_budget_ms`) a PlanCandidates may ask for, ms.
pub const MAX_TIME_BUDGET_MS: u32 = 10_000;
/// The most SolveIK trajectories a session keeps: storing one more drops the oldest (its id
/// then answers NOT_FOUND).
pub const MAX_STORED_TRAJECTORIES: u32 = 64;

use holoplan_planner::candidates::PlanLimits;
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
    /// RRT* iterations per candidate when the request says 0: by default the planner's own
    /// default (`holoplan_planner::candidates::DEFAULT_ITERATIONS`, which says why 300).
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
    /// The table's values; those the planner enforces too are the planner's own defaults
    /// ([`PlanLimits`]), so that each number is written once.
    fn default() -> Self {
        let plan = PlanLimits::default();
        Self {
            max_sessions: 64,
            max_candidates: plan.max_candidates,
            default_candidates: holoplan_planner::candidates::DEFAULT_CANDIDATES,
            max_iterations: plan.max_iterations,
            default_iterations: holoplan_planner::candidates::DEFAULT_ITERATIONS,
            max_scene_objects: plan.max_objects,
            max_vias: plan.max_vias,
            max_samples: plan.max_samples as usize,
            max_frames_per_batch: 600,
            max_holograms_per_path: 64,
            max_calibration_pairs: 1_000,
            max_message_bytes: 4 * 1024 * 1024,
            max_label_bytes: 256,
            max_urdf_bytes: 1024 * 1024,
        }
    }
}

impl Limits {
    /// The limits the planner enforces, from this table: the planner checks the request again
    /// against the same numbers the server validated it with (the replacement tries, which no
    /// deployment changes, are the planner's).
    pub fn plan_limits(&self) -> PlanLimits {
        PlanLimits {
            max_candidates: self.max_candidates,
            max_iterations: self.max_iterations,
            max_vias: self.max_vias,
            max_samples: u32::try_from(self.max_samples).unwrap_or(u32::MAX),
            max_objects: self.max_scene_objects,
            ..PlanLimits::default()
        }
    }
}

/// Limits on calls rather than on what they ask: enforced by the tower stack
/// ([`crate::stack`]) around every `holoplan.v1.HoloPlan` call (health and reflection are not
/// limited, so health stays answerable under overload).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CallLimits {
    /// HoloPlan calls being handled at once, server-wide; one more is shed at once with
    /// RESOURCE_EXHAUSTED instead of queueing. A server-streaming call counts until its stream
    /// is returned (its items are then sent without holding a slot).
    pub max_concurrent_calls: usize,
    /// The longest a call may take to answer when its client set no shorter `grpc-timeout`;
    /// past it the call answers DEADLINE_EXCEEDED. The effective deadline is passed on to the
    /// handler, so planning stops early and answers with what it has (its iteration counts).
    pub request_timeout: Duration,
}

impl Default for CallLimits {
    fn default() -> Self {
        Self {
            // Twice the open-session limit: each session may have a call and a stream being set up.
            max_concurrent_calls: 128,
            // Long enough for a plan at the iteration limit on a small machine.
            request_timeout: Duration::from_secs(120),
        }
    }
}
