//! Independent check: the Python `mcap` reader with `mcap-protobuf-support` decodes every
//! message of every golden recording and of a freshly recorded session with the schemas the
//! files embed (`.ci/check-recordings.py`).

mod support;

use std::path::Path;

use holoplan_server::replay::golden::{self, Script};

fn check(files: &[std::path::PathBuf]) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = support::py_tools().join("bin/python");
    let out = std::process::Command::new(python)
        .arg(root.join(".ci/check-recordings.py"))
        .args(files)
        .output()
        .expect("the venv python runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "check-recordings.py failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn python_decodes_every_golden_recording() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let out = check(&files);
    assert_eq!(
        out.lines().filter(|l| l.starts_with("OK ")).count(),
        files.len(),
        "{out}"
    );
    assert!(
        out.contains("/holoplan.v1.HoloPlan/Calibrate/response: 1"),
        "{out}"
    );
}

#[test]
fn python_decodes_a_fresh_recording_and_fails_on_a_damaged_one() {
    let dir = tempfile::tempdir().unwrap();
    let fresh = dir.path().join("fresh.mcap");
    std::fs::write(&fresh, golden::record_blocking(Script::Calibrate).unwrap()).unwrap();
    let out = check(std::slice::from_ref(&fresh));
    assert!(
        out.contains("/holoplan.v1.HoloPlan/ReportAccuracy/status: 1"),
        "{out}"
    );
    // The check can fail: a file that is not MCAP makes it exit non-zero.
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file").unwrap();
    let python = support::py_tools().join("bin/python");
    let status = std::process::Command::new(python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join(".ci/check-recordings.py"))
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!status.status.success());
    assert!(String::from_utf8_lossy(&status.stdout).contains("FAIL"));
}
