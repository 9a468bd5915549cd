//! Sessions with a Kortex arm replay bit for bit. Each scenario runs as live sessions against the
//! project's Kortex-protocol simulator over TCP in real time (not a scripted robot, not a paused
//! clock), each session with its own simulator speed and progress period (timing jitter between
//! sessions, on top of the real scheduling jitter within one), and every session's recording is
//! then replayed: all must be OK. A replay serves every robot answer from the recording, so a
//! value taken from a live driver instead would differ from session to session; the last test
//! alters one recorded robot answer and finds the replay reporting the difference it makes.
//!
//! `HOLOPLAN_KORTEX_SESSIONS` sets the sessions per scenario (default 20).
//! `HOLOPLAN_WRITE_KORTEX_GOLDEN=DIR` makes `write_the_kortex_golden` (ignored by default) write
//! `DIR/kortex_full.mcap`: the recipe of `recordings/kortex_full.mcap`.

#[path = "support/mcap_rewrite.rs"]
mod mcap_rewrite;
mod support;

use std::{future::Future, path::PathBuf, pin::Pin};

use holoplan_kortex::{KortexSimConfig, SimArmConfig, SimJitter};
use holoplan_proto::pb;
use prost::Message;
use support::{Client, TestSession, answer, kortex::KortexCell, rise_from_home};
use tokio_stream::StreamExt;
use tonic::Code;

/// How long the test's tool rise takes (s, trajectory time): within the Gen3's acceleration
/// limits with the cosine time law.
const RISE_S: f64 = 2.0;

/// The cells' heartbeat timeout: a quarter of the fastest rise's real time.
const HEARTBEAT_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(125);

/// At most this many live sessions at once (each with its own simulator and server).
const PARALLEL: usize = 4;

