//! A stable-toolchain fuzz harness (proptest) over the server's own decode-and-validate path:
//! arbitrary and mutated bytes are decoded with prost as tonic does, then handed to the real
//! `HoloPlanService` handlers on a live session. Whatever the bytes, no handler panics, no
//! answer is INTERNAL or UNKNOWN (those mean a bug), and an INVALID_ARGUMENT names its field
//! (a BadRequest violation whose field path is also in the message).
//!
//! Costs are bounded so the harness fits in CI: a decoded plan within the limits is cut to at
//! most 2 candidates of 60 iterations (over-limit values are kept, to be refused).

mod support;

use std::{future::Future, sync::Arc, sync::OnceLock};

use holoplan_proto::pb::{self, holo_plan_server::HoloPlan};
use holoplan_server::{Config, HoloPlanService, ServerState};
use proptest::prelude::*;
use prost::Message;
use support::{
    answer,
    corpus::{RPCS, Rpc, mutate},
    home_oriented_pose, raw, within,
};
use tonic::{Code, Request, Status};
use tonic_types::StatusExt;

/// The service under test, on a runtime of its own (proptest bodies are synchronous).
fn harness() -> &'static (tokio::runtime::Runtime, HoloPlanService) {
    static HARNESS: OnceLock<(tokio::runtime::Runtime, HoloPlanService)> = OnceLock::new();
    HARNESS.get_or_init(|| {
        let runtime = support::runtime(1);
        let service = runtime.block_on(async {
            let mut config = Config::new(
                "127.0.0.1:0".parse().unwrap(),
                std::env::temp_dir().join("holoplan-fuzz-unused"),
            );
            config.record_sessions = false;
            config.planning_threads = 1;
            HoloPlanService::new(Arc::new(ServerState::new(config)))
        });
        (runtime, service)
    })
}

/// Checks one answer: never a bug's code, and INVALID_ARGUMENT names its field.
fn judge(rpc: &str, result: Result<(), Status>) -> Result<(), TestCaseError> {
    eprintln!("JUDGE {rpc} {:?}", result.as_ref().map_err(|s| s.code()));
    let Err(status) = result else { return Ok(()) };
    prop_assert!(
        !matches!(status.code(), Code::Internal | Code::Unknown),
        "{rpc}: a bug's code: {status:?}"
    );
    if status.code() == Code::InvalidArgument {
        let details = status.get_error_details();
        let bad = details.bad_request();
        prop_assert!(
            bad.is_some(),
            "{rpc}: INVALID_ARGUMENT without BadRequest: {status:?}"
        );
        let violations = &bad.unwrap().field_violations;
        prop_assert!(!violations.is_empty(), "{rpc}: no violation: {status:?}");
        for v in violations {
            prop_assert!(!v.field.is_empty(), "{rpc}: unnamed field: {status:?}");
            prop_assert!(
                status.message().contains(&v.field),
                "{rpc}: message does not name {:?}: {status:?}",
                v.field
            );
        }
    }
    Ok(())
}

/// Checks a request prost could not decode: tonic answers it INTERNAL with prost's text, and
/// the server's stack turns that into INVALID_ARGUMENT naming `request` or the field prost named.
fn judge_undecodable(rpc: Rpc, error: prost::DecodeError) -> Result<(), TestCaseError> {
    let tonic_status = Status::internal(error.to_string());
    let field = holoplan_server::stack::wire_refusal(&tonic_status);
    prop_assert!(
        field.is_some(),
        "{}: not mapped: {tonic_status:?}",
        rpc.name()
    );
    let field = field.unwrap();
    prop_assert!(
        !field.path.is_empty() && !field.path.contains(' '),
        "{field:?}"
    );
    Ok(())
}

