//! The `holoplan.v1.HoloPlan` service: decodes each call, checks it, runs it on its session, and
//! answers. Handlers return [`ServiceError`]; the table in [`crate::error`] picks the code.

use std::{pin::Pin, sync::Arc};

use holoplan_proto::{
    convert::{self, FieldPath},
    pb::{self, holo_plan_server::HoloPlan},
};
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::{
    calibration_rpc, error::ServiceError, session::Session, sessions_rpc, state::ServerState,
};

/// A server-streaming response.
pub type ResponseStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// The HoloPlan service over shared server state.
#[derive(Debug, Clone)]
pub struct HoloPlanService {
    state: Arc<ServerState>,
}

impl HoloPlanService {
    /// A service over `state`.
    pub fn new(state: Arc<ServerState>) -> Self {
        Self { state }
    }
}

impl HoloPlanService {
    /// Runs `handler` on session `id` with the request's sequence number in the session; requests
    /// on one session are serialised by its lock.
    async fn on_session<T>(
        &self,
        id: &str,
        handler: impl FnOnce(&ServerState, &mut Session, u64) -> Result<T, ServiceError>,
    ) -> Result<T, ServiceError> {
        let handle = self.state.sessions.get(session_id(id)?)?;
        let mut session = handle.lock().await;
        let sequence = session.next_sequence();
        session.last_used = tokio::time::Instant::now();
        handler(&self.state, &mut session, sequence)
    }
}

/// Answers a unary call from a handler's result.
fn answer<T>(result: Result<T, ServiceError>) -> Result<Response<T>, Status> {
    result.map(Response::new).map_err(Status::from)
}

/// The answer of an RPC whose capability is not built yet.
fn not_yet<T>(rpc: &'static str, capability: &'static str) -> Result<Response<T>, Status> {
    Err(ServiceError::Unimplemented { rpc, capability }.into())
}

/// A session id field that must be present.
pub(crate) fn session_id(id: &str) -> Result<&str, ServiceError> {
    if id.is_empty() {
        Err(FieldPath::root()
            .field("session_id")
            .error("is required")
            .into())
    } else {
        convert::short_string(&FieldPath::root().field("session_id"), id, 128)?;
        Ok(id)
    }
}

#[tonic::async_trait]
impl HoloPlan for HoloPlanService {
    async fn create_session(
        &self,
        request: Request<pb::CreateSessionRequest>,
    ) -> Result<Response<pb::CreateSessionResponse>, Status> {
        answer(sessions_rpc::create_session(
            &self.state,
            request.into_inner(),
        ))
    }

    async fn get_session(
        &self,
        request: Request<pb::GetSessionRequest>,
    ) -> Result<Response<pb::GetSessionResponse>, Status> {
        answer(sessions_rpc::get_session(&self.state, request.into_inner()).await)
    }

    async fn close_session(
        &self,
        request: Request<pb::CloseSessionRequest>,
    ) -> Result<Response<pb::CloseSessionResponse>, Status> {
        answer(sessions_rpc::close_session(&self.state, request.into_inner()).await)
    }

    async fn calibrate(
        &self,
        request: Request<pb::CalibrateRequest>,
    ) -> Result<Response<pb::CalibrateResponse>, Status> {
        let mut request = request.into_inner();
        let id = request.session_id.clone();
        answer(
            self.on_session(&id, |state, session, sequence| {
                calibration_rpc::calibrate(state, session, sequence, &mut request, &mut || {
                    Err(ServiceError::Unimplemented {
                        rpc: "Calibrate",
                        capability: "use_measured_tool_position (execution through the Kortex gateway)",
                    })
                })
            })
            .await,
        )
    }

    async fn report_accuracy(
        &self,
        request: Request<pb::ReportAccuracyRequest>,
    ) -> Result<Response<pb::ReportAccuracyResponse>, Status> {
        let request = request.into_inner();
        answer(
            self.on_session(&request.session_id, |state, session, _| {
                calibration_rpc::report_accuracy(state, session, &request)
            })
            .await,
        )
    }

