//! Replay of recordings re-written by another writer (the `mcap` crate's own): with one response
//! value altered it reports MISMATCH naming the field; in other layouts (lz4, zstd, other
//! chunking, ids renumbered) it replays OK.

#[path = "support/mcap_rewrite.rs"]
mod mcap_rewrite;

use holoplan_proto::pb;
use holoplan_server::replay::{self, golden::Script};
use mcap_rewrite::{Layout, PLAIN, rewrite};
use prost::Message;

#[test]
fn an_altered_response_value_is_a_mismatch_naming_the_field() {
    let original = replay::golden::record_blocking(Script::Calibrate).unwrap();
    let mut altered_call = None;
    let bytes = rewrite(&original, &PLAIN, |topic, sequence, data| {
        if topic != "/holoplan.v1.HoloPlan/ReportAccuracy/response" {
            return data.to_vec();
        }
        let mut response = pb::ReportAccuracyResponse::decode(data).unwrap();
        let x = response.x.as_mut().unwrap();
        x.mean_m += 1e-9;
        altered_call = Some(sequence);
        response.encode_to_vec()
    });
    let call = altered_call.expect("the recording has a ReportAccuracy response");
    let report = replay::replay_bytes(&bytes).unwrap();
    let mismatch = report
        .first_mismatch()
        .cloned()
        .expect("an altered value must not replay OK");
    assert_eq!(mismatch.call, call);
    assert_eq!(mismatch.rpc, "ReportAccuracy");
    assert_eq!(mismatch.difference.path, "x.mean_m");
    assert_ne!(mismatch.difference.expected, mismatch.difference.actual);
    let line = report.to_string();
    assert!(
        line.starts_with(&format!(
            "call {call} ReportAccuracy response[0]: x.mean_m: expected "
        )),
        "{line}"
    );
    // The calls before it were compared and matched.
    assert_eq!(report.calls, (call - 1) as usize);
    // And the unaltered re-write replays OK: the rewriter itself changes nothing that matters.
    let same = rewrite(&original, &PLAIN, |_, _, d| d.to_vec());
    assert!(replay::replay_bytes(&same).unwrap().is_ok());
}

#[test]
fn an_altered_status_message_is_a_mismatch() {
    let original = replay::golden::record_blocking(Script::InvalidRequest).unwrap();
    let bytes = rewrite(&original, &PLAIN, |topic, _, data| {
        if topic != "/holoplan.v1.HoloPlan/Calibrate/status" {
            return data.to_vec();
        }
        let mut status = holoplan_recorder::RpcStatusRecord::decode(data).unwrap();
        status.message.push('!');
        status.encode_to_vec()
    });
    let m = replay::replay_bytes(&bytes).unwrap().mismatches.remove(0);
    assert_eq!(m.rpc, "Calibrate");
    assert_eq!(m.difference.path, "message");
}

#[test]
fn replays_recordings_in_other_layouts() {
    let layouts = [
        Layout {
            compression: Some(mcap::Compression::Lz4),
            chunk_size: Some(300),
            id_offset: 7,
        },
        Layout {
            compression: Some(mcap::Compression::Zstd),
            chunk_size: Some(1 << 20),
            id_offset: 1000,
        },
        Layout {
            compression: None,
            chunk_size: Some(64),
            id_offset: 40_000,
        },
    ];
    for script in Script::ALL {
        let original = replay::golden::record_blocking(script).unwrap();
        let reference = replay::replay_bytes(&original).unwrap();
        assert!(reference.is_ok(), "{reference}");
        for layout in &layouts {
            let bytes = rewrite(&original, layout, |_, _, d| d.to_vec());
            assert_ne!(bytes, original);
            let report = replay::replay_bytes(&bytes).unwrap();
            assert_eq!(report, reference, "{script:?} {:?}", layout.compression);
        }
    }
}