/// Runs `call` on a fresh session, then closes the session.
fn on_session<F, Fut>(call: F) -> Result<(), Status>
where
    F: FnOnce(&'static HoloPlanService, String) -> Fut,
    Fut: Future<Output = Result<(), Status>>,
{
    let (runtime, service) = harness();
    runtime.block_on(async {
        let session = answer(
            service.create_session(Request::new(pb::CreateSessionRequest {
                seed: Some(1),
                ..Default::default()
            })),
        )
        .await
        .session
        .unwrap()
        .session_id;
        let result = call(service, session.clone()).await;
        service
            .close_session(Request::new(pb::CloseSessionRequest {
                session_id: session,
            }))
            .await
            .unwrap();
        result
    })
}

/// Keeps a plan cheap when it is within the limits; values past them are left to be refused.
fn cheap_plan(request: &mut pb::PlanCandidatesRequest) {
    let limits = holoplan_server::limits::Limits::default();
    if request.candidates <= limits.max_candidates {
        request.candidates = request.candidates.min(2);
    }
    if request.iterations <= limits.max_iterations {
        request.iterations = request.iterations.clamp(1, 60);
    }
    if request.iterations_per_candidate.len() <= limits.max_candidates as usize {
        request.iterations_per_candidate.truncate(2);
        for n in &mut request.iterations_per_candidate {
            if *n <= limits.max_iterations {
                *n = (*n).clamp(1, 60);
            }
        }
    }
}

/// The RPCs under test: each decodes `bytes` as its request (a decode error is tonic's
/// refusal, checked end to end in `malformed_bytes_over_a_real_channel`) and runs the handler
/// on a live session (the decoded session id replaced by it, so validation is reached).
fn run_rpc(rpc: Rpc, bytes: &[u8]) -> Result<(), TestCaseError> {
    macro_rules! unary {
        ($req:ty, $method:ident) => {
            unary!($req, $method, |_: &mut $req| {})
        };
        ($req:ty, $method:ident, $adjust:expr) => {{
            let mut request = match <$req>::decode(bytes) {
                Ok(r) => r,
                Err(e) => return judge_undecodable(rpc, e),
            };
            on_session(|service, session| async move {
                request.session_id = session;
                ($adjust)(&mut request);
                service.$method(Request::new(request)).await.map(drop)
            })
        }};
    }
    let result = match rpc {
        Rpc::CreateSession => {
            let request = match pb::CreateSessionRequest::decode(bytes) {
                Ok(r) => r,
                Err(e) => return judge_undecodable(rpc, e),
            };
            let (runtime, service) = harness();
            runtime.block_on(async {
                let created = service.create_session(Request::new(request)).await?;
                let session_id = created.into_inner().session.unwrap().session_id;
                service
                    .close_session(Request::new(pb::CloseSessionRequest { session_id }))
                    .await
                    .map(drop)
            })
        }
        Rpc::UpdateScene => unary!(pb::UpdateSceneRequest, update_scene),
        Rpc::PlanCandidates => {
            unary!(pb::PlanCandidatesRequest, plan_candidates, cheap_plan)
        }
        Rpc::SolveIk => unary!(pb::SolveIkRequest, solve_ik),
        Rpc::ReportHologramMotion => {
            unary!(pb::ReportHologramMotionRequest, report_hologram_motion)
        }
        Rpc::Calibrate => unary!(pb::CalibrateRequest, calibrate),
        Rpc::ReportAccuracy => unary!(pb::ReportAccuracyRequest, report_accuracy),
        Rpc::SelectPath => unary!(pb::SelectPathRequest, select_path),
        Rpc::Preview => unary!(pb::PreviewRequest, preview),
        Rpc::Execute => unary!(pb::ExecuteRequest, execute),
        Rpc::CommandGripper => unary!(pb::CommandGripperRequest, command_gripper),
    };
    judge(rpc.name(), result)
}

/// Mostly plausible coordinates (so plans run), sometimes anything (NaN, infinities, huge).
fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -1.0..1.0f64,
        1 => any::<f64>(),
        1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -0.0, 1e300]),
    ]
}

fn rpc() -> impl Strategy<Value = Rpc> {
    (0..RPCS.len()).prop_map(|i| RPCS[i])
}

proptest! {
    // No regression files: an integration test has no src/ beside it for proptest to file
    // them under; a failure prints its minimal input.
    #![proptest_config(ProptestConfig {
        cases: 256,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn arbitrary_bytes_never_break_a_handler(
        rpc in rpc(),
        bytes in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        run_rpc(rpc, &bytes)?;
    }

    #[test]
    fn mutated_valid_requests_never_break_a_handler(
        rpc in rpc(),
        edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6),
        cut in prop::option::weighted(0.2, 0usize..400),
    ) {
        run_rpc(rpc, &mutate(rpc.seed_bytes(), &edits, cut))?;
    }

    #[test]
    fn out_of_range_numbers_are_refused_by_name(
        x in coordinate(), y in coordinate(), z in coordinate(),
        w in coordinate(), half in coordinate(),
        candidates in 0u32..40, iterations in 0u32..120_000,
    ) {
        let mut request = pb::PlanCandidatesRequest::decode(
            Rpc::PlanCandidates.seed_bytes().as_slice(),
        )
        .unwrap();
        if let Some(start) = request.start.as_mut() {
            start.position_m = Some(pb::Vector3 { x, y, z });
            if let Some(q) = start.orientation.as_mut() {
                q.w = w;
            }
        }
        if let Some(pb::obstacle::Shape::Box(b)) = request
            .scene
            .as_mut()
            .and_then(|s| s.obstacles.first_mut())
            .and_then(|o| o.shape.as_mut())
        {
            b.half_extents = Some(pb::Vector3 { x: half, y: half, z: half });
        }
        request.candidates = candidates;
        request.iterations = iterations;
        run_rpc(Rpc::PlanCandidates, &request.encode_to_vec())?;
    }
}

