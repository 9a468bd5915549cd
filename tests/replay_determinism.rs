//! The same scripted session recorded twice writes byte-identical files (logical clock, forced
//! session id, fixed seed, pinned writer options), and re-recording a recording through replay
//! (`--update`) reproduces it byte for byte.

use holoplan_server::replay::{self, golden::Script};

#[test]
fn the_same_script_records_identical_bytes() {
    for script in Script::ALL {
        let a = replay::golden::record_blocking(script).unwrap();
        let b = replay::golden::record_blocking(script).unwrap();
        assert!(a.len() > 1000, "{script:?}: {} bytes", a.len());
        assert!(a == b, "{script:?}: two recordings differ");
    }
}

#[test]
fn rerecording_through_replay_reproduces_the_file() {
    for script in Script::ALL {
        let original = replay::golden::record_blocking(script).unwrap();
        let (report, again) = replay::rerecord_bytes(&original).unwrap();
        assert!(report.is_ok(), "{script:?}: {report}");
        assert!(again == original, "{script:?}: the re-recording differs");
    }
}
