//! The guards the robot-moving RPCs share: the operator token, the session's recording (no
//! motion goes unrecorded) and the gripper command's range. Each returns the error the client
//! sees, naming the RPC or the field.

use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};
use tonic::metadata::MetadataMap;

use crate::{error::ServiceError, session::Session, state::ServerState};

/// The operator check of the robot-moving RPCs (Execute, CommandGripper, ClearFaults): the
/// configured operator token, if any ([`crate::auth`]).
pub(crate) fn require_operator(
    state: &ServerState,
    metadata: &MetadataMap,
    rpc: &str,
) -> Result<(), ServiceError> {
    crate::auth::require_operator(state.config.operator_token.as_deref(), metadata, rpc)
}

/// Refuses robot motion (Execute, CommandGripper) in a session whose recording failed: no
/// robot motion goes unrecorded. Stop and the other calls go on.
pub(crate) fn require_recording(session: &Session, rpc: &str) -> Result<(), ServiceError> {
    match session.recording.as_ref().and_then(|r| r.fault()) {
        Some(fault) => Err(ServiceError::precondition(
            rpc,
            session.state.wire_name(),
            format!(
                "the session's recording failed ({fault}) and no robot motion goes unrecorded; \
                 close this session and open a new one"
            ),
        )),
        None => Ok(()),
    }
}

/// A gripper command's position, checked: `<path>.position` in [0, 1].
pub(crate) fn gripper_position(
    path: &FieldPath,
    command: Option<pb::GripperCommand>,
) -> Result<f64, ServiceError> {
    let command = convert::required(path, command.as_ref())?;
    Ok(convert::in_range(
        &path.field("position"),
        command.position,
        0.0,
        1.0,
    )?)
}
