//! The robot's state on the wire: joint names, joint states, faults, connection.

use holoplan_kortex::{ArmState, ConnectionState, Fault, RobotState};
use holoplan_proto::pb;

use crate::session::Session;

/// The joint names reported with robot joints: the session model's, or `joint_1 ..` when there
/// is no session (or the counts differ).
pub(crate) fn joint_names(session: Option<&Session>, count: usize) -> Vec<String> {
    match session.map(|s| s.spec.model.joints()) {
        Some(joints) if joints.len() == count => joints.iter().map(|j| j.name.clone()).collect(),
        _ => (1..=count).map(|i| format!("joint_{i}")).collect(),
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
    }
}
