//! Test support: the stand-in API (proto/test/holoplan_test.proto) and a scripted session that
//! exercises every channel, used by the writer, reader, compare and summary tests.

#![allow(missing_docs, unreachable_pub, dead_code)]

pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/test_api/holoplan.v1.rs"));
}

use crate::foxglove;
use crate::{
    CallTimingRecord, FORMAT_VERSION, Record, RecordSink, RpcStatusRecord, SessionMetadata,
    SessionSchemas, SessionWriter, WriterOptions,
};
use prost::Message;
use std::io::Cursor;

pub const DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/test_api/descriptor.bin"));

pub fn schemas() -> SessionSchemas {
    SessionSchemas::holoplan_v1(DESCRIPTOR_SET)
}

pub fn metadata() -> SessionMetadata {
    SessionMetadata {
        server_version: "0.1.0-test".into(),
        git_commit: "0123abcd".into(),
        effective_config: r#"{"limits":{"candidates_per_plan":32},"sessions_dir":"./sessions"}"#
            .into(),
        session_seed: 42,
        robot_model_digest: "sha256:feedface".into(),
        session_id: "test-session".into(),
        format_version: FORMAT_VERSION,
    }
}

pub fn candidate(id: u32, length_m: f64, status: pb::CandidateStatus) -> pb::Candidate {
    pb::Candidate {
        id,
        waypoints: (0..4)
            .map(|i| pb::Waypoint {
                position: Some(pb::Vec3 {
                    x: f64::from(i) * 0.1,
                    y: f64::from(id),
                    z: 0.5,
                }),
                speed: 0.25,
            })
            .collect(),
        length_m,
        status: status as i32,
        costs: [
            ("length".to_owned(), length_m),
            ("clearance".to_owned(), 0.05),
        ]
        .into_iter()
        .collect(),
        fingerprint: vec![id as u8; 4],
        origin: Some(pb::candidate::Origin::RrtIterations(4000)),
    }
}

pub fn plan_response() -> pb::PlanCandidatesResponse {
    pb::PlanCandidatesResponse {
        plan_id: 1,
        candidates: vec![
            candidate(0, 1.25, pb::CandidateStatus::Found),
            candidate(1, 1.5, pb::CandidateStatus::Found),
            candidate(2, 0.0, pb::CandidateStatus::NoPath),
        ],
        seed: 7,
    }
}

/// The records the scripted session writes, as (call, rpc, request, responses, status).
pub struct ScriptedCall {
    pub call: u32,
    pub rpc: &'static str,
    pub request: Vec<u8>,
    pub responses: Vec<Vec<u8>>,
    pub status: RpcStatusRecord,
}

pub fn scripted_calls() -> Vec<ScriptedCall> {
    vec![
        ScriptedCall {
            call: 0,
            rpc: "CreateSession",
            request: pb::CreateSessionRequest {
                seed: Some(42),
                client: "test".into(),
            }
            .encode_to_vec(),
            responses: vec![
                pb::CreateSessionResponse {
                    session_id: "test-session".into(),
                    seed: 42,
                    created: None,
                }
                .encode_to_vec(),
            ],
            status: RpcStatusRecord::ok(),
        },
        ScriptedCall {
            call: 1,
            rpc: "PlanCandidates",
            request: pb::PlanCandidatesRequest {
                seed: None,
                count: 3,
                goal: Some(pb::Vec3 {
                    x: 0.4,
                    y: 0.1,
                    z: 0.3,
                }),
            }
            .encode_to_vec(),
            responses: vec![plan_response().encode_to_vec()],
            status: RpcStatusRecord::ok(),
        },
        ScriptedCall {
            call: 2,
            rpc: "SelectPath",
            request: pb::SelectPathRequest {
                plan_id: 9,
                candidate_id: 1,
            }
            .encode_to_vec(),
            responses: vec![],
            status: RpcStatusRecord {
                code: 5,
                message: "plan 9 not found".into(),
                details: vec![],
            },
        },
        ScriptedCall {
            call: 3,
            rpc: "SelectPath",
            request: pb::SelectPathRequest {
                plan_id: 1,
                candidate_id: 1,
            }
            .encode_to_vec(),
            responses: vec![pb::SelectPathResponse { candidate_id: 1 }.encode_to_vec()],
            status: RpcStatusRecord::ok(),
        },
        ScriptedCall {
            call: 4,
            rpc: "Execute",
            request: pb::ExecuteRequest {
                trajectory_id: 1,
                confirm: true,
            }
            .encode_to_vec(),
            responses: (1..=3)
                .map(|i| {
                    pb::ExecuteProgress {
                        fraction: f64::from(i) / 3.0,
                        state: if i == 3 { "done" } else { "executing" }.into(),
                    }
                    .encode_to_vec()
                })
                .collect(),
            status: RpcStatusRecord::ok(),
        },
    ]
}

