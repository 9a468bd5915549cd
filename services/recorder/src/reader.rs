//! `read_session`: reads any valid MCAP holding the session topics, whoever wrote it.
//!
//! It scans records linearly (chunks decompressed: none, zstd or lz4), keys channels on topic
//! and schema name (ids are whatever the file says), ignores the summary section, and groups the
//! call records by call number (the MCAP `sequence`). A file without summary or footer (a crash,
//! a kill -9) reads up to its last complete chunk: `complete` is then false and `end_note` says
//! where reading stopped. A file that has its footer must read to its end or it is `Corrupt`.

use crate::contract::{CallTimingRecord, RpcStatusRecord, decode_pool};
use crate::error::RecorderError;
use crate::metadata::{FAULT_METADATA_NAME, METADATA_NAME, SessionMetadata};
use crate::topics::{self, CallRecordKind};
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use prost::Message;
use prost_reflect::DescriptorPool;
use std::collections::BTreeMap;

/// One recorded protobuf message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    /// Log time, ns on the recording's clock.
    pub log_time_ns: u64,
    /// The MCAP sequence (a call record's call number).
    pub sequence: u32,
    /// Fully qualified message name (the channel's schema name).
    pub message_type: String,
    /// The encoded message.
    pub data: Vec<u8>,
}

/// One recorded RPC call.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedCall {
    /// Per-session call number.
    pub call: u32,
    /// Fully qualified service name.
    pub service: String,
    /// Method name.
    pub rpc: String,
    /// The (effective) request.
    pub request: RecordedMessage,
    /// Responses in log-time order (file order among equal times).
    pub responses: Vec<RecordedMessage>,
    /// The final status; `None` when the file ends before it (a crash mid-call).
    pub status: Option<RpcStatusRecord>,
}

/// What a session recording holds.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Recording {
    /// The header's library string.
    pub library: String,
    /// The `holoplan` metadata record, parsed; `None` when the file has none.
    pub metadata: Option<SessionMetadata>,
    /// Every other metadata record (name, map) in file order, e.g. `holoplan.fault`.
    pub other_metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Schema data by schema name (the first definition seen).
    pub schemas: BTreeMap<String, Vec<u8>>,
    /// Calls in call-number order.
    pub calls: Vec<RecordedCall>,
    /// Robot feedback in (log time, sequence) order.
    pub robot_feedback: Vec<RecordedMessage>,
    /// Timing records in call order.
    pub timings: Vec<CallTimingRecord>,
    /// Message counts of the other topics (Foxglove and any extra), by topic.
    pub other_topics: BTreeMap<String, u64>,
    /// Whether the file was whole: data end record, footer and end magic.
    pub complete: bool,
    /// Why reading stopped early in an incomplete file.
    pub end_note: Option<String>,
}

impl Recording {
    /// A descriptor pool for `message_type`, from the schema data recorded for it.
    pub fn pool_for(&self, message_type: &str) -> Result<DescriptorPool, RecorderError> {
        let data =
            self.schemas
                .get(message_type)
                .ok_or_else(|| RecorderError::UnknownMessageType {
                    name: message_type.to_owned(),
                })?;
        decode_pool(data)
    }

    /// The pool of the API: the schema data of the first call's request.
    pub fn api_pool(&self) -> Result<DescriptorPool, RecorderError> {
        let first = self
            .calls
            .first()
            .ok_or_else(|| RecorderError::UnknownMessageType {
                name: "<no recorded call>".to_owned(),
            })?;
        self.pool_for(&first.request.message_type)
    }

    /// Records lost before they reached the file (from `holoplan.fault` records).
    pub fn dropped_records(&self) -> u64 {
        self.other_metadata
            .iter()
            .filter(|(name, _)| name == FAULT_METADATA_NAME)
            .filter_map(|(_, map)| map.get("dropped_records")?.parse::<u64>().ok())
            .sum()
    }
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    schema: String,
}

