//! The robot RPCs through the service on a simulated arm, under paused time: Execute's checks,
//! its progress, stops, the watchdog, automatic mode, and the state RPCs.

use std::{net::SocketAddr, path::Path, sync::Arc, time::Duration};

use holoplan_kortex::{RobotDriver, SimArm, SimArmConfig};
use holoplan_planner::model::RobotModel;
use holoplan_proto::pb::{self, holo_plan_server::HoloPlan};
use prost::Message;
use tokio_stream::StreamExt;
use tonic::{Code, Request, Status};

use super::checks::{self, cosine_trajectory};
use crate::{
    config::Config,
    service::{HoloPlanService, ResponseStream},
    session::{FlowState, StoredTrajectory},
    state::ServerState,
};

struct Rig {
    service: HoloPlanService,
    state: Arc<ServerState>,
    arm: SimArm,
    model: Arc<RobotModel>,
}

fn rig_with(arm: SimArmConfig, adjust: impl FnOnce(&mut Config)) -> Rig {
    let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let mut config = Config::new(addr, std::env::temp_dir().join("holoplan-unit-unused"));
    config.record_sessions = false;
    config.execution_watchdog = Duration::from_millis(200);
    adjust(&mut config);
    let arm = SimArm::new(arm).unwrap();
    let state = Arc::new(ServerState::with_robot(config, Arc::new(arm.clone())));
    Rig {
        service: HoloPlanService::new(state.clone()),
        state,
        arm,
        model: crate::state::gen3_robotiq_2f85(),
    }
}

fn rig() -> Rig {
    rig_with(SimArmConfig::default(), |_| {})
}

/// A rig whose arm starts at `positions_rad` instead of home.
fn rig_starting_at(positions_rad: Vec<f64>) -> Rig {
    rig_with(
        SimArmConfig {
            start_positions_rad: positions_rad,
            ..SimArmConfig::default()
        },
        |_| {},
    )
}

/// A rig that records its sessions into `sessions_dir`.
fn recording_rig(sessions_dir: &Path) -> Rig {
    let sessions_dir = sessions_dir.to_path_buf();
    rig_with(SimArmConfig::default(), move |c| {
        c.record_sessions = true;
        c.sessions_dir = sessions_dir;
    })
}

fn home() -> Vec<f64> {
    RobotModel::gen3_robotiq_2f85().home_rad().to_vec()
}

/// `home` with joint `joint` moved by `delta_rad`.
fn moved(from: &[f64], joint: usize, delta_rad: f64) -> Vec<f64> {
    let mut q = from.to_vec();
    q[joint] += delta_rad;
    q
}

/// A session holding one stored trajectory, and the joints that trajectory ends at.
struct Turn {
    id: String,
    traj: String,
    end: Vec<f64>,
}

impl Rig {
    async fn session(&self) -> String {
        self.service
            .create_session(Request::new(pb::CreateSessionRequest::default()))
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap()
            .session_id
    }

    /// A new session holding one valid trajectory from home that turns the last joint
    /// (`joint_7`) by `delta_rad` over `duration_s`: the motion most tests execute, so that
    /// each states only how far and how long.
    async fn session_with_wrist_turn(&self, delta_rad: f64, duration_s: f64) -> Turn {
        let id = self.session().await;
        let end = moved(&home(), 6, delta_rad);
        let traj = self.store(&id, &home(), &end, duration_s).await;
        Turn { id, traj, end }
    }

    /// Stores a valid trajectory from `from` to `to` over `duration_s` in session `id`.
    async fn store(&self, id: &str, from: &[f64], to: &[f64], duration_s: f64) -> String {
        let wire = cosine_trajectory(&self.model, from, to, duration_s, 25);
        self.store_wire(id, wire, |_| {}).await
    }

    /// Stores in session `id` a short turn of the last joint out from home and the one back
    /// (`there`, `back`): the two motions of a program that can cycle.
    async fn store_there_and_back(&self, id: &str) -> (String, String) {
        let pick = moved(&home(), 6, 0.1);
        let there = self.store(id, &home(), &pick, 0.3).await;
        let back = self.store(id, &pick, &home(), 0.3).await;
        (there, back)
    }

    async fn store_wire(
        &self,
        id: &str,
        wire: pb::JointTrajectory,
        adjust: impl FnOnce(&mut StoredTrajectory),
    ) -> String {
        let handle = self.state.sessions.get(id).unwrap();
        let mut session = handle.lock().await;
        let mut stored = StoredTrajectory {
            id: session.next_trajectory_id(),
            source: None,
            calibration_version: session.calibration_version,
            scene_version: session.scene_version,
            wire,
            valid: true,
            validation_errors: Vec::new(),
        };
        adjust(&mut stored);
        let traj = stored.id.clone();
        session.trajectories.insert(traj.clone(), stored);
        session.state = FlowState::Solved;
        traj
    }

    async fn execute(
        &self,
        request: pb::ExecuteRequest,
    ) -> Result<ResponseStream<pb::ExecuteProgress>, Status> {
        self.service
            .execute(Request::new(request))
            .await
            .map(|r| r.into_inner())
    }

    /// Execute's refusal of `request` (it must refuse, before any stream).
    async fn refused(&self, request: pb::ExecuteRequest) -> Status {
        self.execute(request).await.err().unwrap()
    }

    /// Everything the accepted Execute of `request` streams, read to its end.
    async fn run_to_end(
        &self,
        request: pb::ExecuteRequest,
    ) -> (Vec<pb::ExecuteProgress>, Option<Status>) {
        drain(self.execute(request).await.unwrap()).await
    }

