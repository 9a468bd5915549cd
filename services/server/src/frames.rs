//! Mapping client poses into the robot base frame f_0.
//!
//! A BASE pose passes through. A WORLD pose is first converted from the client's handedness
//! (Unity's left-handed coordinates become right-handed, ARCHITECTURE.md, "Frames"), then mapped
//! through the session's calibration; without a calibration it is FAILED_PRECONDITION.

use holoplan_planner::math::{Point, Pose};
use holoplan_proto::convert::{FieldPath, FramedPose, PoseFrame};

use crate::{
    error::ServiceError,
    session::{ClientHandedness, Session},
};

/// The frames of one session at the time of a request.
#[derive(Debug, Clone, Copy)]
pub struct SessionFrames {
    handedness: ClientHandedness,
    base_from_world: Option<Pose>,
    state: &'static str,
}

impl SessionFrames {
    /// The frames of `session`.
    pub fn of(session: &Session) -> Self {
        Self {
            handedness: session.spec.handedness,
            base_from_world: session.calibration.as_ref().map(|c| c.base_from_world),
            state: session.state.wire_name(),
        }
    }

    /// A world-frame point in client coordinates, made right-handed (no calibration applied).
    pub fn world_point_right_handed(&self, p: Point) -> Point {
        self.handedness.point_to_right_handed(p)
    }

    /// A world-frame pose in client coordinates, made right-handed (no calibration applied).
    pub fn world_pose_right_handed(&self, pose: &Pose) -> Pose {
        self.handedness.pose_to_right_handed(pose)
    }

    /// `pose` (given at `path`) in the base frame.
    pub fn to_base(&self, path: &FieldPath, pose: &FramedPose) -> Result<Pose, ServiceError> {
        match pose.frame {
            PoseFrame::Base => Ok(pose.pose),
            PoseFrame::World => {
                let Some(base_from_world) = self.base_from_world else {
                    return Err(ServiceError::precondition(
                        format!("{path} is a WORLD pose"),
                        format!("{} (not calibrated)", self.state),
                        "calibrate the session first (Calibrate), or send BASE poses",
                    ));
                };
                Ok(base_from_world * self.world_pose_right_handed(&pose.pose))
            }
        }
    }
}
