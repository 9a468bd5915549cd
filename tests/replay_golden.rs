//! Every golden recording in `recordings/` replays bit for bit, and each holds what its README
//! line says (counted here, not trusted).

use std::path::{Path, PathBuf};

use holoplan_proto::pb;
use holoplan_recorder::{RecordedCall, Recording, read_session};
use holoplan_server::replay::{self, golden::Script};
use prost::Message;

fn recordings_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings")
}

fn golden_files() -> Vec<PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(recordings_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_golden_recording_replays_ok() {
    let files = golden_files();
    for script in Script::ALL {
        assert!(
            files.iter().any(|f| f.ends_with(script.file_name())),
            "{} is missing: run `cargo run -- record-golden recordings/`",
            script.file_name()
        );
    }
    for file in &files {
        let report = replay::replay_file(file).unwrap();
        assert!(report.is_ok(), "MISMATCH {}: {report}", file.display());
        assert!(report.calls >= 4, "{}: {report}", file.display());
        let recording = read_session(&std::fs::read(file).unwrap()).unwrap();
        assert!(recording.complete, "{}", file.display());
        assert_eq!(report.calls, recording.calls.len(), "{}", file.display());
    }
}

#[test]
fn every_golden_recording_has_a_readme_line() {
    let readme = std::fs::read_to_string(recordings_dir().join("README.md")).unwrap();
    for file in golden_files() {
        let name = file.file_name().unwrap().to_str().unwrap().to_owned();
        assert!(
            readme.lines().any(|l| l.contains(&format!("`{name}`"))),
            "recordings/README.md has no line for {name}"
        );
    }
}

fn rpc_codes(file: &str) -> Vec<(String, i32)> {
    let recording = read_session(&std::fs::read(recordings_dir().join(file)).unwrap()).unwrap();
    recording
        .calls
        .iter()
        .map(|c| (c.rpc.clone(), c.status.as_ref().unwrap().code))
        .collect()
}

#[test]
fn calibrate_holds_a_calibration_and_an_accuracy_report() {
    let calls = rpc_codes("calibrate.mcap");
    let names: Vec<_> = calls.iter().map(|(r, _)| r.as_str()).collect();
    assert_eq!(
        names,
        [
            "CreateSession",
            "Calibrate",
            "ReportAccuracy",
            "GetSession",
            "CloseSession"
        ]
    );
    assert!(calls.iter().all(|(_, code)| *code == 0), "{calls:?}");
}

#[test]
fn invalid_request_holds_invalid_argument_statuses() {
    let recording =
        read_session(&std::fs::read(recordings_dir().join("invalid_request.mcap")).unwrap())
            .unwrap();
    let refused: Vec<_> = recording
        .calls
        .iter()
        .filter(|c| c.rpc == "Calibrate")
        .map(|c| c.status.clone().unwrap())
        .collect();
    assert_eq!(refused.len(), 2);
    for status in &refused {
        assert_eq!(status.code, tonic::Code::InvalidArgument as i32);
    }
    assert!(
        refused[0].message.contains("point_pairs[1].weight"),
        "{:?}",
        refused[0].message
    );
    assert!(
        refused[1].message.contains("point_pairs"),
        "{:?}",
        refused[1].message
    );
}

fn recording(file: &str) -> Recording {
    read_session(&std::fs::read(recordings_dir().join(file)).unwrap()).unwrap()
}

fn the_call<'a>(recording: &'a Recording, rpc: &str) -> &'a RecordedCall {
    let calls: Vec<_> = recording.calls.iter().filter(|c| c.rpc == rpc).collect();
    assert_eq!(calls.len(), 1, "one {rpc}");
    let call = calls[0];
    assert_eq!(call.status.as_ref().map(|s| s.code), Some(0), "{rpc} OK");
    call
}

fn response<M: Message + Default>(call: &RecordedCall) -> M {
    M::decode(call.responses[0].data.as_slice()).unwrap()
}