    async fn flow_state(&self, id: &str) -> FlowState {
        self.state.sessions.get(id).unwrap().lock().await.state
    }

    /// How many requests session `id` has recorded.
    async fn request_count(&self, id: &str) -> u64 {
        self.state
            .sessions
            .get(id)
            .unwrap()
            .lock()
            .await
            .request_count()
    }

    /// Stop on behalf of no session.
    async fn stop(&self) -> pb::StopResponse {
        self.stop_in("").await
    }

    /// Stop on behalf of `session_id` (which need not name an open session).
    async fn stop_in(&self, session_id: &str) -> pb::StopResponse {
        self.service
            .stop(Request::new(pb::StopRequest {
                session_id: session_id.to_owned(),
            }))
            .await
            .unwrap()
            .into_inner()
    }

    /// The robot state GetRobotState answers for `session_id` (empty: no session).
    async fn robot_state(&self, session_id: &str) -> Result<pb::RobotState, Status> {
        self.service
            .get_robot_state(Request::new(pb::GetRobotStateRequest {
                session_id: session_id.to_owned(),
                ..Default::default()
            }))
            .await
            .map(|r| r.into_inner().state.unwrap())
    }

    /// The robot state ClearFaults answers for `session_id` (empty: no session).
    async fn clear_faults(&self, session_id: &str) -> pb::RobotState {
        self.service
            .clear_faults(Request::new(pb::ClearFaultsRequest {
                session_id: session_id.to_owned(),
            }))
            .await
            .unwrap()
            .into_inner()
            .state
            .unwrap()
    }

    async fn command_gripper(
        &self,
        session_id: &str,
        command: Option<pb::GripperCommand>,
    ) -> Result<pb::CommandGripperResponse, Status> {
        self.service
            .command_gripper(Request::new(pb::CommandGripperRequest {
                session_id: session_id.to_owned(),
                command,
            }))
            .await
            .map(|r| r.into_inner())
    }

    /// WatchRobot on behalf of no session at `max_rate_hz`.
    async fn watch_robot(
        &self,
        max_rate_hz: u32,
    ) -> Result<ResponseStream<pb::RobotState>, Status> {
        self.service
            .watch_robot(Request::new(pb::WatchRobotRequest {
                session_id: String::new(),
                max_rate_hz,
                ..Default::default()
            }))
            .await
            .map(|r| r.into_inner())
    }

    /// What GetSession says of session `id`'s recording.
    async fn recording_info(&self, id: &str) -> pb::RecordingInfo {
        self.service
            .get_session(Request::new(pb::GetSessionRequest {
                session_id: id.to_owned(),
            }))
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap()
            .recording
            .unwrap()
    }

    /// Finishes session `id`'s recording writer under it: what a full disk does to a
    /// recording, which then takes no more records.
    async fn finish_recording(&self, id: &str) {
        let handle = self.state.sessions.get(id).unwrap();
        let session = handle.lock().await;
        session.recording.as_ref().unwrap().finish().unwrap();
    }
}

fn run(session: &str, trajectory: &str) -> pb::ExecuteRequest {
    pb::ExecuteRequest {
        session_id: session.to_owned(),
        trajectory_id: trajectory.to_owned(),
        confirm: true,
        ..Default::default()
    }
}

fn with_approach(request: pb::ExecuteRequest) -> pb::ExecuteRequest {
    pb::ExecuteRequest {
        approach: true,
        ..request
    }
}

/// Everything a stream sends: the messages, then its error if it ended with one.
async fn drain(
    mut stream: ResponseStream<pb::ExecuteProgress>,
) -> (Vec<pb::ExecuteProgress>, Option<Status>) {
    let mut messages = Vec::new();
    while let Some(item) = stream.next().await {
        match item {
            Ok(m) => messages.push(m),
            Err(status) => return (messages, Some(status)),
        }
    }
    (messages, None)
}

fn status_of(m: &pb::ExecuteProgress) -> pb::ExecutionStatus {
    pb::ExecutionStatus::try_from(m.status).unwrap()
}

/// The status of the last message a stream sent.
fn last_status(messages: &[pb::ExecuteProgress]) -> pb::ExecutionStatus {
    status_of(messages.last().unwrap())
}

/// Asserts that `status` has `code` and a message that says `says`, showing the message if not.
#[track_caller]
fn assert_status(status: &Status, code: Code, says: &str) {
    assert_eq!(status.code(), code, "{}", status.message());
    assert!(status.message().contains(says), "{}", status.message());
}

#[tokio::test(start_paused = true)]
async fn execute_streams_progress_to_done() {
    let rig = rig();
    let Turn { id, traj, end } = rig.session_with_wrist_turn(0.1, 0.5).await;
    let stream = rig.execute(run(&id, &traj)).await.unwrap();
    assert_eq!(rig.flow_state(&id).await, FlowState::Executing);
    let (messages, error) = drain(stream).await;
    assert!(error.is_none(), "{error:?}");
    assert_eq!(
        status_of(&messages[0]),
        pb::ExecutionStatus::ExecutionStarted
    );
    let last = messages.last().unwrap();
    assert_eq!(status_of(last), pb::ExecutionStatus::ExecutionDone);
    assert_eq!(last.fraction, 1.0);
    assert_eq!(last.joint_state.as_ref().unwrap().positions_rad, end);
    assert_eq!(last.joint_state.as_ref().unwrap().names[0], "joint_1");
    // 20 Hz or more: no gap over 50 ms of trajectory time, fractions never go back.
    for w in messages.windows(2) {
        assert!(w[1].time_s - w[0].time_s <= 0.05 + 1e-9, "{w:?}");
        assert!(w[1].fraction >= w[0].fraction);
    }
    assert!(
        messages[1..messages.len() - 1]
            .iter()
            .all(|m| status_of(m) == pb::ExecutionStatus::ExecutionMoving)
    );
    assert_eq!(rig.flow_state(&id).await, FlowState::Done);
    assert_eq!(rig.arm.joint_state().await.unwrap().positions_rad, end);
}

