//! Wire values that the end-to-end tests and the server's benches both build: poses, vectors,
//! obstacles and scenes in the base frame, and a seeded session.
//!
//! It depends on `holoplan-proto` and tonic alone, so that `services/server/benches` can
//! include this file by path (`#[path]`) without the rest of the test support.
#![allow(dead_code, unreachable_pub)]

use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use tonic::transport::Channel;

/// A wire vector of `[x, y, z]` (metres where a position).
pub fn vector3([x, y, z]: [f64; 3]) -> Option<pb::Vector3> {
    Some(pb::Vector3 { x, y, z })
}

/// A BASE-frame pose with the Gen3 home tool orientation (w, x, y, z) = (0.5, 0.5, 0.5, 0.5).
pub fn home_oriented_pose(x: f64, y: f64, z: f64) -> pb::Pose {
    pb::Pose {
        position_m: vector3([x, y, z]),
        orientation: Some(pb::Quaternion {
            w: 0.5,
            x: 0.5,
            y: 0.5,
            z: 0.5,
        }),
        frame: pb::Frame::Base as i32,
    }
}

/// A pose at `position_m` with the orientation and the frame left out (identity, BASE).
pub fn at(position_m: [f64; 3]) -> pb::Pose {
    pb::Pose {
        position_m: vector3(position_m),
        ..Default::default()
    }
}

/// A box obstacle `id` at `pose`, of `half_extents_m`.
pub fn box_obstacle(id: &str, pose: pb::Pose, half_extents_m: [f64; 3]) -> pb::Obstacle {
    pb::Obstacle {
        id: id.into(),
        pose: Some(pose),
        shape: Some(pb::obstacle::Shape::Box(pb::Box {
            half_extents: vector3(half_extents_m),
        })),
    }
}

/// A scene of `obstacles`, with the margin and the zones at their defaults.
pub fn scene_of(obstacles: Vec<pb::Obstacle>) -> pb::Scene {
    pb::Scene {
        obstacles,
        ..Default::default()
    }
}

/// Opens a session with session seed `seed`; its id.
pub async fn create_session(client: &mut HoloPlanClient<Channel>, seed: u64) -> String {
    client
        .create_session(pb::CreateSessionRequest {
            seed: Some(seed),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id
}
