//! The robot model: a kinematic chain from a base link to a tip frame, read from a URDF string.
//!
//! Contract:
//! - A chain is the unique path `base_link -> ... -> tip_link` of the URDF tree. Revolute (with
//!   finite limits), continuous and fixed joints are accepted; any other joint type on the chain is
//!   a [`ModelError`]. Fixed joints stay in the chain as frames ([`RobotModel::link_names`]).
//! - The numbers are used exactly as written (Gen3's 3.1416 and 1.5708 included), so that FK
//!   reproduces the reference poses.
//! - Collision bodies are the `<collision>` elements of every chain link and of every link hanging
//!   off the chain (a gripper), expressed in the frame of the chain link they ride on. Off-chain
//!   links are carried rigidly at joint position 0. Capsules follow the SDF/URDF-1.2 convention
//!   (local z axis, centred on the origin, `length` between the cap centres); spheres become
//!   zero-length capsules, cylinders their enclosing capsule; boxes stay boxes; meshes are skipped
//!   (the planner needs primitives).
//! - Acceleration limits are not part of classic URDF: the `acceleration` attribute of URDF 1.2 is
//!   read when present, otherwise the limit is infinite until set with
//!   [`RobotModel::with_acceleration_limits`]. The embedded Gen3 models carry
//!   [`GEN3_ACCELERATION_LIMITS_RAD_S2`].
//! - The model digest is the SHA-256 (lower-case hex) of the URDF text, so a recording names the
//!   exact model it was planned with.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use nalgebra::{Translation3, Unit, UnitQuaternion};
use sha2::{Digest, Sha256};

use crate::math::{Point, Pose, Vec3};

/// The project's Gen3 7-DoF URDF without a gripper (`tool_frame` = `end_effector_link`).
pub const GEN3_URDF: &str = include_str!("../data/gen3.urdf");
/// The project's Gen3 7-DoF URDF with a Robotiq 2F-85 (`tool_frame` 0.120 m along
/// `end_effector_link` z, gripper collision = its open-and-closed bounding box).
pub const GEN3_ROBOTIQ_2F85_URDF: &str = include_str!("../data/gen3_robotiq_2f85.urdf");

/// Gen3 joint accelerations (rad/s^2), joints 1-7: Kinova's motion-planning configuration
/// (ros_kortex `joint_limits.yaml`): 1.0 for the large actuators, 10.0 for the small ones.
pub const GEN3_ACCELERATION_LIMITS_RAD_S2: [f64; 7] = [1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0];

// Defined in the leaf the driver's simulator shares, so that both start from the same home.
pub use holoplan_math::GEN3_HOME_RAD;

/// Link pairs of the Gen3 that Kinova's MoveIt configuration never checks (sampled with the
/// meshes), beyond the adjacent ones.
pub const GEN3_NEVER_COLLIDING_LINKS: [(&str, &str); 15] = [
    ("base_link", "half_arm_1_link"),
    ("base_link", "half_arm_2_link"),
    ("base_link", "forearm_link"),
    ("shoulder_link", "half_arm_2_link"),
    ("shoulder_link", "forearm_link"),
    ("shoulder_link", "spherical_wrist_1_link"),
    ("shoulder_link", "spherical_wrist_2_link"),
    ("half_arm_1_link", "forearm_link"),
    ("half_arm_1_link", "spherical_wrist_1_link"),
    ("half_arm_1_link", "spherical_wrist_2_link"),
    ("half_arm_2_link", "spherical_wrist_1_link"),
    ("half_arm_2_link", "spherical_wrist_2_link"),
    ("forearm_link", "spherical_wrist_2_link"),
    ("forearm_link", "bracelet_link"),
    ("spherical_wrist_1_link", "bracelet_link"),
];

/// Why a URDF could not become a [`RobotModel`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The text is not a URDF urdf-rs can read.
    #[error("urdf: {message}")]
    Parse {
        /// The parser's message.
        message: String,
    },
    /// A link named by the caller is not in the URDF.
    #[error("{field}: no link named {link:?}")]
    UnknownLink {
        /// Which argument (`base_link` or `tip_link`).
        field: &'static str,
        /// The name given.
        link: String,
    },
    /// The tip is not below the base in the URDF tree.
    #[error("tip_link: {tip:?} is not a descendant of {base:?}")]
    NoChain {
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
    },
    /// A joint on the chain has a type the model does not support.
    #[error("joint {joint:?}: type {kind} is not supported (revolute, continuous, fixed)")]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// A joint value (limit, velocity, axis) is out of range.
    #[error("joint {joint:?}: {field} = {value}: {reason}")]
    InvalidJoint {
        /// The joint.
        joint: String,
        /// The offending attribute.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// A collision geometry value is out of range.
    #[error("link {link:?}: collision {field} = {value}: must be finite and >= 0")]
    InvalidGeometry {
        /// The link.
        link: String,
        /// The offending attribute.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A per-joint vector has the wrong length.
    #[error("{field}: expected {expected} values, got {got}")]
    WrongLength {
        /// Which vector.
        field: &'static str,
        /// The model's dof.
        expected: usize,
        /// What arrived.
        got: usize,
    },
    /// A per-joint value is out of range.
    #[error("{field}[{index}] = {value}: {reason}")]
    InvalidValue {
        /// Which vector.
        field: &'static str,
        /// The joint index.
        index: usize,
        /// The value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
}

/// How an actuated joint moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// Rotation within `[lower_rad, upper_rad]`.
    Revolute {
        /// Lower position limit (rad).
        lower_rad: f64,
        /// Upper position limit (rad).
        upper_rad: f64,
    },
    /// Unlimited rotation.
    Continuous,
}

/// An actuated joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Revolute (limited) or continuous.
    pub kind: JointKind,
    /// Velocity limit (rad/s), from the URDF.
    pub velocity_limit_rad_s: f64,
    /// Acceleration limit (rad/s^2); infinite when unknown.
    pub acceleration_limit_rad_s2: f64,
    /// Rotation axis (unit) in the joint frame.
    pub axis: Vec3,
    /// Index into [`RobotModel::link_names`] of the link this joint moves.
    pub child_link: usize,
}