#[derive(Default)]
struct CallParts {
    service: String,
    rpc: String,
    request: Option<RecordedMessage>,
    responses: Vec<RecordedMessage>,
    status: Option<RpcStatusRecord>,
}

/// The longest record the reader accepts, bytes. Lengths come from the file: a damaged one must
/// not make the reader allocate without bound. Far above the server's 4 MiB message limit.
pub(crate) const RECORD_LENGTH_LIMIT: usize = 64 << 20;

/// Reads a session recording from its bytes.
pub fn read_session(bytes: &[u8]) -> Result<Recording, RecorderError> {
    // Chunk CRCs are checked before a chunk's records are parsed, which keeps damaged files away
    // from mcap 0.26's inner-record arithmetic (an inner record longer than its chunk overflows
    // a subtraction in its linear reader). A crafted file with CRCs zeroed can still reach it:
    // contain that here, as an error, rather than let a file crash replay or inspect.
    std::panic::catch_unwind(|| read_session_unguarded(bytes)).unwrap_or_else(|_| {
        Err(RecorderError::Corrupt {
            reason: "the MCAP parser failed on damaged input".to_owned(),
        })
    })
}

fn read_session_unguarded(bytes: &[u8]) -> Result<Recording, RecorderError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(RecorderError::NotMcap);
    }
    let has_end_magic = bytes.len() >= 2 * mcap::MAGIC.len() && bytes.ends_with(mcap::MAGIC);
    let mut state = ReadState::default();
    // Driven by hand (not mcap::read::ChunkFlattener) to bound record lengths inside chunks.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    );
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        let parsed = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let len = need.min(rest.len());
                reader.insert(len).copy_from_slice(&rest[..len]);
                reader.notify_read(len);
                rest = &rest[len..];
                continue;
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                mcap::parse_record(opcode, data).map(Record::into_owned)
            }
            Err(e) => Err(e),
        };
        match parsed {
            Ok(record) => {
                if state.apply(record)? {
                    break;
                }
            }
            Err(e) if !has_end_magic => {
                state.recording.end_note = Some(e.to_string());
                break;
            }
            Err(e) => {
                return Err(RecorderError::Corrupt {
                    reason: e.to_string(),
                });
            }
        }
    }
    let ReadState {
        mut recording,
        calls,
        saw_data_end,
        ..
    } = state;
    recording.complete = saw_data_end && has_end_magic;
    if !recording.complete && recording.end_note.is_none() {
        recording.end_note = Some("file ends before its data end record".to_owned());
    }
    recording.calls = group_calls(calls)?;
    recording
        .robot_feedback
        .sort_by_key(|m| (m.log_time_ns, m.sequence));
    recording.timings.sort_by_key(|t| t.call);
    Ok(recording)
}

#[derive(Default)]
struct ReadState {
    recording: Recording,
    schemas: BTreeMap<u16, (String, String)>,
    channels: BTreeMap<u16, ChannelInfo>,
    calls: BTreeMap<u32, CallParts>,
    saw_data_end: bool,
}

