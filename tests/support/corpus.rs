//! The bad-input corpus: one valid seed request per unary request RPC of the API, and byte
//! mutations of them, shared by the in-process fuzz harness (`tests/fuzz_requests.rs`) and the
//! over-the-wire bad-input round of the `fault_harness` bench.
//!
//! Contract: [`Rpc::seed_bytes`] is a valid encoded request (session id `"s"`) that reaches
//! validation once its session id is a live one; [`mutate`] applies edits deterministically
//! (the same edits give the same bytes); [`generate`] makes `count` mutated requests from a
//! seed, deterministically.
#![allow(dead_code, unreachable_pub)]

use holoplan_proto::pb;
use prost::Message;

use super::{box_obstacle, home_oriented_pose, scene_of};

#[derive(Debug, Clone, Copy)]
pub enum Rpc {
    CreateSession,
    UpdateScene,
    PlanCandidates,
    SolveIk,
    ReportHologramMotion,
    Calibrate,
    ReportAccuracy,
    SelectPath,
    Preview,
    Execute,
    CommandGripper,
}

pub const RPCS: [Rpc; 11] = [
    Rpc::CreateSession,
    Rpc::UpdateScene,
    Rpc::PlanCandidates,
    Rpc::SolveIk,
    Rpc::ReportHologramMotion,
    Rpc::Calibrate,
    Rpc::ReportAccuracy,
    Rpc::SelectPath,
    Rpc::Preview,
    Rpc::Execute,
    Rpc::CommandGripper,
];

impl Rpc {
    pub fn name(self) -> &'static str {
        match self {
            Self::CreateSession => "CreateSession",
            Self::UpdateScene => "UpdateScene",
            Self::PlanCandidates => "PlanCandidates",
            Self::SolveIk => "SolveIK",
            Self::ReportHologramMotion => "ReportHologramMotion",
            Self::Calibrate => "Calibrate",
            Self::ReportAccuracy => "ReportAccuracy",
            Self::SelectPath => "SelectPath",
            Self::Preview => "Preview",
            Self::Execute => "Execute",
            Self::CommandGripper => "CommandGripper",
        }
    }

    /// A valid request of this RPC, encoded: the starting point for mutations, so that they
    /// reach validation past the first missing field.
    pub fn seed_bytes(self) -> Vec<u8> {
        let v = |x, y, z| Some(pb::Vector3 { x, y, z });
        let session_id = "s".to_owned();
        match self {
            Self::CreateSession => pb::CreateSessionRequest {
                label: "fuzz".into(),
                seed: Some(7),
                handedness: pb::Handedness::UnityLeftHanded as i32,
                motion_threshold_m: Some(0.02),
                ..Default::default()
            }
            .encode_to_vec(),
            Self::UpdateScene => pb::UpdateSceneRequest {
                session_id,
                scene: Some(scene()),
            }
            .encode_to_vec(),
            Self::PlanCandidates => pb::PlanCandidatesRequest {
                session_id,
                start: Some(home_oriented_pose(0.45, -0.2, 0.35)),
                goal: Some(home_oriented_pose(0.45, 0.2, 0.35)),
                scene: Some(scene()),
                candidates: 2,
                iterations: 60,
                seed: Some(1),
                ..Default::default()
            }
            .encode_to_vec(),
            Self::SolveIk => pb::SolveIkRequest {
                session_id,
                poses: (0..3)
                    .map(|k| pb::TimedPose {
                        time_s: 0.2 * f64::from(k),
                        pose: Some(home_oriented_pose(0.45, 0.05 * f64::from(k), 0.35)),
                    })
                    .collect(),
                ..Default::default()
            }
            .encode_to_vec(),
            Self::ReportHologramMotion => pb::ReportHologramMotionRequest {
                session_id,
                frames: vec![pb::HologramFrame {
                    time_s: 0.1,
                    paths: vec![pb::PathHolograms {
                        candidate_id: "plan-1.c0".into(),
                        positions_m: vec![pb::Vector3 {
                            x: 0.4,
                            y: 0.0,
                            z: 0.3,
                        }],
                    }],
                    frame: pb::Frame::Base as i32,
                }],
            }
            .encode_to_vec(),
            Self::Calibrate => pb::CalibrateRequest {
                session_id,
                point_pairs: (0..4)
                    .map(|k| {
                        let k = f64::from(k);
                        pb::CalibrationPointPair {
                            world_m: v(k, 1.0 - k, 0.5 * k),
                            base_m: v(k, 1.0 - k, 0.5 * k),
                            ..Default::default()
                        }
                    })
                    .collect(),
                ..Default::default()
            }
            .encode_to_vec(),
            Self::ReportAccuracy => pb::ReportAccuracyRequest {
                session_id,
                ..Default::default()
            }
            .encode_to_vec(),
            Self::SelectPath => pb::SelectPathRequest {
                session_id,
                candidate_id: "plan-1.c0".into(),
            }
            .encode_to_vec(),
            Self::Preview => pb::PreviewRequest {
                session_id,
                source: Some(pb::preview_request::Source::CandidateId("plan-1.c0".into())),
                samples: 50,
                output_frame: pb::Frame::Base as i32,
            }
            .encode_to_vec(),
            Self::Execute => pb::ExecuteRequest {
                session_id,
                trajectory_id: "traj-1".into(),
                confirm: true,
                cycles: 2,
                ..Default::default()
            }
            .encode_to_vec(),
            Self::CommandGripper => pb::CommandGripperRequest {
                session_id,
                ..Default::default()
            }
            .encode_to_vec(),
        }
    }
}

