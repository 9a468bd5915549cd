//! The tower stack end to end: load shedding answers RESOURCE_EXHAUSTED while health stays
//! SERVING; a call past its deadline answers DEADLINE_EXCEEDED (not CANCELLED); the server's
//! request timeout reaches the planner, which stops early and answers with what it has; so does a
//! client that goes away, and the session is free again.

mod support;

use std::time::Duration;

use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use support::{Client, TestServer, answer, health_status, home_oriented_pose, within};
use tonic::Code;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

const CANDIDATES: u32 = 32;
const ITERATIONS: u32 = 100_000;

/// A plan at the candidate and iteration limits: far longer than any deadline below.
fn long_plan(session_id: &str) -> pb::PlanCandidatesRequest {
    pb::PlanCandidatesRequest {
        session_id: session_id.to_owned(),
        start: Some(home_oriented_pose(0.45, -0.2, 0.35)),
        goal: Some(home_oriented_pose(0.45, 0.2, 0.35)),
        candidates: CANDIDATES,
        iterations: ITERATIONS,
        seed: Some(3),
        ..Default::default()
    }
}

fn get(session_id: &str) -> pb::GetSessionRequest {
    pb::GetSessionRequest {
        session_id: session_id.to_owned(),
    }
}

/// Starts [`long_plan`] on session `id` from a client of its own: aborting the task is that
/// client going away.
fn spawn_long_plan(
    channel: &Channel,
    id: &str,
) -> tokio::task::JoinHandle<Result<tonic::Response<pb::PlanCandidatesResponse>, tonic::Status>> {
    let mut client = HoloPlanClient::new(channel.clone());
    let request = long_plan(id);
    tokio::spawn(async move { client.plan_candidates(request).await })
}

