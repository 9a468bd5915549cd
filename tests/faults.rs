//! Faults end to end: clients that vanish mid-stream (StreamCandidates, WatchSelection,
//! WatchRobot, Execute) leave a server that keeps serving, health SERVING, the arm stopped by
//! the watchdog, and the session's recording complete with every call's status; and a
//! server-streaming RPC over gRPC-Web, framed by hand over HTTP/1.1, with its trailers.

mod support;

use std::{sync::Arc, time::Duration};

use holoplan_kortex::{SimArm, SimArmConfig};
use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use prost::Message;
use support::{
    TestServer, answer, box_obstacle, health_status, home_oriented_pose, scene_of,
    web::{web_call, web_frames},
    within,
};
use tokio_stream::StreamExt;
use tonic_health::pb::health_check_response::ServingStatus;

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

fn plan_request(session_id: &str, candidates: u32) -> pb::PlanCandidatesRequest {
    pb::PlanCandidatesRequest {
        session_id: session_id.to_owned(),
        start: Some(home_oriented_pose(0.45, -0.2, 0.35)),
        goal: Some(home_oriented_pose(0.45, 0.2, 0.35)),
        candidates,
        iterations: 1500,
        seed: Some(1),
        ..Default::default()
    }
}

/// A short straight tool path from the home pose, 5 cm up over 0.5 s.
fn poses_from_home() -> Vec<pb::TimedPose> {
    support::rise_from_home(0.05, 0.5)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_vanishing_mid_stream_leave_the_server_serving_and_recording() {
    within(BOUND, async {
        // A slow arm (a twentieth of real time), so Execute is mid-way when its client goes;
        // the watchdog then stops it.
        let arm = SimArm::new(SimArmConfig {
            speed_factor: 0.05,
            ..SimArmConfig::default()
        })
        .unwrap();
        let server = TestServer::start_with_robot(
            |c| c.execution_watchdog = Duration::from_millis(200),
            Arc::new(arm),
        )
        .await;
        let channel = server.channel().await;
        let mut client = HoloPlanClient::new(channel.clone());
        let session = support::TestSession::seeded(&mut client, 21).await;
        let id = &session.id;

        // StreamCandidates: one candidate read, then the client is gone.
        {
            let mut vanishing = server.client().await;
            let mut stream = answer(vanishing.stream_candidates(plan_request(id, 4))).await;
            let first = stream.next().await.unwrap().unwrap();
            assert_eq!(first.total, 4);
        }
        // WatchSelection: opened, then dropped before any event.
        {
            let mut vanishing = server.client().await;
            let stream = answer(vanishing.watch_selection(session.watch())).await;
            drop(stream);
        }
        // WatchRobot: the current state read (more come only as it changes), then dropped.
        {
            let mut vanishing = server.client().await;
            let mut stream = answer(vanishing.watch_robot(pb::WatchRobotRequest {
                max_rate_hz: 50,
                ..session.watch_robot(pb::Frame::Base)
            }))
            .await;
            stream.next().await.unwrap().unwrap();
        }
        // Execute: the first progress read, then the client is gone with the arm moving.
        let solved = answer(client.solve_ik(pb::SolveIkRequest {
            time_law: pb::TimeLaw::TimeOptimal as i32,
            ..session.solve(poses_from_home())
        }))
        .await;
        assert!(solved.valid, "{:?}", solved.validation_errors);
        {
            let mut vanishing = server.client().await;
            let mut stream =
                answer(vanishing.execute(session.execute(&solved.trajectory_id))).await;
            stream.next().await.unwrap().unwrap();
        }

        // The server keeps serving: health, the same session, a new session's plan.
        assert_eq!(
            health_status(channel.clone()).await,
            ServingStatus::Serving as i32
        );
        let other = support::create_session(&mut client, 22).await;
        let plan = support::plan_simple(&mut client, &other, 2).await;
        assert_eq!(plan.candidates.len(), 2);
        // The watchdog stops the arm its client left moving (the session turns aborted).
        loop {
            let state = session.info(&mut client).await.state;
            if state == pb::SessionState::SessionAborted as i32 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        for session_id in [id.clone(), other] {
            client
                .close_session(pb::CloseSessionRequest { session_id })
                .await
                .unwrap();
        }
        assert_eq!(health_status(channel).await, ServingStatus::Serving as i32);

        // The vanished clients' session left a complete recording: every call has its status,
        // the streams' included.
        let mut found = false;
        for entry in std::fs::read_dir(server.sessions_dir.path()).unwrap() {
            let path = entry.unwrap().path();
            let recording = holoplan_recorder::read_session(&std::fs::read(&path).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(recording.complete, "{} is not finished", path.display());
            let rpcs: Vec<&str> = recording.calls.iter().map(|c| c.rpc.as_str()).collect();
            for call in &recording.calls {
                assert!(
                    call.status.is_some(),
                    "{} has no status in {rpcs:?}",
                    call.rpc
                );
            }
            if rpcs.contains(&"Execute") {
                found = true;
                for rpc in ["StreamCandidates", "SolveIK", "Execute"] {
                    assert!(rpcs.contains(&rpc), "{rpc} missing from {rpcs:?}");
                }
                let streamed = recording
                    .calls
                    .iter()
                    .find(|c| c.rpc == "StreamCandidates")
                    .unwrap();
                assert!(
                    !streamed.responses.is_empty(),
                    "the read candidate was not recorded"
                );
            }
        }
        assert!(found, "no recording of the vanished clients' session");
        server.shutdown().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_stream_over_grpc_web_framed_by_hand() {
    within(BOUND, async {
        let server = TestServer::start().await;
        let mut client = server.client().await;
        let session = support::TestSession::seeded(&mut client, 31).await;
        let id = &session.id;
        // HTTP/1.1, as a headset's gRPC-Web client speaks.
        let http1 = support::web::http1();
        let url = format!("{}/holoplan.v1.HoloPlan/StreamCandidates", server.url());

        let response = web_call(&http1, url.clone(), &plan_request(id, 3)).await;
        assert_eq!(response.status(), http::StatusCode::OK);
        assert_eq!(response.version(), http::Version::HTTP_11);
        assert!(
            response.headers()[http::header::CONTENT_TYPE]
                .to_str()
                .unwrap()
                .starts_with("application/grpc-web"),
            "{:?}",
            response.headers()
        );
        let (messages, trailers) = web_frames(response.into_body());
        let candidates: Vec<pb::StreamCandidatesResponse> = messages
            .iter()
            .map(|m| pb::StreamCandidatesResponse::decode(m.clone()).unwrap())
            .collect();
        assert_eq!(candidates.len(), 3, "{candidates:?}");
        let plan_id = &candidates[0].plan_id;
        assert!(!plan_id.is_empty());
        for streamed in &candidates {
            assert_eq!(streamed.total, 3);
            assert_eq!(&streamed.plan_id, plan_id);
            assert!(streamed.candidate.is_some());
        }
        assert!(
            trailers.contains(&("grpc-status".into(), "0".into())),
            "{trailers:?}"
        );

        // A refused stream: the status comes in headers (trailers-only) or a trailer frame.
        let response = web_call(&http1, url, &plan_request("no-such-session", 3)).await;
        assert_eq!(response.status(), http::StatusCode::OK);
        let in_headers = response
            .headers()
            .get("grpc-status")
            .map(|v| v.to_str().unwrap().to_owned());
        let (messages, trailers) = web_frames(response.into_body());
        assert!(messages.is_empty());
        let code = in_headers.or_else(|| {
            trailers
                .iter()
                .find(|(name, _)| name == "grpc-status")
                .map(|(_, v)| v.clone())
        });
        assert_eq!(
            code.as_deref(),
            Some((tonic::Code::NotFound as i32).to_string().as_str())
        );
        server.shutdown().await;
    })
    .await;
}

/// A unary call whose client gives up is not cut off half-way: the handler runs to its end, so
/// the session's recording has the call (request, response, status) and the numbering stays
/// contiguous, and the recording replays bit for bit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_unary_call_its_client_abandons_is_still_recorded_and_replays() {
    within(BOUND, async {
        let server = TestServer::start().await;
        let mut client = server.client().await;
        let session = support::TestSession::seeded(&mut client, 21).await;
        let id = &session.id;
        // 8 candidates x 1,500 arm-steered iterations around a box: seconds of planning, far
        // beyond the client's 50 ms.
        let mut big = plan_request(id, 8);
        big.iterations = 1_500;
        // A box across the straight line, so that RRT* has to run.
        big.scene = Some(scene_of(vec![box_obstacle(
            "box",
            home_oriented_pose(0.45, 0.0, 0.35),
            [0.05; 3],
        )]));
        let _ = tokio::time::timeout(
            Duration::from_millis(50),
            client.clone().plan_candidates(big),
        )
        .await;
        // The next call on the session waits for the abandoned plan, then answers.
        client.get_session(session.get()).await.unwrap();
        client.close_session(session.close()).await.unwrap();
        assert_eq!(
            health_status(server.channel().await).await,
            ServingStatus::Serving as i32
        );

        let recording = server.read_recording(&session.id);
        let rpcs: Vec<(u32, &str)> = recording
            .calls
            .iter()
            .map(|c| (c.call, c.rpc.as_str()))
            .collect();
        let numbers: Vec<u32> = rpcs.iter().map(|(n, _)| *n).collect();
        let first = numbers[0];
        assert_eq!(
            numbers,
            (first..first + numbers.len() as u32).collect::<Vec<_>>(),
            "{rpcs:?}"
        );
        let plan = recording
            .calls
            .iter()
            .find(|c| c.rpc == "PlanCandidates")
            .unwrap_or_else(|| panic!("the abandoned plan is not recorded: {rpcs:?}"));
        assert_eq!(plan.status.as_ref().map(|s| s.code), Some(0));
        assert_eq!(plan.responses.len(), 1);
        // (replay runs its own paused runtime, so off this one)
        server.assert_session_replays(&session.id).await;
        server.shutdown().await;
    })
    .await;
}
