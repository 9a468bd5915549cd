//! The schemas a session is recorded with: the caller's encoded FileDescriptorSet, its service
//! (whose methods give each RPC's request and response types) and the contract messages the
//! recorder encodes itself, `RpcStatus` and `CallTiming`, whose field numbers are fixed here and
//! checked against the caller's descriptors on construction.

use crate::error::RecorderError;
use prost::Message;
use prost_reflect::{DescriptorPool, Kind, MessageDescriptor};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// A call's final status, recorded on `/<service>/<Rpc>/status` as `<package>.RpcStatus`:
/// `int32 code = 1; string message = 2; bytes details = 3;` with gRPC codes (0 = OK).
#[derive(Clone, PartialEq, Eq, prost::Message)]
pub struct RpcStatusRecord {
    /// gRPC status code, 0 = OK.
    #[prost(int32, tag = "1")]
    pub code: i32,
    /// The status message.
    #[prost(string, tag = "2")]
    pub message: String,
    /// Encoded `google.rpc.Status` details (tonic's `Status::details()`), empty when none.
    #[prost(bytes = "vec", tag = "3")]
    pub details: Vec<u8>,
}

impl RpcStatusRecord {
    /// The OK status.
    pub fn ok() -> Self {
        Self::default()
    }
}

/// One call's timing on `/holoplan/timing` as `<package>.CallTiming`:
/// `uint32 call = 1; string rpc = 2; uint64 started_ns = 3; uint64 duration_ns = 4;
/// map<string, uint64> phases_ns = 5;`. Wall-clock values live only here; replay ignores them.
#[derive(Clone, PartialEq, Eq, prost::Message)]
pub struct CallTimingRecord {
    /// The call number the timing belongs to.
    #[prost(uint32, tag = "1")]
    pub call: u32,
    /// Method name.
    #[prost(string, tag = "2")]
    pub rpc: String,
    /// When the call started, on the server's clock, ns.
    #[prost(uint64, tag = "3")]
    pub started_ns: u64,
    /// How long the call took, ns.
    #[prost(uint64, tag = "4")]
    pub duration_ns: u64,
    /// Named phases (e.g. `rrt`, `smoothing`), ns each.
    #[prost(btree_map = "string, uint64", tag = "5")]
    pub phases_ns: BTreeMap<String, u64>,
}

/// Which schemas a session is recorded with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionSchemas {
    /// Encoded `google.protobuf.FileDescriptorSet` holding the service, its messages and their
    /// imports (self-contained: every dependency included).
    pub descriptor_set: Vec<u8>,
    /// Fully qualified service name, e.g. `holoplan.v1.HoloPlan`: the topics' first segment.
    pub service: String,
    /// Fully qualified name of the status message (fields as [`RpcStatusRecord`]).
    pub status_type: String,
    /// Fully qualified name of the timing message (fields as [`CallTimingRecord`]).
    pub timing_type: String,
    /// Fully qualified name of the robot feedback message on `/holoplan/robot/feedback`.
    pub robot_feedback_type: String,
}

impl SessionSchemas {
    /// The holoplan v1 names: `holoplan.v1.HoloPlan`, `holoplan.v1.RpcStatus`,
    /// `holoplan.v1.CallTiming` and `holoplan.v1.RobotFeedback`.
    pub fn holoplan_v1(descriptor_set: impl Into<Vec<u8>>) -> Self {
        Self {
            descriptor_set: descriptor_set.into(),
            service: "holoplan.v1.HoloPlan".to_owned(),
            status_type: "holoplan.v1.RpcStatus".to_owned(),
            timing_type: "holoplan.v1.CallTiming".to_owned(),
            robot_feedback_type: "holoplan.v1.RobotFeedback".to_owned(),
        }
    }
}

/// A descriptor set (source info dropped) that hands out per-message schema data: the message's
/// file and its transitive imports, in the set's order (dependencies first, as protoc and protox
/// emit them), so each schema record is self-contained but carries only what its type needs.
#[derive(Debug, Clone)]
pub(crate) struct DescriptorSource {
    set: prost_types::FileDescriptorSet,
    pool: DescriptorPool,
}

impl DescriptorSource {
    pub(crate) fn new(bytes: &[u8]) -> Result<Self, RecorderError> {
        let stripped = strip_source_info(bytes)?;
        let pool = decode_pool(&stripped)?;
        let set = prost_types::FileDescriptorSet::decode(stripped.as_slice()).map_err(|e| {
            RecorderError::BadDescriptorSet {
                reason: e.to_string(),
            }
        })?;
        Ok(Self { set, pool })
    }

    pub(crate) fn pool(&self) -> &DescriptorPool {
        &self.pool
    }