fn sessions_per_scenario() -> usize {
    std::env::var("HOLOPLAN_KORTEX_SESSIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

/// Session `i`'s simulator: real time scaled by 2 to 4, progress every 20 to 50 ms, and within
/// the session a random delay of up to 0 to 8 ms before every frame the robot sends (answers
/// and notifications), from a seed of its own.
fn jittered(i: usize) -> KortexSimConfig {
    let speeds = [2.0, 2.5, 3.0, 3.5, 4.0];
    let periods = [0.02, 0.03, 0.04, 0.05];
    let max_delays_ms = [0, 2, 5, 8];
    KortexSimConfig {
        arm: SimArmConfig {
            speed_factor: speeds[i % speeds.len()],
            progress_period_s: periods[i % periods.len()],
            ..SimArmConfig::default()
        },
        jitter: Some(SimJitter {
            seed: 0x6a17_7e55 + i as u64,
            max: std::time::Duration::from_millis(max_delays_ms[(i / 5) % max_delays_ms.len()]),
        }),
        ..KortexSimConfig::default()
    }
}

type Scenario = for<'a> fn(
    &'a KortexCell,
    &'a mut Client,
    &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>>;

/// Runs one live session of `scenario` on a fresh cell; the path of its recording.
async fn live_session(i: usize, scenario: Scenario) -> PathBuf {
    // A short heartbeat timeout, so that an execution that asks for heartbeats and gets none
    // is stopped well before its end (the others need none).
    let cell = KortexCell::start_with(jittered(i), |c| {
        c.heartbeat_timeout = HEARTBEAT_TIMEOUT;
    })
    .await;
    let mut client = cell.server.client().await;
    let session = TestSession::seeded(&mut client, 7_000 + i as u64).await;
    scenario(&cell, &mut client, &session).await;
    client.close_session(session.close()).await.unwrap();
    let dir = cell.server.sessions_dir.path().to_owned();
    let path = holoplan_recorder::session_file_path(&dir, &session.id).unwrap();
    let kept = std::env::temp_dir().join(format!("holoplan-kortex-{}.mcap", session.id));
    std::fs::copy(&path, &kept).unwrap();
    cell.shutdown().await;
    kept
}

/// Runs `scenario` as [`sessions_per_scenario`] live sessions, then replays every recording.
async fn scenario_replays(name: &str, scenario: Scenario) {
    let total = sessions_per_scenario();
    let mut files = Vec::with_capacity(total);
    for batch in (0..total).collect::<Vec<_>>().chunks(PARALLEL) {
        let runs: Vec<_> = batch
            .iter()
            .map(|&i| tokio::spawn(live_session(i, scenario)))
            .collect();
        for run in runs {
            files.push(run.await.unwrap());
        }
    }
    for file in files {
        let path = file.clone();
        let report =
            tokio::task::spawn_blocking(move || holoplan_server::replay::replay_file(&path))
                .await
                .unwrap();
        if !matches!(&report, Ok(r) if r.is_ok()) {
            let _ = std::fs::copy(&file, "/work/fail.mcap");
        }
        let _ = std::fs::remove_file(&file);
        match report {
            Ok(report) => assert!(report.is_ok(), "{name}: {}: {report}", file.display()),
            Err(e) => panic!("{name}: {}: {e}", file.display()),
        }
    }
}

/// Reads `stream` to its end: the items, and the error it ended with.
async fn drain<T>(stream: &mut tonic::Streaming<T>) -> (Vec<T>, Option<tonic::Status>) {
    let mut items = Vec::new();
    loop {
        match stream.next().await {
            Some(Ok(item)) => items.push(item),
            Some(Err(e)) => return (items, Some(e)),
            None => return (items, None),
        }
    }
}

fn last_status(items: &[pb::ExecuteProgress]) -> Option<pb::ExecutionStatus> {
    items.last().map(pb::ExecuteProgress::status)
}

fn robot_state(session: &TestSession) -> pb::GetRobotStateRequest {
    pb::GetRobotStateRequest {
        session_id: session.id.clone(),
        ..Default::default()
    }
}

/// A rise of 5 cm from the home tool pose over [`RISE_S`], solved from the measured joints.
async fn solved_rise(client: &mut Client, session: &TestSession) -> pb::SolveIkResponse {
    let solved = answer(client.solve_ik(session.solve(rise_from_home(0.05, RISE_S)))).await;
    assert!(solved.valid, "{:?}", solved.validation_errors);
    solved
}

/// Plan, select, solve the selected candidate, execute it to DONE; a GetRobotState and a
/// WatchRobot while it runs, a GetRobotState after.
fn whole_flow<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        let model = holoplan_server::state::gen3_robotiq_2f85();
        let start = holoplan_proto::convert::pose_to_wire(
            &model.tool_pose(model.home_rad()),
            pb::Frame::Base,
        );
        let mut goal = start;
        if let Some(p) = goal.position_m.as_mut() {
            p.y += 0.15;
            p.z -= 0.05;
        }
        let plan = answer(client.plan_candidates(pb::PlanCandidatesRequest {
            candidates: 2,
            ..session.plan(start, goal)
        }))
        .await;
        let ok = support::ok_candidates(&plan)
            .next()
            .expect("an OK candidate");
        client
            .select_path(session.select(&ok.candidate_id))
            .await
            .unwrap();
        let solved = answer(client.solve_ik(pb::SolveIkRequest {
            session_id: session.id.clone(),
            time_law: pb::TimeLaw::TimeOptimal as i32,
            ..Default::default()
        }))
        .await;
        assert!(solved.valid, "{:?}", solved.validation_errors);
        let mut progress = answer(client.execute(session.execute(&solved.trajectory_id))).await;
        progress.next().await.unwrap().unwrap();
        client.get_robot_state(robot_state(session)).await.unwrap();
        let mut watch = answer(client.watch_robot(pb::WatchRobotRequest {
            session_id: session.id.clone(),
            max_rate_hz: 50,
            ..Default::default()
        }))
        .await;
        for _ in 0..2 {
            watch.next().await.unwrap().unwrap();
        }
        drop(watch);
        let (items, error) = drain(&mut progress).await;
        assert!(error.is_none(), "{error:?}");
        assert_eq!(
            last_status(&items),
            Some(pb::ExecutionStatus::ExecutionDone)
        );
        client.get_robot_state(robot_state(session)).await.unwrap();
    })
}

/// Solves the rise and starts `request` (the session's Execute of it, adjusted), once `n`
/// progress messages came: the motion is under way.
async fn rising(
    client: &mut Client,
    session: &TestSession,
    n: usize,
    adjust: impl FnOnce(&mut pb::ExecuteRequest),
) -> tonic::Streaming<pb::ExecuteProgress> {
    let solved = solved_rise(client, session).await;
    let mut request = session.execute(&solved.trajectory_id);
    adjust(&mut request);
    let mut progress = answer(client.execute(request)).await;
    for _ in 0..n {
        progress.next().await.unwrap().unwrap();
    }
    progress
}

