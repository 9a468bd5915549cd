//! Execute end to end over gRPC: CreateSession -> SolveIK (explicit poses near home, from the
//! measured joints) -> Execute { confirm } on the simulated arm; refusals, Stop mid-way, one
//! trajectory per robot, the stale-plan guard, and the watchdog for a vanished client.

mod support;

use std::{sync::Arc, time::Duration};

use holoplan_kortex::{SimArm, SimArmConfig};
use holoplan_proto::pb;
use support::{Client, TestServer, TestSession};
use tokio_stream::StreamExt;
use tonic::{Code, Status};

/// A server on a simulated arm running at `speed_factor` (trajectory seconds per second).
async fn server(speed_factor: f64, watchdog: Duration) -> TestServer {
    let arm = SimArm::new(SimArmConfig {
        speed_factor,
        ..SimArmConfig::default()
    })
    .unwrap();
    TestServer::start_with_robot(
        |c| {
            c.record_sessions = false;
            c.execution_watchdog = watchdog;
        },
        Arc::new(arm),
    )
    .await
}

/// A short straight tool path from the home pose, `rise_m` up, over 0.5 s.
fn poses_from_home(rise_m: f64) -> Vec<pb::TimedPose> {
    support::rise_from_home(rise_m, 0.5)
}

async fn solve(client: &mut Client, session: &TestSession, rise_m: f64) -> pb::SolveIkResponse {
    let solved = client
        .solve_ik(pb::SolveIkRequest {
            // Retimed within the joint limits (the poses' own 0.5 s is too quick for them).
            time_law: pb::TimeLaw::TimeOptimal as i32,
            ..session.solve(poses_from_home(rise_m))
        })
        .await
        .unwrap()
        .into_inner();
    assert!(solved.valid, "{:?}", solved.validation_errors);
    assert!(!solved.trajectory_id.is_empty());
    solved
}

async fn drain(
    mut stream: tonic::Streaming<pb::ExecuteProgress>,
) -> (Vec<pb::ExecuteProgress>, Option<Status>) {
    let mut messages = Vec::new();
    loop {
        match stream.next().await {
            Some(Ok(m)) => messages.push(m),
            Some(Err(status)) => return (messages, Some(status)),
            None => return (messages, None),
        }
    }
}

fn status_of(m: &pb::ExecuteProgress) -> pb::ExecutionStatus {
    pb::ExecutionStatus::try_from(m.status).unwrap()
}

async fn robot_state(client: &mut Client) -> pb::RobotState {
    client
        .get_robot_state(pb::GetRobotStateRequest::default())
        .await
        .unwrap()
        .into_inner()
        .state
        .unwrap()
}

/// Joint distance modulo 2 pi (the robot measures continuous joints in (-pi, pi]).
fn same_angles(a: &[f64], b: &[f64]) -> bool {
    use std::f64::consts::TAU;
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            let d = (x - y).rem_euclid(TAU);
            d.min(TAU - d) < 1e-6
        })
}

#[tokio::test]
async fn solve_then_execute_runs_to_done() {
    let server = server(1.0, Duration::from_secs(1)).await;
    let mut client = server.client().await;
    let id = TestSession::open(&mut client, Default::default()).await;
    let solved = solve(&mut client, &id, 0.03).await;
    let stream = client
        .execute(id.execute(&solved.trajectory_id))
        .await
        .unwrap()
        .into_inner();
    let (messages, error) = drain(stream).await;
    assert!(error.is_none(), "{error:?}");
    assert_eq!(
        status_of(&messages[0]),
        pb::ExecutionStatus::ExecutionStarted
    );
    let last = messages.last().unwrap();
    assert_eq!(status_of(last), pb::ExecutionStatus::ExecutionDone);
    let trajectory = solved.trajectory.unwrap();
    let goal = &trajectory.points.last().unwrap().positions_rad;
    assert!(same_angles(
        &last.joint_state.as_ref().unwrap().positions_rad,
        goal
    ));
    assert_eq!(id.state(&mut client).await, pb::SessionState::SessionDone);
    let measured = robot_state(&mut client).await.joints.unwrap().positions_rad;
    assert!(same_angles(&measured, goal), "{measured:?} vs {goal:?}");
}

