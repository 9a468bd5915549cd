//! Mapping client poses into the robot base frame f_0, and answers back into the client's frame.
//!
//! Contract:
//! - On entry a BASE pose passes through. A WORLD pose is first converted from the client's
//!   handedness (Unity's left-handed coordinates become right-handed, ARCHITECTURE.md,
//!   "Frames"), then mapped through the session's calibration: `base_from_world * H(p)`. Without
//!   a calibration it is FAILED_PRECONDITION naming the field.
//! - On output ([`OutputFrame`], a request's `output_frame`) BASE passes through and WORLD is
//!   exactly the inverse: `H^-1(world_from_base * p)`, with `world_from_base` the inverse of the
//!   calibration in force when the request arrived. The handedness maps are signed
//!   permutations (bit-exact both ways); the calibration and its inverse round a base pose sent
//!   out as WORLD and back in by a few ulps (well under 1e-12 m and 1e-12 rad at arm scale).
//!   WORLD without a calibration, or without a session (a robot RPC with no session id), is
//!   FAILED_PRECONDITION naming `output_frame`.

use holoplan_planner::math::{Point, Pose};
use holoplan_proto::{
    convert::{self, FieldPath, FramedPose, PoseFrame},
    pb,
};

use holoplan_planner::handedness::Handedness as ClientHandedness;

use crate::error::ServiceError;

/// The frames of one session at the time of a request.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SessionFrames {
    handedness: ClientHandedness,
    base_from_world: Option<Pose>,
    state: &'static str,
}

impl SessionFrames {
    /// The frames of a session with `handedness` and calibration `base_from_world`, in the
    /// flow state named `state` (which a missing calibration's error names).
    pub(crate) fn new(
        handedness: ClientHandedness,
        base_from_world: Option<Pose>,
        state: &'static str,
    ) -> Self {
        Self {
            handedness,
            base_from_world,
            state,
        }
    }

    /// A world-frame point in client coordinates, made right-handed (no calibration applied).
    pub(crate) fn world_point_right_handed(&self, p: Point) -> Point {
        self.handedness.point_to_right_handed(p)
    }

    /// A world-frame pose in client coordinates, made right-handed (no calibration applied).
    pub(crate) fn world_pose_right_handed(&self, pose: &Pose) -> Pose {
        self.handedness.pose_to_right_handed(pose)
    }

    /// The calibration, or FAILED_PRECONDITION: `what` (a WORLD field) needs one.
    fn calibrated(&self, what: String) -> Result<Pose, ServiceError> {
        self.base_from_world.ok_or_else(|| {
            ServiceError::precondition(
                what,
                format!("{} (not calibrated)", self.state),
                "calibrate the session first (Calibrate), or use BASE",
            )
        })
    }

    /// `pose` (given at `path`) in the base frame.
    pub(crate) fn pose_in_base(
        &self,
        path: &FieldPath,
        pose: &FramedPose,
    ) -> Result<Pose, ServiceError> {
        match pose.frame {
            PoseFrame::Base => Ok(pose.pose),
            PoseFrame::World => {
                let base_from_world = self.calibrated(format!("{path} is a WORLD pose"))?;
                Ok(base_from_world * self.world_pose_right_handed(&pose.pose))
            }
        }
    }

    /// A point (given at `path`, in `frame`) in the base frame.
    pub(crate) fn point_to_base(
        &self,
        path: &FieldPath,
        frame: PoseFrame,
        p: Point,
    ) -> Result<Point, ServiceError> {
        match frame {
            PoseFrame::Base => Ok(p),
            PoseFrame::World => {
                let base_from_world = self.calibrated(format!("{path} is WORLD"))?;
                Ok(base_from_world * self.world_point_right_handed(p))
            }
        }
    }

    /// The output frame a request's `output_frame` field (at `path`) asks for.
    pub(crate) fn output(&self, path: &FieldPath, value: i32) -> Result<OutputFrame, ServiceError> {
        match convert::frame(path, value)? {
            PoseFrame::Base => Ok(OutputFrame::BASE),
            PoseFrame::World => {
                let base_from_world = self.calibrated(format!("{path} is WORLD"))?;
                Ok(OutputFrame {
                    world: Some(WorldOutput {
                        world_from_base: base_from_world.inverse(),
                        handedness: self.handedness,
                    }),
                })
            }
        }
    }
}

/// The frame an answer's poses are given in: BASE, or the client's WORLD (the inverse of the
/// entry mapping). Copied into streams, so a stream keeps the calibration it opened with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct OutputFrame {
    world: Option<WorldOutput>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct WorldOutput {
    world_from_base: Pose,
    handedness: ClientHandedness,
}

impl OutputFrame {
    /// Poses stay in the base frame.
    pub(crate) const BASE: Self = Self { world: None };

    /// The output frame of a call with a session's `frames`, if any, for the request's
    /// `output_frame` (at `path`): WORLD needs a calibrated session.
    pub(crate) fn of_call(
        frames: Option<SessionFrames>,
        path: &FieldPath,
        value: i32,
    ) -> Result<Self, ServiceError> {
        match (frames, convert::frame(path, value)?) {
            (Some(frames), _) => frames.output(path, value),
            (None, PoseFrame::Base) => Ok(Self::BASE),
            (None, PoseFrame::World) => Err(ServiceError::precondition(
                format!("{path} is WORLD"),
                "not named (no session_id)",
                "name the calibrated session whose WORLD frame to use (session_id), or use BASE",
            )),
        }
    }

