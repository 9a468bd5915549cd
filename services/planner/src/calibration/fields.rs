//! What the values of a calibration or accuracy pair must be, and which field broke the rule.
//!
//! Contract: [`check_point`], [`check_pose`] and [`check_weight`] accept finite values within
//! [`MAX_COORDINATE_M`] (weights: finite and > 0, rotations: quaternions of norm 1 within
//! [`QUATERNION_NORM_TOLERANCE`]) and otherwise name the first failing component, x before y
//! before z before the rotation. A refused field is a [`PairField`]: which part of the pair and
//! which component, never a string, so the server maps it to its own field path. Its
//! `Display` is the planner's name (`world_m.x`, `base_from_x.rotation`).

use std::fmt;

use crate::math::{Point, Pose, QUATERNION_NORM_TOLERANCE, Real};

/// Largest accepted coordinate magnitude (m). A headset world spans metres; anything beyond this
/// is a unit or serialisation bug, and bounding it keeps every squared sum finite.
pub const MAX_COORDINATE_M: Real = 1.0e4;

/// What is wrong with a value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Problem {
    /// NaN or infinite.
    NonFinite,
    /// Must be > 0.
    NotPositive,
    /// Outside `[min, max]`.
    OutOfRange {
        /// Smallest allowed value.
        min: Real,
        /// Largest allowed value.
        max: Real,
    },
    /// A rotation whose quaternion is not of norm 1 (within
    /// [`QUATERNION_NORM_TOLERANCE`]).
    NotUnitQuaternion {
        /// The norm found.
        norm: Real,
    },
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite => f.write_str("must be finite"),
            Self::NotPositive => f.write_str("must be > 0"),
            Self::OutOfRange { min, max } => write!(f, "must be within [{min}, {max}]"),
            Self::NotUnitQuaternion { norm } => write!(
                f,
                "must be a unit quaternion (norm {norm}, tolerance {QUATERNION_NORM_TOLERANCE})"
            ),
        }
    }
}

/// The part of a pair a value belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairPart {
    /// A point pair's or pose pair's weight.
    Weight,
    /// A point pair's point in the world (`world_m`).
    WorldPoint,
    /// A point pair's point in the base (`base_m`).
    BasePoint,
    /// A pose pair's pose in the world (`world_from_x`).
    WorldPose,
    /// A pose pair's pose in the base (`base_from_x`).
    BasePose,
    /// An accuracy pair's hologram tool pose (`base_from_hologram_tool`).
    HologramToolPose,
    /// An accuracy pair's reached tool pose (`base_from_robot_tool`).
    RobotToolPose,
}

impl PairPart {
    /// The planner's name of the part.
    pub fn planner_name(self) -> &'static str {
        match self {
            Self::Weight => "weight",
            Self::WorldPoint => "world_m",
            Self::BasePoint => "base_m",
            Self::WorldPose => "world_from_x",
            Self::BasePose => "base_from_x",
            Self::HologramToolPose => "base_from_hologram_tool",
            Self::RobotToolPose => "base_from_robot_tool",
        }
    }

    /// True for the parts that are poses (their coordinates sit under a translation).
    pub fn is_pose(self) -> bool {
        matches!(
            self,
            Self::WorldPose | Self::BasePose | Self::HologramToolPose | Self::RobotToolPose
        )
    }
}

/// The component of a point or pose a value is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Component {
    /// The x coordinate (m).
    X,
    /// The y coordinate (m).
    Y,
    /// The z coordinate (m).
    Z,
    /// A pose's rotation.
    Rotation,
}

impl Component {
    /// `x`, `y`, `z` or `rotation`.
    pub fn name(self) -> &'static str {
        match self {
            Self::X => "x",
            Self::Y => "y",
            Self::Z => "z",
            Self::Rotation => "rotation",
        }
    }
}

/// A refused field inside one pair: its part and, for points and poses, the component.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PairField {
    /// Which part of the pair.
    pub part: PairPart,
    /// Which component; `None` for the weight.
    pub component: Option<Component>,
}

impl PairField {
    /// The weight.
    pub const WEIGHT: PairField = PairField {
        part: PairPart::Weight,
        component: None,
    };

    /// Component `component` of `part`.
    pub fn of(part: PairPart, component: Component) -> Self {
        PairField {
            part,
            component: Some(component),
        }
    }
}