/// How far inside its position limits every planned or executed joint position stays (rad).
/// The IK solves within [`Joint::usable_bounds_rad`], and Execute refuses a point outside them,
/// so a solution the IK found is one the executor accepts (a solver clamped to the bare limits
/// could end a hair inside this margin and be refused at Execute).
pub const POSITION_MARGIN_RAD: f64 = 1e-3;

impl Joint {
    /// Position bounds (rad): the limits, or (-inf, inf) for a continuous joint.
    pub fn bounds_rad(&self) -> (f64, f64) {
        match self.kind {
            JointKind::Revolute {
                lower_rad,
                upper_rad,
            } => (lower_rad, upper_rad),
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }

    /// The bounds every planned and executed position keeps (rad): the limits moved
    /// [`POSITION_MARGIN_RAD`] inwards, or the middle of a range narrower than twice that
    /// (so the lower bound never passes the upper one); (-inf, inf) for a continuous joint.
    pub fn usable_bounds_rad(&self) -> (f64, f64) {
        let (lower, upper) = self.bounds_rad();
        if upper - lower >= 2.0 * POSITION_MARGIN_RAD {
            (lower + POSITION_MARGIN_RAD, upper - POSITION_MARGIN_RAD)
        } else {
            let middle = 0.5 * (lower + upper);
            (middle, middle)
        }
    }

    /// True for a continuous joint.
    pub fn is_continuous(&self) -> bool {
        matches!(self.kind, JointKind::Continuous)
    }
}

/// A collision primitive in the frame of one link.
#[derive(Debug, Clone, PartialEq)]
pub enum BodyShape {
    /// All points within `radius_m` of the segment `a_m`-`b_m`.
    Capsule {
        /// First cap centre (m, link frame).
        a_m: Point,
        /// Second cap centre (m, link frame).
        b_m: Point,
        /// Radius (m).
        radius_m: f64,
    },
    /// A box centred on `link_from_box` with these half extents.
    Cuboid {
        /// Box centre and orientation in the link frame.
        link_from_box: Pose,
        /// Half extents along the box axes (m).
        half_extents_m: Vec3,
    },
}

impl BodyShape {
    /// A capsule's segment as a frame and a half length: the frame centred on the segment's
    /// midpoint with its local z axis along the segment (the scene's capsule convention, what a
    /// client draws), and half the segment's length (m). The axis points into z >= 0 (a capsule
    /// is symmetric, so either direction is the same body); a zero-length segment (a sphere)
    /// keeps the link's orientation. None for a box.
    pub fn capsule_frame(&self) -> Option<(Pose, f64)> {
        let BodyShape::Capsule { a_m, b_m, .. } = self else {
            return None;
        };
        let centre = Point::from((a_m.coords + b_m.coords) * 0.5);
        let mut along = b_m - a_m;
        if along.z < 0.0 {
            along = -along;
        }
        let half_length_m = 0.5 * along.norm();
        let rotation = if half_length_m > 0.0 {
            // Never anti-parallel to z (along.z >= 0), so the rotation exists.
            UnitQuaternion::rotation_between(&Vec3::z(), &along).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vec3::x_axis(), std::f64::consts::PI)
            })
        } else {
            UnitQuaternion::identity()
        };
        Some((
            Pose::from_parts(Translation3::from(centre.coords), rotation),
            half_length_m,
        ))
    }
}

/// How one link of the chain hangs off the previous one: the frames a client needs to redo
/// forward kinematics (`base_from_link[i] = base_from_link[i - 1] * parent_from_link * R(axis,
/// q[joint])`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkOrigin {
    /// The link frame in the previous link's frame at joint position 0 (the URDF joint origin).
    pub parent_from_link: Pose,
    /// The actuated joint turning the link (its index in [`RobotModel::joints`]) and its axis
    /// in the link's frame; None for a fixed joint.
    pub joint: Option<(usize, Unit<Vec3>)>,
}

