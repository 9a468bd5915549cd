//! `SessionWriter`: the synchronous writer of one session's MCAP file.
//!
//! Deterministic by construction: options pinned (library string, compression and its level,
//! single-threaded compression, chunk size), schemas and channels registered lazily on first use
//! with ids counted from 1 in first-use order, log times from the caller, no clock read. So the
//! same sequence of calls with the same log times writes the same bytes.
//!
//! Crash safety: messages go into chunks; after each record, and on [`SessionWriter::flush_if_due`],
//! the open chunk is ended and the stream flushed once `flush_interval_ns` passed since the last
//! flush. A killed process thus loses at most that interval, and what was flushed reads back
//! with [`crate::read_session`] even without the summary section.

use crate::contract::{
    CallTimingRecord, DescriptorSource, ResolvedSchemas, RpcStatusRecord, SessionSchemas,
};
use crate::error::RecorderError;
use crate::foxglove;
use crate::metadata::{FAULT_METADATA_NAME, FORMAT_VERSION, METADATA_NAME, SessionMetadata};
use crate::topics::{self, CallRecordKind};
use mcap::records::{MessageHeader, Metadata};
use prost::Message;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{Seek, Write};

/// Chunk compression of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// Uncompressed chunks: the choice for golden fixtures, whose bytes must not depend on a
    /// compressor's version.
    None,
    /// zstd at a fixed level (1..=22; 0 means zstd's default level).
    Zstd {
        /// Compression level.
        level: u32,
    },
    /// lz4 at a fixed level (0 = default).
    Lz4 {
        /// Compression level.
        level: u32,
    },
}

/// Writer options. The default is zstd level 3, 256 KiB chunks, a flush at least every second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Target uncompressed chunk size, bytes: a chunk is closed once it grows past this.
    pub chunk_size_bytes: u64,
    /// The most log time (ns) that may pass between flushes while records are pending.
    pub flush_interval_ns: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd { level: 3 },
            chunk_size_bytes: 256 * 1024,
            flush_interval_ns: 1_000_000_000,
        }
    }
}

impl WriterOptions {
    /// The options for golden fixtures: as the default but uncompressed.
    pub fn golden() -> Self {
        Self {
            compression: ChunkCompression::None,
            ..Self::default()
        }
    }

    fn mcap_options(&self) -> mcap::WriteOptions {
        let (compression, level) = match self.compression {
            ChunkCompression::None => (None, 0),
            ChunkCompression::Zstd { level } => (Some(mcap::Compression::Zstd), level),
            ChunkCompression::Lz4 { level } => (Some(mcap::Compression::Lz4), level),
        };
        mcap::WriteOptions::new()
            .library(format!("holoplan-recorder/{FORMAT_VERSION}"))
            .profile("")
            .compression(compression)
            .compression_level(level)
            // 0 = zstd's single-threaded path: no worker threads, output independent of CPUs.
            .compression_threads(0)
            .chunk_size(Some(self.chunk_size_bytes))
            .use_chunks(true)
    }
}

/// Which descriptor set describes a record's type.
#[derive(Clone, Copy)]
enum Source {
    Api,
    Foxglove,
}

/// Where a record goes: its topic, schema name and the descriptor set describing it.
struct Route<'a> {
    topic: &'a str,
    schema: &'a str,
    source: Source,
}

/// The synchronous writer of one session's recording over any `Write + Seek`.
pub struct SessionWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    schemas: ResolvedSchemas,
    foxglove: DescriptorSource,
    schema_ids: BTreeMap<String, u16>,
    channel_ids: BTreeMap<String, u16>,
    foxglove_sequence: BTreeMap<&'static str, u32>,
    options: WriterOptions,
    last_flush_ns: Option<u64>,
    pending: bool,
    records: u64,
}

