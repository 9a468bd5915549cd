//! Foxglove views of a session: wire-compatible `foxglove.SceneUpdate` / `foxglove.FrameTransform`
//! (same package, names and field numbers as Foxglove's published schemas; fields holoplan never
//! sets are left out), their self-contained FileDescriptorSet (the schema data of the Foxglove
//! channels), and small builders for paths, obstacles and frames.
//!
//! Builders take positions in metres and Hamilton quaternions as `[w, x, y, z]` (the project's
//! convention); Foxglove's `Quaternion` stores x, y, z, w.

#![allow(missing_docs)] // generated message code

include!(concat!(env!("OUT_DIR"), "/foxglove.rs"));

pub(crate) const DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/foxglove_descriptor.bin"));

/// The Foxglove schemas' encoded FileDescriptorSet (google/protobuf timestamp and duration
/// included), without source info.
pub fn descriptor_set() -> Vec<u8> {
    // The build script's set always decodes; fall back to it unchanged rather than panic.
    crate::contract::strip_source_info(DESCRIPTOR_SET).unwrap_or_else(|_| DESCRIPTOR_SET.to_vec())
}

/// A timestamp from nanoseconds on the recording's clock.
pub fn timestamp(time_ns: u64) -> prost_types::Timestamp {
    let seconds = time_ns / 1_000_000_000;
    prost_types::Timestamp {
        seconds: i64::try_from(seconds).unwrap_or(i64::MAX),
        nanos: (time_ns % 1_000_000_000) as i32,
    }
}

/// An RGBA colour, channels in [0, 1].
pub fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A pose from a position (m) and a Hamilton quaternion `[w, x, y, z]`.
pub fn pose(position_m: [f64; 3], orientation_wxyz: [f64; 4]) -> Pose {
    Pose {
        position: Some(vector3(position_m)),
        orientation: Some(quaternion(orientation_wxyz)),
    }
}

fn vector3([x, y, z]: [f64; 3]) -> Vector3 {
    Vector3 { x, y, z }
}

fn quaternion([w, x, y, z]: [f64; 4]) -> Quaternion {
    Quaternion { x, y, z, w }
}

const IDENTITY_WXYZ: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

/// A scene update adding or replacing `entities`.
pub fn scene_update(entities: impl IntoIterator<Item = SceneEntity>) -> SceneUpdate {
    SceneUpdate {
        deletions: Vec::new(),
        entities: entities.into_iter().collect(),
    }
}

/// A scene update deleting every entity on the topic published before `time_ns`.
pub fn scene_clear(time_ns: u64) -> SceneUpdate {
    SceneUpdate {
        deletions: vec![SceneEntityDeletion {
            timestamp: Some(timestamp(time_ns)),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }],
        entities: Vec::new(),
    }
}

/// An empty entity `id` in `frame_id` at `time_ns`; push primitives into it.
pub fn entity(id: impl Into<String>, frame_id: impl Into<String>, time_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(time_ns)),
        frame_id: frame_id.into(),
        id: id.into(),
        ..SceneEntity::default()
    }
}

/// A path drawn as a line strip through `points_m`, `thickness_m` wide.
pub fn line_strip(points_m: &[[f64; 3]], thickness_m: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: Some(pose([0.0; 3], IDENTITY_WXYZ)),
        thickness: thickness_m,
        scale_invariant: false,
        points: points_m
            .iter()
            .map(|&[x, y, z]| Point3 { x, y, z })
            .collect(),
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// A box obstacle from its centre pose and half extents (m), as planning scenes give boxes.
pub fn cuboid(
    center_m: [f64; 3],
    orientation_wxyz: [f64; 4],
    half_extents_m: [f64; 3],
    color: Color,
) -> CubePrimitive {
    CubePrimitive {
        pose: Some(pose(center_m, orientation_wxyz)),
        size: Some(vector3(half_extents_m.map(|h| 2.0 * h))),
        color: Some(color),
    }
}

/// A sphere obstacle from its centre and radius (m).
pub fn sphere(center_m: [f64; 3], radius_m: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(pose(center_m, IDENTITY_WXYZ)),
        size: Some(vector3([2.0 * radius_m; 3])),
        color: Some(color),
    }
}

/// A cylinder obstacle along its pose's z axis, from radius and full height (m).
pub fn cylinder(
    center_m: [f64; 3],
    orientation_wxyz: [f64; 4],
    radius_m: f64,
    height_m: f64,
    color: Color,
) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: Some(pose(center_m, orientation_wxyz)),
        size: Some(vector3([2.0 * radius_m, 2.0 * radius_m, height_m])),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    }
}

