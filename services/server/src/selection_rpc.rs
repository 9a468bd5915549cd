//! SelectPath, ReportHologramMotion and WatchSelection: the human chooses one candidate of the
//! session's current plan, by id (a holographic menu) or by dragging that candidate's holograms
//! ([`crate::selection::motion`], the paper's rule).
//!
//! Contract:
//! - Selecting needs a plan (FAILED_PRECONDITION naming the state otherwise), is refused while
//!   executing, and only takes a candidate of the current plan (NOT_FOUND otherwise, another
//!   session's or an older plan's ids included) whose status is OK.
//! - A new selection moves the session to SESSION_SELECTED and drops the later stages
//!   ([`Session::invalidate_from`]); it is broadcast as a SELECTED event. AMBIGUOUS motion is
//!   broadcast too; CLEARED is broadcast whenever a selection is dropped by
//!   [`Session::invalidate_and_notify`].
//! - WatchSelection streams the events broadcast after it subscribed, until the session closes.
//!   A watcher too slow to keep up misses the oldest events (the stream goes on).

use holoplan_proto::pb;
use tokio_stream::{Stream, StreamExt, wrappers::BroadcastStream};

use crate::{
    call::Call,
    error::ServiceError,
    selection::{MotionContext, MotionEvent},
    session::{FlowState, Session, StoredPlan},
    state::ServerState,
};

/// States in which a candidate may be selected: any with a plan, except while executing.
const SELECTABLE: [FlowState; 5] = [
    FlowState::Planned,
    FlowState::Selected,
    FlowState::Solved,
    FlowState::Done,
    FlowState::Aborted,
];

impl Session {
    /// [`Session::invalidate_from`], and a CLEARED event (saying `reason`) when that dropped the
    /// selection. Calibrate, UpdateScene and PlanCandidates call this.
    pub(crate) fn invalidate_and_notify(&mut self, state: FlowState, reason: &str) {
        let before = self.selection.clone();
        self.invalidate_from(state);
        if let (Some(old), None) = (before, &self.selection) {
            self.selection_tracker.emit(pb::SelectionEvent {
                kind: pb::SelectionEventKind::Cleared as i32,
                message: format!("selection of {} cleared: {reason}", old.candidate_id),
                selection: Some(old),
                ..pb::SelectionEvent::default()
            });
        }
    }

    /// Makes `selection` the session's, dropping the stages after selection, and broadcasts
    /// `event` (a SELECTED event carrying it).
    fn select(&mut self, selection: pb::Selection, event: pb::SelectionEvent) {
        self.invalidate_from(FlowState::Selected);
        self.selection = Some(selection);
        self.state = FlowState::Selected;
        self.selection_tracker.emit(event);
    }
}

/// The current plan of a session about to select: FAILED_PRECONDITION without a plan or while
/// executing.
fn selectable_plan<'s>(session: &'s Session, what: &str) -> Result<&'s StoredPlan, ServiceError> {
    let plan = session.current_plan(what)?;
    session.require_state(
        what,
        &SELECTABLE,
        "wait for the execution to end (or Stop it) before selecting another path",
    )?;
    Ok(plan)
}

fn selected_event(selection: &pb::Selection, displacement_m: Option<f64>) -> pb::SelectionEvent {
    let message = match displacement_m {
        Some(d) => format!(
            "selected {} by moving its holograms {d:.4} m in frame {}",
            selection.candidate_id,
            selection.frame_index.unwrap_or(0)
        ),
        None => format!("selected {} from the menu", selection.candidate_id),
    };
    pb::SelectionEvent {
        kind: pb::SelectionEventKind::Selected as i32,
        selection: Some(selection.clone()),
        frame_index: selection.frame_index,
        moved_candidate_ids: displacement_m
            .map(|_| selection.candidate_id.clone())
            .into_iter()
            .collect(),
        displacements_m: displacement_m.into_iter().collect(),
        message,
    }
}

/// SelectPath on the call's session.
pub(crate) fn select_path(
    call: &mut Call,
    request: &mut pb::SelectPathRequest,
) -> Result<pb::SelectPathResponse, ServiceError> {
    select_path_on(&mut call.session, request)
}

