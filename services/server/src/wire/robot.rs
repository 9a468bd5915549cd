//! The robot's state on the wire: joint names, joint states, the tool pose, faults, connection.
//!
//! The tool pose is forward kinematics of the reported joints with the session's model
//! ([`RobotModel::tool_pose`], the planner's FK), in the call's output frame; it is absent
//! without a session or when the robot reports another joint count than the model has.

use std::sync::Arc;

use holoplan_kortex::{ArmState, ConnectionState, Fault, RobotState};
use holoplan_planner::model::RobotModel;
use holoplan_proto::pb;

use crate::{frames::OutputFrame, session::Session};

/// The joint names reported with robot joints: the model's, or `joint_1 ..` without a model
/// (no session) or when the counts differ.
pub(crate) fn joint_names(model: Option<&RobotModel>, count: usize) -> Vec<String> {
    match model.map(RobotModel::joints) {
        Some(joints) if joints.len() == count => joints.iter().map(|j| j.name.clone()).collect(),
        _ => (1..=count).map(|i| format!("joint_{i}")).collect(),
    }
}

/// How one call reports robot states: with its session's model (joint names, the tool pose)
/// in its output frame, naming the configured robot. Cheap to clone into a stream.
#[derive(Debug, Clone)]
pub(crate) struct StateView {
    model: Option<Arc<RobotModel>>,
    output: OutputFrame,
    robot: String,
}

impl StateView {
    /// The view of a call on `session` (if any) answering in `output`; `robot` is the
    /// configured robot's URI.
    pub(crate) fn new(session: Option<&Session>, output: OutputFrame, robot: String) -> Self {
        Self {
            model: session.map(|s| s.spec.model.clone()),
            output,
            robot,
        }
    }

    /// `state` on the wire.
    pub(crate) fn to_wire(&self, state: &RobotState) -> pb::RobotState {
        let q = &state.joints.positions_rad;
        let names = joint_names(self.model.as_deref(), q.len());
        let tool_pose = self
            .model
            .as_deref()
            .filter(|m| m.dof() == q.len())
            .map(|m| self.output.pose_to_wire(&m.tool_pose(q)));
        pb::RobotState {
            tool_pose,
            ..robot_state_to_wire(state, &names, &self.robot)
        }
    }
}

/// A joint state on the wire.
pub(crate) fn joint_state_to_wire(
    joints: &holoplan_kortex::JointState,
    names: &[String],
) -> pb::JointState {
    pb::JointState {
        names: names.to_vec(),
        positions_rad: joints.positions_rad.clone(),
        velocities_rad_s: joints.velocities_rad_s.clone(),
    }
}

/// A robot fault, as the operator reads it.
pub(crate) fn fault_text(fault: &Fault) -> String {
    match fault {
        Fault::EmergencyStop => "emergency stop applied".to_owned(),
        Fault::Robot { code, description } => format!("{description} (code {code})"),
    }
}

/// The robot state on the wire; `robot` is the configured robot's URI.
pub(crate) fn robot_state_to_wire(
    state: &RobotState,
    names: &[String],
    robot: &str,
) -> pb::RobotState {
    let connection = match state.connection {
        ConnectionState::Connected => pb::ConnectionState::Connected,
        ConnectionState::Connecting => pb::ConnectionState::Connecting,
        ConnectionState::Idle | ConnectionState::Disconnected { .. } => {
            pb::ConnectionState::Disconnected
        }
    };
    let faulted = !state.faults.is_empty() || state.arm == ArmState::Faulted;
    let mut fault = state
        .faults
        .iter()
        .map(fault_text)
        .collect::<Vec<_>>()
        .join("; ");
    if let ConnectionState::Disconnected { reason } = &state.connection {
        // Not a robot fault, but the operator needs the reason just as much.
        if fault.is_empty() {
            fault = format!("disconnected: {reason}");
        }
    }
    pb::RobotState {
        connection: connection as i32,
        joints: Some(joint_state_to_wire(&state.joints, names)),
        faulted,
        fault,
        gripper_position: state.gripper.position,
        executing: state.arm == ArmState::Executing,
        robot: robot.to_owned(),
        tool_pose: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_kortex::JointState;

    fn state(q: Vec<f64>) -> RobotState {
        RobotState {
            connection: ConnectionState::Connected,
            joints: JointState {
                velocities_rad_s: vec![0.0; q.len()],
                positions_rad: q,
            },
            faults: Vec::new(),
            gripper: holoplan_kortex::GripperState::default(),
            arm: ArmState::Idle,
        }
    }

    #[test]
    fn the_tool_pose_is_fk_of_the_joints_with_the_model() {
        let model = crate::state::gen3_robotiq_2f85();
        let q = vec![0.1, 0.4, -2.9, -2.0, 0.3, 0.8, 1.2];
        let view = StateView {
            model: Some(model.clone()),
            output: OutputFrame::BASE,
            robot: "sim".into(),
        };
        let wire = view.to_wire(&state(q.clone()));
        let expected = holoplan_proto::convert::pose_to_wire(&model.tool_pose(&q), pb::Frame::Base);
        assert_eq!(wire.tool_pose, Some(expected));
        assert_eq!(wire.joints.unwrap().names[0], model.joints()[0].name);
        // Another joint count than the model's: no tool pose, generic names.
        let wire = view.to_wire(&state(vec![0.0; 6]));
        assert_eq!(wire.tool_pose, None);
        assert_eq!(wire.joints.unwrap().names[5], "joint_6");
        // No session, no model: no tool pose.
        let wire = StateView::new(None, OutputFrame::BASE, "sim".into()).to_wire(&state(q));
        assert_eq!(wire.tool_pose, None);
    }
}
