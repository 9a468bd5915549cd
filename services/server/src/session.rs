//! Sessions: the per-operator state (seed, handedness, robot model, calibration, scene, plan,
//! selection, trajectories) and the table of open sessions with its limit and idle expiry.
//!
//! Ids handed out inside a session (plans, candidates, trajectories) are counters of that
//! session (`plan-2`, `plan-2.c0`, `traj-1`, see [`Session::scoped_id`]), names within its own
//! namespace: every lookup is in the session the request names, so an id this session never
//! handed out is NOT_FOUND. They do not depend on the (random) session id, so the same requests
//! answer the same bytes in any session, alone or under load, and in a replay. The session id
//! itself is random (from OS entropy) unless a replay forces the recorded one.

use std::{collections::BTreeMap, sync::Arc};

use holoplan_planner::{model::RobotModel, seeds};
use tokio::{sync::Mutex, time::Instant};

pub(crate) use crate::stored::{StoredCandidate, StoredPlan, StoredTrajectory};
use crate::{
    error::ServiceError,
    limits::{Limits, MAX_STORED_TRAJECTORIES},
};

/// Where a session is in its flow (ARCHITECTURE.md, "Session flow").
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum FlowState {
    /// Nothing planned yet.
    Created,
    /// Candidates planned, none selected.
    Planned,
    /// A candidate selected.
    Selected,
    /// The selection solved into a trajectory.
    Solved,
    /// Executing.
    Executing,
    /// The last execution completed.
    Done,
    /// The last execution was stopped or faulted.
    Aborted,
}

impl FlowState {
    /// The wire name (`SESSION_PLANNED`), used in FAILED_PRECONDITION messages.
    pub(crate) fn wire_name(self) -> &'static str {
        match self {
            Self::Created => "SESSION_CREATED",
            Self::Planned => "SESSION_PLANNED",
            Self::Selected => "SESSION_SELECTED",
            Self::Solved => "SESSION_SOLVED",
            Self::Executing => "SESSION_EXECUTING",
            Self::Done => "SESSION_DONE",
            Self::Aborted => "SESSION_ABORTED",
        }
    }
}

pub(crate) use holoplan_planner::handedness::Handedness as ClientHandedness;

/// A session's calibration: the fitted transform (its version is the session's
/// `calibration_version`).
#[derive(Debug, Clone)]
pub(crate) struct SessionCalibration {
    /// The world frame's pose in the base frame.
    pub base_from_world: holoplan_planner::math::Pose,
}

/// What CreateSession asked for, validated.
#[derive(Debug, Clone)]
pub(crate) struct SessionSpec {
    /// Operator's label.
    pub label: String,
    /// Session seed (already drawn if the client gave none).
    pub seed: u64,
    /// Client handedness.
    pub handedness: ClientHandedness,
    /// The robot model.
    pub model: Arc<RobotModel>,
    /// Hologram-motion selection threshold, metres.
    pub motion_threshold_m: f64,
}

/// One open session.
#[derive(Debug)]
pub(crate) struct Session {
    /// The session id.
    pub id: String,
    /// What it was created with.
    pub spec: SessionSpec,
    /// Where it is in its flow.
    pub state: FlowState,
    /// Requests seen so far; the next request gets `request_count + 1`.
    request_count: u64,
    /// Current calibration version (0 = none).
    pub calibration_version: u32,
    /// The current calibration, if any.
    pub calibration: Option<SessionCalibration>,
    /// Current scene version (0 = empty).
    pub scene_version: u32,
    /// The current scene, in the base frame.
    pub scene: holoplan_planner::scene::Scene,
    /// The current plan, if any.
    pub plan: Option<StoredPlan>,
    /// Plans made so far (for plan ids).
    plans_made: u32,
    /// The current selection, if any.
    pub selection: Option<holoplan_proto::pb::Selection>,
    /// Trajectories solved in this session, by id.
    pub trajectories: BTreeMap<String, StoredTrajectory>,
    /// Trajectories solved so far (for trajectory ids).
    trajectories_made: u32,
    /// The session's recording, if recording is on.
    pub recording: Option<crate::recording::SessionRecording>,
    /// When the session was last used (for idle expiry; never recorded).
    last_used: Instant,
    /// Hologram-motion state and selection-event broadcaster (SelectPath, WatchSelection).
    pub selection_tracker: crate::selection::SelectionTracker,
}

impl Session {
    /// A new session `id`: nothing planned, no calibration, the default scene.
    pub(crate) fn new(id: String, spec: SessionSpec) -> Self {
        Self {
            id,
            spec,
            state: FlowState::Created,
            request_count: 0,
            calibration_version: 0,
            calibration: None,
            scene_version: 0,
            scene: default_scene(),
            plan: None,
            plans_made: 0,
            selection: None,
            trajectories: BTreeMap::new(),
            trajectories_made: 0,
            recording: None,
            last_used: Instant::now(),
            selection_tracker: crate::selection::SelectionTracker::new(),
        }
    }