impl<W: Write + Seek> SessionWriter<W> {
    /// Starts a recording: the header, then the `holoplan` metadata record.
    pub fn new(
        writer: W,
        schemas: &SessionSchemas,
        metadata: &SessionMetadata,
        options: WriterOptions,
    ) -> Result<Self, RecorderError> {
        let schemas = ResolvedSchemas::resolve(schemas)?;
        crate::metadata::validate_json(&metadata.effective_config)?;
        let mut mcap = options.mcap_options().create(writer)?;
        mcap.write_metadata(&Metadata {
            name: METADATA_NAME.to_owned(),
            metadata: metadata.to_map(),
        })?;
        // The header and metadata reach the file at once: a session killed before its first
        // flush still leaves a file that says what it was.
        mcap.flush()?;
        Ok(Self {
            mcap,
            schemas,
            foxglove: DescriptorSource::new(foxglove::DESCRIPTOR_SET)?,
            schema_ids: BTreeMap::new(),
            channel_ids: BTreeMap::new(),
            foxglove_sequence: BTreeMap::new(),
            options,
            last_flush_ns: None,
            pending: false,
            records: 0,
        })
    }

    /// Records a call's request. `call` is the per-session call number.
    pub fn record_call_request(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        request: &[u8],
    ) -> Result<(), RecorderError> {
        self.write_call(log_time_ns, call, rpc, CallRecordKind::Request, request)
    }

    /// Records one response of a call (a server stream records one per streamed message).
    pub fn record_call_response(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        response: &[u8],
    ) -> Result<(), RecorderError> {
        self.write_call(log_time_ns, call, rpc, CallRecordKind::Response, response)
    }

    /// Records a call's final status (exactly one per call, after its responses).
    pub fn record_call_status(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        status: &RpcStatusRecord,
    ) -> Result<(), RecorderError> {
        let bytes = status.encode_to_vec();
        self.write_call(log_time_ns, call, rpc, CallRecordKind::Status, &bytes)
    }

    /// Records a call's timing on `/holoplan/timing` (sequence = its call number).
    pub fn record_timing(
        &mut self,
        log_time_ns: u64,
        timing: &CallTimingRecord,
    ) -> Result<(), RecorderError> {
        let bytes = timing.encode_to_vec();
        let schema = self.schemas.timing_type.clone();
        let route = Route {
            topic: topics::TIMING,
            schema: &schema,
            source: Source::Api,
        };
        self.write(&route, timing.call, log_time_ns, &bytes)
    }

    /// Records one robot feedback message (encoded `robot_feedback_type`).
    pub fn record_robot_feedback(
        &mut self,
        log_time_ns: u64,
        sequence: u32,
        feedback: &[u8],
    ) -> Result<(), RecorderError> {
        let schema = self.schemas.robot_feedback_type.clone();
        let route = Route {
            topic: topics::ROBOT_FEEDBACK,
            schema: &schema,
            source: Source::Api,
        };
        self.write(&route, sequence, log_time_ns, feedback)
    }

    /// Records a Foxglove scene update on `/foxglove/scene`.
    pub fn record_foxglove_scene(
        &mut self,
        log_time_ns: u64,
        update: &foxglove::SceneUpdate,
    ) -> Result<(), RecorderError> {
        self.write_foxglove(
            log_time_ns,
            topics::FOXGLOVE_SCENE,
            "foxglove.SceneUpdate",
            &update.encode_to_vec(),
        )
    }

    /// Records a Foxglove transform on `/foxglove/tf`.
    pub fn record_foxglove_tf(
        &mut self,
        log_time_ns: u64,
        transform: &foxglove::FrameTransform,
    ) -> Result<(), RecorderError> {
        self.write_foxglove(
            log_time_ns,
            topics::FOXGLOVE_TF,
            "foxglove.FrameTransform",
            &transform.encode_to_vec(),
        )
    }

    /// Writes the [`FAULT_METADATA_NAME`] record: `dropped` records never reached the file.
    pub fn record_fault(&mut self, dropped: u64, reason: &str) -> Result<(), RecorderError> {
        let metadata = [
            ("dropped_records".to_owned(), dropped.to_string()),
            ("reason".to_owned(), reason.to_owned()),
        ]
        .into_iter()
        .collect();
        self.mcap.write_metadata(&Metadata {
            name: FAULT_METADATA_NAME.to_owned(),
            metadata,
        })?;
        Ok(())
    }