impl ReadState {
    /// Takes one record; returns true at the end of the data section.
    fn apply(&mut self, record: Record<'static>) -> Result<bool, RecorderError> {
        match record {
            Record::Header(header) => self.recording.library = header.library,
            Record::Schema { header, data } => {
                if header.encoding == "protobuf" {
                    self.recording
                        .schemas
                        .entry(header.name.clone())
                        .or_insert_with(|| data.into_owned());
                }
                // Other encodings are not ours to decode; a session channel using one is
                // refused below.
                self.schemas
                    .insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(channel) => {
                let (schema, encoding) = self
                    .schemas
                    .get(&channel.schema_id)
                    .cloned()
                    .unwrap_or_default();
                if is_session_topic(&channel.topic) {
                    if channel.message_encoding != "protobuf" {
                        return Err(RecorderError::UnsupportedEncoding {
                            topic: channel.topic,
                            what: "message",
                            encoding: channel.message_encoding,
                        });
                    }
                    if encoding != "protobuf" {
                        return Err(RecorderError::UnsupportedEncoding {
                            topic: channel.topic,
                            what: "schema",
                            encoding,
                        });
                    }
                }
                self.channels.insert(
                    channel.id,
                    ChannelInfo {
                        topic: channel.topic,
                        schema,
                    },
                );
            }
            Record::Message { header, data } => {
                let channel =
                    self.channels
                        .get(&header.channel_id)
                        .ok_or(RecorderError::UnknownChannel {
                            channel_id: header.channel_id,
                        })?;
                let message = RecordedMessage {
                    log_time_ns: header.log_time,
                    sequence: header.sequence,
                    message_type: channel.schema.clone(),
                    data: data.into_owned(),
                };
                let topic = channel.topic.clone();
                route(&mut self.recording, &mut self.calls, &topic, message)?;
            }
            Record::Metadata(metadata) => {
                if metadata.name == METADATA_NAME && self.recording.metadata.is_none() {
                    self.recording.metadata = Some(SessionMetadata::from_map(&metadata.metadata)?);
                } else {
                    self.recording
                        .other_metadata
                        .push((metadata.name, metadata.metadata));
                }
            }
            Record::DataEnd(_) => {
                self.saw_data_end = true;
                return Ok(true);
            }
            _ => {}
        }
        Ok(false)
    }
}

fn is_session_topic(topic: &str) -> bool {
    topic == topics::TIMING
        || topic == topics::ROBOT_FEEDBACK
        || topics::parse_call_topic(topic).is_some()
}

fn route(
    recording: &mut Recording,
    calls: &mut BTreeMap<u32, CallParts>,
    topic: &str,
    message: RecordedMessage,
) -> Result<(), RecorderError> {
    if topic == topics::ROBOT_FEEDBACK {
        recording.robot_feedback.push(message);
        return Ok(());
    }
    if topic == topics::TIMING {
        let timing = CallTimingRecord::decode(message.data.as_slice()).map_err(|e| {
            RecorderError::BadRecord {
                topic: topic.to_owned(),
                sequence: message.sequence,
                reason: e.to_string(),
            }
        })?;
        recording.timings.push(timing);
        return Ok(());
    }
    let Some((service, rpc, kind)) = topics::parse_call_topic(topic) else {
        *recording.other_topics.entry(topic.to_owned()).or_insert(0) += 1;
        return Ok(());
    };
    let call = message.sequence;
    let parts = calls.entry(call).or_insert_with(|| CallParts {
        service: service.to_owned(),
        rpc: rpc.to_owned(),
        ..CallParts::default()
    });
    if parts.rpc != rpc || parts.service != service {
        return Err(RecorderError::RpcConflict {
            call,
            first: parts.rpc.clone(),
            second: rpc.to_owned(),
        });
    }
    match kind {
        CallRecordKind::Request => {
            if parts.request.is_some() {
                return Err(RecorderError::DuplicateRequest {
                    call,
                    rpc: rpc.to_owned(),
                });
            }
            parts.request = Some(message);
        }
        CallRecordKind::Response => parts.responses.push(message),
        CallRecordKind::Status => {
            if parts.status.is_some() {
                return Err(RecorderError::DuplicateStatus {
                    call,
                    rpc: rpc.to_owned(),
                });
            }
            let status = RpcStatusRecord::decode(message.data.as_slice()).map_err(|e| {
                RecorderError::BadRecord {
                    topic: topic.to_owned(),
                    sequence: call,
                    reason: e.to_string(),
                }
            })?;
            parts.status = Some(status);
        }
    }
    Ok(())
}

fn group_calls(calls: BTreeMap<u32, CallParts>) -> Result<Vec<RecordedCall>, RecorderError> {
    calls
        .into_iter()
        .map(|(call, mut parts)| {
            let request = parts.request.ok_or_else(|| RecorderError::OrphanRecord {
                call,
                rpc: parts.rpc.clone(),
                kind: if parts.responses.is_empty() {
                    "status"
                } else {
                    "response"
                },
            })?;
            // Stable: equal log times keep file order.
            parts.responses.sort_by_key(|m| m.log_time_ns);
            Ok(RecordedCall {
                call,
                service: parts.service,
                rpc: parts.rpc,
                request,
                responses: parts.responses,
                status: parts.status,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_api::{self, scripted_bytes, scripted_calls};
    use crate::{ChunkCompression, SessionWriter, WriterOptions};
    use std::cell::RefCell;
    use std::io::{Cursor, Seek, SeekFrom, Write};
    use std::rc::Rc;

    fn assert_same_content(a: &Recording, b: &Recording) {
        assert_eq!(a.metadata, b.metadata);
        assert_eq!(a.schemas, b.schemas);
        assert_eq!(a.calls, b.calls);
        assert_eq!(a.robot_feedback, b.robot_feedback);
        assert_eq!(a.timings, b.timings);
        assert_eq!(a.other_topics, b.other_topics);
    }

    #[test]
    fn reads_back_what_the_writer_wrote() {
        let rec = read_session(&scripted_bytes(WriterOptions::default())).unwrap();
        assert!(rec.complete, "{:?}", rec.end_note);
        assert_eq!(rec.end_note, None);
        assert_eq!(rec.library, "holoplan-recorder/4");
        assert_eq!(rec.metadata, Some(test_api::metadata()));
        let script = scripted_calls();
        assert_eq!(rec.calls.len(), script.len());
        for (got, want) in rec.calls.iter().zip(&script) {
            assert_eq!(got.call, want.call);
            assert_eq!(got.rpc, want.rpc);
            assert_eq!(got.service, "holoplan.v1.HoloPlan");
            assert_eq!(got.request.data, want.request);
            assert_eq!(got.request.sequence, want.call);
            let responses: Vec<_> = got.responses.iter().map(|r| r.data.clone()).collect();
            assert_eq!(responses, want.responses);
            assert_eq!(got.status.as_ref(), Some(&want.status));
        }
        assert_eq!(
            rec.calls[1].request.message_type,
            "holoplan.v1.PlanCandidatesRequest"
        );
        assert_eq!(
            rec.calls[1].responses[0].message_type,
            "holoplan.v1.PlanCandidatesResponse"
        );
        assert_eq!(rec.robot_feedback.len(), 6);
        assert_eq!(rec.robot_feedback[5].data, test_api::feedback(5));
        assert_eq!(rec.timings.len(), 5);
        assert_eq!(rec.timings[4].duration_ns, 100_004);
        assert_eq!(rec.other_topics.get(topics::FOXGLOVE_SCENE), Some(&1));
        assert_eq!(rec.other_topics.get(topics::FOXGLOVE_TF), Some(&1));
        assert_eq!(rec.dropped_records(), 0);
        let pool = rec.api_pool().unwrap();
        assert!(pool.get_message_by_name("holoplan.v1.RpcStatus").is_some());
        assert!(rec.pool_for("foxglove.SceneUpdate").is_ok());
    }

    /// How a foreign writer lays out the same session.
    struct Layout {
        compression: Option<mcap::Compression>,
        chunk_size: Option<u64>,
        use_chunks: bool,
        id_offset: u16,
        reverse_registration: bool,
        group_by_topic: bool,
        summary: bool,
    }

    /// Rewrites `original` with mcap's own writer in another layout: other compression and
    /// chunking, ids renumbered, channels registered in another order, messages regrouped
    /// across channels (each channel's own order kept).
    fn rewrite(original: &[u8], layout: &Layout) -> Vec<u8> {
        let mut messages: Vec<mcap::Message<'static>> = mcap::MessageStream::new(original)
            .unwrap()
            .map(|m| m.unwrap())
            .collect();
        let mut opts = mcap::WriteOptions::new()
            .library("someone-else")
            .compression(layout.compression)
            .chunk_size(layout.chunk_size)
            .use_chunks(layout.use_chunks);
        if !layout.summary {
            opts = opts.emit_summary_records(false).emit_summary_offsets(false);
        }
        let mut w = opts.create(Cursor::new(Vec::new())).unwrap();
        let summary = mcap::Summary::read(original).unwrap().unwrap();
        for index in &summary.metadata_indexes {
            w.write_metadata(&mcap::read::metadata(original, index).unwrap())
                .unwrap();
        }
        let mut topics: Vec<_> = summary.channels.values().cloned().collect();
        topics.sort_by(|a, b| a.topic.cmp(&b.topic));
        if layout.reverse_registration {
            topics.reverse();
        }
        let mut schema_ids = BTreeMap::new();
        let mut channel_ids = BTreeMap::new();
        for channel in &topics {
            let schema = channel.schema.as_ref().unwrap();
            let next = layout.id_offset + schema_ids.len() as u16;
            let schema_id = *schema_ids.entry(schema.name.clone()).or_insert_with(|| {
                w.add_schema_with_id(next, &schema.name, &schema.encoding, &schema.data)
                    .unwrap()
            });
            let id = layout.id_offset + 7 + channel_ids.len() as u16;
            w.add_channel_with_id(
                id,
                schema_id,
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
            )
            .unwrap();
            channel_ids.insert(channel.topic.clone(), id);
        }
        if layout.group_by_topic {
            messages.sort_by(|a, b| a.channel.topic.cmp(&b.channel.topic));
        }
        for m in &messages {
            let header = mcap::records::MessageHeader {
                channel_id: channel_ids[&m.channel.topic],
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            };
            w.write_to_known_channel(&header, &m.data).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    #[test]
    fn reads_any_layout_identically() {
        let original = scripted_bytes(WriterOptions::default());
        let reference = read_session(&original).unwrap();
        let layouts = [
            (None, Some(64), true, 1, false, false, true),
            (None, None, false, 1, true, true, true),
            (
                Some(mcap::Compression::Zstd),
                Some(1 << 20),
                true,
                300,
                true,
                false,
                true,
            ),
            (
                Some(mcap::Compression::Lz4),
                Some(200),
                true,
                1000,
                false,
                true,
                true,
            ),
            (
                Some(mcap::Compression::Lz4),
                Some(1 << 20),
                true,
                5,
                true,
                true,
                false,
            ),
            (
                Some(mcap::Compression::Zstd),
                Some(10),
                true,
                40000,
                false,
                false,
                false,
            ),
        ];
        for (compression, chunk_size, use_chunks, id_offset, reverse, group, summary) in layouts {
            let layout = Layout {
                compression,
                chunk_size,
                use_chunks,
                id_offset,
                reverse_registration: reverse,
                group_by_topic: group,
                summary,
            };
            let bytes = rewrite(&original, &layout);
            assert_ne!(bytes, original);
            let rec = read_session(&bytes).unwrap();
            assert!(rec.complete);
            assert_eq!(rec.library, "someone-else");
            assert_same_content(&rec, &reference);
        }
        // And our own writer's options.
        for compression in [
            ChunkCompression::None,
            ChunkCompression::Lz4 { level: 0 },
            ChunkCompression::Zstd { level: 19 },
        ] {
            for chunk_size_bytes in [1, 4096, 1 << 22] {
                let opts = WriterOptions {
                    compression,
                    chunk_size_bytes,
                    flush_interval_ns: 1_000_000_000,
                };
                let rec = read_session(&scripted_bytes(opts)).unwrap();
                assert_same_content(&rec, &reference);
            }
        }
    }

    /// A stream whose bytes the test can snapshot while the writer still owns it, as a crash
    /// would leave them on disk.
    #[derive(Clone, Default)]
    struct Shared(Rc<RefCell<Cursor<Vec<u8>>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.borrow_mut().write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for Shared {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.0.borrow_mut().seek(pos)
        }
    }

    #[test]
    fn a_crash_loses_only_what_was_not_flushed() {
        let shared = Shared::default();
        let opts = WriterOptions {
            flush_interval_ns: u64::MAX,
            ..WriterOptions::default()
        };
        let mut w = SessionWriter::new(
            shared.clone(),
            &test_api::schemas(),
            &test_api::metadata(),
            opts,
        )
        .unwrap();
        let script = scripted_calls();
        let snapshot = || shared.0.borrow().get_ref().clone();
        for (done, c) in script.iter().enumerate() {
            w.record_call_request(10, c.call, c.rpc, &c.request)
                .unwrap();
            // Crash mid-call, before any flush of it: the earlier calls are all there.
            let crashed = read_session(&snapshot()).unwrap();
            assert!(!crashed.complete);
            assert_eq!(crashed.calls.len(), done);
            for r in &c.responses {
                w.record_call_response(11, c.call, c.rpc, r).unwrap();
            }
            w.record_call_status(12, c.call, c.rpc, &c.status).unwrap();
            w.flush().unwrap();
            let crashed = read_session(&snapshot()).unwrap();
            assert!(!crashed.complete);
            assert!(crashed.end_note.is_some());
            assert_eq!(crashed.calls.len(), done + 1);
            assert_eq!(crashed.calls[done].status.as_ref(), Some(&c.status));
            assert_eq!(crashed.metadata, Some(test_api::metadata()));
        }
    }

    #[test]
    fn reads_every_truncation_of_a_file_up_to_its_last_whole_chunk() {
        let full = scripted_bytes(WriterOptions {
            chunk_size_bytes: 512,
            ..WriterOptions::golden()
        });
        let whole = read_session(&full).unwrap();
        let mut last_count = 0;
        for cut in (0..full.len()).step_by(7).chain([full.len() - 1]) {
            let part = &full[..cut];
            let rec = match read_session(part) {
                Err(RecorderError::NotMcap) => {
                    assert!(cut < mcap::MAGIC.len());
                    continue;
                }
                other => other.unwrap(),
            };
            assert!(!rec.complete, "cut {cut}");
            let count = rec.calls.len() + rec.robot_feedback.len() + rec.timings.len();
            assert!(
                count >= last_count,
                "cut {cut}: reading more bytes never reads less"
            );
            last_count = count;
            // What was read is a prefix of the whole: requests equal, responses a prefix.
            for (got, want) in rec.calls.iter().zip(&whole.calls) {
                assert_eq!(got.request, want.request);
                assert_eq!(got.responses[..], want.responses[..got.responses.len()]);
                assert!(got.status.is_none() || got.status == want.status);
            }
        }
        assert_eq!(
            last_count,
            whole.calls.len() + whole.robot_feedback.len() + whole.timings.len(),
            "the data section alone (no summary, no footer) holds everything"
        );
    }

    #[test]
    fn refuses_garbage_and_corruption_in_a_whole_file() {
        assert!(matches!(
            read_session(b"not an mcap file"),
            Err(RecorderError::NotMcap)
        ));
        let mut bytes = scripted_bytes(WriterOptions::golden());
        let middle = bytes.len() / 3;
        bytes[middle] ^= 0xff;
        assert!(
            read_session(&bytes).is_err(),
            "a flipped byte in a whole file is an error"
        );
    }

    fn raw_file(records: &[(&str, &str, u32, &[u8])]) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let mut channels = BTreeMap::new();
        for &(topic, schema, sequence, data) in records {
            let id = *channels.entry(topic.to_owned()).or_insert_with(|| {
                let s = w
                    .add_schema(schema, "protobuf", test_api::DESCRIPTOR_SET)
                    .unwrap();
                w.add_channel(s, topic, "protobuf", &BTreeMap::new())
                    .unwrap()
            });
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence,
                log_time: 0,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, data).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    #[test]
    fn refuses_inconsistent_calls() {
        let status = RpcStatusRecord::ok().encode_to_vec();
        let req = "/holoplan.v1.HoloPlan/SelectPath/request";
        let st = "/holoplan.v1.HoloPlan/SelectPath/status";
        let orphan = raw_file(&[(st, "holoplan.v1.RpcStatus", 3, &status)]);
        assert!(matches!(
            read_session(&orphan),
            Err(RecorderError::OrphanRecord {
                call: 3,
                kind: "status",
                ..
            })
        ));
        let twice = raw_file(&[
            (req, "holoplan.v1.SelectPathRequest", 1, b""),
            (req, "holoplan.v1.SelectPathRequest", 1, b""),
        ]);
        assert!(matches!(
            read_session(&twice),
            Err(RecorderError::DuplicateRequest { call: 1, .. })
        ));
        let conflict = raw_file(&[
            (req, "holoplan.v1.SelectPathRequest", 1, b""),
            (
                "/holoplan.v1.HoloPlan/Execute/request",
                "holoplan.v1.ExecuteRequest",
                1,
                b"",
            ),
        ]);
        assert!(matches!(
            read_session(&conflict),
            Err(RecorderError::RpcConflict { call: 1, .. })
        ));
        let bad_status = raw_file(&[
            (req, "holoplan.v1.SelectPathRequest", 1, b""),
            (st, "holoplan.v1.RpcStatus", 1, &[0xff, 0xff]),
        ]);
        assert!(matches!(
            read_session(&bad_status),
            Err(RecorderError::BadRecord { sequence: 1, .. })
        ));
        // A file without the holoplan metadata still reads: replay decides what it needs.
        let bare = raw_file(&[(req, "holoplan.v1.SelectPathRequest", 1, b"")]);
        let rec = read_session(&bare).unwrap();
        assert_eq!(rec.metadata, None);
        assert_eq!(rec.calls.len(), 1);
        assert_eq!(rec.calls[0].status, None);
    }

    #[test]
    fn a_crafted_chunk_is_an_error_not_a_crash() {
        // CRCs off (0 = unchecked), so the damage reaches the chunk's inner records.
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .calculate_chunk_crcs(false)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let schema = w
            .add_schema(
                "holoplan.v1.RobotFeedback",
                "protobuf",
                test_api::DESCRIPTOR_SET,
            )
            .unwrap();
        let channel = w
            .add_channel(schema, topics::ROBOT_FEEDBACK, "protobuf", &BTreeMap::new())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, b"MARKER").unwrap();
        w.flush().unwrap();
        // A second chunk, so that the overlong record's bytes exist in the file.
        w.write_to_known_channel(&header, &vec![0u8; 2 << 20])
            .unwrap();
        w.finish().unwrap();
        let mut bytes = w.into_inner().into_inner();
        let marker = bytes.windows(6).position(|win| win == b"MARKER").unwrap();
        // The message record: opcode, u64 length, a 22-byte header, then the data.
        let len_at = marker - 22 - 8;
        bytes[len_at..len_at + 8].copy_from_slice(&(1u64 << 20).to_le_bytes());
        assert!(matches!(
            read_session(&bytes),
            Err(RecorderError::Corrupt { .. })
        ));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        /// Damaged input is an error or a partial read, never a panic.
        #[test]
        fn damaged_files_never_panic(
            flips in proptest::collection::vec((0usize..100_000, 1u8..=255), 1..8),
            cut in 0usize..100_000,
            lz4 in proptest::bool::ANY,
        ) {
            let opts = WriterOptions {
                compression: if lz4 { ChunkCompression::Lz4 { level: 0 } } else { ChunkCompression::None },
                chunk_size_bytes: 2048,
                ..WriterOptions::default()
            };
            let mut bytes = scripted_bytes(opts);
            for (at, mask) in flips {
                let at = at % bytes.len();
                bytes[at] ^= mask;
            }
            let _ = read_session(&bytes);
            let _ = read_session(&bytes[..cut % bytes.len()]);
        }
    }
}
