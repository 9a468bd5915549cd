//! Every golden recording in `recordings/` replays bit for bit, and each holds what its README
//! line says (counted here, not trusted).

use std::path::{Path, PathBuf};

use holoplan_recorder::read_session;
use holoplan_server::replay::{self, golden::Script};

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