    pub(crate) fn schema_data(&self, message_type: &str) -> Result<Vec<u8>, RecorderError> {
        let root = message(&self.pool, message_type)?.parent_file();
        let mut needed = BTreeSet::new();
        let mut stack = vec![root];
        while let Some(file) = stack.pop() {
            if needed.insert(file.name().to_owned()) {
                stack.extend(file.dependencies());
            }
        }
        let file = self
            .set
            .file
            .iter()
            .filter(|f| needed.contains(f.name()))
            .cloned()
            .collect();
        Ok(prost_types::FileDescriptorSet { file }.encode_to_vec())
    }
}

/// The resolved form the writer uses: per RPC its request and response type names, and the
/// API's descriptors.
#[derive(Debug, Clone)]
pub(crate) struct ResolvedSchemas {
    pub(crate) service: String,
    pub(crate) api: Arc<DescriptorSource>,
    pub(crate) rpcs: BTreeMap<String, RpcTypes>,
    pub(crate) status_type: String,
    pub(crate) timing_type: String,
    pub(crate) robot_feedback_type: String,
}

#[derive(Debug, Clone)]
pub(crate) struct RpcTypes {
    pub(crate) request: String,
    pub(crate) response: String,
}

impl ResolvedSchemas {
    pub(crate) fn resolve(schemas: &SessionSchemas) -> Result<Self, RecorderError> {
        let api = DescriptorSource::new(&schemas.descriptor_set)?;
        let pool = api.pool();
        let service = pool.get_service_by_name(&schemas.service).ok_or_else(|| {
            RecorderError::UnknownMessageType {
                name: schemas.service.clone(),
            }
        })?;
        let rpcs = service
            .methods()
            .map(|m| {
                let types = RpcTypes {
                    request: m.input().full_name().to_owned(),
                    response: m.output().full_name().to_owned(),
                };
                (m.name().to_owned(), types)
            })
            .collect();
        check_fields(
            &message(pool, &schemas.status_type)?,
            &[
                (1, "int32 code", Kind::Int32, false),
                (2, "string message", Kind::String, false),
                (3, "bytes details", Kind::Bytes, false),
            ],
        )?;
        let timing = message(pool, &schemas.timing_type)?;
        check_fields(
            &timing,
            &[
                (1, "uint32 call", Kind::Uint32, false),
                (2, "string rpc", Kind::String, false),
                (3, "uint64 started_ns", Kind::Uint64, false),
                (4, "uint64 duration_ns", Kind::Uint64, false),
            ],
        )?;
        check_phases(&timing)?;
        message(pool, &schemas.robot_feedback_type)?;
        Ok(Self {
            service: schemas.service.clone(),
            api: Arc::new(api),
            rpcs,
            status_type: schemas.status_type.clone(),
            timing_type: schemas.timing_type.clone(),
            robot_feedback_type: schemas.robot_feedback_type.clone(),
        })
    }
}

/// Decodes an encoded FileDescriptorSet into a pool.
pub(crate) fn decode_pool(bytes: &[u8]) -> Result<DescriptorPool, RecorderError> {
    DescriptorPool::decode(bytes).map_err(|e| RecorderError::BadDescriptorSet {
        reason: e.to_string(),
    })
}

/// Drops comments and spans: each schema record carries the whole set, and Foxglove and the
/// Python decoders need only the types. Re-encoding with prost is deterministic.
pub(crate) fn strip_source_info(bytes: &[u8]) -> Result<Vec<u8>, RecorderError> {
    let mut set = prost_types::FileDescriptorSet::decode(bytes).map_err(|e| {
        RecorderError::BadDescriptorSet {
            reason: e.to_string(),
        }
    })?;
    for file in &mut set.file {
        file.source_code_info = None;
    }
    Ok(set.encode_to_vec())
}

fn message(pool: &DescriptorPool, name: &str) -> Result<MessageDescriptor, RecorderError> {
    pool.get_message_by_name(name)
        .ok_or_else(|| RecorderError::UnknownMessageType {
            name: name.to_owned(),
        })
}

fn check_fields(
    desc: &MessageDescriptor,
    wanted: &[(u32, &'static str, Kind, bool)],
) -> Result<(), RecorderError> {
    for &(number, expected, ref kind, list) in wanted {
        let ok = desc
            .get_field(number)
            .is_some_and(|f| f.kind() == *kind && f.is_list() == list && !f.is_map());
        if !ok {
            return Err(RecorderError::SchemaContract {
                message_type: desc.full_name().to_owned(),
                number,
                expected,
            });
        }
    }
    Ok(())
}

fn check_phases(timing: &MessageDescriptor) -> Result<(), RecorderError> {
    let ok = timing.get_field(5).is_some_and(|f| {
        f.is_map()
            && matches!(f.kind(), Kind::Message(entry)
                if entry.map_entry_key_field().kind() == Kind::String
                    && entry.map_entry_value_field().kind() == Kind::Uint64)
    });
    if ok {
        Ok(())
    } else {
        Err(RecorderError::SchemaContract {
            message_type: timing.full_name().to_owned(),
            number: 5,
            expected: "map<string, uint64> phases_ns",
        })
    }
}