    /// Ends the open chunk and flushes the stream if records are pending and `flush_interval_ns`
    /// passed since the last flush (the first call only starts the interval). Returns whether it
    /// flushed.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecorderError> {
        let Some(last) = self.last_flush_ns else {
            self.last_flush_ns = Some(now_ns);
            return Ok(false);
        };
        if self.pending && now_ns.saturating_sub(last) >= self.options.flush_interval_ns {
            self.flush()?;
            self.last_flush_ns = Some(now_ns);
            return Ok(true);
        }
        Ok(false)
    }

    /// Ends the open chunk and flushes the stream now.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.mcap.flush()?;
        self.pending = false;
        Ok(())
    }

    /// The fully qualified service name of the call topics.
    pub fn service(&self) -> &str {
        &self.schemas.service
    }

    /// The service's method names.
    pub fn rpc_names(&self) -> BTreeSet<String> {
        self.schemas.rpcs.keys().cloned().collect()
    }

    /// How many message records were written.
    pub fn records_written(&self) -> u64 {
        self.records
    }

    /// Writes the summary and footer and hands back the stream (flushed).
    pub fn finish(mut self) -> Result<W, RecorderError> {
        self.mcap.finish()?;
        let mut inner = self.mcap.into_inner();
        inner.flush()?;
        Ok(inner)
    }

    fn write_call(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        kind: CallRecordKind,
        bytes: &[u8],
    ) -> Result<(), RecorderError> {
        let types = self
            .schemas
            .rpcs
            .get(rpc)
            .ok_or_else(|| RecorderError::UnknownRpc {
                service: self.schemas.service.clone(),
                rpc: rpc.to_owned(),
            })?;
        let schema = match kind {
            CallRecordKind::Request => types.request.clone(),
            CallRecordKind::Response => types.response.clone(),
            CallRecordKind::Status => self.schemas.status_type.clone(),
        };
        let topic = topics::call_topic(&self.schemas.service, rpc, kind);
        let route = Route {
            topic: &topic,
            schema: &schema,
            source: Source::Api,
        };
        self.write(&route, call, log_time_ns, bytes)
    }

    fn write_foxglove(
        &mut self,
        log_time_ns: u64,
        topic: &'static str,
        schema: &str,
        bytes: &[u8],
    ) -> Result<(), RecorderError> {
        let sequence = self.foxglove_sequence.entry(topic).or_insert(0);
        let this = *sequence;
        *sequence = sequence.wrapping_add(1);
        let route = Route {
            topic,
            schema,
            source: Source::Foxglove,
        };
        self.write(&route, this, log_time_ns, bytes)
    }

    fn write(
        &mut self,
        route: &Route<'_>,
        sequence: u32,
        log_time_ns: u64,
        bytes: &[u8],
    ) -> Result<(), RecorderError> {
        let channel_id = self.channel_id(route)?;
        self.mcap.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            },
            bytes,
        )?;
        self.records += 1;
        self.pending = true;
        self.flush_if_due(log_time_ns)?;
        Ok(())
    }

    fn channel_id(&mut self, route: &Route<'_>) -> Result<u16, RecorderError> {
        if let Some(&id) = self.channel_ids.get(route.topic) {
            return Ok(id);
        }
        let schema_id = match self.schema_ids.get(route.schema) {
            Some(&id) => id,
            None => {
                let id = next_id(self.schema_ids.len())?;
                let data = match route.source {
                    Source::Api => self.schemas.api.schema_data(route.schema)?,
                    Source::Foxglove => self.foxglove.schema_data(route.schema)?,
                };
                self.mcap
                    .add_schema_with_id(id, route.schema, "protobuf", &data)?;
                self.schema_ids.insert(route.schema.to_owned(), id);
                id
            }
        };
        let id = next_id(self.channel_ids.len())?;
        self.mcap
            .add_channel_with_id(id, schema_id, route.topic, "protobuf", &BTreeMap::new())?;
        self.channel_ids.insert(route.topic.to_owned(), id);
        Ok(id)
    }
}