    /// The wire frame these poses say.
    pub(crate) fn wire_frame(&self) -> pb::Frame {
        match self.world {
            None => pb::Frame::Base,
            Some(_) => pb::Frame::World,
        }
    }

    /// `base_from_x` in this frame, in the client's coordinates.
    pub(crate) fn pose(&self, base_from_x: &Pose) -> Pose {
        match &self.world {
            None => *base_from_x,
            Some(w) => w
                .handedness
                .pose_from_right_handed(&(w.world_from_base * base_from_x)),
        }
    }

    /// `base_from_x` on the wire in this frame (orientation with w >= 0, saying its frame).
    pub(crate) fn pose_to_wire(&self, base_from_x: &Pose) -> pb::Pose {
        convert::pose_to_wire(&self.pose(base_from_x), self.wire_frame())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_planner::math::Vec3;
    use nalgebra::{Translation3, UnitQuaternion};

    fn frames(handedness: ClientHandedness, calibrated: bool) -> SessionFrames {
        SessionFrames {
            handedness,
            base_from_world: calibrated.then(|| {
                Pose::from_parts(
                    Translation3::new(0.4, -0.1, 0.2),
                    UnitQuaternion::from_euler_angles(0.1, -0.2, 30f64.to_radians()),
                )
            }),
            state: "SESSION_CREATED",
        }
    }

    fn some_pose() -> Pose {
        Pose::from_parts(
            Translation3::new(0.55, -0.12, 0.31),
            UnitQuaternion::from_euler_angles(2.0, -0.5, 0.9),
        )
    }

    #[test]
    fn base_output_passes_through_bit_for_bit() {
        let out = frames(ClientHandedness::UnityLeftHanded, true)
            .output(
                &FieldPath::root().field("output_frame"),
                pb::Frame::Base as i32,
            )
            .unwrap();
        assert_eq!(out, OutputFrame::BASE);
        let p = some_pose();
        assert_eq!(out.pose(&p), p);
        assert_eq!(
            out.pose_to_wire(&p),
            convert::pose_to_wire(&p, pb::Frame::Base)
        );
    }

    #[test]
    fn world_output_inverts_the_entry_mapping() {
        for handedness in [
            ClientHandedness::RightHanded,
            ClientHandedness::UnityLeftHanded,
        ] {
            let f = frames(handedness, true);
            let path = FieldPath::root().field("output_frame");
            let out = f.output(&path, pb::Frame::World as i32).unwrap();
            assert_eq!(out.wire_frame(), pb::Frame::World);
            let base = some_pose();
            let wire = out.pose_to_wire(&base);
            assert_eq!(wire.frame, pb::Frame::World as i32);
            // Back in through the wire, as a client would send it.
            let framed = convert::pose(&FieldPath::root(), &wire).unwrap();
            let back = f.pose_in_base(&FieldPath::root(), &framed).unwrap();
            let dt = (back.translation.vector - base.translation.vector).norm();
            assert!(dt < 1e-12, "{handedness:?}: {dt} m");
            let dr = back.rotation.angle_to(&base.rotation);
            assert!(dr < 1e-12, "{handedness:?}: {dr} rad");
            // And a point the same way.
            let p = out.pose(&base).translation.vector;
            let q = f
                .point_to_base(&path, PoseFrame::World, Point::from(p))
                .unwrap();
            assert!((q.coords - base.translation.vector).norm() < 1e-12);
        }
    }

    #[test]
    fn unity_output_is_left_handed() {
        // Identity calibration: WORLD is BASE up to the handedness map, bit for bit.
        let f = SessionFrames {
            base_from_world: Some(Pose::identity()),
            ..frames(ClientHandedness::UnityLeftHanded, false)
        };
        let out = f
            .output(
                &FieldPath::root().field("output_frame"),
                pb::Frame::World as i32,
            )
            .unwrap();
        let base = Pose::translation(3.0, -1.0, 2.0);
        let unity = out.pose(&base).translation.vector;
        assert_eq!(unity, Vec3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn world_without_calibration_or_session_is_a_precondition_naming_the_field() {
        let path = FieldPath::root().field("output_frame");
        let e = frames(ClientHandedness::RightHanded, false)
            .output(&path, pb::Frame::World as i32)
            .unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }), "{e}");
        assert!(e.to_string().contains("output_frame is WORLD"), "{e}");
        assert!(e.to_string().contains("not calibrated"), "{e}");
        let e = OutputFrame::of_call(None, &path, pb::Frame::World as i32).unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }), "{e}");
        assert!(e.to_string().contains("no session_id"), "{e}");
        assert_eq!(
            OutputFrame::of_call(None, &path, 0).unwrap(),
            OutputFrame::BASE
        );
        let e = OutputFrame::of_call(None, &path, 9).unwrap_err();
        assert!(matches!(e, ServiceError::InvalidArgument(_)), "{e}");
        assert!(e.to_string().starts_with("output_frame:"), "{e}");
        let e = frames(ClientHandedness::RightHanded, false)
            .point_to_base(
                &FieldPath::root().field("frames").index(2),
                PoseFrame::World,
                Point::origin(),
            )
            .unwrap_err();
        assert!(e.to_string().contains("frames[2] is WORLD"), "{e}");
    }
}
