//! The holoplan v1 wire contract.
//!
//! - [`pb`]: the generated prost messages and tonic client/server for `holoplan.v1`, and the
//!   encoded [`pb::FILE_DESCRIPTOR_SET`] (for server reflection and MCAP schemas).
//! - [`convert`]: wire -> math-type conversions (`holoplan-math`; no domain crate) that validate
//!   as they go and name the offending field by its proto path
//!   (`scene.obstacles[3].box.half_extents.x: must be > 0`). Conversions to and from the
//!   planner's and the driver's types live in the server (`wire/`).
//!
//! The .proto files live under `proto/holoplan/v1/`, rooted at `proto/`, so any stock protoc
//! (grpcio-tools, Grpc.Tools) generates stubs from them directly.
#![forbid(unsafe_code)]

pub mod convert;

/// Generated protobuf types and services of the `holoplan.v1` package.
#[allow(missing_docs, unreachable_pub, clippy::all, clippy::pedantic)]
pub mod pb {
    tonic::include_proto!("holoplan.v1");

    /// The encoded `FileDescriptorSet` of every holoplan v1 file (with source info, so
    /// reflection shows the proto comments).
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        include_bytes!(concat!(env!("OUT_DIR"), "/holoplan_descriptor.bin"));
}

/// Every `.proto` file of the package as `(path under proto/, text)`, sorted by path, for
/// clients that read the schema at run time (the web console parses them with protobuf.js).
pub const PROTO_SOURCES: &[(&str, &str)] = include!(concat!(env!("OUT_DIR"), "/proto_sources.rs"));

/// The fully qualified service name, as reflection and health report it.
pub const SERVICE_NAME: &str = "holoplan.v1.HoloPlan";

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn proto_sources_hold_every_file_of_the_descriptor() {
        let fds = prost_types::FileDescriptorSet::decode(pb::FILE_DESCRIPTOR_SET).unwrap();
        let mut described: Vec<&str> = fds.file.iter().map(|f| f.name()).collect();
        described.sort_unstable();
        let sources: Vec<&str> = PROTO_SOURCES.iter().map(|(path, _)| *path).collect();
        assert_eq!(sources, described);
        let (_, holoplan) = PROTO_SOURCES
            .iter()
            .find(|(path, _)| *path == "holoplan/v1/holoplan.proto")
            .unwrap();
        assert!(holoplan.contains("service HoloPlan {"));
    }

    #[test]
    fn file_descriptor_set_decodes_and_holds_the_service() {
        let fds = prost_types::FileDescriptorSet::decode(pb::FILE_DESCRIPTOR_SET).unwrap();
        let service = fds
            .file
            .iter()
            .flat_map(|f| f.service.iter().map(move |s| (f.package(), s)))
            .find(|(p, s)| *p == "holoplan.v1" && s.name() == "HoloPlan")
            .expect("service in descriptor");
        let methods: Vec<&str> = service.1.method.iter().map(|m| m.name()).collect();
        for rpc in [
            "CreateSession",
            "GetSession",
            "CloseSession",
            "GetRobotModel",
            "Calibrate",
            "ReportAccuracy",
            "UpdateScene",
            "PlanCandidates",
            "StreamCandidates",
            "SelectPath",
            "ReportHologramMotion",
            "WatchSelection",
            "SolveIK",
            "Preview",
            "Execute",
            "Stop",
            "EmergencyStop",
            "ClearFaults",
            "CommandGripper",
            "GetRobotState",
            "WatchRobot",
        ] {
            assert!(methods.contains(&rpc), "{rpc} missing");
        }
        // Headsets speak gRPC-Web: nothing may be client-streaming.
        assert!(service.1.method.iter().all(|m| !m.client_streaming()));
    }

    #[test]
    fn descriptor_keeps_comments_for_reflection() {
        let fds = prost_types::FileDescriptorSet::decode(pb::FILE_DESCRIPTOR_SET).unwrap();
        assert!(fds.file.iter().all(|f| f.source_code_info.is_some()));
    }
}