    /// The session's frames now: its handedness and calibration, for mapping poses in and out.
    pub(crate) fn frames(&self) -> crate::frames::SessionFrames {
        crate::frames::SessionFrames::new(
            self.spec.handedness,
            self.calibration.as_ref().map(|c| c.base_from_world),
            self.state.wire_name(),
        )
    }

    /// Counts a request and returns its sequence number in the session (1-based).
    pub(crate) fn next_sequence(&mut self) -> u64 {
        self.request_count += 1;
        self.request_count
    }

    /// The seed of a request: the one it carries, or derived from the session seed and the
    /// request's sequence number.
    pub(crate) fn request_seed(&self, given: Option<u64>, sequence: u64) -> u64 {
        given.unwrap_or_else(|| seeds::derive_request_seed(self.spec.seed, sequence))
    }

    /// Requests seen so far.
    pub(crate) fn request_count(&self) -> u64 {
        self.request_count
    }

    /// Marks the session used now (the idle reaper spares it).
    pub(crate) fn touch(&mut self) {
        self.last_used = Instant::now();
    }

    /// The id of the session's next plan (`plan-<n>`), counted.
    pub(crate) fn next_plan_id(&mut self) -> String {
        self.plans_made += 1;
        self.scoped_id("plan", self.plans_made)
    }

    /// The id of the session's next stored trajectory (`traj-<n>`), counted; the oldest stored
    /// trajectory past [`MAX_STORED_TRAJECTORIES`] is dropped (its id then answers NOT_FOUND),
    /// so the store stays bounded.
    pub(crate) fn next_trajectory_id(&mut self) -> String {
        self.trajectories_made += 1;
        if let Some(oldest) = self.trajectories_made.checked_sub(MAX_STORED_TRAJECTORIES) {
            let dropped = self.scoped_id("traj", oldest);
            self.trajectories.remove(&dropped);
        }
        self.scoped_id("traj", self.trajectories_made)
    }

    /// The `n`-th id of `kind` in this session: `<kind>-<n>`.
    pub(crate) fn scoped_id(&self, kind: &str, n: u32) -> String {
        format!("{kind}-{n}")
    }

    /// Invalidates every stage after `state`: a new plan, scene or calibration makes the later
    /// stages stale (the plan, the selection and the trajectories go with them). Never moves a
    /// session forward.
    pub(crate) fn invalidate_from(&mut self, state: FlowState) {
        if state < FlowState::Planned {
            self.plan = None;
        }
        if state < FlowState::Selected {
            self.selection = None;
        }
        if state < FlowState::Solved {
            self.trajectories.clear();
        }
        if self.state > state && self.state != FlowState::Executing {
            self.state = state;
        }
    }

    /// The current plan, or FAILED_PRECONDITION naming the state.
    pub(crate) fn current_plan(&self, what: &str) -> Result<&StoredPlan, ServiceError> {
        self.plan.as_ref().ok_or_else(|| {
            ServiceError::precondition(what, self.state.wire_name(), "plan first (PlanCandidates)")
        })
    }

    /// Refuses unless the session is in one of `allowed`, naming the current state and `needed`.
    pub(crate) fn require_state(
        &self,
        what: &str,
        allowed: &[FlowState],
        needed: &str,
    ) -> Result<(), ServiceError> {
        if allowed.contains(&self.state) {
            Ok(())
        } else {
            Err(ServiceError::precondition(
                what,
                self.state.wire_name(),
                needed,
            ))
        }
    }
}

pub(crate) use crate::wire::scene::default_scene;

/// A shared handle on one session; requests on a session are serialised by its lock.
pub(crate) type SessionHandle = Arc<Mutex<Session>>;

/// The open sessions.
#[derive(Debug)]
pub(crate) struct Sessions {
    open: std::sync::Mutex<BTreeMap<String, SessionHandle>>,
    limits: Limits,
}

impl Sessions {
    /// An empty table.
    pub(crate) fn new(limits: Limits) -> Self {
        Self {
            open: std::sync::Mutex::new(BTreeMap::new()),
            limits,
        }
    }

    fn table(&self) -> std::sync::MutexGuard<'_, BTreeMap<String, SessionHandle>> {
        // A panic while holding this lock cannot leave the map inconsistent (every update is a
        // single insert or remove), so a poisoned lock is still usable.
        self.open.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Opens a session with `id`, refusing past the session limit.
    pub(crate) fn open(
        &self,
        id: String,
        spec: SessionSpec,
    ) -> Result<SessionHandle, ServiceError> {
        let mut open = self.table();
        if open.len() >= self.limits.max_sessions {
            return Err(ServiceError::ResourceExhausted {
                what: "open sessions",
                limit: self.limits.max_sessions,
            });
        }
        if open.contains_key(&id) {
            return Err(ServiceError::Internal(format!(
                "session id {id:?} already in use"
            )));
        }
        let handle = Arc::new(Mutex::new(Session::new(id.clone(), spec)));
        open.insert(id, handle.clone());
        Ok(handle)
    }