#[tokio::test(start_paused = true)]
async fn execute_needs_confirm_and_this_sessions_trajectory() {
    let rig = rig();
    let Turn { id: a, traj, .. } = rig.session_with_wrist_turn(0.1, 0.5).await;
    let b = rig.session().await;
    let unconfirmed = pb::ExecuteRequest {
        confirm: false,
        ..run(&a, &traj)
    };
    let e = rig.refused(unconfirmed).await;
    assert_status(&e, Code::FailedPrecondition, "SESSION_SOLVED");
    assert!(e.message().contains("confirm: true"), "{}", e.message());
    assert!(e.message().contains("Preview"), "{}", e.message());
    // Session b has no trajectory of that id: another session's ids are unknown.
    let e = rig.refused(run(&b, &traj)).await;
    assert_eq!(e.code(), Code::NotFound);
    let e = rig.refused(run(&a, "traj-99")).await;
    assert_eq!(e.code(), Code::NotFound);
    let e = rig.refused(run(&a, "")).await;
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("trajectory_id:"), "{}", e.message());
    let e = rig
        .refused(pb::ExecuteRequest {
            cycles: 2,
            ..run(&a, &traj)
        })
        .await;
    assert!(e.message().starts_with("cycles:"), "{}", e.message());
    // Nothing moved, nothing changed.
    assert!(!rig.arm.is_executing());
    assert_eq!(rig.flow_state(&a).await, FlowState::Solved);
}

#[tokio::test(start_paused = true)]
async fn invalid_stale_or_unselected_trajectories_are_refused() {
    let rig = rig();
    let id = rig.session().await;
    let wire = cosine_trajectory(&rig.model, &home(), &moved(&home(), 6, 0.1), 0.5, 10);
    let invalid = rig
        .store_wire(&id, wire.clone(), |t| {
            t.valid = false;
            t.validation_errors = vec!["sample 3 unreachable".into()];
        })
        .await;
    let e = rig.refused(run(&id, &invalid)).await;
    assert_status(&e, Code::FailedPrecondition, "sample 3 unreachable");

    let stale = rig
        .store_wire(&id, wire.clone(), |t| t.scene_version += 1)
        .await;
    let e = rig.refused(run(&id, &stale)).await;
    assert_status(&e, Code::FailedPrecondition, "stale");

    let unselected = rig
        .store_wire(&id, wire, |t| {
            t.source = Some(("plan-1".into(), "plan-1.c0".into()))
        })
        .await;
    let e = rig.refused(run(&id, &unselected)).await;
    assert_status(&e, Code::FailedPrecondition, "plan-1.c0");
    // Selected, it passes.
    {
        let handle = rig.state.sessions.get(&id).unwrap();
        handle.lock().await.selection = Some(pb::Selection {
            plan_id: "plan-1".into(),
            candidate_id: "plan-1.c0".into(),
            ..Default::default()
        });
    }
    let (messages, error) = rig.run_to_end(run(&id, &unselected)).await;
    assert!(error.is_none());
    assert_eq!(last_status(&messages), pb::ExecutionStatus::ExecutionDone);
}

#[tokio::test(start_paused = true)]
async fn limits_are_checked_again_naming_sample_and_joint() {
    let rig = rig();
    let id = rig.session().await;
    // Joint 5 by 1 rad in 0.5 s: 3.1 rad/s at the peak, over 1.2218.
    let fast = rig.store(&id, &home(), &moved(&home(), 4, 1.0), 0.5).await;
    let e = rig.refused(run(&id, &fast)).await;
    assert_status(&e, Code::FailedPrecondition, "joint 4 (joint_5)");
    assert!(e.message().contains("sample "), "{}", e.message());
    let details = tonic_types::pb::Status::decode(e.details()).unwrap();
    let violations: Vec<pb::LimitViolation> = details
        .details
        .iter()
        .filter(|d| d.type_url.ends_with("holoplan.v1.LimitViolation"))
        .map(|d| pb::LimitViolation::decode(&d.value[..]).unwrap())
        .collect();
    assert!(!violations.is_empty());
    assert!(violations.iter().all(|v| v.joint == 4));
    assert!(!rig.arm.is_executing());
}

#[tokio::test(start_paused = true)]
async fn a_path_through_an_obstacle_is_refused() {
    use holoplan_planner::{
        math::{Pose, Vec3},
        scene::{ObjectShape, SceneObject},
    };
    let rig = rig();
    let id = rig.session().await;
    let end = moved(&home(), 0, 0.4);
    let traj = rig.store(&id, &home(), &end, 2.0).await;
    {
        let handle = rig.state.sessions.get(&id).unwrap();
        let mut session = handle.lock().await;
        let mid = cosine_trajectory(&rig.model, &home(), &end, 1.0, 2).points[1]
            .positions_rad
            .clone();
        let tool = rig.model.tool_pose(&mid).translation.vector;
        session.scene.obstacles.push(SceneObject {
            id: "crate".into(),
            base_from_object: Pose::translation(tool.x, tool.y, tool.z),
            shape: ObjectShape::Box {
                half_extents_m: Vec3::new(0.03, 0.03, 0.03),
            },
        });
    }
    let e = rig.refused(run(&id, &traj)).await;
    assert_status(&e, Code::FailedPrecondition, "\"crate\"");
}

