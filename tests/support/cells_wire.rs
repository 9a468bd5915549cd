//! The bench cells (`services/planner/data/cells.json`, read by the planner's own loader) on
//! the wire: their poses and scenes as a gRPC client sends them, for the end-to-end re-check
//! and the StreamCandidates bench.

use holoplan_planner::math::{Pose, Real};
use holoplan_proto::pb;
use nalgebra::{Translation3, UnitQuaternion, Vector3};

use super::cells;

/// A vector on the wire.
pub fn v3(v: &Vector3<Real>) -> pb::Vector3 {
    pb::Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

/// A BASE-frame pose on the wire.
pub fn pose_to_wire(p: &Pose) -> pb::Pose {
    let q = p.rotation.quaternion();
    pb::Pose {
        position_m: Some(v3(&p.translation.vector)),
        orientation: Some(pb::Quaternion {
            w: q.w,
            x: q.i,
            y: q.j,
            z: q.k,
        }),
        frame: pb::Frame::Base as i32,
    }
}

/// A wire pose back (its frame is taken as BASE).
pub fn pose_from_wire(p: &pb::Pose) -> Pose {
    let t = p.position_m.unwrap_or_default();
    let q = p.orientation.unwrap_or_default();
    Pose::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// A cell's scene on the wire: its boxes, bounds and margin.
pub fn scene_to_wire(cell: &cells::Cell) -> pb::Scene {
    use holoplan_planner::scene::ObjectShape;
    let obstacles = cell
        .scene
        .obstacles
        .iter()
        .map(|o| {
            let ObjectShape::Box { half_extents_m } = &o.shape else {
                panic!("{}: the cells hold boxes only", o.id)
            };
            pb::Obstacle {
                id: o.id.clone(),
                pose: Some(pose_to_wire(&o.base_from_object)),
                shape: Some(pb::obstacle::Shape::Box(pb::Box {
                    half_extents: Some(v3(half_extents_m)),
                })),
            }
        })
        .collect();
    let bounds = &cell.scene.bounds;
    pb::Scene {
        obstacles,
        protection_zones: vec![],
        bounds: Some(pb::Bounds {
            low_m: Some(v3(&bounds.low_m.coords)),
            high_m: Some(v3(&bounds.high_m.coords)),
        }),
        margin_m: Some(cell.scene.margin_m),
    }
}
