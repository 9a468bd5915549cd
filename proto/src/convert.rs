//! Wire -> domain conversions that validate as they go.
//!
//! Every failure is a [`FieldError`] naming the field by its proto path from the request root
//! and the rule it broke, e.g. `scene.obstacles[3].box.half_extents.x: must be > 0`. The server
//! turns it into INVALID_ARGUMENT with a `BadRequest` field violation, so a grpcurl user sees what
//! is wrong and where. Nothing here panics on client data.

use std::fmt;

use holoplan_math::{self as math, Pose, QuaternionError, Real, Vec3};
use nalgebra::UnitQuaternion;

use crate::pb;

/// A proto field path under construction, from the request root: `scene.obstacles[3].box`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FieldPath(String);

impl FieldPath {
    /// The request root.
    pub fn root() -> Self {
        Self(String::new())
    }

    /// The path of a sub-field.
    pub fn field(&self, name: &str) -> Self {
        if self.0.is_empty() {
            Self(name.to_owned())
        } else {
            Self(format!("{}.{name}", self.0))
        }
    }

    /// The path of element `index` of this repeated field.
    pub fn index(&self, index: usize) -> Self {
        Self(format!("{}[{index}]", self.0))
    }

    /// An error at this path.
    pub fn error(&self, rule: impl Into<String>) -> FieldError {
        FieldError {
            path: self.0.clone(),
            rule: rule.into(),
        }
    }

    /// The path as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A request field that is malformed, out of range, or over a limit.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {rule}")]
pub struct FieldError {
    /// Proto path of the field from the request root.
    pub path: String,
    /// The rule it broke, phrased as what it must be.
    pub rule: String,
}

/// Result of a conversion.
pub type Result<T> = std::result::Result<T, FieldError>;

/// A value that must be finite.
pub fn finite(path: &FieldPath, value: Real) -> Result<Real> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(path.error("must be finite"))
    }
}

/// A value that must be finite and > 0.
pub fn positive(path: &FieldPath, value: Real) -> Result<Real> {
    let v = finite(path, value)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(path.error("must be > 0"))
    }
}

/// A value that must be finite and >= 0.
pub fn non_negative(path: &FieldPath, value: Real) -> Result<Real> {
    let v = finite(path, value)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(path.error("must be >= 0"))
    }
}

/// A value that must lie in `[low, high]`.
pub fn in_range(path: &FieldPath, value: Real, low: Real, high: Real) -> Result<Real> {
    let v = finite(path, value)?;
    if (low..=high).contains(&v) {
        Ok(v)
    } else {
        Err(path.error(format!("must be in [{low}, {high}]")))
    }
}

/// A count (of a repeated field, a budget) that must not exceed `limit`.
pub fn at_most(path: &FieldPath, count: usize, limit: usize) -> Result<()> {
    if count <= limit {
        Ok(())
    } else {
        Err(path.error(format!("at most {limit} allowed, got {count}")))
    }
}

/// A string that must not exceed `limit` bytes.
pub fn short_string(path: &FieldPath, value: &str, limit: usize) -> Result<()> {
    if value.len() <= limit {
        Ok(())
    } else {
        Err(path.error(format!(
            "must be at most {limit} bytes, got {}",
            value.len()
        )))
    }
}

/// A required message field.
pub fn required<'a, T>(path: &FieldPath, value: Option<&'a T>) -> Result<&'a T> {
    value.ok_or_else(|| path.error("is required"))
}

/// A vector whose components must be finite.
pub fn vector3(path: &FieldPath, value: &pb::Vector3) -> Result<Vec3> {
    Ok(Vec3::new(
        finite(&path.field("x"), value.x)?,
        finite(&path.field("y"), value.y)?,
        finite(&path.field("z"), value.z)?,
    ))
}

/// A required vector.
pub fn required_vector3(path: &FieldPath, value: Option<&pb::Vector3>) -> Result<Vec3> {
    vector3(path, required(path, value)?)
}

/// A quaternion, normalised; absent means the identity.
pub fn quaternion(
    path: &FieldPath,
    value: Option<&pb::Quaternion>,
) -> Result<UnitQuaternion<Real>> {
    let Some(q) = value else {
        return Ok(UnitQuaternion::identity());
    };
    math::unit_quaternion_wxyz(q.w, q.x, q.y, q.z).map_err(|e| match e {
        QuaternionError::NonFinite => path.error("components must be finite"),
        QuaternionError::Zero => path.error("must not be zero (w, x, y, z all 0)"),
        QuaternionError::NotUnit { norm, tolerance } => path.error(format!(
            "must have norm 1 within {tolerance} (got {norm}); order is w, x, y, z"
        )),
    })
}