#[tokio::test(start_paused = true)]
async fn a_stale_start_is_refused_or_approached() {
    let rig = rig_starting_at(moved(&home(), 1, 0.05));
    let Turn { id, traj, end } = rig.session_with_wrist_turn(0.1, 0.5).await;
    let e = rig.refused(run(&id, &traj)).await;
    assert_status(&e, Code::FailedPrecondition, "joint 1 (joint_2)");
    assert!(e.message().contains("0.0500 rad"), "{}", e.message());
    assert!(e.message().contains("approach: true"), "{}", e.message());
    assert!(!rig.arm.is_executing());

    let (messages, error) = rig.run_to_end(with_approach(run(&id, &traj))).await;
    assert!(error.is_none(), "{error:?}");
    assert_eq!(
        status_of(&messages[0]),
        pb::ExecutionStatus::ExecutionStarted
    );
    assert!(messages[0].message.contains("approach"));
    // The trajectory itself ran after the approach, to its end.
    assert!(
        messages
            .iter()
            .any(|m| m.message.is_empty() && m.time_s > 0.0)
    );
    let last = messages.last().unwrap();
    assert_eq!(status_of(last), pb::ExecutionStatus::ExecutionDone);
    assert_eq!(last.joint_state.as_ref().unwrap().positions_rad, end);

    // Too far for an approach.
    let far = rig_starting_at(moved(&home(), 0, 0.8));
    let Turn { id, traj, .. } = far.session_with_wrist_turn(0.1, 0.5).await;
    let e = far.refused(with_approach(run(&id, &traj))).await;
    assert_status(&e, Code::FailedPrecondition, "at most 0.5 rad");
}

#[tokio::test(start_paused = true)]
async fn stop_mid_way_aborts_then_the_session_goes_on() {
    let rig = rig();
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.2, 1.0).await;
    let mut stream = rig.execute(run(&id, &traj)).await.unwrap();
    let first = stream.next().await.unwrap().unwrap();
    assert_eq!(status_of(&first), pb::ExecutionStatus::ExecutionStarted);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(rig.stop().await.was_moving);
    let (messages, error) = drain(stream).await;
    let error = error.expect("the stream ends with an error");
    assert_status(&error, Code::Aborted, "stopped");
    let aborted = messages.last().unwrap();
    assert_eq!(status_of(aborted), pb::ExecutionStatus::ExecutionAborted);
    assert!(aborted.fraction > 0.0 && aborted.fraction < 1.0);
    assert_eq!(aborted.message, error.message());
    assert_eq!(rig.flow_state(&id).await, FlowState::Aborted);
    assert!(!rig.stop().await.was_moving, "stop when idle is a no-op");

    // The session goes on: back to the start with an approach, then the same trajectory.
    assert!(!rig.clear_faults(&id).await.faulted);
    let (messages, error) = rig.run_to_end(with_approach(run(&id, &traj))).await;
    assert!(error.is_none(), "{error:?}");
    assert_eq!(last_status(&messages), pb::ExecutionStatus::ExecutionDone);
    assert_eq!(rig.flow_state(&id).await, FlowState::Done);
}

/// A panic in the execution task (a bug) must not leave the arm moving unwatched, nor end the
/// client's stream as if the motion had finished.
#[tokio::test(start_paused = true)]
async fn a_panicking_execution_task_stops_the_arm_and_ends_internal() {
    let rig = rig();
    let Turn { id, end, .. } = rig.session_with_wrist_turn(0.2, 1.0).await;
    let handle = rig.state.sessions.get(&id).unwrap();
    handle.lock().await.state = FlowState::Executing;
    let wire = cosine_trajectory(&rig.model, &home(), &end, 5.0, 25);
    let _motion = rig.arm.execute(checks::to_kortex(&wire)).await.unwrap();
    assert!(rig.arm.is_executing());

    let (tx, mut rx) = tokio::sync::mpsc::channel(4);
    let work = tokio::spawn(async { panic!("an executor bug") });
    let on_panic = super::execute::stop_after_a_panic(rig.state.clone(), handle.clone(), tx);
    super::execute::supervise(work, on_panic).await;

    assert!(!rig.arm.is_executing(), "the arm was stopped");
    assert_eq!(rig.flow_state(&id).await, FlowState::Aborted);
    let ended = rx
        .recv()
        .await
        .expect("the stream gets an end")
        .unwrap_err();
    let status = Status::from(ended);
    assert_eq!(status.code(), Code::Internal);
    assert!(
        !status.message().contains("executor bug"),
        "{}",
        status.message()
    );
}

#[tokio::test(start_paused = true)]
async fn a_finished_execution_task_is_left_alone() {
    let rig = rig();
    let id = rig.session().await;
    let handle = rig.state.sessions.get(&id).unwrap();
    let (tx, mut rx) = tokio::sync::mpsc::channel(4);
    let work = tokio::spawn(async {});
    let on_panic = super::execute::stop_after_a_panic(rig.state.clone(), handle, tx);
    super::execute::supervise(work, on_panic).await;
    assert!(
        rx.recv().await.is_none(),
        "nothing sent: the stream is the executor's"
    );
    assert_ne!(rig.flow_state(&id).await, FlowState::Aborted);
}

