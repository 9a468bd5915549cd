//! Execute end to end over gRPC: CreateSession -> SolveIK (explicit poses near home, from the
//! measured joints) -> Execute { confirm } on the simulated arm; refusals, Stop mid-way, one
//! trajectory per robot, the stale-plan guard, and the watchdog for a vanished client.

mod support;

use std::{sync::Arc, time::Duration};

use holoplan_kortex::{SimArm, SimArmConfig};
use holoplan_proto::pb;
use support::{Client, TestServer, TestSession, answer, refusal, robot_state};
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
    let solved = answer(client.solve_ik(pb::SolveIkRequest {
        // Retimed within the joint limits (the poses' own 0.5 s is too quick for them).
        time_law: pb::TimeLaw::TimeOptimal as i32,
        ..session.solve(poses_from_home(rise_m))
    }))
    .await;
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

/// Executes `request` and reads its progress to the end.
async fn execute_to_end(
    client: &mut Client,
    request: pb::ExecuteRequest,
) -> (Vec<pb::ExecuteProgress>, Option<Status>) {
    drain(answer(client.execute(request)).await).await
}

fn status_of(m: &pb::ExecuteProgress) -> pb::ExecutionStatus {
    pb::ExecutionStatus::try_from(m.status).unwrap()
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
    let (messages, error) = execute_to_end(&mut client, id.execute(&solved.trajectory_id)).await;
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
    let e = refusal(client.execute(pb::ExecuteRequest {
        confirm: false,
        ..a.execute(&solved.trajectory_id)
    }))
    .await;
    support::assert_refused(&e, Code::FailedPrecondition, "confirm");
    let e = refusal(client.execute(b.execute(&solved.trajectory_id))).await;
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
    let mut stream = answer(client.execute(id.execute(&solved.trajectory_id))).await;
    let first = stream.next().await.unwrap().unwrap();
    assert_eq!(status_of(&first), pb::ExecutionStatus::ExecutionStarted);
    assert_eq!(
        id.state(&mut client).await,
        pb::SessionState::SessionExecuting,
        "other calls on the session work while it executes"
    );
    // Stop from another client with no session at all.
    let mut other = server.client().await;
    let stopped = answer(other.stop(pb::StopRequest::default())).await;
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
    let again = answer(client.execute(pb::ExecuteRequest {
        approach: true,
        ..id.execute(&solved.trajectory_id)
    }))
    .await;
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
    let mut running = answer(client.execute(a.execute(&ta.trajectory_id))).await;
    running.next().await.unwrap().unwrap();
    let e = refusal(client.execute(b.execute(&tb.trajectory_id))).await;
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
    let stream = answer(client.execute(id.execute(&first.trajectory_id))).await;
    let (_, error) = drain(stream).await;
    assert!(error.is_none(), "{error:?}");
    // The robot is now at the end of `first`; `old` starts at home.
    let e = refusal(client.execute(id.execute(&old.trajectory_id))).await;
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
        let mut stream = answer(vanishing.execute(id.execute(&solved.trajectory_id))).await;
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

/// A server whose simulated arm starts at `start_rad`, at 8x real time.
async fn server_at(start_rad: Vec<f64>) -> TestServer {
    let arm = SimArm::new(SimArmConfig {
        speed_factor: 8.0,
        start_positions_rad: start_rad,
        ..SimArmConfig::default()
    })
    .unwrap();
    TestServer::start_with_robot(|c| c.record_sessions = false, Arc::new(arm)).await
}

/// Twenty-one timed BASE poses over `duration_s`: the tool poses (FK) of the straight joint-space
/// line from `from_rad` to `to_rad`.
fn tool_poses_between(from_rad: &[f64], to_rad: &[f64], duration_s: f64) -> Vec<pb::TimedPose> {
    let model = holoplan_server::state::gen3_robotiq_2f85();
    (0..=20)
        .map(|k| {
            let s = f64::from(k) / 20.0;
            let q: Vec<f64> = from_rad
                .iter()
                .zip(to_rad)
                .map(|(a, b)| a + (b - a) * s)
                .collect();
            pb::TimedPose {
                time_s: duration_s * s,
                pose: Some(holoplan_proto::convert::pose_to_wire(
                    &model.tool_pose(&q),
                    pb::Frame::Base,
                )),
            }
        })
        .collect()
}

/// SolveIK's `valid` promises Execute: a tool path whose elbow (joint_4) ends near its lower
/// limit is solved within the usable bounds (the limits less the margin Execute keeps), and a
/// valid answer runs to DONE. The IK once clamped to the bare limits, so a pose reachable only
/// inside the margin was answered valid and then refused by Execute (found by the console
/// test).
#[tokio::test]
async fn a_valid_solve_near_a_joint_limit_is_one_execute_takes() {
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let elbow = 3;
    let (lower, _) = model.joints()[elbow].bounds_rad();
    let (usable_lower, _) = model.joints()[elbow].usable_bounds_rad();
    for (end_from_limit_rad, must_be_valid) in [(3e-3, true), (4e-4, false), (0.0, false)] {
        let mut from = model.home_rad().to_vec();
        from[elbow] = lower + 0.1;
        let mut to = from.clone();
        to[elbow] = lower + end_from_limit_rad;
        to[1] += 0.05;
        let server = server_at(from.clone()).await;
        let mut client = server.client().await;
        let session = TestSession::open(&mut client, Default::default()).await;
        let solved = answer(client.solve_ik(pb::SolveIkRequest {
            // Within the velocity limits whatever the redundancy does near the limit.
            time_law: pb::TimeLaw::TimeOptimal as i32,
            ..session.solve(tool_poses_between(&from, &to, 3.0))
        }))
        .await;
        let trajectory = solved.trajectory.clone().unwrap();
        let reached = trajectory.points.last().unwrap().positions_rad[elbow];
        eprintln!(
            "elbow {end_from_limit_rad} rad from its limit: valid {}, ends at {reached} \
             (usable bound {usable_lower}), {:?}",
            solved.valid, solved.validation_errors
        );
        if must_be_valid {
            assert!(solved.valid, "{:?}", solved.validation_errors);
        }
        if !solved.valid {
            assert!(!solved.validation_errors.is_empty());
            server.shutdown().await;
            continue;
        }
        for (i, p) in trajectory.points.iter().enumerate() {
            for (j, (q, joint)) in p.positions_rad.iter().zip(model.joints()).enumerate() {
                let (lo, hi) = joint.usable_bounds_rad();
                assert!(
                    (lo..=hi).contains(q),
                    "{end_from_limit_rad}: sample {i} joint {j} at {q} outside [{lo}, {hi}]"
                );
            }
        }
        let (messages, error) =
            execute_to_end(&mut client, session.execute(&solved.trajectory_id)).await;
        assert!(error.is_none(), "{end_from_limit_rad}: {error:?}");
        assert_eq!(
            status_of(messages.last().unwrap()),
            pb::ExecutionStatus::ExecutionDone
        );
        server.shutdown().await;
    }
}

/// An arm standing within the margin of a limit (it tracked to a usable bound and settled a
/// hair past it) can still be brought to a trajectory by an approach move: the approach starts
/// where the arm stands, and only the trajectory itself must keep the margin.
#[tokio::test]
async fn an_approach_from_inside_the_margin_of_a_limit_is_taken() {
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let elbow = 3;
    let (lower, _) = model.joints()[elbow].bounds_rad();
    let mut measured = model.home_rad().to_vec();
    measured[elbow] = lower + 4e-4;
    let mut from = measured.clone();
    from[elbow] = lower + 0.05;
    let mut to = from.clone();
    to[elbow] += 0.05;
    let server = server_at(measured).await;
    let mut client = server.client().await;
    let session = TestSession::open(&mut client, Default::default()).await;
    let solved = answer(client.solve_ik(pb::SolveIkRequest {
        start_joints_rad: from.clone(),
        time_law: pb::TimeLaw::TimeOptimal as i32,
        ..session.solve(tool_poses_between(&from, &to, 3.0))
    }))
    .await;
    assert!(solved.valid, "{:?}", solved.validation_errors);
    let (messages, error) = execute_to_end(
        &mut client,
        pb::ExecuteRequest {
            approach: true,
            ..session.execute(&solved.trajectory_id)
        },
    )
    .await;
    assert!(error.is_none(), "{error:?}");
    assert_eq!(
        status_of(messages.last().unwrap()),
        pb::ExecutionStatus::ExecutionDone
    );
    server.shutdown().await;
}

/// The plan's start offset tells beforehand what Execute will do: planned from the arm's tool
/// pose it is nil and the selected candidate runs without an approach; planned from a start
/// 0.23 m away it reports an approach past Execute's bound, and Execute (approach: true)
/// refuses the selected candidate for that reason.
#[tokio::test]
async fn the_plans_start_offset_says_whether_execute_can_reach_its_start() {
    let server = server(20.0, Duration::from_secs(2)).await;
    let mut client = server.client().await;
    let id = TestSession::open(&mut client, Default::default()).await;
    let goal = support::pose(0.5, 0.2, 0.35);
    let at_arm = poses_from_home(0.0)[0].pose.unwrap();
    let far = support::pose(0.5, -0.2, 0.35);
    // The refused one first: the arm stays at home for the second plan.
    for (start, reachable) in [(far, false), (at_arm, true)] {
        let plan = answer(client.plan_candidates(pb::PlanCandidatesRequest {
            candidates: 2,
            ..id.plan(start, goal)
        }))
        .await;
        let o = plan
            .start_offset
            .clone()
            .expect("the plan reports its start offset");
        assert!(o.reached, "{o:?}");
        if reachable {
            assert!(o.tool_position_m < 1e-6 && o.approach_rad < 1e-3, "{o:?}");
        } else {
            assert!((o.tool_position_m - 0.231).abs() < 0.01, "{o:?}");
            assert!(
                o.approach_rad > 0.5 && o.approach_contact.is_empty(),
                "{o:?}"
            );
        }
        let ok = support::ok_candidates(&plan)
            .next()
            .expect("an OK candidate");
        client
            .select_path(id.select(&ok.candidate_id))
            .await
            .unwrap();
        let solved = answer(client.solve_ik(id.solve_selection())).await;
        assert!(solved.valid, "{:?}", solved.validation_errors);
        let run = pb::ExecuteRequest {
            approach: true,
            ..id.execute(&solved.trajectory_id)
        };
        if reachable {
            let (_, error) = execute_to_end(&mut client, run).await;
            assert!(error.is_none(), "{error:?}");
        } else {
            let e = refusal(client.execute(run)).await;
            assert_eq!(e.code(), Code::FailedPrecondition);
            assert!(
                e.message().contains("an approach moves at most 0.5 rad"),
                "{e:?}"
            );
        }
    }
}
