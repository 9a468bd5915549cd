//! The driver's types to and from their recorded form (`holoplan.v1.Recorded*`), exactly: every
//! float is carried as its bits, every enum by a stable name, so that a replay serves back what
//! the driver said. Decoding names what is wrong with a record it cannot read.

use holoplan_kortex::{
    AbortReason, ArmState, ConnectionState, DriverError, ErrorClass, Fault, GripperState,
    JointState, Progress, ProgressStatus, RobotState,
};
use holoplan_proto::pb;

/// Measured joints, recorded (names empty: the driver has none).
pub(crate) fn joints_to_wire(joints: &JointState) -> pb::JointState {
    pb::JointState {
        names: Vec::new(),
        positions_rad: joints.positions_rad.clone(),
        velocities_rad_s: joints.velocities_rad_s.clone(),
    }
}

/// Recorded joints back.
pub(crate) fn joints_from_wire(joints: Option<&pb::JointState>) -> JointState {
    joints.map_or_else(JointState::default, |j| JointState {
        positions_rad: j.positions_rad.clone(),
        velocities_rad_s: j.velocities_rad_s.clone(),
    })
}

fn fault_to_wire(fault: &Fault) -> pb::RecordedFault {
    match fault {
        Fault::EmergencyStop => pb::RecordedFault {
            kind: "emergency_stop".into(),
            ..Default::default()
        },
        Fault::Robot { code, description } => pb::RecordedFault {
            kind: "robot".into(),
            code: *code,
            description: description.clone(),
        },
    }
}

fn fault_from_wire(fault: &pb::RecordedFault) -> Result<Fault, String> {
    match fault.kind.as_str() {
        "emergency_stop" => Ok(Fault::EmergencyStop),
        "robot" => Ok(Fault::Robot {
            code: fault.code,
            description: fault.description.clone(),
        }),
        other => Err(format!("unknown fault kind {other:?}")),
    }
}

/// A robot state, recorded.
pub(crate) fn state_to_wire(state: &RobotState) -> pb::RecordedRobotState {
    let (connection, disconnect_reason) = match &state.connection {
        ConnectionState::Idle => ("idle", String::new()),
        ConnectionState::Connecting => ("connecting", String::new()),
        ConnectionState::Connected => ("connected", String::new()),
        ConnectionState::Disconnected { reason } => ("disconnected", reason.clone()),
    };
    let arm = match state.arm {
        ArmState::Unknown => "unknown",
        ArmState::Idle => "idle",
        ArmState::Executing => "executing",
        ArmState::Faulted => "faulted",
    };
    pb::RecordedRobotState {
        connection: connection.into(),
        disconnect_reason,
        joints: Some(joints_to_wire(&state.joints)),
        faults: state.faults.iter().map(fault_to_wire).collect(),
        gripper_position: state.gripper.position,
        arm: arm.into(),
    }
}

/// A recorded robot state back.
pub(crate) fn state_from_wire(state: &pb::RecordedRobotState) -> Result<RobotState, String> {
    let connection = match state.connection.as_str() {
        "idle" => ConnectionState::Idle,
        "connecting" => ConnectionState::Connecting,
        "connected" => ConnectionState::Connected,
        "disconnected" => ConnectionState::Disconnected {
            reason: state.disconnect_reason.clone(),
        },
        other => return Err(format!("unknown connection state {other:?}")),
    };
    let arm = match state.arm.as_str() {
        "unknown" => ArmState::Unknown,
        "idle" => ArmState::Idle,
        "executing" => ArmState::Executing,
        "faulted" => ArmState::Faulted,
        other => return Err(format!("unknown arm state {other:?}")),
    };
    Ok(RobotState {
        connection,
        joints: joints_from_wire(state.joints.as_ref()),
        faults: state
            .faults
            .iter()
            .map(fault_from_wire)
            .collect::<Result<_, _>>()?,
        gripper: GripperState {
            position: state.gripper_position,
        },
        arm,
    })
}

/// A progress event, recorded.
pub(crate) fn progress_to_wire(event: &Progress) -> pb::RecordedProgress {
    let mut wire = pb::RecordedProgress {
        seq: event.seq,
        time_from_start_s: event.time_from_start_s,
        fraction: event.fraction,
        joints: Some(joints_to_wire(&event.joints)),
        ..Default::default()
    };
    wire.status = match &event.status {
        ProgressStatus::Started => "started",
        ProgressStatus::Moving => "moving",
        ProgressStatus::WaypointReached { index } => {
            wire.waypoint_index = u64::try_from(*index).unwrap_or(u64::MAX);
            "waypoint_reached"
        }
        ProgressStatus::Done => "done",
        ProgressStatus::Aborted { reason } => {
            wire.abort_reason = match reason {
                AbortReason::Stopped => "stopped",
                AbortReason::EmergencyStop => "emergency_stop",
                AbortReason::ConnectionInactivity => "connection_inactivity",
                AbortReason::Disconnected => "disconnected",
                AbortReason::CompletionTimeout { timeout_ms } => {
                    wire.timeout_ms = *timeout_ms;
                    "completion_timeout"
                }
                AbortReason::Robot {
                    sub_code,
                    description,
                } => {
                    wire.sub_code = *sub_code;
                    wire.description.clone_from(description);
                    "robot"
                }
            }
            .into();
            "aborted"
        }
        ProgressStatus::Faulted { fault } => {
            wire.fault = Some(fault_to_wire(fault));
            "faulted"
        }
    }
    .into();
    wire
}