/// An execution stopped mid-way by Stop (naming the session).
fn stopped_midway<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        let mut progress = rising(client, session, 3, |_| {}).await;
        let stopped = answer(client.stop(pb::StopRequest {
            session_id: session.id.clone(),
        }))
        .await;
        assert!(stopped.was_moving);
        let (_, error) = drain(&mut progress).await;
        assert_eq!(error.map(|e| e.code()), Some(Code::Aborted));
        client.get_robot_state(robot_state(session)).await.unwrap();
    })
}

/// An EmergencyStop mid-way (with an empty session id), then ClearFaults.
fn emergency_stop_then_clear<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        let mut progress = rising(client, session, 2, |_| {}).await;
        client
            .emergency_stop(pb::EmergencyStopRequest::default())
            .await
            .unwrap();
        let (_, error) = drain(&mut progress).await;
        assert!(error.is_some());
        let state = client.get_robot_state(robot_state(session)).await.unwrap();
        assert!(state.into_inner().state.unwrap().faulted);
        let cleared = answer(client.clear_faults(pb::ClearFaultsRequest {
            session_id: session.id.clone(),
        }))
        .await;
        assert!(!cleared.state.unwrap().faulted);
    })
}

/// A gripper command, then the state.
fn gripper<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        client
            .command_gripper(pb::CommandGripperRequest {
                session_id: session.id.clone(),
                command: Some(pb::GripperCommand { position: 0.8 }),
            })
            .await
            .unwrap();
        client.get_robot_state(robot_state(session)).await.unwrap();
    })
}

/// An automatic-mode program of 2 cycles: up, close the gripper, down, open it.
fn automatic_two_cycles<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        let up = solved_rise(client, session).await;
        let top = up
            .trajectory
            .as_ref()
            .and_then(|t| t.points.last())
            .map(|p| p.positions_rad.clone())
            .unwrap();
        let rise = rise_from_home(0.05, RISE_S);
        let end_s = rise.last().map_or(0.0, |p| p.time_s);
        let descent: Vec<pb::TimedPose> = rise
            .iter()
            .rev()
            .map(|p| pb::TimedPose {
                time_s: end_s - p.time_s,
                pose: p.pose,
            })
            .collect();
        let down = answer(client.solve_ik(pb::SolveIkRequest {
            start_joints_rad: top,
            ..session.solve(descent)
        }))
        .await;
        assert!(down.valid, "{:?}", down.validation_errors);
        let motion = |id: &str| pb::ProgramStep {
            step: Some(pb::program_step::Step::TrajectoryId(id.to_owned())),
        };
        let grip = |position| pb::ProgramStep {
            step: Some(pb::program_step::Step::Gripper(pb::GripperCommand {
                position,
            })),
        };
        let mut progress = answer(client.execute(pb::ExecuteRequest {
            session_id: session.id.clone(),
            confirm: true,
            program: vec![
                motion(&up.trajectory_id),
                grip(1.0),
                motion(&down.trajectory_id),
                grip(0.0),
            ],
            cycles: 2,
            ..Default::default()
        }))
        .await;
        let (items, error) = drain(&mut progress).await;
        assert!(error.is_none(), "{error:?}");
        assert_eq!(
            last_status(&items),
            Some(pb::ExecutionStatus::ExecutionDone)
        );
    })
}

/// The robot link drops mid-Execute: the execution ends, the server reconnects.
fn link_dropped<'a>(
    cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        let mut progress = rising(client, session, 2, |_| {}).await;
        cell.sim.drop_connections();
        let (_, error) = drain(&mut progress).await;
        assert!(error.is_some(), "the execution must not end well");
        support::kortex::until_connected(client).await;
        client.get_robot_state(robot_state(session)).await.unwrap();
    })
}