/// Sends `bytes` as the request of unary `rpc` and returns the refusal.
async fn raw_unary(
    channel: &tonic::transport::Channel,
    rpc: &'static str,
    bytes: Vec<u8>,
) -> Status {
    match raw::unary(channel, rpc, bytes).await {
        Ok(response) => panic!("{rpc} accepted {response:?}"),
        Err(status) => status,
    }
}

/// Sends `bytes` as the request of server-streaming `rpc` and returns the refusal.
async fn raw_stream(
    channel: &tonic::transport::Channel,
    rpc: &'static str,
    bytes: Vec<u8>,
) -> Status {
    match raw::server_streaming(channel, rpc, bytes).await {
        Ok(()) => panic!("{rpc} accepted its request"),
        Err(status) => status,
    }
}

fn refused_naming(status: &Status, field: &str) {
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    let details = status.get_error_details();
    let violations = &details
        .bad_request()
        .expect("BadRequest details")
        .field_violations;
    assert!(
        violations.iter().any(|v| v.field == field),
        "{field} not named in {violations:?}"
    );
    assert!(status.message().contains(field), "{status:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_bytes_over_a_real_channel_are_invalid_arguments_and_health_serves() {
    use tonic_health::pb::health_check_response::ServingStatus;
    within(std::time::Duration::from_secs(60), async {
        // Small enough to pass cheaply, large enough for a one-candidate plan's answer.
        const MAX_MESSAGE_BYTES: usize = 64 * 1024;
        let server =
            support::TestServer::start_with(|c| c.limits.max_message_bytes = MAX_MESSAGE_BYTES)
                .await;
        let channel = server.channel().await;
        let mut client = server.client().await;
        let session = support::create_session(&mut client, 3).await;
        let still_serving = async || {
            let status = support::health_status(channel.clone()).await;
            assert_eq!(status, ServingStatus::Serving as i32);
        };

        // Not protobuf at all.
        let status = raw_unary(&channel, "PlanCandidates", vec![0xff; 9]).await;
        refused_naming(&status, "request");
        still_serving().await;
        // A nested field of the wrong wire type: prost names it, and so does the answer.
        let status = raw_unary(
            &channel,
            "PlanCandidates",
            vec![0x12, 0x04, 0x0a, 0x02, 0x0a, 0x00],
        )
        .await;
        refused_naming(&status, "start.position_m.x");
        // The same on a server-streaming RPC.
        let status = raw_stream(&channel, "StreamCandidates", vec![0xff; 9]).await;
        refused_naming(&status, "request");
        // Over the message size limit (one byte past it).
        let mut big = pb::CreateSessionRequest {
            label: "x".repeat(MAX_MESSAGE_BYTES),
            ..Default::default()
        }
        .encode_to_vec();
        big.truncate(MAX_MESSAGE_BYTES + 1);
        let status = raw_unary(&channel, "CreateSession", big).await;
        refused_naming(&status, "request");
        assert!(status.message().contains("size limit"), "{status:?}");
        still_serving().await;

        // Well-formed protobuf with out-of-range values, on a real session.
        let mut request =
            pb::PlanCandidatesRequest::decode(Rpc::PlanCandidates.seed_bytes().as_slice()).unwrap();
        request.session_id = session.clone();
        request.start = Some(home_oriented_pose(f64::NAN, 0.0, 0.35));
        let status = raw_unary(&channel, "PlanCandidates", request.encode_to_vec()).await;
        refused_naming(&status, "start.position_m.x");
        request.start = Some(home_oriented_pose(0.45, -0.2, 0.35));
        request.candidates = 33;
        let status = raw_unary(&channel, "PlanCandidates", request.encode_to_vec()).await;
        refused_naming(&status, "candidates");
        still_serving().await;

        // And the server still does its job.
        let plan = support::plan_simple(&mut client, &session, 1).await;
        assert_eq!(plan.candidates.len(), 1);
        server.shutdown().await;
    })
    .await;
}
