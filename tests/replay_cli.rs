//! `holoplan replay`, `holoplan inspect` and `holoplan record-golden` as a user runs them.

use std::{path::Path, process::Command};

fn holoplan(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_holoplan"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn record_golden_then_replay_inspect_and_update() {
    let dir = tempfile::tempdir().unwrap();
    let out = holoplan(&["record-golden".as_ref(), dir.path().as_os_str()]);
    assert!(out.status.success(), "{out:?}");
    let calibrate = dir.path().join("calibrate.mcap");
    let invalid = dir.path().join("invalid_request.mcap");
    assert!(calibrate.exists() && invalid.exists());

    let out = holoplan(&[
        "replay".as_ref(),
        calibrate.as_os_str(),
        invalid.as_os_str(),
    ]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains(&format!("OK {}: 5 calls", calibrate.display())),
        "{text}"
    );
    assert!(
        text.contains(&format!("OK {}: 5 calls", invalid.display())),
        "{text}"
    );

    let out = holoplan(&["inspect".as_ref(), calibrate.as_os_str()]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("session golden-calibrate seed 20261213"),
        "{text}"
    );
    assert!(
        text.contains("Calibrate: 1 calls (1 ok, 0 failed, 0 unfinished)"),
        "{text}"
    );
    assert!(text.contains("/foxglove/tf: 1 messages"), "{text}");

    let before = std::fs::read(&calibrate).unwrap();
    let out = holoplan(&[
        "replay".as_ref(),
        "--update".as_ref(),
        calibrate.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", stdout(&out));
    assert!(stdout(&out).contains("UPDATED"), "{}", stdout(&out));
    assert_eq!(
        std::fs::read(&calibrate).unwrap(),
        before,
        "same build, same bytes"
    );
}

#[test]
fn replay_exits_1_on_a_file_it_cannot_replay() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file").unwrap();
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/calibrate.mcap");
    let out = holoplan(&["replay".as_ref(), golden.as_os_str(), bad.as_os_str()]);
    assert_eq!(out.status.code(), Some(1));
    let text = stdout(&out);
    assert!(text.contains("OK "), "{text}");
    assert!(text.contains(&format!("ERROR {}", bad.display())), "{text}");
}