    /// The session `id`, or NOT_FOUND.
    pub(crate) fn get(&self, id: &str) -> Result<SessionHandle, ServiceError> {
        self.table()
            .get(id)
            .cloned()
            .ok_or_else(|| ServiceError::not_found("session", id))
    }

    /// Removes the session `id`, or NOT_FOUND.
    pub(crate) fn remove(&self, id: &str) -> Result<SessionHandle, ServiceError> {
        self.table()
            .remove(id)
            .ok_or_else(|| ServiceError::not_found("session", id))
    }

    /// The ids of the open sessions, in order.
    pub(crate) fn ids(&self) -> Vec<String> {
        self.table().keys().cloned().collect()
    }

    /// Removes and returns every open session (shutdown).
    pub(crate) fn take_all(&self) -> Vec<SessionHandle> {
        std::mem::take(&mut *self.table()).into_values().collect()
    }

    /// Removes and returns the sessions unused since before `cutoff`. A session busy with a
    /// request (its lock held) or executing is in use, so it is kept.
    pub(crate) fn take_idle(&self, cutoff: Instant) -> Vec<SessionHandle> {
        let mut open = self.table();
        let idle: Vec<String> = open
            .iter()
            // An executing session is in use however long its motion lasts.
            .filter(|(_, s)| {
                s.try_lock()
                    .is_ok_and(|s| s.last_used < cutoff && s.state != FlowState::Executing)
            })
            .map(|(id, _)| id.clone())
            .collect();
        idle.iter().filter_map(|id| open.remove(id)).collect()
    }
}

/// A fresh random session id (128 bits from OS entropy, hex).
pub(crate) fn random_session_id() -> Result<String, ServiceError> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes)
        .map_err(|e| ServiceError::Internal(format!("OS entropy unavailable: {e}")))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// A fresh session seed from OS entropy.
pub(crate) fn random_seed() -> Result<u64, ServiceError> {
    let mut bytes = [0u8; 8];
    getrandom::fill(&mut bytes)
        .map_err(|e| ServiceError::Internal(format!("OS entropy unavailable: {e}")))?;
    Ok(u64::from_le_bytes(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SessionSpec {
        SessionSpec {
            label: String::new(),
            seed: 1,
            handedness: ClientHandedness::RightHanded,
            model: Arc::new(RobotModel::gen3_robotiq_2f85()),
            motion_threshold_m: 0.005,
        }
    }

    #[tokio::test]
    async fn session_limit_at_and_past() {
        let limits = Limits {
            max_sessions: 2,
            ..Limits::default()
        };
        let sessions = Sessions::new(limits);
        sessions.open("a".into(), spec()).unwrap();
        sessions.open("b".into(), spec()).unwrap();
        let e = sessions.open("c".into(), spec()).unwrap_err();
        assert!(matches!(
            e,
            ServiceError::ResourceExhausted { limit: 2, .. }
        ));
        sessions.remove("a").unwrap();
        sessions.open("c".into(), spec()).unwrap();
    }

    #[tokio::test]
    async fn unknown_session_is_not_found() {
        let sessions = Sessions::new(Limits::default());
        assert!(matches!(
            sessions.get("nope"),
            Err(ServiceError::NotFound {
                kind: "session",
                ..
            })
        ));
    }

    #[tokio::test(start_paused = true)]
    async fn idle_sessions_expire_busy_ones_do_not() {
        let sessions = Sessions::new(Limits::default());
        let a = sessions.open("a".into(), spec()).unwrap();
        let _b = sessions.open("b".into(), spec()).unwrap();
        tokio::time::advance(std::time::Duration::from_secs(60)).await;
        let held = a.lock().await;
        let taken = sessions.take_idle(Instant::now());
        assert_eq!(taken.len(), 1, "only the unlocked idle session goes");
        drop(held);
        assert_eq!(sessions.take_idle(Instant::now()).len(), 1);
        assert!(sessions.ids().is_empty());
    }

    #[test]
    fn request_seeds_derive_from_session_seed_and_sequence() {
        let mut s = Session::new("x".into(), spec());
        let n = s.next_sequence();
        assert_eq!(n, 1);
        assert_eq!(s.request_seed(Some(0), n), 0, "0 is a valid seed");
        assert_eq!(s.request_seed(None, n), seeds::derive_request_seed(1, 1));
    }

    #[test]
    fn state_errors_name_the_state() {
        let mut s = Session::new("x".into(), spec());
        s.state = FlowState::Planned;
        let e = s
            .require_state(
                "SolveIK",
                &[FlowState::Selected],
                "select a candidate first",
            )
            .unwrap_err();
        assert!(e.to_string().contains("SESSION_PLANNED"), "{e}");
    }
}