/// Ids count from 1 in registration order.
fn next_id(registered: usize) -> Result<u16, RecorderError> {
    u16::try_from(registered + 1).map_err(|_| RecorderError::Mcap(mcap::McapError::TooManyChannels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_api::{self, scripted_bytes};
    use std::io::Cursor;

    fn all_options() -> [WriterOptions; 4] {
        [
            WriterOptions::default(),
            WriterOptions::golden(),
            WriterOptions {
                compression: ChunkCompression::Lz4 { level: 0 },
                chunk_size_bytes: 300,
                flush_interval_ns: 500_000_000,
            },
            WriterOptions {
                compression: ChunkCompression::Zstd { level: 19 },
                chunk_size_bytes: 1,
                flush_interval_ns: u64::MAX,
            },
        ]
    }

    #[test]
    fn the_same_script_writes_the_same_bytes() {
        for opts in all_options() {
            let (a, b) = (scripted_bytes(opts), scripted_bytes(opts));
            assert_eq!(a, b, "{opts:?}");
        }
        // And the bytes do depend on what was recorded (the test can fail).
        let mut other_meta = test_api::metadata();
        other_meta.session_seed = 43;
        let mut w = SessionWriter::new(
            Cursor::new(Vec::new()),
            &test_api::schemas(),
            &other_meta,
            WriterOptions::default(),
        )
        .unwrap();
        test_api::write_scripted(&mut w);
        assert_ne!(
            w.finish().unwrap().into_inner(),
            scripted_bytes(WriterOptions::default())
        );
    }

    #[test]
    fn pins_the_header_and_registers_ids_in_first_use_order() {
        let bytes = scripted_bytes(WriterOptions::default());
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let mut channels: Vec<_> = summary
            .channels
            .values()
            .map(|c| {
                (
                    c.id,
                    c.topic.clone(),
                    c.schema.as_ref().map(|s| (s.id, s.name.to_string())),
                )
            })
            .collect();
        channels.sort();
        let first: Vec<_> = channels.iter().take(5).cloned().collect();
        let s = |id: u16, name: &str| Some((id, name.to_owned()));
        assert_eq!(
            first,
            vec![
                (
                    1,
                    "/holoplan.v1.HoloPlan/CreateSession/request".into(),
                    s(1, "holoplan.v1.CreateSessionRequest")
                ),
                (
                    2,
                    "/holoplan.v1.HoloPlan/CreateSession/response".into(),
                    s(2, "holoplan.v1.CreateSessionResponse")
                ),
                (
                    3,
                    "/holoplan/robot/feedback".into(),
                    s(3, "holoplan.v1.RobotFeedback")
                ),
                (
                    4,
                    "/holoplan.v1.HoloPlan/CreateSession/status".into(),
                    s(4, "holoplan.v1.RpcStatus")
                ),
                (5, "/holoplan/timing".into(), s(5, "holoplan.v1.CallTiming")),
            ]
        );
        assert!(
            channels
                .iter()
                .all(|c| summary.channels[&c.0].message_encoding == "protobuf")
        );
        let header = mcap::read::LinearReader::new(&bytes)
            .unwrap()
            .next()
            .unwrap()
            .unwrap();
        let mcap::records::Record::Header(header) = header else {
            panic!("{header:?}")
        };
        assert_eq!(header.library, "holoplan-recorder/4");
        assert_eq!(header.profile, "");
        // Several chunks: the one-second flushes on the logical clock ended them.
        assert!(
            summary.chunk_indexes.len() >= 5,
            "{}",
            summary.chunk_indexes.len()
        );
        assert!(
            summary
                .chunk_indexes
                .iter()
                .all(|c| c.compression == "zstd")
        );
    }

    #[test]
    fn schema_data_is_a_self_contained_descriptor_set_without_source_info() {
        let bytes = scripted_bytes(WriterOptions::golden());
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let mut schemas: Vec<_> = summary.schemas.values().collect();
        schemas.sort_by_key(|s| s.id);
        for schema in schemas {
            assert_eq!(schema.encoding, "protobuf");
            let set = prost_types::FileDescriptorSet::decode(&schema.data[..]).unwrap();
            assert!(set.file.iter().all(|f| f.source_code_info.is_none()));
            let names: Vec<_> = set.file.iter().filter_map(|f| f.name.clone()).collect();
            assert!(
                names.iter().any(|n| n == "google/protobuf/timestamp.proto"),
                "{names:?}"
            );
            let pool = prost_reflect::DescriptorPool::decode(&schema.data[..]).unwrap();
            assert!(
                pool.get_message_by_name(&schema.name).is_some(),
                "{}",
                schema.name
            );
            if schema.name == "foxglove.FrameTransform" {
                // Only the type's own file and its imports.
                assert_eq!(
                    names,
                    [
                        "foxglove/Quaternion.proto",
                        "foxglove/Vector3.proto",
                        "google/protobuf/timestamp.proto",
                        "foxglove/FrameTransform.proto"
                    ]
                );
            }
        }
    }

    #[test]
    fn refuses_what_it_cannot_record() {
        let mut w = SessionWriter::new(
            Cursor::new(Vec::new()),
            &test_api::schemas(),
            &test_api::metadata(),
            WriterOptions::default(),
        )
        .unwrap();
        assert!(matches!(
            w.record_call_request(0, 0, "NoSuchRpc", b""),
            Err(RecorderError::UnknownRpc { rpc, .. }) if rpc == "NoSuchRpc"
        ));
        let new = |schemas: &SessionSchemas, meta: &SessionMetadata| {
            SessionWriter::new(
                Cursor::new(Vec::new()),
                schemas,
                meta,
                WriterOptions::default(),
            )
            .err()
        };
        let meta = test_api::metadata();
        let bad_set = SessionSchemas::holoplan_v1(vec![0xff, 0x01]);
        assert!(matches!(
            new(&bad_set, &meta),
            Some(RecorderError::BadDescriptorSet { .. })
        ));
        let mut wrong_status = test_api::schemas();
        wrong_status.status_type = "holoplan.v1.SelectPathRequest".into();
        assert!(matches!(
            new(&wrong_status, &meta),
            Some(RecorderError::SchemaContract { number: 1, .. })
        ));
        let mut wrong_timing = test_api::schemas();
        wrong_timing.timing_type = "holoplan.v1.RpcStatus".into();
        assert!(matches!(
            new(&wrong_timing, &meta),
            Some(RecorderError::SchemaContract { .. })
        ));
        let mut no_service = test_api::schemas();
        no_service.service = "holoplan.v1.Nope".into();
        assert!(matches!(
            new(&no_service, &meta),
            Some(RecorderError::UnknownMessageType { .. })
        ));
        let mut bad_config = test_api::metadata();
        bad_config.effective_config = "{".into();
        assert!(matches!(
            new(&test_api::schemas(), &bad_config),
            Some(RecorderError::BadMetadata {
                key: "effective_config",
                ..
            })
        ));
    }

    #[test]
    fn flushes_once_the_interval_passed_with_records_pending() {
        let mut w = SessionWriter::new(
            Cursor::new(Vec::new()),
            &test_api::schemas(),
            &test_api::metadata(),
            WriterOptions::golden(),
        )
        .unwrap();
        assert!(
            !w.flush_if_due(0).unwrap(),
            "the first call starts the interval"
        );
        assert!(!w.flush_if_due(5_000_000_000).unwrap(), "nothing pending");
        w.record_robot_feedback(999_999_999, 0, &test_api::feedback(0))
            .unwrap();
        assert!(!w.flush_if_due(999_999_999).unwrap());
        assert!(w.flush_if_due(1_000_000_000).unwrap());
        assert!(
            !w.flush_if_due(3_000_000_000).unwrap(),
            "flushed, nothing pending"
        );
        assert_eq!(w.records_written(), 1);
    }
}