/// Waits (bounded) until the session is ABORTED, asking GetSession: the server stopped the
/// arm on its own account.
async fn until_aborted(client: &mut Client, session: &TestSession) {
    for _ in 0..500 {
        if session.state(client).await == pb::SessionState::SessionAborted {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    panic!("the session did not end ABORTED");
}

/// The client drops its Execute stream mid-way: the server's watchdog stops the arm.
fn client_gone<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        drop(rising(client, session, 2, |_| {}).await);
        until_aborted(client, session).await;
        client.get_robot_state(robot_state(session)).await.unwrap();
    })
}

/// An execution that asks for heartbeats and gets none: the heartbeat watchdog stops it.
fn no_heartbeat<'a>(
    _cell: &'a KortexCell,
    client: &'a mut Client,
    session: &'a TestSession,
) -> Pin<Box<dyn Future<Output = ()> + Send + 'a>> {
    Box::pin(async move {
        let mut progress = rising(client, session, 1, |r| r.heartbeat = true).await;
        let (_, error) = drain(&mut progress).await;
        let error = error.expect("the execution is stopped");
        assert_eq!(error.code(), Code::Aborted, "{error:?}");
        assert!(error.message().contains("no Heartbeat"), "{error:?}");
        client.get_robot_state(robot_state(session)).await.unwrap();
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_goes_away_replays() {
    scenario_replays("client gone", client_gone).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_heartbeat_replays() {
    scenario_replays("no heartbeat", no_heartbeat).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_whole_flow_replays() {
    scenario_replays("whole flow", whole_flow).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_midway_replays() {
    scenario_replays("stop mid-way", stopped_midway).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_emergency_stop_then_clear_faults_replays() {
    scenario_replays("emergency stop", emergency_stop_then_clear).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gripper_command_replays() {
    scenario_replays("gripper", gripper).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_automatic_program_of_two_cycles_replays() {
    scenario_replays("automatic", automatic_two_cycles).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_dropped_midway_replays() {
    scenario_replays("link dropped", link_dropped).await;
}

/// The race the client-gone scenario met under load, laid out on purpose: a GetSession that
/// read SESSION_EXECUTING is logged after the robot's last event of the execution (the abort
/// its Stop caused) but before the execution set the session ABORTED. A replay that let the
/// execution end as soon as that event reached it read ABORTED there; the replay must end it
/// only after the calls recorded before its end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_get_session_between_the_last_event_and_the_end_replays() {
    // A session whose client polled GetSession while the arm stopped (on a loaded machine
    // the first poll may already read ABORTED: then another session).
    for i in 0..8 {
        let file = live_session(i, client_gone).await;
        let recorded = std::fs::read(&file).unwrap();
        let _ = std::fs::remove_file(&file);
        let Some(raced) = get_session_moved_after_the_last_event(&recorded) else {
            continue;
        };
        for bytes in [recorded, raced] {
            support::assert_replays_ok(bytes).await;
        }
        return;
    }
    panic!("no session polled GetSession while the arm stopped");
}

/// `recorded` with its last GetSession that read EXECUTING moved to just after the robot's
/// last event (request, response and status in their order, before the execution's end);
/// None when no GetSession read EXECUTING.
fn get_session_moved_after_the_last_event(recorded: &[u8]) -> Option<Vec<u8>> {
    let messages: Vec<_> = mcap::MessageStream::new(recorded)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let feedback = |op: pb::RobotOp| {
        messages
            .iter()
            .filter(|m| m.channel.topic == "/holoplan/robot/feedback")
            .filter(|m| pb::RobotFeedback::decode(&m.data[..]).unwrap().op == op as i32)
            .map(|m| m.log_time)
            .collect::<Vec<_>>()
    };
    let last_event_ns = *feedback(pb::RobotOp::Progress).last().unwrap();
    let [ended_ns] = feedback(pb::RobotOp::ExecutionEnded)[..] else {
        panic!("one execution, one end")
    };
    assert!(
        ended_ns > last_event_ns + 3,
        "no room between the event and the end"
    );
    let get_session: Vec<_> = messages
        .iter()
        .filter(|m| m.channel.topic.contains("/GetSession/"))
        .collect();
    let executing = get_session.iter().rposition(|m| {
        m.channel.topic.ends_with("/response")
            && pb::GetSessionResponse::decode(&m.data[..])
                .unwrap()
                .session
                .is_some_and(|s| s.state == pb::SessionState::SessionExecuting as i32)
    })?;
    let call: Vec<(String, u64)> = get_session[executing - 1..=executing + 1]
        .iter()
        .map(|m| (m.channel.topic.clone(), m.log_time))
        .collect();
    assert!(call[0].0.ends_with("/request") && call[2].0.ends_with("/status"));
    Some(mcap_rewrite::retime(
        recorded,
        |topic, _, log_time| match call
            .iter()
            .position(|(t, ns)| t == topic && *ns == log_time)
        {
            Some(k) => last_event_ns + 1 + k as u64,
            None => log_time,
        },
    ))
}

/// Runs a live session of `scenario`, passes each of its recorded robot answers through
/// `alter`, and replays the altered file.
async fn replay_altered(
    scenario: Scenario,
    mut alter: impl FnMut(&mut pb::RobotFeedback) + Send + 'static,
) -> Result<holoplan_server::replay::ReplayReport, holoplan_server::replay::ReplayError> {
    let file = live_session(0, scenario).await;
    let original = std::fs::read(&file).unwrap();
    let _ = std::fs::remove_file(&file);
    let bytes = mcap_rewrite::rewrite(&original, &mcap_rewrite::PLAIN, |topic, _, data| {
        if topic != "/holoplan/robot/feedback" {
            return data.to_vec();
        }
        let mut feedback = pb::RobotFeedback::decode(data).unwrap();
        alter(&mut feedback);
        feedback.encode_to_vec()
    });
    tokio::task::spawn_blocking(move || holoplan_server::replay::replay_bytes(&bytes))
        .await
        .unwrap()
}

/// A recorded robot answer altered in the file changes the replayed answer built on it: the
/// replay takes it from the recording, not from any driver.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_replay_answers_from_the_recorded_robot_not_a_driver() {
    // Every recorded state says the gripper is at 0.125: GetRobotState's answers must say so.
    let report = replay_altered(stopped_midway, |feedback| {
        if let Some(state) = feedback.state.as_mut() {
            state.gripper_position = 0.125;
        }
    })
    .await
    .unwrap();
    let mismatch = report.first_mismatch().expect("the altered answer differs");
    assert_eq!(mismatch.rpc, "GetRobotState", "{report}");
    let difference = mismatch.difference.to_string();
    assert!(
        difference.contains("gripper_position") && difference.contains("0.125"),
        "{report}"
    );
}

/// A robot answer the recording lacks is a replay error naming the call, not a difference
/// (and not an answer from some driver).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_answer_missing_from_the_recording_is_an_error_naming_the_call() {
    // The gripper command's record now says it was a clear-faults.
    let gripper_call = std::sync::Arc::new(std::sync::Mutex::new(None));
    let seen = gripper_call.clone();
    let result = replay_altered(gripper, move |feedback| {
        if feedback.op == pb::RobotOp::CommandGripper as i32 {
            feedback.op = pb::RobotOp::ClearFaults as i32;
            *seen.lock().unwrap() = Some(feedback.call);
        }
    })
    .await;
    let gripper_call = gripper_call
        .lock()
        .unwrap()
        .expect("the gripper command is recorded");
    match result {
        Err(holoplan_server::replay::ReplayError::Unrecorded(gap)) => {
            assert_eq!(gap.call, Some(gripper_call), "{gap}");
            assert!(
                gap.what.contains("command_gripper") && gap.what.contains("clear_faults"),
                "{gap}"
            );
        }
        other => panic!("expected an unrecorded robot answer, got {other:?}"),
    }
}

/// Writes the golden Kortex session (`recordings/kortex_full.mcap`): `HOLOPLAN_WRITE_KORTEX_GOLDEN=
/// recordings cargo test --test replay_kortex write_the_kortex_golden -- --ignored`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "writes the golden Kortex recording; run by hand (recordings/README.md)"]
async fn write_the_kortex_golden() {
    let dir = PathBuf::from(std::env::var("HOLOPLAN_WRITE_KORTEX_GOLDEN").unwrap());
    let file = live_session(0, whole_flow).await;
    let path = file.clone();
    let report = tokio::task::spawn_blocking(move || holoplan_server::replay::replay_file(&path))
        .await
        .unwrap();
    assert!(report.as_ref().is_ok_and(|r| r.is_ok()), "{report:?}");
    std::fs::copy(&file, dir.join("kortex_full.mcap")).unwrap();
    let _ = std::fs::remove_file(&file);
}
