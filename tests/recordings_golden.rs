//! The golden scripts still record what `recordings/` holds: a fresh recording of each script
//! has the same calls (requests, responses, statuses) as its committed file. The metadata is
//! not compared (it names the build's git commit); regenerate with
//! `cargo run -- record-golden recordings/` when a change of answers is intended.

use std::path::Path;

use holoplan_recorder::read_session;
use holoplan_server::replay::golden::{self, Script};

#[test]
fn fresh_recordings_of_the_scripts_match_the_golden_files() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings");
    for script in Script::ALL {
        let fresh = read_session(&golden::record_blocking(script).unwrap()).unwrap();
        let committed =
            read_session(&std::fs::read(dir.join(script.file_name())).unwrap()).unwrap();
        assert_eq!(fresh.calls.len(), committed.calls.len(), "{script:?}");
        for (f, c) in fresh.calls.iter().zip(&committed.calls) {
            assert_eq!(f, c, "{script:?} call {}", c.call);
        }
        let (fm, cm) = (fresh.metadata.unwrap(), committed.metadata.unwrap());
        assert_eq!(fm.session_id, cm.session_id);
        assert_eq!(fm.session_seed, cm.session_seed);
        assert_eq!(fm.effective_config, cm.effective_config);
    }
}
