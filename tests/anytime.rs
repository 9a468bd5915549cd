//! Anytime planning (`time_budget_ms`): the budget ends the search, each candidate says how many
//! iterations it ran, the recorded effective request holds those counts instead of the budget,
//! and replaying the recording reproduces every answer byte for byte. Out-of-range budgets are refused
//! naming the field.

mod support;

use holoplan_proto::pb;
use support::{
    TestServer, TestSession, answer, at, box_obstacle, home_oriented_pose, refusal, scene_of,
};

/// A post between start and goal, so the search needs a tree (the straight line is blocked).
fn post_scene() -> pb::Scene {
    scene_of(vec![box_obstacle(
        "post",
        at([0.6, 0.0, 0.3]),
        [0.03, 0.03, 0.3],
    )])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_time_budget_ends_the_search_and_the_recording_replays_it_exactly() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 5).await;
    let plan = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        candidates: 2,
        scene: Some(post_scene()),
        time_budget_ms: Some(150),
        ..session.plan(
            home_oriented_pose(0.6, -0.2, 0.35),
            home_oriented_pose(0.6, 0.2, 0.35),
        )
    }))
    .await;
    assert_eq!(plan.candidates.len(), 2);
    // The budget, not the (absent) iteration count, ended the search: no candidate ran the
    // most iterations allowed, and each says how far it got.
    let max = holoplan_server::limits::Limits::default().max_iterations;
    for c in &plan.candidates {
        assert!(
            c.iterations_run < max,
            "{}: {}",
            c.candidate_id,
            c.iterations_run
        );
    }
    assert!(
        plan.candidates.iter().any(|c| c.iterations_run > 0),
        "the search ran"
    );
    client.close_session(session.close()).await.unwrap();

    let effective: pb::PlanCandidatesRequest =
        server.recorded_request(&session.id, "PlanCandidates");
    assert_eq!(
        effective.time_budget_ms, None,
        "the counts stand for the budget"
    );
    let ran: Vec<u32> = plan.candidates.iter().map(|c| c.iterations_run).collect();
    assert_eq!(effective.iterations_per_candidate, ran);
    // Replaying runs the recorded counts, not the clock: every answer byte for byte. (Replay
    // runs its own paused runtime, so off this one.)
    server.assert_session_replays(&session.id).await;
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_of_range_budgets_name_the_field() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 5).await;
    for ms in [0, 10_001, u32::MAX] {
        let err = refusal(client.plan_candidates(pb::PlanCandidatesRequest {
            time_budget_ms: Some(ms),
            ..session.plan(
                home_oriented_pose(0.6, -0.2, 0.35),
                home_oriented_pose(0.6, 0.2, 0.35),
            )
        }))
        .await;
        assert_eq!(err.code(), tonic::Code::InvalidArgument, "{ms}");
        assert!(
            err.message().contains("time_budget_ms"),
            "{ms}: {}",
            err.message()
        );
    }
    // At the limit it is accepted.
    let ok = client
        .plan_candidates(pb::PlanCandidatesRequest {
            candidates: 1,
            time_budget_ms: Some(10_000),
            iterations: 50,
            ..session.plan(
                home_oriented_pose(0.6, -0.2, 0.35),
                home_oriented_pose(0.6, 0.2, 0.35),
            )
        })
        .await;
    assert!(ok.is_ok(), "{ok:?}");
    server.shutdown().await;
}