#[tokio::test(start_paused = true)]
async fn one_trajectory_per_robot_a_second_execute_is_aborted() {
    let rig = rig();
    let a = rig.session_with_wrist_turn(0.1, 0.5).await;
    let b = rig.session_with_wrist_turn(0.1, 0.5).await;
    let stream = rig.execute(run(&a.id, &a.traj)).await.unwrap();
    let e = rig.refused(run(&b.id, &b.traj)).await;
    assert_status(&e, Code::Aborted, "busy");
    assert_eq!(rig.flow_state(&b.id).await, FlowState::Solved);
    // Session a's own second Execute too.
    let e = rig.refused(run(&a.id, &a.traj)).await;
    assert_eq!(e.code(), Code::Aborted);
    let (_, error) = drain(stream).await;
    assert!(error.is_none());
    assert_eq!(rig.flow_state(&a.id).await, FlowState::Done);
}

#[tokio::test(start_paused = true)]
async fn a_client_that_drops_its_stream_stops_the_arm_at_once() {
    let rig = rig();
    let Turn { id, traj, end } = rig.session_with_wrist_turn(0.3, 1.0).await;
    let mut stream = rig.execute(run(&id, &traj)).await.unwrap();
    stream.next().await.unwrap().unwrap();
    let vanished = tokio::time::Instant::now();
    drop(stream);
    while rig.arm.is_executing() {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let stopped_after = tokio::time::Instant::now() - vanished;
    // Paused clock: nobody can read the progress any more, so the stop comes with the next
    // progress period (the sim's 40 ms), not after the not-reading watchdog (200 ms here).
    assert!(
        stopped_after < Duration::from_millis(200),
        "{stopped_after:?}"
    );
    let joints = rig.arm.joint_state().await.unwrap().positions_rad;
    assert!(
        joints[6] < end[6] - 0.05,
        "stopped short of the end: {joints:?}"
    );
    while rig.flow_state(&id).await != FlowState::Aborted {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

#[tokio::test(start_paused = true)]
async fn a_client_that_stops_reading_is_stopped_after_the_watchdog() {
    let rig = rig();
    let Turn { id, traj, end } = rig.session_with_wrist_turn(1.0, 4.0).await;
    // Held, never read: the server's buffer fills (16 messages, 0.64 s at 25 Hz), then the
    // watchdog (200 ms here) counts the client as gone.
    let stream = rig.execute(run(&id, &traj)).await.unwrap();
    let started = tokio::time::Instant::now();
    while rig.arm.is_executing() {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let stopped_after = tokio::time::Instant::now() - started;
    assert!(stopped_after < Duration::from_secs(2), "{stopped_after:?}");
    assert!(rig.arm.joint_state().await.unwrap().positions_rad[6] < end[6] - 0.3);
    // What the client did not read is gone; the status it can still read says why.
    let (_, error) = drain(stream).await;
    let error = error.expect("an error ends the stream");
    assert_status(&error, Code::Aborted, "the client went away");
}

impl Rig {
    async fn heartbeat(&self, id: &str) -> Result<pb::HeartbeatResponse, Status> {
        self.service
            .heartbeat(Request::new(pb::HeartbeatRequest {
                session_id: id.to_owned(),
            }))
            .await
            .map(|r| r.into_inner())
    }
}

fn with_heartbeat(request: pb::ExecuteRequest) -> pb::ExecuteRequest {
    pb::ExecuteRequest {
        heartbeat: true,
        ..request
    }
}

#[tokio::test(start_paused = true)]
async fn an_execution_without_heartbeats_is_stopped_at_the_timeout() {
    let rig = rig_with(SimArmConfig::default(), |c| {
        c.heartbeat_timeout = Duration::from_millis(3000);
    });
    let Turn { id, traj, end } = rig.session_with_wrist_turn(1.0, 10.0).await;
    let started = tokio::time::Instant::now();
    let stream = rig.execute(with_heartbeat(run(&id, &traj))).await.unwrap();
    // The client reads its progress, but its heartbeats stop after the first two seconds.
    let reader = tokio::spawn(drain(stream));
    for _ in 0..2 {
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(rig.heartbeat(&id).await.unwrap().timeout_ms, 3000);
    }
    let (_, error) = reader.await.unwrap();
    let stopped_after = tokio::time::Instant::now() - started;
    let error = error.expect("the execution ends with an error");
    assert_status(
        &error,
        Code::Aborted,
        "no Heartbeat of the session for 3000 ms",
    );
    // The last heartbeat came at 2 s: the stop at 5 s, then the sim's deceleration.
    assert!(stopped_after >= Duration::from_secs(5), "{stopped_after:?}");
    assert!(stopped_after < Duration::from_secs(7), "{stopped_after:?}");
    assert!(!rig.arm.is_executing());
    assert!(rig.arm.joint_state().await.unwrap().positions_rad[6] < end[6] - 0.1);
}

#[tokio::test(start_paused = true)]
async fn an_execution_with_heartbeats_runs_to_its_end() {
    let rig = rig();
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.8, 8.0).await;
    let stream = rig.execute(with_heartbeat(run(&id, &traj))).await.unwrap();
    let reader = tokio::spawn(drain(stream));
    while !reader.is_finished() {
        tokio::time::sleep(Duration::from_millis(900)).await;
        rig.heartbeat(&id).await.unwrap();
    }
    let (messages, error) = reader.await.unwrap();
    assert!(error.is_none(), "{error:?}");
    assert_eq!(last_status(&messages), pb::ExecutionStatus::ExecutionDone);
}

#[tokio::test(start_paused = true)]
async fn an_execution_that_did_not_ask_needs_no_heartbeat() {
    let rig = rig();
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.6, 6.0).await;
    let (_, error) = rig.run_to_end(run(&id, &traj)).await;
    assert!(error.is_none(), "{error:?}");
}

#[tokio::test(start_paused = true)]
async fn heartbeat_names_a_bad_session_and_works_without_an_execution() {
    let rig = rig();
    let e = rig.heartbeat("").await.unwrap_err();
    assert_status(&e, Code::InvalidArgument, "session_id");
    let e = rig.heartbeat("no-such-session").await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let id = rig.session().await;
    assert_eq!(rig.heartbeat(&id).await.unwrap().timeout_ms, 3000);
}

#[tokio::test(start_paused = true)]
async fn close_session_during_execute_stops_the_arm_then_closes() {
    let rig = rig();
    let Turn { id, traj, end } = rig.session_with_wrist_turn(1.0, 10.0).await;
    let stream = rig.execute(run(&id, &traj)).await.unwrap();
    let reader = tokio::spawn(drain(stream));
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(rig.arm.is_executing());
    rig.service
        .close_session(Request::new(pb::CloseSessionRequest {
            session_id: id.clone(),
        }))
        .await
        .unwrap();
    // The answer came after the execution ended: the arm is still, the stream finished.
    assert!(!rig.arm.is_executing());
    assert!(!rig.state.executions.is_running(&id));
    let (_, error) = reader.await.unwrap();
    assert_eq!(error.unwrap().code(), Code::Aborted);
    assert!(rig.arm.joint_state().await.unwrap().positions_rad[6] < end[6] - 0.5);
    assert!(
        rig.state.sessions.get(&id).is_err(),
        "the session is closed"
    );
}

#[tokio::test(start_paused = true)]
async fn emergency_stop_aborts_and_latches_until_clear_faults() {
    let rig = rig();
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.2, 1.0).await;
    let stream = rig.execute(run(&id, &traj)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    rig.service
        .emergency_stop(Request::new(pb::EmergencyStopRequest::default()))
        .await
        .unwrap();
    let (_, error) = drain(stream).await;
    assert_status(&error.unwrap(), Code::Aborted, "emergency stop");
    let state = rig.robot_state("").await.unwrap();
    assert!(state.faulted);
    assert!(state.fault.contains("emergency stop"), "{}", state.fault);
    let e = rig.refused(with_approach(run(&id, &traj))).await;
    assert_status(&e, Code::FailedPrecondition, "ClearFaults");
    assert!(!rig.clear_faults("").await.faulted);
    let (_, error) = rig.run_to_end(with_approach(run(&id, &traj))).await;
    assert!(error.is_none(), "{error:?}");
}

#[tokio::test(start_paused = true)]
async fn a_lost_connection_ends_the_stream_unavailable() {
    let rig = rig();
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.2, 1.0).await;
    let stream = rig.execute(run(&id, &traj)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    rig.arm.disconnect().await.unwrap();
    let (messages, error) = drain(stream).await;
    let error = error.unwrap();
    assert_eq!(error.code(), Code::Unavailable, "{}", error.message());
    assert_eq!(
        last_status(&messages),
        pb::ExecutionStatus::ExecutionAborted
    );
    assert_eq!(rig.flow_state(&id).await, FlowState::Aborted);
    let state = rig.robot_state("").await.unwrap();
    assert_eq!(state.connection, pb::ConnectionState::Disconnected as i32);
    let e = rig.stop_status().await;
    assert_eq!(e.code(), Code::Unavailable);
}

impl Rig {
    async fn stop_status(&self) -> Status {
        self.service
            .stop(Request::new(pb::StopRequest::default()))
            .await
            .err()
            .unwrap()
    }
}

fn motion_step(id: &str) -> pb::ProgramStep {
    pb::ProgramStep {
        step: Some(pb::program_step::Step::TrajectoryId(id.to_owned())),
    }
}

fn gripper_step(position: f64) -> pb::ProgramStep {
    pb::ProgramStep {
        step: Some(pb::program_step::Step::Gripper(pb::GripperCommand {
            position,
        })),
    }
}

fn program(session: &str, steps: Vec<pb::ProgramStep>, cycles: u32) -> pb::ExecuteRequest {
    pb::ExecuteRequest {
        session_id: session.to_owned(),
        confirm: true,
        program: steps,
        cycles,
        ..Default::default()
    }
}

#[tokio::test(start_paused = true)]
async fn automatic_mode_runs_the_program_cycles_with_progress_per_step() {
    let rig = rig();
    let id = rig.session().await;
    let (there, back) = rig.store_there_and_back(&id).await;
    let steps = vec![
        motion_step(&there),
        gripper_step(1.0),
        motion_step(&back),
        gripper_step(0.0),
    ];
    let (messages, error) = rig.run_to_end(program(&id, steps, 3)).await;
    assert!(error.is_none(), "{error:?}");
    let done: Vec<(u32, u32)> = messages
        .iter()
        .filter(|m| status_of(m) == pb::ExecutionStatus::ExecutionStepDone)
        .map(|m| (m.cycle, m.step))
        .collect();
    let expected: Vec<(u32, u32)> = (0..3).flat_map(|c| (0..4).map(move |s| (c, s))).collect();
    assert_eq!(done, expected);
    assert_eq!(
        messages
            .iter()
            .filter(|m| status_of(m) == pb::ExecutionStatus::ExecutionStarted)
            .count(),
        1
    );
    assert_eq!(last_status(&messages), pb::ExecutionStatus::ExecutionDone);
    assert_eq!(rig.arm.watch_state().borrow().gripper.position, 0.0);
    assert_eq!(rig.flow_state(&id).await, FlowState::Done);
}

#[tokio::test(start_paused = true)]
async fn a_stop_ends_a_program_between_steps_too() {
    let rig = rig();
    let id = rig.session().await;
    let (there, back) = rig.store_there_and_back(&id).await;
    let steps = vec![motion_step(&there), motion_step(&back)];
    let mut stream = rig.execute(program(&id, steps, 100)).await.unwrap();
    // Let a few cycles run, then stop.
    let mut seen = 0;
    while seen < 3 {
        let m = stream.next().await.unwrap().unwrap();
        if status_of(&m) == pb::ExecutionStatus::ExecutionStepDone {
            seen += 1;
        }
    }
    rig.stop().await;
    let (messages, error) = drain(stream).await;
    assert_eq!(error.unwrap().code(), Code::Aborted);
    assert!(
        messages
            .iter()
            .filter(|m| status_of(m) == pb::ExecutionStatus::ExecutionStepDone)
            .count()
            <= 1
    );
    assert!(!rig.arm.is_executing());
    assert_eq!(rig.flow_state(&id).await, FlowState::Aborted);
}

#[tokio::test(start_paused = true)]
async fn programs_are_checked_before_anything_moves() {
    let rig = rig();
    let id = rig.session().await;
    let pick = moved(&home(), 6, 0.1);
    let there = rig.store(&id, &home(), &pick, 0.3).await;
    let elsewhere = rig.store(&id, &moved(&home(), 6, 0.3), &home(), 1.0).await;

    let e = rig
        .refused(program(
            &id,
            vec![motion_step(&there), motion_step(&elsewhere)],
            1,
        ))
        .await;
    assert_status(&e, Code::FailedPrecondition, "step 1 starts");
    // One motion that does not come back cannot cycle.
    let e = rig
        .refused(program(&id, vec![motion_step(&there)], 2))
        .await;
    assert_eq!(e.code(), Code::FailedPrecondition);
    let e = rig
        .refused(program(&id, vec![gripper_step(0.5)], 1_001))
        .await;
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("cycles:"), "{}", e.message());
    let e = rig
        .refused(program(
            &id,
            vec![motion_step(&there), gripper_step(1.5)],
            1,
        ))
        .await;
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().starts_with("program[1].gripper.position:"),
        "{}",
        e.message()
    );
    let e = rig
        .refused(program(&id, vec![pb::ProgramStep { step: None }], 1))
        .await;
    assert!(
        e.message().starts_with("program[0].step:"),
        "{}",
        e.message()
    );
    let e = rig
        .refused(program(&id, vec![motion_step("traj-77")], 1))
        .await;
    assert_eq!(e.code(), Code::NotFound);
    let too_many = vec![gripper_step(0.5); super::execute::MAX_PROGRAM_STEPS + 1];
    let e = rig.refused(program(&id, too_many, 1)).await;
    assert!(e.message().starts_with("program:"), "{}", e.message());
    assert!(!rig.arm.is_executing());
    // At the limits: 1,000 cycles and the most steps are accepted (then stopped).
    let at_limit = vec![gripper_step(0.5); super::execute::MAX_PROGRAM_STEPS];
    let stream = rig.execute(program(&id, at_limit, 1_000)).await.unwrap();
    drop(stream);
}

