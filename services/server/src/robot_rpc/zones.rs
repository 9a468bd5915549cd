//! The session's protection zones as zones the robot enforces itself
//! ([`holoplan_kortex::RobotDriver::sync_protection_zones`]), installed before every Execute:
//! holoplan checks each trajectory against the zones before it sends it, and a Kortex arm then
//! also stops on its own if anything (a fault, a bug, a jog from the pendant) takes it into one.
//!
//! Contract: one robot zone per session zone, in the session's order, named after the zone id,
//! in the base frame. Kortex has boxes, spheres and cylinders; a capsule becomes the cylinder
//! that encloses it (radius r, height 2h + 2r), so the robot's zone is never smaller than ours.
//! Kortex's `ZoneShape.origin` is taken as the shape's centre (the protocol notes do not say).

use holoplan_kortex::{ProtectionZone, ZoneShape};
use holoplan_planner::scene::{ObjectShape, Scene};

/// The robot zones of `scene`'s protection zones.
pub(crate) fn robot_zones(scene: &Scene) -> Vec<ProtectionZone> {
    scene
        .protection_zones
        .iter()
        .map(|zone| {
            let shape = match zone.shape {
                ObjectShape::Box { half_extents_m: h } => ZoneShape::Box {
                    size_m: [2.0 * h.x, 2.0 * h.y, 2.0 * h.z],
                },
                ObjectShape::Sphere { radius_m } => ZoneShape::Sphere { radius_m },
                ObjectShape::Cylinder {
                    radius_m,
                    half_height_m,
                } => ZoneShape::Cylinder {
                    radius_m,
                    height_m: 2.0 * half_height_m,
                },
                ObjectShape::Capsule {
                    radius_m,
                    half_height_m,
                } => ZoneShape::Cylinder {
                    radius_m,
                    height_m: 2.0 * (half_height_m + radius_m),
                },
            };
            let t = zone.base_from_object.translation.vector;
            let r = zone.base_from_object.rotation.to_rotation_matrix();
            let m = r.matrix();
            ProtectionZone {
                name: zone.id.clone(),
                enabled: true,
                shape,
                base_from_zone_origin_m: [t.x, t.y, t.z],
                base_from_zone_rotation: [
                    [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                    [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                    [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
                ],
                envelope_thickness_m: 0.0,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_planner::math::{Point, Pose, Vec3};
    use holoplan_planner::scene::{Bounds, SceneObject};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn zone(id: &str, pose: Pose, shape: ObjectShape) -> SceneObject {
        SceneObject {
            id: id.to_owned(),
            base_from_object: pose,
            shape,
        }
    }

    #[test]
    fn every_shape_becomes_a_robot_zone_at_least_as_large() {
        let turned = Isometry3::from_parts(
            Translation3::new(0.4, -0.2, 0.1),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let scene = Scene {
            obstacles: vec![zone(
                "not a zone",
                Pose::identity(),
                ObjectShape::Sphere { radius_m: 0.1 },
            )],
            protection_zones: vec![
                zone(
                    "table",
                    turned,
                    ObjectShape::Box {
                        half_extents_m: Vec3::new(0.5, 0.25, 0.05),
                    },
                ),
                zone(
                    "head",
                    Pose::translation(0.0, 0.5, 0.6),
                    ObjectShape::Sphere { radius_m: 0.2 },
                ),
                zone(
                    "post",
                    Pose::identity(),
                    ObjectShape::Cylinder {
                        radius_m: 0.05,
                        half_height_m: 0.3,
                    },
                ),
                zone(
                    "arm",
                    Pose::identity(),
                    ObjectShape::Capsule {
                        radius_m: 0.125,
                        half_height_m: 0.25,
                    },
                ),
            ],
            bounds: Bounds {
                low_m: Point::new(-1.0, -1.0, 0.0),
                high_m: Point::new(1.0, 1.0, 1.0),
            },
            margin_m: 0.0,
        };
        let zones = robot_zones(&scene);
        let names: Vec<_> = zones.iter().map(|z| z.name.as_str()).collect();
        assert_eq!(names, ["table", "head", "post", "arm"]);
        assert_eq!(
            zones[0].shape,
            ZoneShape::Box {
                size_m: [1.0, 0.5, 0.1]
            }
        );
        assert_eq!(zones[0].base_from_zone_origin_m, [0.4, -0.2, 0.1]);
        // A quarter turn about z: the zone's x axis is the base's y axis.
        let rows = zones[0].base_from_zone_rotation;
        assert!((rows[0][1] + 1.0).abs() < 1e-12 && (rows[1][0] - 1.0).abs() < 1e-12);
        assert_eq!(zones[1].shape, ZoneShape::Sphere { radius_m: 0.2 });
        assert_eq!(
            zones[2].shape,
            ZoneShape::Cylinder {
                radius_m: 0.05,
                height_m: 0.6
            }
        );
        // The capsule's enclosing cylinder: caps included.
        assert_eq!(
            zones[3].shape,
            ZoneShape::Cylinder {
                radius_m: 0.125,
                height_m: 0.75
            }
        );
        assert!(zones.iter().all(|z| z.enabled));
    }
}