#[tokio::test]
async fn execute_without_confirm_or_with_another_sessions_trajectory_is_refused() {
    let server = server(1.0, Duration::from_secs(1)).await;
    let mut client = server.client().await;
    let a = TestSession::open(&mut client, Default::default()).await;
    let b = TestSession::open(&mut client, Default::default()).await;
    let solved = solve(&mut client, &a, 0.03).await;
    let e = client
        .execute(pb::ExecuteRequest {
            confirm: false,
            ..a.execute(&solved.trajectory_id)
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(e.message().contains("confirm"), "{}", e.message());
    let e = client
        .execute(b.execute(&solved.trajectory_id))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(!robot_state(&mut client).await.executing);
}

#[tokio::test]
async fn stop_mid_way_aborts_then_clear_faults_and_execute_again() {
    // A quarter of real time: the 0.5 s trajectory takes about 2 s.
    let server = server(0.25, Duration::from_secs(1)).await;
    let mut client = server.client().await;
    let id = TestSession::open(&mut client, Default::default()).await;
    let solved = solve(&mut client, &id, 0.05).await;
    let mut stream = client
        .execute(id.execute(&solved.trajectory_id))
        .await
        .unwrap()
        .into_inner();
    let first = stream.next().await.unwrap().unwrap();
    assert_eq!(status_of(&first), pb::ExecutionStatus::ExecutionStarted);
    assert_eq!(
        id.state(&mut client).await,
        pb::SessionState::SessionExecuting,
        "other calls on the session work while it executes"
    );
    // Stop from another client with no session at all.
    let mut other = server.client().await;
    let stopped = other
        .stop(pb::StopRequest::default())
        .await
        .unwrap()
        .into_inner();
    assert!(stopped.was_moving);
    let (messages, error) = drain(stream).await;
    let error = error.expect("ends with a status");
    assert_eq!(error.code(), Code::Aborted, "{}", error.message());
    assert_eq!(
        status_of(messages.last().unwrap()),
        pb::ExecutionStatus::ExecutionAborted
    );
    assert_eq!(
        id.state(&mut client).await,
        pb::SessionState::SessionAborted
    );
    client
        .clear_faults(pb::ClearFaultsRequest {
            session_id: id.id.clone(),
        })
        .await
        .unwrap();
    let again = client
        .execute(pb::ExecuteRequest {
            approach: true,
            ..id.execute(&solved.trajectory_id)
        })
        .await
        .unwrap()
        .into_inner();
    let (messages, error) = drain(again).await;
    assert!(error.is_none(), "{error:?}");
    assert_eq!(
        status_of(messages.last().unwrap()),
        pb::ExecutionStatus::ExecutionDone
    );
}

#[tokio::test]
async fn a_second_execute_while_one_runs_is_aborted() {
    let server = server(0.25, Duration::from_secs(1)).await;
    let mut client = server.client().await;
    let a = TestSession::open(&mut client, Default::default()).await;
    let b = TestSession::open(&mut client, Default::default()).await;
    let ta = solve(&mut client, &a, 0.05).await;
    let tb = solve(&mut client, &b, 0.05).await;
    let mut running = client
        .execute(a.execute(&ta.trajectory_id))
        .await
        .unwrap()
        .into_inner();
    running.next().await.unwrap().unwrap();
    let e = client
        .execute(b.execute(&tb.trajectory_id))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Aborted, "{}", e.message());
    let (_, error) = drain(running).await;
    assert!(error.is_none(), "{error:?}");
}

#[tokio::test]
async fn a_plan_from_before_the_robot_moved_is_stale() {
    let server = server(1.0, Duration::from_secs(1)).await;
    let mut client = server.client().await;
    let id = TestSession::open(&mut client, Default::default()).await;
    let first = solve(&mut client, &id, 0.03).await;
    let old = solve(&mut client, &id, 0.02).await;
    let stream = client
        .execute(id.execute(&first.trajectory_id))
        .await
        .unwrap()
        .into_inner();
    let (_, error) = drain(stream).await;
    assert!(error.is_none(), "{error:?}");
    // The robot is now at the end of `first`; `old` starts at home.
    let e = client
        .execute(id.execute(&old.trajectory_id))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(
        e.message()
            .contains(" rad from the trajectory's first point on joint")
    );
}

#[tokio::test]
async fn a_vanished_client_cannot_leave_the_arm_moving_past_the_watchdog() {
    // 0.5 s of trajectory at a twentieth of real time: 10 s of motion, watchdog 200 ms.
    let server = server(0.05, Duration::from_millis(200)).await;
    let mut client = server.client().await;
    let id = TestSession::open(&mut client, Default::default()).await;
    let solved = solve(&mut client, &id, 0.05).await;
    {
        let mut vanishing = server.client().await;
        let mut stream = vanishing
            .execute(id.execute(&solved.trajectory_id))
            .await
            .unwrap()
            .into_inner();
        stream.next().await.unwrap().unwrap();
        // The client goes away: its stream and channel are dropped here.
    }
    let deadline = tokio::time::Instant::now() + Duration::from_secs(8);
    while robot_state(&mut client).await.executing {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the arm kept moving without its client"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let goal = solved
        .trajectory
        .unwrap()
        .points
        .last()
        .unwrap()
        .positions_rad
        .clone();
    let measured = robot_state(&mut client).await.joints.unwrap().positions_rad;
    assert!(!same_angles(&measured, &goal), "stopped before the end");
    while id.state(&mut client).await != pb::SessionState::SessionAborted {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
