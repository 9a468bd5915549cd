//! What a session keeps of its answers: the current plan's candidates (the wire message and the
//! timed tool path) and the trajectories SolveIK solved. Plain data, looked up by the ids the
//! session handed out; the recorder's side channels read it too, so it depends on nothing of
//! the session itself.

use crate::error::ServiceError;
use holoplan_proto::pb;

/// A candidate of the session's current plan.
#[derive(Debug, Clone)]
pub(crate) struct StoredCandidate {
    /// Its id (`<plan id>.c<index>`).
    pub id: String,
    /// What the client was sent.
    pub wire: pb::Candidate,
    /// The timed tool path in the base frame (empty unless the status is OK).
    pub path: Vec<holoplan_planner::path_ik::TimedPose>,
}

impl StoredCandidate {
    /// Refuses a candidate without a path (status other than OK), naming `what` and the
    /// session's state.
    pub(crate) fn require_selectable(
        &self,
        what: &str,
        state_name: &str,
    ) -> Result<(), ServiceError> {
        if self.wire.status == pb::CandidateStatus::Ok as i32 && !self.path.is_empty() {
            return Ok(());
        }
        let status =
            pb::CandidateStatus::try_from(self.wire.status).map_or("UNKNOWN", |s| s.as_str_name());
        Err(ServiceError::precondition(
            format!("{what}: candidate {}", self.id),
            state_name,
            format!(
                "the candidate has status {status} (no path to follow); choose a candidate with status OK"
            ),
        ))
    }
}

/// The session's current plan.
#[derive(Debug, Clone)]
pub(crate) struct StoredPlan {
    /// Its id (`plan-<n>`).
    pub id: String,
    /// The candidates, in index order.
    pub candidates: Vec<StoredCandidate>,
}

impl StoredPlan {
    /// The candidate `id`, or NOT_FOUND (another session's or an older plan's ids are unknown
    /// here).
    pub(crate) fn candidate(&self, id: &str) -> Result<&StoredCandidate, ServiceError> {
        self.candidates
            .iter()
            .find(|c| c.id == id)
            .ok_or_else(|| ServiceError::not_found("candidate", id))
    }
}

/// A joint trajectory solved by SolveIK.
#[derive(Debug, Clone)]
pub(crate) struct StoredTrajectory {
    /// Its id (`traj-<n>`, [`crate::session::Session::scoped_id`]).
    pub id: String,
    /// The plan and candidate it was solved from (None for explicit poses).
    pub source: Option<(String, String)>,
    /// The calibration version in force when it was solved.
    pub calibration_version: u32,
    /// The scene version in force when it was solved.
    pub scene_version: u32,
    /// What the client was sent.
    pub wire: pb::JointTrajectory,
    /// Whether it passed validation (limits, reachability, whole-arm collision).
    pub valid: bool,
    /// Why not, when not valid.
    pub validation_errors: Vec<String>,
}