impl fmt::Display for PairField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.part.planner_name())?;
        match self.component {
            None => Ok(()),
            Some(Component::Rotation) => f.write_str(".rotation"),
            Some(axis) if self.part.is_pose() => write!(f, ".translation.{}", axis.name()),
            Some(axis) => write!(f, ".{}", axis.name()),
        }
    }
}

const AXES: [Component; 3] = [Component::X, Component::Y, Component::Z];

/// Checks a point's coordinates; the error names the first bad axis.
pub(super) fn check_point(point: &Point, part: PairPart) -> Result<(), (PairField, Problem)> {
    for (value, axis) in point.coords.iter().zip(AXES) {
        let field = PairField::of(part, axis);
        if !value.is_finite() {
            return Err((field, Problem::NonFinite));
        }
        if value.abs() > MAX_COORDINATE_M {
            return Err((
                field,
                Problem::OutOfRange {
                    min: -MAX_COORDINATE_M,
                    max: MAX_COORDINATE_M,
                },
            ));
        }
    }
    Ok(())
}

/// Checks a pose's translation (as [`check_point`]) and then its rotation.
pub(crate) fn check_pose(pose: &Pose, part: PairPart) -> Result<(), (PairField, Problem)> {
    check_point(&pose.translation.vector.into(), part)?;
    let rotation = PairField::of(part, Component::Rotation);
    let q = pose.rotation.quaternion();
    if !q.coords.iter().all(|c| c.is_finite()) {
        return Err((rotation, Problem::NonFinite));
    }
    // A `UnitQuaternion` built unchecked may not be unit; a fit's rotations would then scale.
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err((rotation, Problem::NotUnitQuaternion { norm }));
    }
    Ok(())
}

/// Checks a pair's weight.
pub(super) fn check_weight(weight: Real) -> Result<(), (PairField, Problem)> {
    let problem = if !weight.is_finite() {
        Problem::NonFinite
    } else if weight <= 0.0 {
        Problem::NotPositive
    } else {
        return Ok(());
    };
    Err((PairField::WEIGHT, problem))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion, UnitQuaternion};

    #[test]
    fn fields_print_the_planner_names() {
        let cases = [
            (PairField::WEIGHT, "weight"),
            (
                PairField::of(PairPart::WorldPoint, Component::X),
                "world_m.x",
            ),
            (PairField::of(PairPart::BasePoint, Component::Z), "base_m.z"),
            (
                PairField::of(PairPart::WorldPose, Component::Y),
                "world_from_x.translation.y",
            ),
            (
                PairField::of(PairPart::BasePose, Component::Rotation),
                "base_from_x.rotation",
            ),
            (
                PairField::of(PairPart::RobotToolPose, Component::Y),
                "base_from_robot_tool.translation.y",
            ),
        ];
        for (field, name) in cases {
            assert_eq!(field.to_string(), name);
        }
    }

    #[test]
    fn checks_name_the_first_bad_component() {
        let point = Point::new(0.0, Real::NAN, Real::INFINITY);
        assert_eq!(
            check_point(&point, PairPart::BasePoint),
            Err((
                PairField::of(PairPart::BasePoint, Component::Y),
                Problem::NonFinite
            ))
        );
        let far = Point::new(0.0, 0.0, 2.0 * MAX_COORDINATE_M);
        assert!(matches!(
            check_point(&far, PairPart::WorldPoint),
            Err((field, Problem::OutOfRange { .. })) if field.component == Some(Component::Z)
        ));
        let mut pose = Pose::identity();
        assert_eq!(check_pose(&pose, PairPart::WorldPose), Ok(()));
        pose.rotation = UnitQuaternion::new_unchecked(Quaternion::new(1.1, 0.0, 0.0, 0.0));
        assert!(matches!(
            check_pose(&pose, PairPart::WorldPose),
            Err((field, Problem::NotUnitQuaternion { .. }))
                if field == PairField::of(PairPart::WorldPose, Component::Rotation)
        ));
        assert_eq!(check_weight(1.0), Ok(()));
        assert_eq!(
            check_weight(0.0),
            Err((PairField::WEIGHT, Problem::NotPositive))
        );
        assert_eq!(
            check_weight(Real::NAN),
            Err((PairField::WEIGHT, Problem::NonFinite))
        );
    }
}
