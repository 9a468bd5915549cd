//! `holoctl demo` end to end against a running server: the paper's pick-and-place flow
//! (calibrate, plan around a camera-sized obstacle, select, solve, execute on the simulated
//! arm) runs to EXECUTION_DONE, closes its session, and leaves that session's recording; and a
//! second demo, which finds the arm where the first left it, runs to EXECUTION_DONE too.

mod support;

use support::TestServer;

#[test]
fn demo_runs_pick_and_place_to_done_and_records_it() {
    let server = TestServer::start();
    let view = server.holoctl(&["--json", "demo"]).json();

    let session_id = view["session"]["sessionId"].as_str().unwrap().to_owned();
    assert!(!session_id.is_empty(), "{view}");
    assert_eq!(view["calibration"]["calibrationVersion"], 1, "{view}");
    let candidates = view["plan"]["candidates"].as_array().unwrap();
    assert_eq!(candidates.len(), 4, "{view}");
    let selected = view["selection"]["candidateId"].as_str().unwrap();
    assert!(
        candidates.iter().any(|c| c["candidateId"] == selected),
        "the selected candidate {selected} is not one of the plan's: {view}"
    );
    assert_eq!(view["execution"]["status"], "EXECUTION_DONE", "{view}");
    assert_eq!(view["execution"]["fraction"], 1.0, "{view}");
    assert_eq!(view["closed"], true, "{view}");

    // The session is closed: the server no longer knows it...
    let gone = server.holoctl(&["session", "get", &session_id]);
    assert!(gone.failure().contains("NOT_FOUND"), "{gone:?}");
    // ...and its recording is on disk.
    let recordings: Vec<_> = std::fs::read_dir(server.sessions_dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(recordings.len(), 1, "{recordings:?}");
    assert!(std::fs::metadata(&recordings[0]).unwrap().len() > 0);

    // A second demo on the same server starts with the arm at the place pose, where the first
    // left it: its move to the pick pose must clear the camera too.
    let again = server.holoctl(&["--json", "demo"]).json();
    assert_eq!(again["execution"]["status"], "EXECUTION_DONE", "{again}");
}
