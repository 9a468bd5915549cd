//! The Foxglove view of a session (`/foxglove/scene`, `/foxglove/tf`), built from plain session
//! data: the scene (obstacles grey, protection zones translucent red), the current plan's
//! candidate paths as line strips (the selected one green and thicker) in `base_link`, and the
//! calibration as the transform `world -> base_link`. Never read back by replay.

use holoplan_planner::{
    math::Pose,
    scene::{ObjectShape, Scene, SceneObject},
};
use holoplan_recorder::foxglove::{self, Color, SceneEntity, SceneUpdate};

use crate::stored::StoredCandidate;

/// The frame scene entities are drawn in.
pub(crate) const BASE_FRAME: &str = "base_link";
/// The headset's world frame.
pub(crate) const WORLD_FRAME: &str = "world";
/// The tool frame's name (the URDF's tip frame).
pub(crate) const TOOL_FRAME: &str = "tool_frame";

fn obstacle_color() -> Color {
    foxglove::color(0.55, 0.55, 0.6, 0.9)
}

fn zone_color() -> Color {
    foxglove::color(0.9, 0.1, 0.1, 0.3)
}

fn candidate_color(selected: bool) -> Color {
    if selected {
        foxglove::color(0.1, 0.85, 0.2, 1.0)
    } else {
        foxglove::color(0.2, 0.5, 1.0, 0.6)
    }
}

fn wxyz(pose: &Pose) -> [f64; 4] {
    let q = pose.rotation.quaternion();
    [q.w, q.i, q.j, q.k]
}

fn xyz(pose: &Pose) -> [f64; 3] {
    let t = pose.translation.vector;
    [t.x, t.y, t.z]
}

fn draw(entity: &mut SceneEntity, object: &SceneObject, color: Color) {
    let pose = &object.base_from_object;
    match object.shape {
        ObjectShape::Box { half_extents_m: h } => {
            entity.cubes.push(foxglove::cuboid(
                xyz(pose),
                wxyz(pose),
                [h.x, h.y, h.z],
                color,
            ));
        }
        ObjectShape::Sphere { radius_m } => {
            entity
                .spheres
                .push(foxglove::sphere(xyz(pose), radius_m, color));
        }
        ObjectShape::Cylinder {
            radius_m,
            half_height_m,
        }
        | ObjectShape::Capsule {
            radius_m,
            half_height_m,
        } => {
            entity.cylinders.push(foxglove::cylinder(
                xyz(pose),
                wxyz(pose),
                radius_m,
                2.0 * half_height_m,
                color,
            ));
            // A capsule is that cylinder with a ball at each end of its core segment.
            if let ObjectShape::Capsule { .. } = object.shape {
                for sign in [-1.0, 1.0] {
                    let end =
                        pose * holoplan_planner::math::Point::new(0.0, 0.0, sign * half_height_m);
                    entity
                        .spheres
                        .push(foxglove::sphere([end.x, end.y, end.z], radius_m, color));
                }
            }
        }
    }
}

/// The scene update showing `scene` and `candidates` (`selected` highlighted) at `time_ns`. It
/// first deletes everything drawn before, so an older plan's paths do not linger.
pub(crate) fn scene_update(
    time_ns: u64,
    scene: &Scene,
    candidates: &[StoredCandidate],
    selected: Option<&str>,
) -> SceneUpdate {
    let mut obstacles = foxglove::entity("obstacles", BASE_FRAME, time_ns);
    for object in &scene.obstacles {
        draw(&mut obstacles, object, obstacle_color());
    }
    let mut zones = foxglove::entity("protection_zones", BASE_FRAME, time_ns);
    for object in &scene.protection_zones {
        draw(&mut zones, object, zone_color());
    }
    let paths = candidates.iter().filter(|c| !c.path.is_empty()).map(|c| {
        let is_selected = selected == Some(c.id.as_str());
        let points: Vec<[f64; 3]> = c.path.iter().map(|p| xyz(&p.base_from_tool)).collect();
        let mut entity = foxglove::entity(format!("candidate/{}", c.id), BASE_FRAME, time_ns);
        let thickness_m = if is_selected { 0.012 } else { 0.005 };
        entity.lines.push(foxglove::line_strip(
            &points,
            thickness_m,
            candidate_color(is_selected),
        ));
        entity
    });
    let entities: Vec<SceneEntity> = [obstacles, zones].into_iter().chain(paths).collect();
    SceneUpdate {
        deletions: foxglove::scene_clear(time_ns).deletions,
        entities,
    }
}

