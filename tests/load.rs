//! Load: 32 sessions planning at once. Each session's answers are byte-identical to the same
//! session run alone, every session's recording is complete, and health stays SERVING.

mod support;

use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use prost::Message;
use support::{TestServer, answer, at, box_obstacle, create_session, pose, scene_of};
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;

const SESSIONS: u64 = 32;

/// One scripted session: create (seeded), plan around a box, solve the first candidate's path
/// as explicit poses, close. Returns the encoded answers (without the random session id).
async fn scripted(mut client: HoloPlanClient<Channel>, seed: u64) -> Vec<Vec<u8>> {
    let id = create_session(&mut client, seed).await;
    let plan = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        session_id: id.clone(),
        start: Some(pose(0.5, -0.2, 0.35)),
        goal: Some(pose(0.5, 0.2, 0.35)),
        scene: Some(scene_of(vec![box_obstacle(
            "box",
            at([0.5, 0.0, 0.35]),
            [0.03, 0.03, 0.08],
        )])),
        candidates: 2,
        iterations: 800,
        ..Default::default()
    }))
    .await;
    let mut answers = vec![plan.encode_to_vec()];
    let path = plan
        .candidates
        .iter()
        .find(|c| c.status == pb::CandidateStatus::Ok as i32)
        .map(|c| c.waypoints.clone())
        .unwrap_or_default();
    if !path.is_empty() {
        let solved = answer(client.solve_ik(pb::SolveIkRequest {
            session_id: id.clone(),
            poses: path,
            start_joints_rad: holoplan_planner::model::GEN3_HOME_RAD.to_vec(),
            ..Default::default()
        }))
        .await;
        answers.push(solved.encode_to_vec());
    }
    client
        .close_session(pb::CloseSessionRequest { session_id: id })
        .await
        .unwrap();
    answers
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_sessions_answer_as_if_alone() {
    let server = TestServer::start().await;
    let channel = server.channel().await;

    let concurrent: Vec<_> = (0..SESSIONS)
        .map(|seed| tokio::spawn(scripted(HoloPlanClient::new(channel.clone()), seed)))
        .collect();
    let status = support::health_status(channel.clone()).await;
    assert_eq!(status, ServingStatus::Serving as i32, "health under load");
    let mut together = Vec::new();
    for task in concurrent {
        together.push(task.await.unwrap());
    }

    for seed in 0..SESSIONS {
        let alone = scripted(HoloPlanClient::new(channel.clone()), seed).await;
        assert_eq!(
            alone, together[seed as usize],
            "session with seed {seed} answered differently under load"
        );
    }

    // Every session (32 under load, 32 alone) left a complete, readable recording.
    let files: Vec<_> = std::fs::read_dir(server.sessions_dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 2 * SESSIONS as usize);
    for file in files {
        let bytes = std::fs::read(&file).unwrap();
        let recording = holoplan_recorder::read_session(&bytes).unwrap();
        assert!(recording.complete, "{} is not finished", file.display());
        assert!(recording.calls.len() >= 3, "{}", file.display());
        assert!(recording.calls.iter().all(|c| c.status.is_some()));
    }
    let status = support::health_status(channel.clone()).await;
    assert_eq!(status, ServingStatus::Serving as i32);
}