/// A recorded progress event back.
pub(crate) fn progress_from_wire(event: &pb::RecordedProgress) -> Result<Progress, String> {
    let status = match event.status.as_str() {
        "started" => ProgressStatus::Started,
        "moving" => ProgressStatus::Moving,
        "waypoint_reached" => ProgressStatus::WaypointReached {
            index: usize::try_from(event.waypoint_index)
                .map_err(|_| format!("waypoint index {} too large", event.waypoint_index))?,
        },
        "done" => ProgressStatus::Done,
        "aborted" => ProgressStatus::Aborted {
            reason: match event.abort_reason.as_str() {
                "stopped" => AbortReason::Stopped,
                "emergency_stop" => AbortReason::EmergencyStop,
                "connection_inactivity" => AbortReason::ConnectionInactivity,
                "disconnected" => AbortReason::Disconnected,
                "completion_timeout" => AbortReason::CompletionTimeout {
                    timeout_ms: event.timeout_ms,
                },
                "robot" => AbortReason::Robot {
                    sub_code: event.sub_code,
                    description: event.description.clone(),
                },
                other => return Err(format!("unknown abort reason {other:?}")),
            },
        },
        "faulted" => ProgressStatus::Faulted {
            fault: fault_from_wire(
                event
                    .fault
                    .as_ref()
                    .ok_or("a faulted progress event without its fault")?,
            )?,
        },
        other => return Err(format!("unknown progress status {other:?}")),
    };
    Ok(Progress {
        seq: event.seq,
        time_from_start_s: event.time_from_start_s,
        fraction: event.fraction,
        joints: joints_from_wire(event.joints.as_ref()),
        status,
    })
}

/// A driver error, recorded: its class and its text (all a caller decides on).
pub(crate) fn error_to_wire(error: &DriverError) -> pb::RecordedDriverError {
    pb::RecordedDriverError {
        class: error.class().name().into(),
        text: error.to_string(),
    }
}

/// A recorded driver error back, as [`DriverError::Recorded`].
pub(crate) fn error_from_wire(error: &pb::RecordedDriverError) -> Result<DriverError, String> {
    let class = ErrorClass::from_name(&error.class)
        .ok_or_else(|| format!("unknown driver error class {:?}", error.class))?;
    Ok(DriverError::Recorded {
        class,
        text: error.text.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints(seed: f64) -> JointState {
        JointState {
            positions_rad: vec![seed, -0.0, f64::MIN_POSITIVE, 1.0 / 3.0],
            velocities_rad_s: vec![seed * 1e-9, 2.5],
        }
    }

    fn bits(j: &JointState) -> Vec<u64> {
        j.positions_rad
            .iter()
            .chain(&j.velocities_rad_s)
            .map(|x| x.to_bits())
            .collect()
    }

    #[test]
    fn every_robot_state_comes_back_bit_for_bit() {
        let connections = [
            ConnectionState::Idle,
            ConnectionState::Connecting,
            ConnectionState::Connected,
            ConnectionState::Disconnected {
                reason: "eof".into(),
            },
        ];
        let arms = [
            ArmState::Unknown,
            ArmState::Idle,
            ArmState::Executing,
            ArmState::Faulted,
        ];
        for connection in connections {
            for arm in arms.clone() {
                let state = RobotState {
                    connection: connection.clone(),
                    joints: joints(0.1),
                    faults: vec![
                        Fault::EmergencyStop,
                        Fault::Robot {
                            code: 9,
                            description: "over current".into(),
                        },
                    ],
                    gripper: GripperState { position: 0.7 },
                    arm,
                };
                let back = state_from_wire(&state_to_wire(&state)).unwrap();
                assert_eq!(back, state);
                assert_eq!(bits(&back.joints), bits(&state.joints));
                assert_eq!(
                    back.gripper.position.to_bits(),
                    state.gripper.position.to_bits()
                );
            }
        }
    }

    #[test]
    fn every_progress_status_comes_back_bit_for_bit() {
        let statuses = [
            ProgressStatus::Started,
            ProgressStatus::Moving,
            ProgressStatus::WaypointReached { index: 12 },
            ProgressStatus::Done,
            ProgressStatus::Aborted {
                reason: AbortReason::Stopped,
            },
            ProgressStatus::Aborted {
                reason: AbortReason::EmergencyStop,
            },
            ProgressStatus::Aborted {
                reason: AbortReason::ConnectionInactivity,
            },
            ProgressStatus::Aborted {
                reason: AbortReason::Disconnected,
            },
            ProgressStatus::Aborted {
                reason: AbortReason::CompletionTimeout { timeout_ms: 7_000 },
            },
            ProgressStatus::Aborted {
                reason: AbortReason::Robot {
                    sub_code: 3,
                    description: "joint limit".into(),
                },
            },
            ProgressStatus::Faulted {
                fault: Fault::Robot {
                    code: 4,
                    description: "brake".into(),
                },
            },
        ];
        for (i, status) in statuses.into_iter().enumerate() {
            let event = Progress {
                seq: u32::try_from(i).unwrap(),
                time_from_start_s: 0.1 * i as f64,
                fraction: 1.0 / 7.0,
                joints: joints(i as f64),
                status,
            };
            let back = progress_from_wire(&progress_to_wire(&event)).unwrap();
            assert_eq!(back, event);
            assert_eq!(
                back.time_from_start_s.to_bits(),
                event.time_from_start_s.to_bits()
            );
            assert_eq!(bits(&back.joints), bits(&event.joints));
        }
    }

    #[test]
    fn unknown_names_are_refused_with_what_is_wrong() {
        let state = pb::RecordedRobotState {
            connection: "sideways".into(),
            ..Default::default()
        };
        assert!(state_from_wire(&state).unwrap_err().contains("sideways"));
        let error = pb::RecordedDriverError {
            class: "cosmic".into(),
            text: String::new(),
        };
        assert!(error_from_wire(&error).unwrap_err().contains("cosmic"));
    }
}