/// Which frame a pose is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseFrame {
    /// The robot base f_0.
    Base,
    /// The headset world f_w.
    World,
}

/// A validated pose as the client sent it, in the client's coordinates of its frame (the server
/// maps WORLD poses through the session's handedness and calibration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramedPose {
    /// The frame it is expressed in.
    pub frame: PoseFrame,
    /// The pose, in that frame's (client) coordinates.
    pub pose: Pose,
}

/// A frame enum value.
pub fn frame(path: &FieldPath, value: i32) -> Result<PoseFrame> {
    match pb::Frame::try_from(value) {
        Ok(pb::Frame::Base) => Ok(PoseFrame::Base),
        Ok(pb::Frame::World) => Ok(PoseFrame::World),
        Err(_) => Err(path.error(format!("unknown frame {value} (BASE or WORLD)"))),
    }
}

/// A pose: position required, orientation optional (identity).
pub fn pose(path: &FieldPath, value: &pb::Pose) -> Result<FramedPose> {
    let position = required_vector3(&path.field("position_m"), value.position_m.as_ref())?;
    let rotation = quaternion(&path.field("orientation"), value.orientation.as_ref())?;
    Ok(FramedPose {
        frame: frame(&path.field("frame"), value.frame)?,
        pose: math::pose_from_parts(position, rotation),
    })
}

/// A required pose.
pub fn required_pose(path: &FieldPath, value: Option<&pb::Pose>) -> Result<FramedPose> {
    pose(path, required(path, value)?)
}

/// The wire form of a base-frame pose (orientation with w >= 0).
pub fn pose_to_wire(pose: &Pose, frame: pb::Frame) -> pb::Pose {
    let t = pose.translation.vector;
    let [w, x, y, z] = math::wxyz_canonical(&pose.rotation);
    pb::Pose {
        position_m: Some(pb::Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        orientation: Some(pb::Quaternion { w, x, y, z }),
        frame: frame as i32,
    }
}

/// The wire form of a vector.
pub fn vector3_to_wire(v: &Vec3) -> pb::Vector3 {
    pb::Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_compose_like_proto_paths() {
        let p = FieldPath::root()
            .field("scene")
            .field("obstacles")
            .index(3)
            .field("box")
            .field("half_extents")
            .field("x");
        assert_eq!(
            p.error("must be > 0").to_string(),
            "scene.obstacles[3].box.half_extents.x: must be > 0"
        );
    }

    #[test]
    fn pose_requires_position_and_checks_the_quaternion() {
        let root = FieldPath::root().field("goal");
        let missing = pb::Pose::default();
        assert_eq!(pose(&root, &missing).unwrap_err().path, "goal.position_m");
        let zero_q = pb::Pose {
            position_m: Some(pb::Vector3::default()),
            orientation: Some(pb::Quaternion::default()),
            frame: 0,
        };
        let e = pose(&root, &zero_q).unwrap_err();
        assert_eq!(e.path, "goal.orientation");
        assert!(e.rule.contains("zero"));
        let nan = pb::Pose {
            position_m: Some(pb::Vector3 {
                x: f64::NAN,
                y: 0.0,
                z: 0.0,
            }),
            ..Default::default()
        };
        assert_eq!(pose(&root, &nan).unwrap_err().path, "goal.position_m.x");
        let bad_frame = pb::Pose {
            position_m: Some(pb::Vector3::default()),
            frame: 7,
            ..Default::default()
        };
        assert_eq!(pose(&root, &bad_frame).unwrap_err().path, "goal.frame");
    }

    #[test]
    fn absent_orientation_is_identity_and_round_trips() {
        let wire = pb::Pose {
            position_m: Some(pb::Vector3 {
                x: 0.1,
                y: -0.2,
                z: 0.3,
            }),
            orientation: None,
            frame: pb::Frame::World as i32,
        };
        let p = pose(&FieldPath::root(), &wire).unwrap();
        assert_eq!(p.frame, PoseFrame::World);
        assert_eq!(p.pose.rotation, UnitQuaternion::identity());
        let back = pose_to_wire(&p.pose, pb::Frame::World);
        assert_eq!(back.position_m, wire.position_m);
    }

    #[test]
    fn limits_name_the_limit() {
        let e = at_most(&FieldPath::root().field("vias"), 17, 16).unwrap_err();
        assert_eq!(e.to_string(), "vias: at most 16 allowed, got 17");
        assert!(at_most(&FieldPath::root().field("vias"), 16, 16).is_ok());
    }
}
