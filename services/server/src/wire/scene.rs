//! The scene on the wire and in the planner: [`scene_from_wire`] converts a client's scene
//! (WORLD or BASE poses, through the session's frames) into the planner's, checking every
//! field by its proto path against the limits; [`scene_field`] names a planner scene field by
//! its proto path, so a refusal of the planner reads as one of the server. What an absent field
//! means (the default bounds and margin) is here too.

use holoplan_planner::{
    math::Point,
    scene::{self, ObjectShape, Scene, SceneError, SceneField, SceneObject},
};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};

use crate::{error::ServiceError, frames::SessionFrames, limits::Limits};

/// Default workspace bounds of the tool point (m, base frame): the Gen3's reach box.
pub(crate) const DEFAULT_BOUNDS_LOW_M: [f64; 3] = [-1.0, -1.0, 0.0];
/// See [`DEFAULT_BOUNDS_LOW_M`].
pub(crate) const DEFAULT_BOUNDS_HIGH_M: [f64; 3] = [1.0, 1.0, 1.2];
/// Default safety margin around obstacles (m).
pub(crate) const DEFAULT_MARGIN_M: f64 = 0.05;

/// The scene of a new session: no obstacles, the default bounds and margin.
pub(crate) fn default_scene() -> Scene {
    Scene {
        obstacles: Vec::new(),
        protection_zones: Vec::new(),
        bounds: scene::Bounds {
            low_m: Point::from(DEFAULT_BOUNDS_LOW_M),
            high_m: Point::from(DEFAULT_BOUNDS_HIGH_M),
        },
        margin_m: DEFAULT_MARGIN_M,
    }
}

fn object_shape(
    path: &FieldPath,
    shape: Option<&pb::obstacle::Shape>,
) -> Result<ObjectShape, ServiceError> {
    use pb::obstacle::Shape;
    let Some(shape) = shape else {
        return Err(path
            .field("shape")
            .error("is required: one of box, sphere, cylinder, capsule")
            .into());
    };
    Ok(match shape {
        Shape::Box(b) => {
            let p = path.field("box").field("half_extents");
            let h = convert::required_vector3(&p, b.half_extents.as_ref())?;
            for (axis, v) in ["x", "y", "z"].iter().zip(h.iter()) {
                convert::positive(&p.field(axis), *v)?;
            }
            ObjectShape::Box { half_extents_m: h }
        }
        Shape::Sphere(s) => ObjectShape::Sphere {
            radius_m: convert::positive(&path.field("sphere").field("radius_m"), s.radius_m)?,
        },
        Shape::Cylinder(c) => ObjectShape::Cylinder {
            radius_m: convert::positive(&path.field("cylinder").field("radius_m"), c.radius_m)?,
            half_height_m: convert::positive(
                &path.field("cylinder").field("half_height_m"),
                c.half_height_m,
            )?,
        },
        Shape::Capsule(c) => ObjectShape::Capsule {
            radius_m: convert::positive(&path.field("capsule").field("radius_m"), c.radius_m)?,
            half_height_m: convert::non_negative(
                &path.field("capsule").field("half_height_m"),
                c.half_height_m,
            )?,
        },
    })
}

/// The protection-zone shape oneof has the same cases as the obstacle's.
fn zone_shape(shape: &pb::protection_zone::Shape) -> pb::obstacle::Shape {
    use pb::{obstacle::Shape as O, protection_zone::Shape as Z};
    match shape {
        Z::Box(b) => O::Box(*b),
        Z::Sphere(s) => O::Sphere(*s),
        Z::Cylinder(c) => O::Cylinder(*c),
        Z::Capsule(c) => O::Capsule(*c),
    }
}

fn scene_object(
    frames: &SessionFrames,
    path: &FieldPath,
    id: &str,
    pose: Option<&pb::Pose>,
    shape: Option<&pb::obstacle::Shape>,
    max_id_bytes: usize,
) -> Result<SceneObject, ServiceError> {
    if id.is_empty() {
        return Err(path.field("id").error("is required").into());
    }
    convert::short_string(&path.field("id"), id, max_id_bytes)?;
    let pose_path = path.field("pose");
    let framed = convert::required_pose(&pose_path, pose)?;
    Ok(SceneObject {
        id: id.to_owned(),
        base_from_object: frames.pose_in_base(&pose_path, &framed)?,
        shape: object_shape(path, shape)?,
    })
}

