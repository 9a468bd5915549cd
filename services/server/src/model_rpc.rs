//! GetRobotModel: the session's robot model as a client draws it (link frames and collision
//! shapes, [`crate::wire::model`]).
//!
//! Contract: works in any session state and changes nothing; the answer depends on the
//! session's model alone (the same bytes for the same model digest), so a client asks once and
//! caches it by `SessionInfo.robot_model_digest`. It is a call of its own rather than a
//! SessionInfo field because SessionInfo travels in every CreateSession, GetSession and
//! CloseSession answer (and their recordings), and the geometry never changes in a session.

use holoplan_proto::pb;

use crate::{call::Call, error::ServiceError, wire::model::robot_model_to_wire};

/// GetRobotModel.
pub(crate) fn get_robot_model(
    call: &mut Call,
    _request: &mut pb::GetRobotModelRequest,
) -> Result<pb::GetRobotModelResponse, ServiceError> {
    Ok(pb::GetRobotModelResponse {
        model: Some(robot_model_to_wire(&call.session.spec.model)),
    })
}