/// The pose of `child` in `parent` at `time_ns`: translation (m), Hamilton rotation `[w, x, y, z]`.
pub fn frame_transform(
    parent: impl Into<String>,
    child: impl Into<String>,
    translation_m: [f64; 3],
    rotation_wxyz: [f64; 4],
    time_ns: u64,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(time_ns)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(vector3(translation_m)),
        rotation: Some(quaternion(rotation_wxyz)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;
    use prost_reflect::{DescriptorPool, DynamicMessage, Value};

    #[test]
    fn descriptor_set_is_self_contained_and_matches_foxglove_numbers() {
        let pool = DescriptorPool::decode(descriptor_set().as_slice()).unwrap();
        let files: Vec<_> = pool.files().map(|f| f.name().to_owned()).collect();
        assert!(
            files.iter().any(|f| f == "google/protobuf/timestamp.proto"),
            "{files:?}"
        );
        assert!(
            files.iter().any(|f| f == "google/protobuf/duration.proto"),
            "{files:?}"
        );
        let number = |msg: &str, field: &str| {
            pool.get_message_by_name(msg)
                .unwrap()
                .get_field_by_name(field)
                .unwrap()
                .number()
        };
        // Foxglove's published numbers.
        assert_eq!(number("foxglove.SceneUpdate", "entities"), 2);
        assert_eq!(number("foxglove.SceneEntity", "cubes"), 8);
        assert_eq!(number("foxglove.SceneEntity", "lines"), 11);
        assert_eq!(number("foxglove.LinePrimitive", "points"), 5);
        assert_eq!(number("foxglove.CylinderPrimitive", "color"), 5);
        assert_eq!(number("foxglove.FrameTransform", "rotation"), 5);
        assert_eq!(number("foxglove.Quaternion", "w"), 4);
        assert!(
            pool.files()
                .all(|f| f.file_descriptor_proto().source_code_info.is_none())
        );
    }

    #[test]
    fn builders_fill_foxglove_fields() {
        let mut e = entity("obstacles", "base_link", 1_500_000_001);
        e.cubes.push(cuboid(
            [1.0, 0.0, 0.5],
            IDENTITY_WXYZ,
            [0.1, 0.2, 0.3],
            color(1.0, 0.0, 0.0, 1.0),
        ));
        e.spheres
            .push(sphere([0.0, 1.0, 0.0], 0.25, color(0.0, 1.0, 0.0, 1.0)));
        e.cylinders.push(cylinder(
            [0.0; 3],
            IDENTITY_WXYZ,
            0.05,
            0.4,
            color(0.0, 0.0, 1.0, 1.0),
        ));
        e.lines.push(line_strip(
            &[[0.0; 3], [1.0, 1.0, 1.0]],
            0.01,
            color(1.0, 1.0, 1.0, 1.0),
        ));
        let update = scene_update([e]);
        let bytes = update.encode_to_vec();
        let pool = DescriptorPool::decode(descriptor_set().as_slice()).unwrap();
        let msg = DynamicMessage::decode(
            pool.get_message_by_name("foxglove.SceneUpdate").unwrap(),
            bytes.as_slice(),
        )
        .unwrap();
        let entities = msg.get_field_by_name("entities").unwrap();
        let Value::List(entities) = &*entities else {
            panic!()
        };
        let Value::Message(entity) = &entities[0] else {
            panic!()
        };
        let ts = entity.get_field_by_name("timestamp").unwrap();
        let Value::Message(ts) = &*ts else { panic!() };
        assert_eq!(ts.get_field_by_name("seconds").unwrap().as_i64(), Some(1));
        assert_eq!(
            ts.get_field_by_name("nanos").unwrap().as_i32(),
            Some(500_000_001)
        );
        let cube = &update.entities[0].cubes[0];
        assert_eq!(
            cube.size,
            Some(Vector3 {
                x: 0.2,
                y: 0.4,
                z: 0.6
            })
        );
        assert_eq!(
            update.entities[0].spheres[0].size.as_ref().map(|s| s.x),
            Some(0.5)
        );
        assert_eq!(
            update.entities[0].cylinders[0]
                .size
                .as_ref()
                .map(|s| (s.x, s.z)),
            Some((0.1, 0.4))
        );
        let tf = frame_transform(
            "world",
            "base_link",
            [1.0, 2.0, 3.0],
            [0.5, 0.1, 0.2, 0.3],
            7,
        );
        assert_eq!(
            tf.rotation,
            Some(Quaternion {
                x: 0.1,
                y: 0.2,
                z: 0.3,
                w: 0.5
            })
        );
        assert_eq!(
            scene_clear(3).deletions[0].r#type,
            scene_entity_deletion::Type::All as i32
        );
    }
}