/// Converts a wire scene at `path` into the base frame, validated against the limits.
pub(crate) fn scene_from_wire(
    limits: &Limits,
    frames: &SessionFrames,
    path: &FieldPath,
    wire: &pb::Scene,
) -> Result<Scene, ServiceError> {
    let count = wire.obstacles.len() + wire.protection_zones.len();
    if count > limits.max_scene_objects {
        return Err(path
            .field("obstacles")
            .error(format!(
                "at most {} obstacles + protection zones allowed, got {count}",
                limits.max_scene_objects
            ))
            .into());
    }
    let mut obstacles = Vec::with_capacity(wire.obstacles.len());
    for (i, o) in wire.obstacles.iter().enumerate() {
        let p = path.field("obstacles").index(i);
        obstacles.push(scene_object(
            frames,
            &p,
            &o.id,
            o.pose.as_ref(),
            o.shape.as_ref(),
            128,
        )?);
    }
    let mut protection_zones = Vec::with_capacity(wire.protection_zones.len());
    for (i, z) in wire.protection_zones.iter().enumerate() {
        let p = path.field("protection_zones").index(i);
        let shape = z.shape.as_ref().map(zone_shape);
        protection_zones.push(scene_object(
            frames,
            &p,
            &z.id,
            z.pose.as_ref(),
            shape.as_ref(),
            128,
        )?);
    }
    let bounds = match &wire.bounds {
        None => default_scene().bounds,
        Some(b) => {
            let bp = path.field("bounds");
            let low = convert::required_vector3(&bp.field("low_m"), b.low_m.as_ref())?;
            let high = convert::required_vector3(&bp.field("high_m"), b.high_m.as_ref())?;
            for (axis, (l, h)) in ["x", "y", "z"].iter().zip(low.iter().zip(high.iter())) {
                if l >= h {
                    return Err(bp
                        .field("high_m")
                        .field(axis)
                        .error(format!("must be > low_m.{axis} ({l})"))
                        .into());
                }
            }
            scene::Bounds {
                low_m: Point::from(low),
                high_m: Point::from(high),
            }
        }
    };
    let margin_m = match wire.margin_m {
        None => DEFAULT_MARGIN_M,
        Some(m) => convert::in_range(&path.field("margin_m"), m, 0.0, 0.5)?,
    };
    let scene = Scene {
        obstacles,
        protection_zones,
        bounds,
        margin_m,
    };
    // What the conversion does not check itself (unique ids) the planner does.
    scene
        .validate(limits.max_scene_objects)
        .map_err(|e| scene_error(path, &e))?;
    Ok(scene)
}

/// A planner scene error as the client's field error, the scene at `path`.
pub(crate) fn scene_error(path: &FieldPath, e: &SceneError) -> ServiceError {
    scene_field(path, e.field()).error(e.rule()).into()
}

/// The proto path of planner scene field `field`, the scene at `path`. The planner names
/// fields as the domain does (`sphere.radius`, `margin`, `bounds.low.x`); the wire spells the
/// unit in the name (`radius_m`, `margin_m`, `low_m`), one rename per segment.
pub(crate) fn scene_field(path: &FieldPath, field: SceneField) -> FieldPath {
    match field {
        SceneField::Object { list, index, field } => {
            wire_segments(&path.field(&list.to_string()).index(index), field)
        }
        SceneField::Scene(field) => wire_segments(path, field),
        // The count is checked against the first list, as the server's own check does.
        SceneField::Objects => path.field("obstacles"),
    }
}

fn wire_segments(path: &FieldPath, domain: &str) -> FieldPath {
    domain.split('.').fold(path.clone(), |p, segment| {
        p.field(match segment {
            "position" => "position_m",
            "radius" => "radius_m",
            "half_height" => "half_height_m",
            "margin" => "margin_m",
            "low" => "low_m",
            "high" => "high_m",
            other => other,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_planner::{handedness::Handedness, scene::ObjectList};

    fn wire_path(field: SceneField) -> String {
        scene_field(&FieldPath::root().field("scene"), field).to_string()
    }

    #[test]
    fn planner_scene_fields_read_as_proto_paths() {
        let object = |list, field| SceneField::Object {
            list,
            index: 3,
            field,
        };
        // Each planner field with the proto path it reads as.
        let cases = [
            (
                object(ObjectList::Obstacles, "sphere.radius"),
                "scene.obstacles[3].sphere.radius_m",
            ),
            (
                object(ObjectList::ProtectionZones, "pose.position.y"),
                "scene.protection_zones[3].pose.position_m.y",
            ),
            (
                object(ObjectList::Obstacles, "box.half_extents.x"),
                "scene.obstacles[3].box.half_extents.x",
            ),
            (object(ObjectList::Obstacles, "id"), "scene.obstacles[3].id"),
            (SceneField::Scene("margin"), "scene.margin_m"),
            (SceneField::Scene("bounds.high.z"), "scene.bounds.high_m.z"),
            (SceneField::Objects, "scene.obstacles"),
        ];
        for (field, path) in cases {
            assert_eq!(wire_path(field), path);
        }
    }

    #[test]
    fn a_duplicate_id_is_refused_by_its_proto_path() {
        let frames = SessionFrames::new(Handedness::default(), None, "CREATED");
        let sphere = |id: &str| pb::Obstacle {
            id: id.into(),
            pose: Some(pb::Pose {
                position_m: Some(pb::Vector3 {
                    x: 0.5,
                    y: 0.0,
                    z: 0.5,
                }),
                ..Default::default()
            }),
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere { radius_m: 0.1 })),
        };
        let wire = pb::Scene {
            obstacles: vec![sphere("a"), sphere("a")],
            ..Default::default()
        };
        let e = scene_from_wire(
            &Limits::default(),
            &frames,
            &FieldPath::root().field("scene"),
            &wire,
        )
        .unwrap_err();
        let ServiceError::InvalidArgument(convert::FieldError { path, rule }) = e else {
            panic!("not a field error: {e:?}");
        };
        assert_eq!(path, "scene.obstacles[1].id");
        assert_eq!(rule, "must be unique");
    }
}
