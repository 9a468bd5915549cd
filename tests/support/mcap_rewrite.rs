//! Re-writing a recording with the `mcap` crate's own writer (another writer than holoplan's),
//! in another layout and with chosen records altered: how the replay tests make recordings that
//! differ from what the server answers, or that come from "another build".
#![allow(dead_code, unreachable_pub)]

use std::{collections::BTreeMap, io::Cursor};

/// The layout of a re-written file.
pub struct Layout {
    pub compression: Option<mcap::Compression>,
    pub chunk_size: Option<u64>,
    pub id_offset: u16,
}

/// Uncompressed, one chunk-less stream, ids from 1.
pub const PLAIN: Layout = Layout {
    compression: None,
    chunk_size: None,
    id_offset: 1,
};

/// Re-writes `original` message by message in `layout`, passing each message's bytes through
/// `alter(topic, sequence, data)`.
pub fn rewrite(
    original: &[u8],
    layout: &Layout,
    alter: impl FnMut(&str, u32, &[u8]) -> Vec<u8>,
) -> Vec<u8> {
    rewrite_with_metadata(original, layout, |_| {}, alter)
}

/// [`rewrite`], with each Metadata record's map passed through `alter_metadata(name, map)`.
pub fn rewrite_with_metadata(
    original: &[u8],
    layout: &Layout,
    alter_metadata: impl FnMut(&mut mcap::records::Metadata),
    alter: impl FnMut(&str, u32, &[u8]) -> Vec<u8>,
) -> Vec<u8> {
    rewrite_all(original, layout, alter_metadata, |_, _, t| t, alter)
}

/// Re-writes `original` (in [`PLAIN`]) with each message's log time passed through
/// `time(topic, data, log_time_ns)`: how a test lays out a race the server may record.
pub fn retime(original: &[u8], time: impl FnMut(&str, &[u8], u64) -> u64) -> Vec<u8> {
    rewrite_all(original, &PLAIN, |_| {}, time, |_, _, data| data.to_vec())
}

fn rewrite_all(
    original: &[u8],
    layout: &Layout,
    mut alter_metadata: impl FnMut(&mut mcap::records::Metadata),
    mut time: impl FnMut(&str, &[u8], u64) -> u64,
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
        let mut metadata = mcap::read::metadata(original, index).unwrap();
        alter_metadata(&mut metadata);
        w.write_metadata(&metadata).unwrap();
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
            log_time: time(&channel.topic, &message.data, message.log_time),
            publish_time: message.publish_time,
        };
        let data = alter(&channel.topic, message.sequence, &message.data);
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}
