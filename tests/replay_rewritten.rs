//! Replay of recordings re-written by another writer (the `mcap` crate's own): with one response
//! value altered it reports MISMATCH naming the field; in other layouts (lz4, zstd, other
//! chunking, ids renumbered) it replays OK.

use std::{collections::BTreeMap, io::Cursor};

use holoplan_proto::pb;
use holoplan_server::replay::{self, golden::Script};
use prost::Message;

struct Layout {
    compression: Option<mcap::Compression>,
    chunk_size: Option<u64>,
    id_offset: u16,
}

/// Re-writes `original` message by message in `layout`, passing each message's bytes through
/// `alter(topic, sequence, data)`.
fn rewrite(
    original: &[u8],
    layout: &Layout,
    mut alter: impl FnMut(&str, u32, &[u8]) -> Vec<u8>,
) -> Vec<u8> {
    let summary = mcap::Summary::read(original).unwrap().unwrap();
    let mut w = mcap::WriteOptions::new()
        .library("replay-test-rewriter")
        .compression(layout.compression)
        .chunk_size(layout.chunk_size)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    for index in &summary.metadata_indexes {
        w.write_metadata(&mcap::read::metadata(original, index).unwrap())
            .unwrap();
    }
    let mut schema_ids = BTreeMap::new();
    let mut channel_ids = BTreeMap::new();
    for message in mcap::MessageStream::new(original).unwrap() {
        let message = message.unwrap();
        let channel = &message.channel;
        let id = match channel_ids.get(&channel.topic) {
            Some(&id) => id,
            None => {
                let schema = channel.schema.as_ref().unwrap();
                let next = layout.id_offset + schema_ids.len() as u16;
                let schema_id = *schema_ids.entry(schema.name.clone()).or_insert_with(|| {
                    w.add_schema_with_id(next, &schema.name, &schema.encoding, &schema.data)
                        .unwrap()
                });
                let id = layout.id_offset + 100 + channel_ids.len() as u16;
                w.add_channel_with_id(
                    id,
                    schema_id,
                    &channel.topic,
                    &channel.message_encoding,
                    &channel.metadata,
                )
                .unwrap();
                channel_ids.insert(channel.topic.clone(), id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: message.sequence,
            log_time: message.log_time,
            publish_time: message.publish_time,
        };
        let data = alter(&channel.topic, message.sequence, &message.data);
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

const PLAIN: Layout = Layout {
    compression: None,
    chunk_size: None,
    id_offset: 1,
};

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
        .mismatch
        .clone()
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
    let m = replay::replay_bytes(&bytes).unwrap().mismatch.unwrap();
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