/// The transform `world -> base_link` of a calibration (`base_from_world`) at `time_ns`:
/// Foxglove wants the child's pose in the parent, i.e. `world_from_base`.
pub(crate) fn calibration_transform(
    time_ns: u64,
    base_from_world: &Pose,
) -> foxglove::FrameTransform {
    let world_from_base = base_from_world.inverse();
    foxglove::frame_transform(
        WORLD_FRAME,
        BASE_FRAME,
        xyz(&world_from_base),
        wxyz(&world_from_base),
        time_ns,
    )
}

/// The transform `base_link -> tool_frame` of a tool pose (`base_from_tool`) at `time_ns`.
pub(crate) fn tool_transform(time_ns: u64, base_from_tool: &Pose) -> foxglove::FrameTransform {
    foxglove::frame_transform(
        BASE_FRAME,
        TOOL_FRAME,
        xyz(base_from_tool),
        wxyz(base_from_tool),
        time_ns,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_planner::math::{Point, Vec3};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    #[test]
    fn draws_every_shape_and_highlights_the_selection() {
        let at =
            |x| Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity());
        let object = |id: &str, x, shape| SceneObject {
            id: id.into(),
            base_from_object: at(x),
            shape,
        };
        let scene = Scene {
            obstacles: vec![
                object(
                    "box",
                    0.5,
                    ObjectShape::Box {
                        half_extents_m: Vec3::new(0.1, 0.2, 0.3),
                    },
                ),
                object("ball", 0.6, ObjectShape::Sphere { radius_m: 0.05 }),
                object(
                    "pill",
                    0.7,
                    ObjectShape::Capsule {
                        radius_m: 0.02,
                        half_height_m: 0.1,
                    },
                ),
            ],
            protection_zones: vec![object(
                "zone",
                -0.5,
                ObjectShape::Cylinder {
                    radius_m: 0.2,
                    half_height_m: 0.5,
                },
            )],
            bounds: holoplan_planner::scene::Bounds {
                low_m: Point::new(-1.0, -1.0, 0.0),
                high_m: Point::new(1.0, 1.0, 1.0),
            },
            margin_m: 0.01,
        };
        let update = scene_update(5, &scene, &[], None);
        assert_eq!(update.deletions.len(), 1);
        let obstacles = &update.entities[0];
        assert_eq!(obstacles.cubes.len(), 1);
        assert_eq!(obstacles.cubes[0].size.as_ref().map(|s| s.y), Some(0.4));
        assert_eq!(
            obstacles.spheres.len(),
            3,
            "a ball and the capsule's two ends"
        );
        assert_eq!(obstacles.cylinders.len(), 1);
        let zones = &update.entities[1];
        assert_eq!(zones.cylinders[0].size.as_ref().map(|s| s.z), Some(1.0));
        assert!(
            zones.cylinders[0]
                .color
                .as_ref()
                .is_some_and(|c| c.r > 0.8 && c.a < 0.5)
        );
        assert_eq!(update.entities.len(), 2, "no candidates, no paths");
    }

    #[test]
    fn the_tool_transform_is_the_tool_pose_in_base() {
        let base_from_tool = Isometry3::from_parts(
            Translation3::new(0.5, -0.1, 0.3),
            UnitQuaternion::from_euler_angles(0.0, 1.0, 0.0),
        );
        let t = tool_transform(42, &base_from_tool);
        assert_eq!(t.parent_frame_id, BASE_FRAME);
        assert_eq!(t.child_frame_id, TOOL_FRAME);
        let v = t.translation.unwrap();
        assert_eq!([v.x, v.y, v.z], [0.5, -0.1, 0.3]);
        let q = t.rotation.unwrap();
        let r = base_from_tool.rotation.quaternion();
        assert_eq!([q.w, q.x, q.y, q.z], [r.w, r.i, r.j, r.k]);
    }

    #[test]
    fn the_calibration_transform_is_the_base_pose_in_world() {
        let base_from_world = Isometry3::from_parts(
            Translation3::new(0.5, 0.1, 0.05),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let tf = calibration_transform(3, &base_from_world);
        assert_eq!(tf.parent_frame_id, "world");
        assert_eq!(tf.child_frame_id, "base_link");
        let t = tf.translation.unwrap();
        // world_from_base maps the base origin to where base_from_world sends to the origin.
        let origin = base_from_world * Point::new(t.x, t.y, t.z);
        assert!(origin.coords.norm() < 1e-12, "{origin:?}");
    }
}