#[tokio::test(start_paused = true)]
async fn robot_state_names_joints_by_session_model() {
    let rig = rig();
    let state = rig.robot_state("").await.unwrap();
    assert_eq!(state.connection, pb::ConnectionState::Connected as i32);
    assert_eq!(state.robot, "sim");
    assert!(!state.faulted && !state.executing);
    let joints = state.joints.unwrap();
    assert_eq!(joints.positions_rad, home());
    assert_eq!(
        joints.names,
        (1..=7).map(|i| format!("joint_{i}")).collect::<Vec<_>>()
    );
    let id = rig.session().await;
    let state = rig.robot_state(&id).await.unwrap();
    let names: Vec<String> = rig.model.joints().iter().map(|j| j.name.clone()).collect();
    assert_eq!(state.joints.unwrap().names, names);
    assert_eq!(
        rig.robot_state("nope").await.unwrap_err().code(),
        Code::NotFound
    );
}

#[tokio::test(start_paused = true)]
async fn command_gripper_checks_the_position() {
    let rig = rig();
    let grip = |position: f64| Some(pb::GripperCommand { position });
    let ok = rig.command_gripper("", grip(0.6)).await.unwrap();
    assert_eq!(ok.position, 0.6);
    for bad in [-0.01, 1.01, f64::NAN] {
        let e = rig.command_gripper("", grip(bad)).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument);
        assert!(
            e.message().starts_with("command.position:"),
            "{}",
            e.message()
        );
    }
    let e = rig.command_gripper("", None).await.unwrap_err();
    assert_eq!(e.message(), "command: is required");
    for edge in [0.0, 1.0] {
        rig.command_gripper("", grip(edge)).await.unwrap();
    }
}