pub fn scene() -> pb::Scene {
    scene_of(vec![box_obstacle(
        "box",
        home_oriented_pose(0.5, 0.0, 0.35),
        [0.03, 0.03, 0.08],
    )])
}

/// `bytes` with byte edits applied (mostly overwrites, which keep protobuf's lengths intact so
/// that the request still decodes, with odd values; sometimes an insert or a delete), then cut
/// at `cut`.
pub fn mutate(mut bytes: Vec<u8>, edits: &[(usize, u8, u8)], cut: Option<usize>) -> Vec<u8> {
    for &(at, kind, value) in edits {
        let at = if bytes.is_empty() {
            0
        } else {
            at % (bytes.len() + 1)
        };
        match kind % 10 {
            0..8 if at < bytes.len() => bytes[at] = value,
            8 => bytes.insert(at, value),
            _ if at < bytes.len() => {
                bytes.remove(at);
            }
            _ => bytes.push(value),
        }
    }
    if let Some(cut) = cut {
        bytes.truncate(cut);
    }
    bytes
}

/// Appends field 1 = `session_id` to an encoded request: protobuf keeps the last value of a
/// repeated scalar field, so this names a live session in any request whose field 1 is its
/// session id (all of [`RPCS`] but CreateSession), mutated or not.
pub fn with_session(mut bytes: Vec<u8>, session_id: &str) -> Vec<u8> {
    prost::encoding::string::encode(1, &session_id.to_owned(), &mut bytes);
    bytes
}

/// `count` mutated requests, deterministically from `seed`: RPCs in turn, each seed request
/// with one to eight byte edits and, one time in four, cut short.
pub fn generate(count: usize, seed: u64) -> Vec<(Rpc, Vec<u8>)> {
    // SplitMix64: enough to spread edits; no dependency for it.
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    (0..count)
        .map(|i| {
            let rpc = RPCS[i % RPCS.len()];
            let seed_bytes = rpc.seed_bytes();
            let edits: Vec<(usize, u8, u8)> = (0..1 + next() % 8)
                .map(|_| {
                    let r = next();
                    (r as usize % 4096, (r >> 16) as u8, (r >> 24) as u8)
                })
                .collect();
            let cut = (next() % 4 == 0).then(|| next() as usize % (seed_bytes.len() + 1));
            (rpc, mutate(seed_bytes, &edits, cut))
        })
        .collect()
}