pub fn feedback(i: u32) -> Vec<u8> {
    pb::RobotFeedback {
        joint_positions_rad: vec![f64::from(i) * 0.01; 7],
        joint_velocities_rad_s: vec![0.0; 7],
        sequence: u64::from(i),
    }
    .encode_to_vec()
}

/// Writes the scripted session on a logical clock: call `n` starts at `n` seconds, so the
/// writer's one-second flushes fall between calls and the file has several chunks.
pub fn write_scripted(w: &mut impl RecordSink) {
    let mut feedback_seq = 0;
    for c in scripted_calls() {
        let t0 = u64::from(c.call) * 1_000_000_000 + 10;
        let (call, rpc) = (c.call, c.rpc);
        let request = &c.request;
        w.record(t0, Record::CallRequest { call, rpc, request })
            .unwrap();
        for (i, r) in c.responses.iter().enumerate() {
            let t = t0 + 1_000 * (i as u64 + 1);
            w.record(
                t,
                Record::CallResponse {
                    call,
                    rpc,
                    response: r,
                },
            )
            .unwrap();
            let bytes = feedback(feedback_seq);
            let record = Record::RobotFeedback {
                sequence: feedback_seq,
                feedback: &bytes,
            };
            w.record(t, record).unwrap();
            feedback_seq += 1;
        }
        let status = &c.status;
        w.record(t0 + 100_000, Record::CallStatus { call, rpc, status })
            .unwrap();
        w.record(
            t0 + 100_000,
            Record::Timing(&CallTimingRecord {
                call: c.call,
                rpc: c.rpc.into(),
                started_ns: t0,
                duration_ns: 100_000 + u64::from(c.call),
                phases_ns: [("total".to_owned(), 100_000)].into_iter().collect(),
            }),
        )
        .unwrap();
        if c.rpc == "PlanCandidates" {
            let mut e = foxglove::entity("candidate-0", "base_link", t0);
            e.lines.push(foxglove::line_strip(
                &[[0.0, 0.0, 0.5], [0.3, 0.0, 0.5]],
                0.01,
                foxglove::color(0.0, 0.5, 1.0, 1.0),
            ));
            e.cubes.push(foxglove::cuboid(
                [0.5, 0.0, 0.2],
                [1.0, 0.0, 0.0, 0.0],
                [0.1, 0.1, 0.2],
                foxglove::color(1.0, 0.0, 0.0, 0.5),
            ));
            let scene = foxglove::scene_update([e]);
            w.record(t0 + 200_000, Record::FoxgloveScene(&scene))
                .unwrap();
            let tf =
                foxglove::frame_transform("world", "base_link", [0.0; 3], [1.0, 0.0, 0.0, 0.0], t0);
            w.record(t0 + 200_000, Record::FoxgloveTf(&tf)).unwrap();
        }
    }
}

pub fn scripted_bytes(options: WriterOptions) -> Vec<u8> {
    let mut w =
        SessionWriter::new(Cursor::new(Vec::new()), &schemas(), &metadata(), options).unwrap();
    write_scripted(&mut w);
    w.finish().unwrap().into_inner()
}