#[tokio::test(start_paused = true)]
async fn watch_robot_is_rate_limited_and_checks_the_rate() {
    let rig = rig();
    let e = rig
        .watch_robot(super::MAX_WATCH_RATE_HZ + 1)
        .await
        .err()
        .unwrap();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("max_rate_hz:"), "{}", e.message());
    drop(rig.watch_robot(super::MAX_WATCH_RATE_HZ).await.unwrap());

    let mut states = rig.watch_robot(10).await.unwrap();
    let first = states.next().await.unwrap().unwrap();
    assert!(!first.executing);
    // A 1 s motion publishes at 25 Hz; the watch passes at most 10 a second.
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.2, 1.0).await;
    // The Execute client reads its progress (one that does not is stopped by the watchdog).
    let run_stream = tokio::spawn(drain(rig.execute(run(&id, &traj)).await.unwrap()));
    let started = tokio::time::Instant::now();
    let mut count = 0;
    let mut saw_executing = false;
    while tokio::time::Instant::now() - started < Duration::from_millis(900) {
        let s = states.next().await.unwrap().unwrap();
        saw_executing |= s.executing;
        count += 1;
    }
    assert!(saw_executing);
    assert!(
        (8..=11).contains(&count),
        "{count} states in 0.9 s at 10 Hz"
    );
    let (_, error) = run_stream.await.unwrap();
    assert!(error.is_none(), "{error:?}");
}