/// One collision body riding on a chain link.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionBody {
    /// The URDF collision name, or `<link>_<k>` when unnamed.
    pub name: String,
    /// Index into [`RobotModel::link_names`].
    pub link: usize,
    /// The primitive, in that link's frame.
    pub shape: BodyShape,
}

/// One step of the chain: the frame of link `i + 1` relative to link `i`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LinkStep {
    /// Parent link frame to joint frame (the URDF joint origin).
    pub(crate) parent_from_joint: Pose,
    /// The actuated joint index and its axis, or `None` for a fixed joint.
    pub(crate) actuated: Option<(usize, Unit<Vec3>)>,
}

/// An actuated step with the fixed joints before it folded in (the fast path of IK).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ActuatedStep {
    /// Frame of the previous actuated joint (or base) to this joint's frame at q = 0.
    pub(crate) prev_from_joint: Pose,
    /// Rotation axis in the joint frame.
    pub(crate) axis: Unit<Vec3>,
}

/// A serial robot: chain, limits, collision bodies and self-collision pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    name: String,
    digest_hex: String,
    joints: Vec<Joint>,
    home_rad: Vec<f64>,
    link_names: Vec<String>,
    collision_bodies: Vec<CollisionBody>,
    self_collision_pairs: Vec<(usize, usize)>,
    pub(crate) steps: Vec<LinkStep>,
    pub(crate) actuated: Vec<ActuatedStep>,
    /// Last actuated joint frame to tip frame.
    pub(crate) last_from_tip: Pose,
    /// Number of actuated joints between the base and each link (rigid groups).
    link_group: Vec<usize>,
}

fn pose_from_urdf(p: &urdf_rs::Pose) -> Pose {
    Pose::from_parts(
        Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]),
    )
}

fn finite_nonneg(link: &str, field: &'static str, value: f64) -> Result<f64, ModelError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ModelError::InvalidGeometry {
            link: link.to_owned(),
            field,
            value,
        })
    }
}

fn shape_from_geometry(
    link: &str,
    link_from_geom: &Pose,
    geometry: &urdf_rs::Geometry,
) -> Result<Option<BodyShape>, ModelError> {
    let capsule = |half_len: f64, radius: f64| BodyShape::Capsule {
        a_m: link_from_geom * Point::new(0.0, 0.0, -half_len),
        b_m: link_from_geom * Point::new(0.0, 0.0, half_len),
        radius_m: radius,
    };
    Ok(Some(match geometry {
        urdf_rs::Geometry::Capsule { radius, length } => capsule(
            0.5 * finite_nonneg(link, "length", *length)?,
            finite_nonneg(link, "radius", *radius)?,
        ),
        urdf_rs::Geometry::Cylinder { radius, length } => {
            // The enclosing capsule: conservative by the two end caps.
            capsule(
                0.5 * finite_nonneg(link, "length", *length)?,
                finite_nonneg(link, "radius", *radius)?,
            )
        }
        urdf_rs::Geometry::Sphere { radius } => {
            capsule(0.0, finite_nonneg(link, "radius", *radius)?)
        }
        urdf_rs::Geometry::Box { size } => BodyShape::Cuboid {
            link_from_box: *link_from_geom,
            half_extents_m: Vec3::new(
                0.5 * finite_nonneg(link, "size.x", size[0])?,
                0.5 * finite_nonneg(link, "size.y", size[1])?,
                0.5 * finite_nonneg(link, "size.z", size[2])?,
            ),
        },
        urdf_rs::Geometry::Mesh { .. } => return Ok(None),
    }))
}

fn joint_kind_name(kind: &urdf_rs::JointType) -> &'static str {
    match kind {
        urdf_rs::JointType::Revolute => "revolute",
        urdf_rs::JointType::Continuous => "continuous",
        urdf_rs::JointType::Prismatic => "prismatic",
        urdf_rs::JointType::Fixed => "fixed",
        urdf_rs::JointType::Floating => "floating",
        urdf_rs::JointType::Planar => "planar",
        urdf_rs::JointType::Spherical => "spherical",
    }
}

impl RobotModel {
    /// The default model: Gen3 7-DoF with a Robotiq 2F-85, tool frame 0.120 m past
    /// `end_effector_link`.
    pub fn gen3_robotiq_2f85() -> RobotModel {
        static MODEL: OnceLock<RobotModel> = OnceLock::new();
        MODEL
            .get_or_init(|| Self::gen3_from(GEN3_ROBOTIQ_2F85_URDF))
            .clone()
    }

    /// Gen3 7-DoF without a gripper (`tool_frame` = `end_effector_link`).
    pub fn gen3_no_gripper() -> RobotModel {
        static MODEL: OnceLock<RobotModel> = OnceLock::new();
        MODEL.get_or_init(|| Self::gen3_from(GEN3_URDF)).clone()
    }

    fn gen3_from(urdf: &str) -> RobotModel {
        // The embedded files are fixed data checked by the tests below, not client input.
        Self::from_urdf(urdf, "base_link", "tool_frame")
            .and_then(|m| m.with_acceleration_limits(&GEN3_ACCELERATION_LIMITS_RAD_S2))
            .and_then(|m| m.with_home_rad(&GEN3_HOME_RAD))
            .map(|m| m.without_collision_pairs(&GEN3_NEVER_COLLIDING_LINKS))
            .expect("embedded Gen3 URDF is valid (checked by model tests)")
    }