    async fn update_scene(
        &self,
        _request: Request<pb::UpdateSceneRequest>,
    ) -> Result<Response<pb::UpdateSceneResponse>, Status> {
        not_yet("UpdateScene", "the planning core (scene, RRT* candidates)")
    }

    async fn plan_candidates(
        &self,
        _request: Request<pb::PlanCandidatesRequest>,
    ) -> Result<Response<pb::PlanCandidatesResponse>, Status> {
        not_yet(
            "PlanCandidates",
            "the planning core (scene, RRT* candidates)",
        )
    }

    type StreamCandidatesStream = ResponseStream<pb::StreamCandidatesResponse>;

    async fn stream_candidates(
        &self,
        _request: Request<pb::PlanCandidatesRequest>,
    ) -> Result<Response<Self::StreamCandidatesStream>, Status> {
        not_yet(
            "StreamCandidates",
            "the planning core (scene, RRT* candidates)",
        )
    }

    async fn select_path(
        &self,
        _request: Request<pb::SelectPathRequest>,
    ) -> Result<Response<pb::SelectPathResponse>, Status> {
        not_yet("SelectPath", "path selection")
    }

    async fn report_hologram_motion(
        &self,
        _request: Request<pb::ReportHologramMotionRequest>,
    ) -> Result<Response<pb::ReportHologramMotionResponse>, Status> {
        not_yet("ReportHologramMotion", "path selection")
    }

    type WatchSelectionStream = ResponseStream<pb::SelectionEvent>;

    async fn watch_selection(
        &self,
        _request: Request<pb::WatchSelectionRequest>,
    ) -> Result<Response<Self::WatchSelectionStream>, Status> {
        not_yet("WatchSelection", "path selection")
    }

    async fn solve_ik(
        &self,
        _request: Request<pb::SolveIkRequest>,
    ) -> Result<Response<pb::SolveIkResponse>, Status> {
        not_yet("SolveIK", "Gen3 inverse kinematics")
    }

    async fn preview(
        &self,
        _request: Request<pb::PreviewRequest>,
    ) -> Result<Response<pb::PreviewResponse>, Status> {
        not_yet("Preview", "path selection and preview")
    }

    type ExecuteStream = ResponseStream<pb::ExecuteProgress>;

    async fn execute(
        &self,
        _request: Request<pb::ExecuteRequest>,
    ) -> Result<Response<Self::ExecuteStream>, Status> {
        not_yet("Execute", "execution through the Kortex gateway")
    }

    async fn stop(
        &self,
        _request: Request<pb::StopRequest>,
    ) -> Result<Response<pb::StopResponse>, Status> {
        not_yet("Stop", "execution through the Kortex gateway")
    }

    async fn emergency_stop(
        &self,
        _request: Request<pb::EmergencyStopRequest>,
    ) -> Result<Response<pb::EmergencyStopResponse>, Status> {
        not_yet("EmergencyStop", "execution through the Kortex gateway")
    }

    async fn clear_faults(
        &self,
        _request: Request<pb::ClearFaultsRequest>,
    ) -> Result<Response<pb::ClearFaultsResponse>, Status> {
        not_yet("ClearFaults", "execution through the Kortex gateway")
    }

    async fn command_gripper(
        &self,
        _request: Request<pb::CommandGripperRequest>,
    ) -> Result<Response<pb::CommandGripperResponse>, Status> {
        not_yet("CommandGripper", "execution through the Kortex gateway")
    }

    async fn get_robot_state(
        &self,
        _request: Request<pb::GetRobotStateRequest>,
    ) -> Result<Response<pb::GetRobotStateResponse>, Status> {
        not_yet("GetRobotState", "execution through the Kortex gateway")
    }

    type WatchRobotStream = ResponseStream<pb::RobotState>;

    async fn watch_robot(
        &self,
        _request: Request<pb::WatchRobotRequest>,
    ) -> Result<Response<Self::WatchRobotStream>, Status> {
        not_yet("WatchRobot", "execution through the Kortex gateway")
    }
}