#[tokio::test(start_paused = true)]
async fn stop_needs_no_session_and_records_in_a_known_one() {
    let rig = rig();
    assert!(!rig.stop().await.was_moving);
    // An unknown or malformed session id does not keep Stop from working.
    for session_id in ["nope".to_owned(), "x".repeat(1000)] {
        rig.stop_in(&session_id).await;
    }
    let id = rig.session().await;
    let before = rig.request_count(&id).await;
    rig.stop_in(&id).await;
    let after = rig.request_count(&id).await;
    assert_eq!(after, before + 1);
    // With the session busy in another call, Stop answers at once and counts later.
    let handle = rig.state.sessions.get(&id).unwrap();
    let held = handle.lock().await;
    let traj_arm = rig.arm.clone();
    let mut q = traj_arm.joint_state().await.unwrap().positions_rad;
    let from = q.clone();
    q[0] += 0.1;
    let moving = traj_arm
        .execute(checks::to_kortex(&cosine_trajectory(
            &rig.model, &from, &q, 1.0, 10,
        )))
        .await
        .unwrap();
    let answer = rig.stop_in(&id).await;
    assert!(answer.was_moving);
    assert!(!rig.arm.is_executing());
    drop(moving);
    drop(held);
    tokio::task::yield_now().await;
    let mut counted = rig.request_count(&id).await;
    while counted < after + 1 {
        tokio::task::yield_now().await;
        counted = rig.request_count(&id).await;
    }
    assert_eq!(counted, after + 1);
}

/// Once a session's recording has failed (here: its writer finished under it), Execute and
/// CommandGripper answer FAILED_PRECONDITION saying so and the arm does not move; Stop and
/// the other calls still answer.
#[tokio::test(start_paused = true)]
async fn a_failed_recording_refuses_motion_but_not_stop() {
    let dir = tempfile::tempdir().unwrap();
    let rig = recording_rig(dir.path());
    let Turn { id, traj, .. } = rig.session_with_wrist_turn(0.1, 0.5).await;
    rig.finish_recording(&id).await;
    let e = rig.refused(run(&id, &traj)).await;
    assert_status(&e, Code::FailedPrecondition, "recording failed");
    assert!(!rig.arm.is_executing());
    let e = rig
        .command_gripper(&id, Some(pb::GripperCommand { position: 0.5 }))
        .await
        .unwrap_err();
    assert_status(&e, Code::FailedPrecondition, "recording failed");
    rig.stop().await;
    let info = rig.recording_info(&id).await;
    assert_eq!(info.state(), pb::RecordingState::RecordingFailed);
    assert_eq!(info.failure, "recorder finished");
}

#[tokio::test(start_paused = true)]
async fn a_recording_that_fails_mid_motion_stops_the_arm() {
    let dir = tempfile::tempdir().unwrap();
    let rig = recording_rig(dir.path());
    let id = rig.session().await;
    let recording = rig.recording_info(&id).await;
    assert_eq!(recording.state(), pb::RecordingState::RecordingOk);
    assert!(recording.failure.is_empty());

    let end = moved(&home(), 6, 1.0);
    let traj = rig.store(&id, &home(), &end, 5.0).await;
    let stream = rig.execute(run(&id, &traj)).await.unwrap();
    let reader = tokio::spawn(drain(stream));
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(rig.arm.is_executing());
    // The recording stops taking records (what a full disk does to it) with the arm moving.
    rig.finish_recording(&id).await;
    let (_, error) = reader.await.unwrap();
    let error = error.expect("the execution ends with an error");
    assert_status(&error, Code::Aborted, "recording failed");
    assert!(
        error.message().contains("unrecorded"),
        "{}",
        error.message()
    );
    assert!(!rig.arm.is_executing());
    assert!(rig.arm.joint_state().await.unwrap().positions_rad[6] < end[6] - 0.3);
}
