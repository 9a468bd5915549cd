//! MCAP session recording for holoplan: the writer the server records every session with, the
//! reader replay and `holoplan inspect` use, and the comparison that prints replay's `MISMATCH`.
//!
//! Contract (see ARCHITECTURE.md, "Recording and replay"): one MCAP file per session, generic over the
//! caller's protobuf API. Every recorded RPC call has a per-session call number carried as the MCAP
//! `sequence` of all its records: its request on `/<service>/<Rpc>/request`, zero or more
//! responses on `/<service>/<Rpc>/response`, then exactly one status on `/<service>/<Rpc>/status`
//! (schema `<package>.RpcStatus`). Timings go on `/holoplan/timing` (never compared), robot
//! feedback on `/holoplan/robot/feedback`, Foxglove views on `/foxglove/scene` and `/foxglove/tf`,
//! and a Metadata record named `holoplan` describes the session. Every channel is protobuf with the
//! fully qualified message name as schema name and a self-contained FileDescriptorSet as data.
//!
//! The writer never reads a clock: log times come from the caller. With a logical clock the same
//! session writes the same bytes.

mod compare;
mod contract;
mod diff;
mod error;
pub mod foxglove;
mod metadata;
mod reader;
mod sink;
mod summary;
mod threaded;
pub mod topics;
mod writer;

#[cfg(test)]
mod test_api;

pub use compare::{MessageIndex, Mismatch, compare_calls};
pub use contract::{CallTimingRecord, RpcStatusRecord, SessionSchemas};
pub use diff::{FieldDifference, first_difference};
pub use error::{RecorderError, RecorderFault};
pub use metadata::{FAULT_METADATA_NAME, FORMAT_VERSION, METADATA_NAME, SessionMetadata};
pub use reader::{RecordedCall, RecordedMessage, Recording, read_session};
pub use sink::{Record, RecordSink};
pub use summary::{PlanSummary, RpcStats, Summary, summarize};
pub use threaded::{
    Recorder, RecorderHandle, RecorderOptions, session_file_name, session_file_path,
};
pub use writer::{ChunkCompression, SessionWriter, WriterOptions};