#[test]
fn full_holds_the_whole_flow() {
    let r = recording("full.mcap");
    let calibrate: pb::CalibrateResponse = response(the_call(&r, "Calibrate"));
    assert!(calibrate.report.is_some());

    // PlanCandidates at the default budgets: the effective request echoes 4 candidates and
    // 300 iterations, and the plan went around the camera (RRT* ran, no straight segment).
    let plan_call = the_call(&r, "PlanCandidates");
    let request = pb::PlanCandidatesRequest::decode(plan_call.request.data.as_slice()).unwrap();
    assert_eq!(request.candidates, 4);
    assert_eq!(request.iterations, 300);
    assert!(request.iterations_per_candidate.iter().all(|&i| i > 0));
    let plan: pb::PlanCandidatesResponse = response(plan_call);
    assert_eq!(plan.candidates.len(), 4);
    for c in &plan.candidates {
        assert_eq!(c.status, pb::CandidateStatus::Ok as i32);
        let reach = c.reachability.as_ref().unwrap();
        assert!(reach.ik_reachable && reach.arm_clear, "{reach:?}");
    }

    // The selection by hologram motion.
    let motion: pb::ReportHologramMotionResponse = response(the_call(&r, "ReportHologramMotion"));
    let selection = motion.selection.unwrap();
    assert_eq!(selection.source, pb::SelectionSource::HologramMotion as i32);
    assert_eq!(selection.plan_id, plan.plan_id);

    // SolveIK of the selected candidate: at least 100 samples, a valid stored trajectory.
    let solved: pb::SolveIkResponse = response(the_call(&r, "SolveIK"));
    assert_eq!(solved.candidate_id, selection.candidate_id);
    assert!(solved.valid, "{:?}", solved.validation_errors);
    assert!(solved.trajectory.as_ref().unwrap().points.len() >= 100);

    // A complete Execute: progress from start to done.
    let execute = the_call(&r, "Execute");
    let progress: Vec<pb::ExecuteProgress> = execute
        .responses
        .iter()
        .map(|m| pb::ExecuteProgress::decode(m.data.as_slice()).unwrap())
        .collect();
    assert!(progress.len() > 20);
    assert_eq!(
        progress.first().unwrap().status,
        pb::ExecutionStatus::ExecutionStarted as i32
    );
    let last = progress.last().unwrap();
    assert_eq!(last.status, pb::ExecutionStatus::ExecutionDone as i32);
    assert_eq!(last.fraction, 1.0);
    // The Foxglove view: the scene after each change, the calibration and the tool's path.
    assert!(r.other_topics.get("/foxglove/scene").copied().unwrap_or(0) >= 3);
    assert!(r.other_topics.get("/foxglove/tf").copied().unwrap_or(0) >= 101);
}

#[test]
fn unreachable_goal_is_a_status_and_cannot_be_selected() {
    let r = recording("unreachable_goal.mcap");
    let plan: pb::PlanCandidatesResponse = response(the_call(&r, "PlanCandidates"));
    assert!(!plan.candidates.is_empty());
    assert!(
        plan.candidates
            .iter()
            .all(|c| c.status == pb::CandidateStatus::GoalUnreachable as i32)
    );
    let select = r.calls.iter().find(|c| c.rpc == "SelectPath").unwrap();
    assert_eq!(
        select.status.as_ref().unwrap().code,
        tonic::Code::FailedPrecondition as i32
    );
    let execute = r.calls.iter().find(|c| c.rpc == "Execute").unwrap();
    assert_eq!(
        execute.status.as_ref().unwrap().code,
        tonic::Code::NotFound as i32
    );
}

#[test]
fn stopped_execution_ends_aborted_after_the_stop() {
    let r = recording("stopped_execution.mcap");
    let execute = r.calls.iter().find(|c| c.rpc == "Execute").unwrap();
    let stop = the_call(&r, "Stop");
    // The Stop came in while the arm moved: some progress before it, the end after it.
    let before = execute
        .responses
        .iter()
        .filter(|m| m.log_time_ns < stop.request.log_time_ns)
        .count();
    assert!(before >= 4 && before < execute.responses.len(), "{before}");
    let last =
        pb::ExecuteProgress::decode(execute.responses.last().unwrap().data.as_slice()).unwrap();
    let aborted = last.status == pb::ExecutionStatus::ExecutionAborted as i32
        || execute.status.as_ref().unwrap().code == tonic::Code::Aborted as i32;
    assert!(aborted, "{last:?} {:?}", execute.status);
    assert!(last.fraction < 1.0, "{last:?}");
}
