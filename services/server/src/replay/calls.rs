//! Feeding one recorded request to the service: the request decoded with the prost type of its
//! RPC (a match on the method name), the trait method called directly, and the answer encoded
//! back to bytes: a unary response, or a stream of encoded items.

use std::pin::Pin;

use holoplan_proto::pb::{self, holo_plan_server::HoloPlan};
use prost::Message;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Status};

use super::error::ReplayError;
pub(crate) use crate::recording::status_record;
use crate::service::HoloPlanService;

/// A streaming call's encoded items.
pub(crate) type ByteStream = Pin<Box<dyn Stream<Item = Result<Vec<u8>, Status>> + Send>>;

/// What a call answered when it was started.
pub(crate) enum Started {
    /// A unary call's encoded response, or its error.
    Unary(Result<Vec<u8>, Status>),
    /// A server-streaming call's stream, or the error that refused it.
    Stream(Result<ByteStream, Status>),
}

fn decode<M: Message + Default>(call: u32, rpc: &str, bytes: &[u8]) -> Result<M, ReplayError> {
    M::decode(bytes).map_err(|e| ReplayError::BadRequest {
        call,
        rpc: rpc.to_owned(),
        reason: e.to_string(),
    })
}

fn boxed<T, S>(stream: S) -> ByteStream
where
    T: Message,
    S: Stream<Item = Result<T, Status>> + Send + 'static,
{
    Box::pin(stream.map(|item| item.map(|m| m.encode_to_vec())))
}

/// Starts call `call` of `rpc` with the recorded `request` bytes.
pub(crate) async fn start(
    service: &HoloPlanService,
    call: u32,
    rpc: &str,
    request: &[u8],
) -> Result<Started, ReplayError> {
    macro_rules! unary {
        ($method:ident, $req:ty) => {{
            let request: $req = decode(call, rpc, request)?;
            Started::Unary(
                service
                    .$method(Request::new(request))
                    .await
                    .map(|r| r.into_inner().encode_to_vec()),
            )
        }};
    }
    macro_rules! stream {
        ($method:ident, $req:ty) => {{
            let request: $req = decode(call, rpc, request)?;
            Started::Stream(
                service
                    .$method(Request::new(request))
                    .await
                    .map(|r| boxed(r.into_inner())),
            )
        }};
    }
    Ok(match rpc {
        "CreateSession" => unary!(create_session, pb::CreateSessionRequest),
        "GetSession" => unary!(get_session, pb::GetSessionRequest),
        "CloseSession" => unary!(close_session, pb::CloseSessionRequest),
        "GetRobotModel" => unary!(get_robot_model, pb::GetRobotModelRequest),
        "Calibrate" => unary!(calibrate, pb::CalibrateRequest),
        "ReportAccuracy" => unary!(report_accuracy, pb::ReportAccuracyRequest),
        "UpdateScene" => unary!(update_scene, pb::UpdateSceneRequest),
        "PlanCandidates" => unary!(plan_candidates, pb::PlanCandidatesRequest),
        "StreamCandidates" => stream!(stream_candidates, pb::PlanCandidatesRequest),
        "SelectPath" => unary!(select_path, pb::SelectPathRequest),
        "ReportHologramMotion" => unary!(report_hologram_motion, pb::ReportHologramMotionRequest),
        "WatchSelection" => stream!(watch_selection, pb::WatchSelectionRequest),
        "SolveIK" => unary!(solve_ik, pb::SolveIkRequest),
        "Preview" => unary!(preview, pb::PreviewRequest),
        "Execute" => stream!(execute, pb::ExecuteRequest),
        "Heartbeat" => unary!(heartbeat, pb::HeartbeatRequest),
        "Stop" => unary!(stop, pb::StopRequest),
        "EmergencyStop" => unary!(emergency_stop, pb::EmergencyStopRequest),
        "ClearFaults" => unary!(clear_faults, pb::ClearFaultsRequest),
        "CommandGripper" => unary!(command_gripper, pb::CommandGripperRequest),
        "GetRobotState" => unary!(get_robot_state, pb::GetRobotStateRequest),
        "WatchRobot" => stream!(watch_robot, pb::WatchRobotRequest),
        other => {
            return Err(ReplayError::UnknownRpc {
                call,
                rpc: other.to_owned(),
            });
        }
    })
}