/// Waits until a short call on session `id` cannot get through because another call holds the
/// session, and returns how that short call was refused.
async fn held_by_another_call(client: &mut Client, id: &str) -> tonic::Status {
    loop {
        let mut request = tonic::Request::new(get(id));
        request.set_timeout(Duration::from_millis(400));
        match client.get_session(request).await {
            Ok(_) => tokio::time::sleep(Duration::from_millis(10)).await,
            Err(status) => break status,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_the_concurrency_limit_calls_are_shed_and_health_serves() {
    within(BOUND, async {
        let server = TestServer::start_with(|c| {
            c.calls.max_concurrent_calls = 1;
            c.record_sessions = false;
        })
        .await;
        let channel = server.channel().await;
        let mut client = HoloPlanClient::new(channel.clone());
        let busy = support::create_session(&mut client, 1).await;
        let other = support::create_session(&mut client, 2).await;

        // The one slot is taken by a long plan...
        let mut long = spawn_long_plan(&channel, &busy);
        // ...so once it is in, any other call is shed at once (until then they pass).
        let shed = loop {
            if long.is_finished() {
                // It came in while a probe below held the slot, and was shed itself: the same
                // rule, seen from the other side. It cannot end otherwise before it is let go.
                let refused = long.await.unwrap().expect_err("the long plan answered");
                assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
                long = spawn_long_plan(&channel, &busy);
            }
            match client.get_session(get(&other)).await {
                Ok(_) => tokio::time::sleep(Duration::from_millis(10)).await,
                Err(status) => break status,
            }
        };
        // A gRPC status, not an HTTP 503 (tonic would read that as UNAVAILABLE).
        assert_eq!(shed.code(), Code::ResourceExhausted, "{shed:?}");
        assert!(shed.message().contains("concurrent calls"), "{shed:?}");
        assert_eq!(
            health_status(channel.clone()).await,
            ServingStatus::Serving as i32
        );

        // The long call's client goes away; its slot comes back and calls pass again.
        long.abort();
        let _ = long.await;
        while let Err(status) = client.get_session(get(&other)).await {
            assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        assert_eq!(health_status(channel).await, ServingStatus::Serving as i32);
    })
    .await;
}

/// A server whose one session is held by [`long_plan`], started from a client of its own.
struct Held {
    server: TestServer,
    channel: Channel,
    client: Client,
    id: String,
    long:
        tokio::task::JoinHandle<Result<tonic::Response<pb::PlanCandidatesResponse>, tonic::Status>>,
    /// How a short call on the session was refused once the plan held it.
    refusal: tonic::Status,
}

impl Held {
    async fn start() -> Self {
        let server = TestServer::start().await;
        let channel = server.channel().await;
        let mut client = HoloPlanClient::new(channel.clone());
        let id = support::create_session(&mut client, 5).await;
        let long = spawn_long_plan(&channel, &id);
        let refusal = held_by_another_call(&mut client, &id).await;
        Held {
            server,
            channel,
            client,
            id,
            long,
            refusal,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_call_past_its_deadline_answers_deadline_exceeded() {
    within(BOUND, async {
        // Calls on one session are serialised: while the long plan holds the session, a call
        // on it waits, and its deadline passes.
        let Held {
            server,
            channel,
            long,
            refusal: expired,
            ..
        } = Held::start().await;
        assert_eq!(expired.code(), Code::DeadlineExceeded, "{expired:?}");
        assert!(expired.message().contains("grpc-timeout"), "{expired:?}");
        assert_eq!(
            health_status(channel.clone()).await,
            ServingStatus::Serving as i32
        );
        long.abort();
        let _ = long.await;
        server.shutdown().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_request_timeout_reaches_the_planner_which_answers_early() {
    within(BOUND, async {
        let server =
            TestServer::start_with(|c| c.calls.request_timeout = Duration::from_secs(3)).await;
        let mut client = server.client().await;
        let id = support::create_session(&mut client, 9).await;

        // No client deadline: the server's request timeout is the call's deadline, passed on
        // to the planner, which stops early and says how far each candidate got (ARCHITECTURE.md, "Determinism":
        // "a deadline may stop a run early; the response then says how many iterations"). On
        // a loaded machine the answer may still miss the deadline: then it is DEADLINE_EXCEEDED
        // from the server's timeout, never the plan's whole budget nor a hang.
        match client.plan_candidates(long_plan(&id)).await {
            Ok(plan) => {
                let plan = plan.into_inner();
                assert_eq!(plan.candidates.len(), CANDIDATES as usize);
                let run: u64 = plan
                    .candidates
                    .iter()
                    .map(|c| u64::from(c.iterations_run))
                    .sum();
                assert!(
                    run < u64::from(CANDIDATES) * u64::from(ITERATIONS),
                    "every candidate ran its whole budget: the deadline did not reach the planner"
                );
            }
            Err(status) => {
                assert_eq!(status.code(), Code::DeadlineExceeded, "{status:?}");
                assert!(status.message().contains("request timeout"), "{status:?}");
            }
        }
        // The session is usable again once the stopped plan let go of it.
        let info = answer(client.get_session(get(&id))).await;
        assert_eq!(info.session.unwrap().session_id, id);
        server.shutdown().await;
    })
    .await;
}

/// How long a session may stay held after the client of the plan holding it went away: far
/// more than a stopped plan needs to answer, far less than the plan's own deadline (80% of
/// the server's 120 s request timeout), which held it before clients' leaving reached it.
const FREED_WITHIN: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_whose_client_went_away_stops_and_is_recorded_as_it_ran() {
    within(BOUND, async {
        let Held {
            server,
            mut client,
            id,
            long,
            ..
        } = Held::start().await;
        long.abort();
        let _ = long.await;

        // The plan stopped and gave the session back.
        let mut request = tonic::Request::new(get(&id));
        request.set_timeout(FREED_WITHIN);
        answer(client.get_session(request)).await;
        client
            .close_session(pb::CloseSessionRequest {
                session_id: id.clone(),
            })
            .await
            .unwrap();

        // What it ran is recorded, short of the budget, and replays as it ran.
        let effective: pb::PlanCandidatesRequest = server.recorded_request(&id, "PlanCandidates");
        assert_eq!(
            effective.iterations_per_candidate.len(),
            CANDIDATES as usize
        );
        assert!(
            effective
                .iterations_per_candidate
                .iter()
                .all(|&n| n < ITERATIONS),
            "stopped short: {:?}",
            effective.iterations_per_candidate
        );
        server.assert_session_replays(&id).await;
        server.shutdown().await;
    })
    .await;
}