    /// Reads the chain `base_link -> tip_link` of a URDF. Home is 0 for every joint (clamped into
    /// the limits); acceleration limits come from URDF 1.2 `acceleration` attributes or are
    /// infinite; self-collision pairs exclude bodies on the same rigid group or one actuated joint
    /// apart.
    pub fn from_urdf(
        urdf: &str,
        base_link: &str,
        tip_link: &str,
    ) -> Result<RobotModel, ModelError> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| ModelError::Parse {
            message: e.to_string(),
        })?;
        for (field, link) in [("base_link", base_link), ("tip_link", tip_link)] {
            if !robot.links.iter().any(|l| l.name == link) {
                return Err(ModelError::UnknownLink {
                    field,
                    link: link.to_owned(),
                });
            }
        }
        let joint_by_child: BTreeMap<&str, &urdf_rs::Joint> = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();

        // Walk up from the tip; bounded by the joint count, so a cyclic file cannot hang us.
        let mut chain_joints: Vec<&urdf_rs::Joint> = Vec::new();
        let mut cursor = tip_link;
        while cursor != base_link {
            let joint = joint_by_child
                .get(cursor)
                .ok_or_else(|| ModelError::NoChain {
                    base: base_link.to_owned(),
                    tip: tip_link.to_owned(),
                })?;
            if chain_joints.len() > robot.joints.len() {
                return Err(ModelError::NoChain {
                    base: base_link.to_owned(),
                    tip: tip_link.to_owned(),
                });
            }
            chain_joints.push(joint);
            cursor = joint.parent.link.as_str();
        }
        chain_joints.reverse();

        let mut link_names = vec![base_link.to_owned()];
        let mut steps = Vec::with_capacity(chain_joints.len());
        let mut joints = Vec::new();
        let mut link_group = vec![0usize];
        for uj in &chain_joints {
            let child_index = link_names.len();
            link_names.push(uj.child.link.clone());
            let parent_from_joint = pose_from_urdf(&uj.origin);
            let invalid = |field, value, reason| ModelError::InvalidJoint {
                joint: uj.name.clone(),
                field,
                value,
                reason,
            };
            let kind = match uj.joint_type {
                urdf_rs::JointType::Fixed => None,
                urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
                urdf_rs::JointType::Revolute => {
                    let (lo, hi) = (uj.limit.lower, uj.limit.upper);
                    if !lo.is_finite() {
                        return Err(invalid("limit.lower", lo, "must be finite"));
                    }
                    if !hi.is_finite() || hi < lo {
                        return Err(invalid("limit.upper", hi, "must be finite and >= lower"));
                    }
                    Some(JointKind::Revolute {
                        lower_rad: lo,
                        upper_rad: hi,
                    })
                }
                ref other => {
                    return Err(ModelError::UnsupportedJoint {
                        joint: uj.name.clone(),
                        kind: joint_kind_name(other).to_owned(),
                    });
                }
            };
            let actuated = match kind {
                None => None,
                Some(kind) => {
                    let axis = Vec3::new(uj.axis.xyz[0], uj.axis.xyz[1], uj.axis.xyz[2]);
                    let norm = axis.norm();
                    if !norm.is_finite() || norm < 1e-9 {
                        return Err(invalid("axis", norm, "must be a finite non-zero vector"));
                    }
                    let velocity = uj.limit.velocity;
                    if !velocity.is_finite() || velocity <= 0.0 {
                        return Err(invalid(
                            "limit.velocity",
                            velocity,
                            "must be finite and > 0",
                        ));
                    }
                    let accel = uj.limit.acceleration;
                    if accel.is_nan() || accel <= 0.0 {
                        return Err(invalid("limit.acceleration", accel, "must be > 0"));
                    }
                    let axis = Unit::new_normalize(axis);
                    joints.push(Joint {
                        name: uj.name.clone(),
                        kind,
                        velocity_limit_rad_s: velocity,
                        acceleration_limit_rad_s2: accel,
                        axis: axis.into_inner(),
                        child_link: child_index,
                    });
                    Some((joints.len() - 1, axis))
                }
            };
            let group = link_group.last().copied().unwrap_or(0) + usize::from(actuated.is_some());
            link_group.push(group);
            steps.push(LinkStep {
                parent_from_joint,
                actuated,
            });
        }

        // Fold the fixed steps into the actuated ones for the fast FK of IK.
        let mut actuated = Vec::with_capacity(joints.len());
        let mut acc = Pose::identity();
        for step in &steps {
            acc *= step.parent_from_joint;
            if let Some((_, axis)) = step.actuated {
                actuated.push(ActuatedStep {
                    prev_from_joint: acc,
                    axis,
                });
                acc = Pose::identity();
            }
        }
        let last_from_tip = acc;

        let collision_bodies = collect_collision_bodies(&robot, &link_names)?;
        let mut model = RobotModel {
            name: robot.name.clone(),
            digest_hex: hex_sha256(urdf),
            home_rad: joints
                .iter()
                .map(|j| {
                    let (lo, hi) = j.bounds_rad();
                    0.0f64.clamp(lo, hi)
                })
                .collect(),
            joints,
            link_names,
            collision_bodies,
            self_collision_pairs: Vec::new(),
            steps,
            actuated,
            last_from_tip,
            link_group,
        };
        model.self_collision_pairs = model.default_pairs();
        Ok(model)
    }

    fn default_pairs(&self) -> Vec<(usize, usize)> {
        let group = |b: &CollisionBody| self.link_group.get(b.link).copied().unwrap_or(0);
        let mut pairs = Vec::new();
        for (i, a) in self.collision_bodies.iter().enumerate() {
            for (j, b) in self.collision_bodies.iter().enumerate().skip(i + 1) {
                // Same rigid group: never moves relative; one joint apart: touching by design.
                if group(a).abs_diff(group(b)) > 1 {
                    pairs.push((i, j));
                }
            }
        }
        pairs
    }

    /// Removes the self-collision pairs between bodies on the named links (either order).
    pub fn without_collision_pairs(mut self, link_pairs: &[(&str, &str)]) -> RobotModel {
        let bodies = &self.collision_bodies;
        let names = &self.link_names;
        let link_of = |b: usize| {
            bodies
                .get(b)
                .and_then(|body| names.get(body.link))
                .map_or("", String::as_str)
        };
        self.self_collision_pairs.retain(|&(i, j)| {
            let (a, b) = (link_of(i), link_of(j));
            !link_pairs
                .iter()
                .any(|&(x, y)| (x == a && y == b) || (x == b && y == a))
        });
        self
    }

    /// Sets the acceleration limits (rad/s^2, one per actuated joint, each > 0).
    pub fn with_acceleration_limits(mut self, limits: &[f64]) -> Result<RobotModel, ModelError> {
        self.check_len("acceleration_limits_rad_s2", limits.len())?;
        for (index, (joint, &value)) in self.joints.iter_mut().zip(limits).enumerate() {
            if value.is_nan() || value <= 0.0 {
                return Err(ModelError::InvalidValue {
                    field: "acceleration_limits_rad_s2",
                    index,
                    value,
                    reason: "must be > 0",
                });
            }
            joint.acceleration_limit_rad_s2 = value;
        }
        Ok(self)
    }

    /// Sets the home configuration (rad; within the limits).
    pub fn with_home_rad(mut self, home_rad: &[f64]) -> Result<RobotModel, ModelError> {
        self.check_joints("home_rad", home_rad)?;
        self.home_rad = home_rad.to_vec();
        Ok(self)
    }

    fn check_len(&self, field: &'static str, got: usize) -> Result<(), ModelError> {
        if got == self.dof() {
            Ok(())
        } else {
            Err(ModelError::WrongLength {
                field,
                expected: self.dof(),
                got,
            })
        }
    }

    /// Checks a configuration: one finite value per joint, revolute joints within their limits.
    pub fn check_joints(&self, field: &'static str, q_rad: &[f64]) -> Result<(), ModelError> {
        self.check_len(field, q_rad.len())?;
        for (index, (joint, &value)) in self.joints.iter().zip(q_rad).enumerate() {
            let (lo, hi) = joint.bounds_rad();
            if !value.is_finite() {
                return Err(ModelError::InvalidValue {
                    field,
                    index,
                    value,
                    reason: "must be finite",
                });
            }
            if value < lo || value > hi {
                return Err(ModelError::InvalidValue {
                    field,
                    index,
                    value,
                    reason: "outside the joint limits",
                });
            }
        }
        Ok(())
    }

    /// The URDF robot name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// SHA-256 of the URDF text, lower-case hex.
    pub fn digest_hex(&self) -> &str {
        &self.digest_hex
    }

    /// Number of actuated joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The actuated joints in chain order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The home configuration (rad).
    pub fn home_rad(&self) -> &[f64] {
        &self.home_rad
    }

    /// The chain's link frames, base first, tip last (what `link_frames_into` fills).
    pub fn link_names(&self) -> &[String] {
        &self.link_names
    }

    /// How link `link` (an index into [`Self::link_names`]) hangs off the previous one; None
    /// for the base link (link 0) and past the tip.
    pub fn link_origin(&self, link: usize) -> Option<LinkOrigin> {
        let step = self.steps.get(link.checked_sub(1)?)?;
        Some(LinkOrigin {
            parent_from_link: step.parent_from_joint,
            joint: step.actuated,
        })
    }

    /// Index of a link in [`Self::link_names`].
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.link_names.iter().position(|n| n == name)
    }

    /// The first link of the tool: the links fixed past the last actuated joint's link (the
    /// wrist link that joint turns is arm, not tool). `None` for a chain without joints.
    pub(crate) fn first_tool_link(&self) -> Option<usize> {
        // steps[i] leads to link i + 1: the links after the last actuated one's are the tool.
        self.steps
            .iter()
            .rposition(|step| step.actuated.is_some())
            .map(|i| i + 2)
    }

    /// How far the tool's own collision bodies reach from the tool point (m): the largest
    /// distance from the tool frame's origin to a point of a body on a link fixed past the last
    /// actuated joint's link (a gripper on the flange; the wrist link the last joint turns is
    /// arm, not tool). A tool point kept this much farther from obstacles than the margin keeps
    /// the whole tool outside the margin. 0 without such bodies.
    pub fn tool_body_reach_m(&self) -> f64 {
        let mut frames = vec![Pose::identity(); self.link_names().len()];
        self.link_frames_into(self.home_rad(), &mut frames);
        let Some(tool_link) = frames.len().checked_sub(1) else {
            return 0.0;
        };
        let tool_from_base = frames[tool_link].inverse();
        let Some(first_tool_link) = self.first_tool_link() else {
            return 0.0;
        };
        let reach = |p_link: Point, base_from_link: &Pose| -> f64 {
            (tool_from_base * (base_from_link * p_link)).coords.norm()
        };
        let mut max_m = 0.0f64;
        for body in self.collision_bodies() {
            if body.link < first_tool_link {
                continue;
            }
            let Some(base_from_link) = frames.get(body.link) else {
                continue;
            };
            match &body.shape {
                BodyShape::Capsule { a_m, b_m, radius_m } => {
                    // The distance is convex along the axis: the farthest point is off a cap.
                    for c in [a_m, b_m] {
                        max_m = max_m.max(reach(*c, base_from_link) + radius_m);
                    }
                }
                BodyShape::Cuboid {
                    link_from_box,
                    half_extents_m: h,
                } => {
                    for corner in 0..8u8 {
                        let sign = |bit: u8| if corner & bit == 0 { -1.0 } else { 1.0 };
                        let local = Point::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z);
                        max_m = max_m.max(reach(link_from_box * local, base_from_link));
                    }
                }
            }
        }
        max_m
    }

    /// Collision bodies, each in the frame of its link.
    pub fn collision_bodies(&self) -> &[CollisionBody] {
        &self.collision_bodies
    }

    /// Body index pairs `(i, j)`, `i < j`, to check for self-collision.
    pub fn self_collision_pairs(&self) -> &[(usize, usize)] {
        &self.self_collision_pairs
    }
}