/// SelectPath on `session`.
fn select_path_on(
    session: &mut Session,
    request: &pb::SelectPathRequest,
) -> Result<pb::SelectPathResponse, ServiceError> {
    const WHAT: &str = "SelectPath";
    let plan = selectable_plan(session, WHAT)?;
    if request.candidate_id.is_empty() {
        return Err(holoplan_proto::convert::FieldPath::root()
            .field("candidate_id")
            .error("is required")
            .into());
    }
    let candidate = plan.candidate(&request.candidate_id)?;
    candidate.require_selectable(WHAT, session.state.wire_name())?;
    let selection = pb::Selection {
        plan_id: plan.id.clone(),
        candidate_id: candidate.id.clone(),
        source: pb::SelectionSource::Menu as i32,
        frame_index: None,
    };
    let event = selected_event(&selection, None);
    session.select(selection.clone(), event);
    Ok(pb::SelectPathResponse {
        selection: Some(selection),
    })
}

/// ReportHologramMotion on the call's session.
pub(crate) fn report_hologram_motion(
    call: &mut Call,
    request: &mut pb::ReportHologramMotionRequest,
) -> Result<pb::ReportHologramMotionResponse, ServiceError> {
    report_hologram_motion_on(&call.state, &mut call.session, request)
}

/// ReportHologramMotion on `session`.
fn report_hologram_motion_on(
    state: &ServerState,
    session: &mut Session,
    request: &pb::ReportHologramMotionRequest,
) -> Result<pb::ReportHologramMotionResponse, ServiceError> {
    let plan = selectable_plan(session, "ReportHologramMotion")?;
    let selected = session
        .selection
        .as_ref()
        .filter(|s| s.plan_id == plan.id)
        .and_then(|s| plan.candidates.iter().position(|c| c.id == s.candidate_id));
    let context = MotionContext {
        plan,
        threshold_m: session.spec.motion_threshold_m,
        limits: &state.config.limits,
        selected,
        state_name: session.state.wire_name(),
        frames: session.frames(),
    };
    let (motion, outcome) = session
        .selection_tracker
        .motion
        .apply(&context, &request.frames)?;
    let plan_id = plan.id.clone();
    let id_of = |index: usize| {
        plan.candidates
            .get(index)
            .map(|c| c.id.clone())
            .ok_or_else(|| ServiceError::Internal(format!("candidate index {index} out of range")))
    };
    // Wire events first (the plan is borrowed), then apply them to the session in order.
    let mut changes = Vec::with_capacity(outcome.events.len());
    for event in &outcome.events {
        match event {
            MotionEvent::Selected {
                frame_index,
                candidate,
                displacement_m,
            } => {
                let selection = pb::Selection {
                    plan_id: plan_id.clone(),
                    candidate_id: id_of(*candidate)?,
                    source: pb::SelectionSource::HologramMotion as i32,
                    frame_index: Some(*frame_index),
                };
                let wire = selected_event(&selection, Some(*displacement_m));
                changes.push((Some(selection), wire));
            }
            MotionEvent::Ambiguous { frame_index, moved } => {
                let ids = moved
                    .iter()
                    .map(|(c, _)| id_of(*c))
                    .collect::<Result<Vec<_>, _>>()?;
                let wire = pb::SelectionEvent {
                    kind: pb::SelectionEventKind::Ambiguous as i32,
                    selection: None,
                    frame_index: Some(*frame_index),
                    message: format!(
                        "{} paths moved in frame {frame_index} ({}); nothing selected: move one \
                         path's holograms at a time",
                        ids.len(),
                        ids.join(", ")
                    ),
                    moved_candidate_ids: ids,
                    displacements_m: moved.iter().map(|(_, d)| *d).collect(),
                };
                changes.push((None, wire));
            }
        }
    }
    session.selection_tracker.motion = motion;
    let mut events = Vec::with_capacity(changes.len());
    for (selection, wire) in changes {
        match selection {
            Some(selection) => session.select(selection, wire.clone()),
            None => session.selection_tracker.emit(wire.clone()),
        }
        events.push(wire);
    }
    if session.selection_tracker.motion.frames_skipped() > 0 {
        tracing::debug!(
            session = %session.id,
            skipped = session.selection_tracker.motion.frames_skipped(),
            "hologram frames skipped by the frame-rate limit"
        );
    }
    Ok(pb::ReportHologramMotionResponse {
        events,
        selection: session.selection.clone(),
        frames_total: session.selection_tracker.motion.frames_total(),
    })
}