fn hex_sha256(text: &str) -> String {
    let digest = Sha256::digest(text.as_bytes());
    let mut out = String::with_capacity(64);
    for byte in digest {
        use std::fmt::Write;
        // Writing to a String cannot fail.
        let _ = write!(out, "{byte:02x}");
    }
    out
}

/// Collision bodies of chain links and of links rigidly hanging off them, ordered by chain link
/// then by file order.
fn collect_collision_bodies(
    robot: &urdf_rs::Robot,
    link_names: &[String],
) -> Result<Vec<CollisionBody>, ModelError> {
    let joint_by_child: BTreeMap<&str, &urdf_rs::Joint> = robot
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();
    let mut bodies: Vec<(usize, usize, CollisionBody)> = Vec::new();
    for (file_order, link) in robot.links.iter().enumerate() {
        // Find the chain link this one rides on, composing joint origins at position 0.
        let mut chain_from_link = Pose::identity();
        let mut cursor = link.name.as_str();
        let mut chain_index = None;
        for _ in 0..=robot.joints.len() {
            if let Some(i) = link_names.iter().position(|n| n == cursor) {
                chain_index = Some(i);
                break;
            }
            match joint_by_child.get(cursor) {
                Some(j) => {
                    chain_from_link = pose_from_urdf(&j.origin) * chain_from_link;
                    cursor = j.parent.link.as_str();
                }
                None => break,
            }
        }
        let Some(chain_index) = chain_index else {
            continue;
        };
        for (k, collision) in link.collision.iter().enumerate() {
            let link_from_geom = chain_from_link * pose_from_urdf(&collision.origin);
            if let Some(shape) =
                shape_from_geometry(&link.name, &link_from_geom, &collision.geometry)?
            {
                let name = collision
                    .name
                    .clone()
                    .unwrap_or_else(|| format!("{}_{k}", link.name));
                bodies.push((
                    chain_index,
                    file_order,
                    CollisionBody {
                        name,
                        link: chain_index,
                        shape,
                    },
                ));
            }
        }
    }
    bodies.sort_by_key(|(chain, order, _)| (*chain, *order));
    Ok(bodies.into_iter().map(|(_, _, b)| b).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tool_body_reach_covers_the_gripper_box_around_the_tool_point() {
        // No gripper: nothing is fixed past the bracelet (the last joint's link).
        assert_eq!(RobotModel::gen3_no_gripper().tool_body_reach_m(), 0.0);
        // 2F-85 box: 0.14845 x 0.075 x 0.165745 m centred 0.0801325 m past the flange; the tool
        // point is 0.120 m past it, so the box's far corners (towards the wrist) are
        // 0.120 - 0.0801325 + 0.0828725 = 0.12274 m behind it and 0.074225 m, 0.0375 m aside.
        let expected = (0.074_225f64.powi(2) + 0.0375f64.powi(2) + 0.122_74f64.powi(2)).sqrt();
        let got = RobotModel::gen3_robotiq_2f85().tool_body_reach_m();
        assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
    }

    #[test]
    fn link_origins_redo_the_link_frames() {
        let model = RobotModel::gen3_robotiq_2f85();
        let q = [0.3, -0.4, 1.1, -1.9, 0.2, 0.7, -2.5];
        let frames = model.link_frames(&q);
        assert!(model.link_origin(0).is_none());
        assert!(model.link_origin(frames.len()).is_none());
        let mut base_from = Pose::identity();
        let mut joints_seen = 0;
        for (link, expected) in frames.iter().enumerate().skip(1) {
            let origin = model.link_origin(link).unwrap();
            base_from *= origin.parent_from_link;
            if let Some((joint, axis)) = origin.joint {
                assert_eq!(joint, joints_seen);
                joints_seen += 1;
                base_from *= Pose::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&axis, q[joint]),
                );
            }
            let err = (base_from.translation.vector - expected.translation.vector).norm();
            assert!(err < 1e-12, "link {link}: {err}");
            assert!(base_from.rotation.angle_to(&expected.rotation) < 1e-12);
        }
        assert_eq!(joints_seen, model.dof());
    }

    #[test]
    fn capsule_frames_put_the_segment_on_local_z() {
        let capsule = |a: [f64; 3], b: [f64; 3]| BodyShape::Capsule {
            a_m: Point::from(Vec3::from(a)),
            b_m: Point::from(Vec3::from(b)),
            radius_m: 0.05,
        };
        for (a, b) in [
            ([0.0, 0.0, -0.1], [0.0, 0.0, 0.3]),
            ([0.1, 0.2, 0.3], [0.1, 0.2, -0.3]),
            ([0.0, 0.0, 0.0], [0.4, 0.0, 0.0]),
            ([-0.1, 0.05, 0.2], [0.3, -0.2, 0.1]),
        ] {
            let (frame, half) = capsule(a, b).capsule_frame().unwrap();
            let ends = [
                frame * Point::new(0.0, 0.0, -half),
                frame * Point::new(0.0, 0.0, half),
            ];
            let (a, b) = (Point::from(Vec3::from(a)), Point::from(Vec3::from(b)));
            let matches = |p: &Point, q: &Point| (p - q).norm() < 1e-12;
            assert!(
                (matches(&ends[0], &a) && matches(&ends[1], &b))
                    || (matches(&ends[0], &b) && matches(&ends[1], &a)),
                "{ends:?} vs {a} {b}"
            );
        }
        let (sphere, half) = capsule([0.1, 0.2, 0.3], [0.1, 0.2, 0.3])
            .capsule_frame()
            .unwrap();
        assert_eq!(half, 0.0);
        assert_eq!(sphere.rotation, UnitQuaternion::identity());
        let cuboid = BodyShape::Cuboid {
            link_from_box: Pose::identity(),
            half_extents_m: Vec3::new(0.1, 0.1, 0.1),
        };
        assert!(cuboid.capsule_frame().is_none());
    }

    #[test]
    fn gen3_models_load() {
        for (model, gripper) in [
            (RobotModel::gen3_no_gripper(), false),
            (RobotModel::gen3_robotiq_2f85(), true),
        ] {
            assert_eq!(model.dof(), 7);
            assert_eq!(model.link_names().len(), 10);
            assert_eq!(model.link_names()[0], "base_link");
            assert_eq!(model.link_names()[9], "tool_frame");
            assert_eq!(model.collision_bodies().len(), if gripper { 9 } else { 8 });
            assert_eq!(model.home_rad(), &GEN3_HOME_RAD);
            assert_eq!(model.digest_hex().len(), 64);
            let continuous: Vec<bool> = model.joints().iter().map(Joint::is_continuous).collect();
            assert_eq!(continuous, [true, false, true, false, true, false, true]);
            let vel: Vec<f64> = model
                .joints()
                .iter()
                .map(|j| j.velocity_limit_rad_s)
                .collect();
            assert_eq!(
                vel,
                [1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218]
            );
            let acc: Vec<f64> = model
                .joints()
                .iter()
                .map(|j| j.acceleration_limit_rad_s2)
                .collect();
            assert_eq!(acc, GEN3_ACCELERATION_LIMITS_RAD_S2);
            assert_eq!(
                model.joints()[1].kind,
                JointKind::Revolute {
                    lower_rad: -2.24,
                    upper_rad: 2.24
                }
            );
            assert_eq!(model.joints()[3].bounds_rad(), (-2.57, 2.57));
            assert_eq!(model.joints()[5].bounds_rad(), (-2.09, 2.09));
        }
        assert_ne!(
            RobotModel::gen3_no_gripper().digest_hex(),
            RobotModel::gen3_robotiq_2f85().digest_hex()
        );
    }

    #[test]
    fn digest_is_sha256_of_the_text() {
        // sha256("") is a published constant.
        assert_eq!(
            hex_sha256(""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        assert_eq!(
            RobotModel::gen3_no_gripper().digest_hex(),
            hex_sha256(GEN3_URDF)
        );
    }

    fn json() -> serde_json::Value {
        serde_json::from_str(include_str!("../data/gen3_collision_approx.json")).unwrap()
    }

    fn point(v: &serde_json::Value) -> Point {
        Point::new(
            v[0].as_f64().unwrap(),
            v[1].as_f64().unwrap(),
            v[2].as_f64().unwrap(),
        )
    }

    #[test]
    fn capsules_match_the_collision_table() {
        let json = json();
        let model = RobotModel::gen3_robotiq_2f85();
        for body in model.collision_bodies() {
            let link = &model.link_names()[body.link];
            let BodyShape::Capsule { a_m, b_m, radius_m } = &body.shape else {
                continue;
            };
            let c = &json["arm_links"][link.as_str()]["capsule"];
            assert!((point(&c["p0_m"]) - a_m).norm() < 1e-6, "{link} p0");
            assert!((point(&c["p1_m"]) - b_m).norm() < 1e-6, "{link} p1");
            assert_eq!(*radius_m, c["radius_m"].as_f64().unwrap());
        }
        let gripper = model
            .collision_bodies()
            .iter()
            .find(|b| b.name == "robotiq_2f_85_box")
            .unwrap();
        assert_eq!(model.link_names()[gripper.link], "end_effector_link");
        let BodyShape::Cuboid {
            link_from_box,
            half_extents_m,
        } = &gripper.shape
        else {
            panic!("gripper is a box");
        };
        let g = &json["gripper_whole_open_and_closed"];
        let lo = point(&g["aabb_min_m"]);
        let hi = point(&g["aabb_max_m"]);
        let centre = link_from_box.translation.vector;
        assert!((centre - (lo.coords + hi.coords) * 0.5).norm() < 1e-12);
        assert!((half_extents_m - (hi - lo) * 0.5).norm() < 1e-12);
    }

    #[test]
    fn self_collision_pairs_skip_adjacent_and_never_pairs() {
        let model = RobotModel::gen3_robotiq_2f85();
        let name = |i: usize| model.link_names()[model.collision_bodies()[i].link].as_str();
        let pairs: Vec<(&str, &str)> = model
            .self_collision_pairs()
            .iter()
            .map(|&(i, j)| (name(i), name(j)))
            .collect();
        let expected = [
            ("base_link", "spherical_wrist_1_link"),
            ("base_link", "spherical_wrist_2_link"),
            ("base_link", "bracelet_link"),
            ("base_link", "end_effector_link"),
            ("shoulder_link", "bracelet_link"),
            ("shoulder_link", "end_effector_link"),
            ("half_arm_1_link", "bracelet_link"),
            ("half_arm_1_link", "end_effector_link"),
            ("half_arm_2_link", "bracelet_link"),
            ("half_arm_2_link", "end_effector_link"),
            ("forearm_link", "end_effector_link"),
            ("spherical_wrist_1_link", "end_effector_link"),
        ];
        assert_eq!(pairs, expected);
        for &(i, j) in model.self_collision_pairs() {
            assert!(i < j);
        }
    }

    const TWO_LINK: &str = r#"<robot name="two" version="1.2">
      <link name="a"/><link name="b"/><link name="c"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
        <axis xyz="0 0 2"/><limit lower="-1" upper="1" effort="1" velocity="2" acceleration="3"/></joint>
      <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/>
        <limit lower="-1" upper="1" effort="1" velocity="2"/></joint>
    </robot>"#;

    #[test]
    fn from_urdf_reads_limits_and_rejects_bad_chains() {
        let m = RobotModel::from_urdf(TWO_LINK, "a", "b").unwrap();
        assert_eq!(m.dof(), 1);
        assert_eq!(m.joints()[0].axis, Vec3::z());
        assert_eq!(m.joints()[0].acceleration_limit_rad_s2, 3.0);
        assert_eq!(m.home_rad(), &[0.0]);
        assert!(matches!(
            RobotModel::from_urdf(TWO_LINK, "a", "c"),
            Err(ModelError::UnsupportedJoint { .. })
        ));
        assert!(matches!(
            RobotModel::from_urdf(TWO_LINK, "b", "a"),
            Err(ModelError::NoChain { .. })
        ));
        assert!(matches!(
            RobotModel::from_urdf(TWO_LINK, "a", "zz"),
            Err(ModelError::UnknownLink {
                field: "tip_link",
                ..
            })
        ));
        assert!(matches!(
            RobotModel::from_urdf("<robot", "a", "b"),
            Err(ModelError::Parse { .. })
        ));
        assert!(matches!(
            m.clone().with_home_rad(&[2.0]),
            Err(ModelError::InvalidValue {
                field: "home_rad",
                index: 0,
                ..
            })
        ));
        assert!(matches!(
            m.with_acceleration_limits(&[1.0, 2.0]),
            Err(ModelError::WrongLength { .. })
        ));
    }
}