/// WatchSelection on the call's session: the events broadcast from now until the session
/// closes. Subscribed under the session lock, so no event after this call is missed.
pub(crate) fn watch_selection(
    call: &mut Call,
    _request: &mut pb::WatchSelectionRequest,
) -> Result<
    impl Stream<Item = Result<pb::SelectionEvent, ServiceError>> + Send + 'static + use<>,
    ServiceError,
> {
    Ok(watch_selection_on(&call.session))
}

/// The selection events of `session` from now on.
fn watch_selection_on(
    session: &Session,
) -> impl Stream<Item = Result<pb::SelectionEvent, ServiceError>> + Send + 'static + use<> {
    let session_id = session.id.clone();
    BroadcastStream::new(session.selection_tracker.subscribe()).filter_map(move |item| match item {
        Ok(event) => Some(Ok(event)),
        Err(tokio_stream::wrappers::errors::BroadcastStreamRecvError::Lagged(missed)) => {
            tracing::warn!(session = %session_id, missed, "a selection watcher fell behind");
            None
        }
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use std::sync::Arc;

    use holoplan_planner::{math::Pose, model::RobotModel, path_ik::TimedPose};

    use super::*;
    use crate::{
        config::Config,
        session::{ClientHandedness, SessionSpec, StoredCandidate, StoredTrajectory},
    };

    /// A plan `plan-1` of `n` OK candidates (`plan-1.c<i>`) with a two-sample path each.
    pub(crate) fn plan_with(n: usize) -> StoredPlan {
        StoredPlan {
            id: "plan-1".into(),
            candidates: (0..n)
                .map(|i| StoredCandidate {
                    id: format!("plan-1.c{i}"),
                    wire: pb::Candidate {
                        candidate_id: format!("plan-1.c{i}"),
                        index: u32::try_from(i).unwrap(),
                        status: pb::CandidateStatus::Ok as i32,
                        ..pb::Candidate::default()
                    },
                    path: vec![
                        TimedPose {
                            time_s: 0.0,
                            base_from_tool: Pose::identity(),
                        },
                        TimedPose {
                            time_s: 1.0,
                            base_from_tool: Pose::identity(),
                        },
                    ],
                })
                .collect(),
        }
    }

    /// A session in `state` with `plan`.
    pub(crate) fn session_with(state: FlowState, plan: Option<StoredPlan>) -> Session {
        let mut session = Session::new(
            "s".into(),
            SessionSpec {
                label: String::new(),
                seed: 7,
                handedness: ClientHandedness::RightHanded,
                model: Arc::new(RobotModel::gen3_robotiq_2f85()),
                motion_threshold_m: 0.005,
            },
        );
        session.state = state;
        session.plan = plan;
        session.next_plan_id();
        session
    }

    pub(crate) fn server_state() -> ServerState {
        ServerState::new(Config::new(
            "127.0.0.1:0".parse().unwrap(),
            std::env::temp_dir().join("holoplan-selection-unit"),
        ))
    }

    fn select(id: &str) -> pb::SelectPathRequest {
        pb::SelectPathRequest {
            session_id: "s".into(),
            candidate_id: id.into(),
        }
    }

    fn trajectory(id: &str) -> StoredTrajectory {
        StoredTrajectory {
            id: id.into(),
            source: Some(("plan-1".into(), "plan-1.c0".into())),
            calibration_version: 0,
            scene_version: 0,
            wire: pb::JointTrajectory::default(),
            valid: true,
            validation_errors: Vec::new(),
        }
    }

    #[test]
    fn select_by_id_sets_the_selection_moves_the_state_and_broadcasts() {
        let mut s = session_with(FlowState::Planned, Some(plan_with(3)));
        let mut rx = s.selection_tracker.subscribe();
        let r = select_path_on(&mut s, &select("plan-1.c2")).unwrap();
        let sel = r.selection.unwrap();
        assert_eq!(sel.candidate_id, "plan-1.c2");
        assert_eq!(sel.plan_id, "plan-1");
        assert_eq!(sel.source, pb::SelectionSource::Menu as i32);
        assert_eq!(s.state, FlowState::Selected);
        assert_eq!(s.selection.as_ref(), Some(&sel));
        let e = rx.try_recv().unwrap();
        assert_eq!(e.kind, pb::SelectionEventKind::Selected as i32);
        assert_eq!(e.selection, Some(sel));
    }

    #[test]
    fn a_new_selection_drops_solved_trajectories() {
        let mut s = session_with(FlowState::Planned, Some(plan_with(2)));
        select_path_on(&mut s, &select("plan-1.c0")).unwrap();
        s.trajectories.insert("traj-1".into(), trajectory("traj-1"));
        s.state = FlowState::Solved;
        select_path_on(&mut s, &select("plan-1.c1")).unwrap();
        assert!(s.trajectories.is_empty());
        assert_eq!(s.state, FlowState::Selected);
    }

    #[test]
    fn select_refusals_name_the_state_or_the_id() {
        let mut s = session_with(FlowState::Created, None);
        let e = select_path_on(&mut s, &select("plan-1.c0")).unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }));
        assert!(e.to_string().contains("SESSION_CREATED"), "{e}");
        assert!(e.to_string().contains("PlanCandidates"), "{e}");

        let mut plan = plan_with(2);
        plan.candidates[1].wire.status = pb::CandidateStatus::NoPath as i32;
        plan.candidates[1].path.clear();
        let mut s = session_with(FlowState::Planned, Some(plan));
        for id in ["plan-1.c9", "plan-0.c0", "other-session.c0"] {
            let e = select_path_on(&mut s, &select(id)).unwrap_err();
            assert!(
                matches!(
                    e,
                    ServiceError::NotFound {
                        kind: "candidate",
                        ..
                    }
                ),
                "{e}"
            );
        }
        let e = select_path_on(&mut s, &select("")).unwrap_err();
        assert!(matches!(e, ServiceError::InvalidArgument(_)), "{e}");
        let e = select_path_on(&mut s, &select("plan-1.c1")).unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }));
        assert!(e.to_string().contains("NO_PATH"), "{e}");
        assert!(e.to_string().contains("SESSION_PLANNED"), "{e}");
        assert!(s.selection.is_none());

        s.state = FlowState::Executing;
        let e = select_path_on(&mut s, &select("plan-1.c0")).unwrap_err();
        assert!(e.to_string().contains("SESSION_EXECUTING"), "{e}");
        let e = report_hologram_motion_on(
            &server_state(),
            &mut s,
            &pb::ReportHologramMotionRequest::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("SESSION_EXECUTING"), "{e}");
    }

    #[test]
    fn invalidation_broadcasts_cleared_only_when_a_selection_is_dropped() {
        let mut s = session_with(FlowState::Planned, Some(plan_with(2)));
        let mut rx = s.selection_tracker.subscribe();
        // Nothing selected: nothing to clear.
        s.invalidate_and_notify(FlowState::Planned, "a new plan");
        assert!(rx.try_recv().is_err());
        select_path_on(&mut s, &select("plan-1.c1")).unwrap();
        let _selected = rx.try_recv().unwrap();
        // Invalidating only what follows the selection keeps it.
        s.invalidate_and_notify(FlowState::Selected, "nothing");
        assert!(rx.try_recv().is_err());
        s.invalidate_and_notify(FlowState::Created, "a new calibration");
        let e = rx.try_recv().unwrap();
        assert_eq!(e.kind, pb::SelectionEventKind::Cleared as i32);
        assert!(e.message.contains("a new calibration"), "{}", e.message);
        assert_eq!(e.selection.unwrap().candidate_id, "plan-1.c1");
        assert!(s.selection.is_none());
        assert_eq!(s.state, FlowState::Created);
    }

    fn motion_request(frames: Vec<(f64, Vec<(&str, f64)>)>) -> pb::ReportHologramMotionRequest {
        pb::ReportHologramMotionRequest {
            session_id: "s".into(),
            frames: frames
                .into_iter()
                .map(|(time_s, paths)| pb::HologramFrame {
                    time_s,
                    paths: paths
                        .into_iter()
                        .map(|(id, x)| pb::PathHolograms {
                            candidate_id: id.into(),
                            positions_m: vec![pb::Vector3 { x, y: 0.0, z: 0.0 }],
                        })
                        .collect(),
                    frame: pb::Frame::Base as i32,
                })
                .collect(),
        }
    }

    #[test]
    fn motion_selects_broadcasts_and_answers_in_frame_order() {
        let state = server_state();
        let mut s = session_with(FlowState::Planned, Some(plan_with(2)));
        let mut rx = s.selection_tracker.subscribe();
        let request = motion_request(vec![
            (0.0, vec![("plan-1.c0", 0.0), ("plan-1.c1", 0.0)]),
            (0.1, vec![("plan-1.c0", 0.01), ("plan-1.c1", 0.01)]),
            (0.2, vec![("plan-1.c0", 0.01), ("plan-1.c1", 0.02)]),
            (0.3, vec![("plan-1.c0", 0.01), ("plan-1.c1", 0.03)]),
        ]);
        let r = report_hologram_motion_on(&state, &mut s, &request).unwrap();
        assert_eq!(r.frames_total, 4);
        let kinds: Vec<i32> = r.events.iter().map(|e| e.kind).collect();
        assert_eq!(
            kinds,
            vec![
                pb::SelectionEventKind::Ambiguous as i32,
                pb::SelectionEventKind::Selected as i32
            ]
        );
        assert_eq!(r.events[0].frame_index, Some(1));
        assert_eq!(
            r.events[0].moved_candidate_ids,
            vec!["plan-1.c0", "plan-1.c1"]
        );
        assert_eq!(r.events[1].frame_index, Some(2));
        let sel = r.selection.unwrap();
        assert_eq!(sel.candidate_id, "plan-1.c1");
        assert_eq!(sel.source, pb::SelectionSource::HologramMotion as i32);
        assert_eq!(sel.frame_index, Some(2));
        assert_eq!(s.state, FlowState::Selected);
        assert_eq!(rx.try_recv().unwrap(), r.events[0]);
        assert_eq!(rx.try_recv().unwrap(), r.events[1]);
        assert!(
            rx.try_recv().is_err(),
            "frame 3 re-chooses the selected path: no event"
        );
    }

    #[test]
    fn a_refused_batch_changes_nothing() {
        let state = server_state();
        let mut s = session_with(FlowState::Planned, Some(plan_with(2)));
        let ok = motion_request(vec![(0.0, vec![("plan-1.c0", 0.0)])]);
        report_hologram_motion_on(&state, &mut s, &ok).unwrap();
        let before = s.selection_tracker.motion.clone();
        // A drag that would select, then a bad frame: all or nothing.
        let bad = motion_request(vec![
            (0.1, vec![("plan-1.c0", 0.5)]),
            (0.2, vec![("plan-1.c7", 0.5)]),
        ]);
        let e = report_hologram_motion_on(&state, &mut s, &bad).unwrap_err();
        assert!(matches!(e, ServiceError::NotFound { .. }), "{e}");
        assert_eq!(s.selection_tracker.motion, before);
        assert!(s.selection.is_none());
        assert_eq!(s.state, FlowState::Planned);
    }

    #[test]
    fn motion_before_a_plan_names_the_state() {
        let state = server_state();
        let mut s = session_with(FlowState::Created, None);
        let e = report_hologram_motion_on(&state, &mut s, &motion_request(vec![])).unwrap_err();
        assert!(e.to_string().contains("SESSION_CREATED"), "{e}");
    }

    #[tokio::test]
    async fn watchers_get_events_and_end_when_the_session_goes() {
        let mut s = session_with(FlowState::Planned, Some(plan_with(2)));
        let stream = watch_selection_on(&s);
        select_path_on(&mut s, &select("plan-1.c0")).unwrap();
        s.invalidate_and_notify(FlowState::Planned, "a new plan");
        drop(s);
        let events: Vec<_> = stream.collect().await;
        let kinds: Vec<i32> = events.iter().map(|e| e.as_ref().unwrap().kind).collect();
        assert_eq!(
            kinds,
            vec![
                pb::SelectionEventKind::Selected as i32,
                pb::SelectionEventKind::Cleared as i32
            ]
        );
    }
}
