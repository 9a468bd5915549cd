//! The `holoplan.v1.HoloPlan` service: decodes each call, checks it, runs it on its session, and
//! answers. Handlers return [`ServiceError`]; the table in [`crate::error`] picks the code.

use std::{pin::Pin, sync::Arc};

use holoplan_proto::{
    convert::{self, FieldPath},
    pb::{self, holo_plan_server::HoloPlan},
};
use prost::Message;
use tokio::sync::OwnedMutexGuard;
use tokio_stream::{Stream, StreamExt};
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

/// A call in progress on a session: the session (locked: calls on one session are
/// serialised) and the call's sequence number in it.
pub(crate) struct SessionCall {
    /// The locked session.
    pub(crate) session: OwnedMutexGuard<Session>,
    /// The call's sequence number in the session (1-based).
    pub(crate) sequence: u64,
}

impl HoloPlanService {
    /// Starts a call on session `id`: NOT_FOUND for an unknown (or another session's) id.
    pub(crate) async fn begin(&self, id: &str) -> Result<SessionCall, Status> {
        let handle = self
            .state
            .sessions
            .get(session_id(id)?)
            .map_err(Status::from)?;
        let mut session = handle.lock_owned().await;
        let sequence = session.next_sequence();
        session.last_used = tokio::time::Instant::now();
        Ok(SessionCall { session, sequence })
    }

    /// Ends a unary call: records its effective request, its response or status, and answers.
    pub(crate) fn finish<Req: Message, Resp: Message>(
        call: SessionCall,
        rpc: &'static str,
        request: &Req,
        result: Result<Resp, ServiceError>,
    ) -> Result<Response<Resp>, Status> {
        let result = result.map_err(Status::from);
        if let Some(recording) = &call.session.recording {
            let recorder = recording.call(call.sequence, rpc);
            recorder.request(request);
            match &result {
                Ok(response) => {
                    recorder.response(response);
                    recorder.status(None);
                }
                Err(status) => recorder.status(Some(status)),
            }
        }
        result.map(Response::new)
    }

    /// Ends the setup of a server-streaming call: records its effective request now, then each
    /// item as it is sent and the final status when the stream ends (CANCELLED if the client
    /// went away), and answers with the stream.
    pub(crate) fn finish_stream<Req, T, S>(
        call: SessionCall,
        rpc: &'static str,
        request: &Req,
        result: Result<S, ServiceError>,
    ) -> Result<Response<ResponseStream<T>>, Status>
    where
        Req: Message,
        T: Message + Send + 'static,
        S: Stream<Item = Result<T, ServiceError>> + Send + 'static,
    {
        let recorder = call
            .session
            .recording
            .as_ref()
            .map(|r| r.call(call.sequence, rpc));
        if let Some(recorder) = &recorder {
            recorder.request(request);
        }
        let stream = match result {
            Ok(stream) => stream,
            Err(error) => {
                let status = Status::from(error);
                if let Some(recorder) = &recorder {
                    recorder.status(Some(&status));
                }
                return Err(status);
            }
        };
        drop(call);
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            let mut stream = std::pin::pin!(stream);
            let mut end: Option<Status> = None;
            while let Some(item) = stream.next().await {
                match item {
                    Ok(message) => {
                        if let Some(recorder) = &recorder {
                            recorder.response(&message);
                        }
                        if tx.send(Ok(message)).await.is_err() {
                            end = Some(Status::cancelled("the client went away"));
                            break;
                        }
                    }
                    Err(error) => {
                        let status = Status::from(error);
                        end = Some(status.clone());
                        let _ = tx.send(Err(status)).await;
                        break;
                    }
                }
            }
            if let Some(recorder) = &recorder {
                recorder.status(end.as_ref());
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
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
        let mut request = request.into_inner();
        // Refusals before a session exists have no session to be recorded in.
        let handle =
            sessions_rpc::create_session(&self.state, &mut request).map_err(Status::from)?;
        let mut session = handle.lock_owned().await;
        let sequence = session.next_sequence();
        let result = Ok(pb::CreateSessionResponse {
            session: Some(sessions_rpc::session_info(&session)),
        });
        Self::finish(
            SessionCall { session, sequence },
            "CreateSession",
            &request,
            result,
        )
    }

    async fn get_session(
        &self,
        request: Request<pb::GetSessionRequest>,
    ) -> Result<Response<pb::GetSessionResponse>, Status> {
        let request = request.into_inner();
        let call = self.begin(&request.session_id).await?;
        let result = Ok(pb::GetSessionResponse {
            session: Some(sessions_rpc::session_info(&call.session)),
        });
        Self::finish(call, "GetSession", &request, result)
    }

    async fn close_session(
        &self,
        request: Request<pb::CloseSessionRequest>,
    ) -> Result<Response<pb::CloseSessionResponse>, Status> {
        let request = request.into_inner();
        let call = self.begin(&request.session_id).await?;
        self.state
            .sessions
            .remove(&request.session_id)
            .map_err(Status::from)?;
        let result = Ok(pb::CloseSessionResponse {
            session: Some(sessions_rpc::session_info(&call.session)),
        });
        let recording = call.session.recording.as_ref().map(|r| r.finish_handle());
        let answer = Self::finish(call, "CloseSession", &request, result);
        if let Some(finish) = recording {
            finish.finish().map_err(Status::from)?;
        }
        answer
    }

    async fn calibrate(
        &self,
        request: Request<pb::CalibrateRequest>,
    ) -> Result<Response<pb::CalibrateResponse>, Status> {
        let mut request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let result =
            calibration_rpc::calibrate(&self.state, &mut call.session, call.sequence, &mut request)
                .await;
        if result.is_ok()
            && let (Some(recording), Some(calibration)) =
                (&call.session.recording, &call.session.calibration)
        {
            recording.foxglove_calibration(&calibration.base_from_world);
        }
        Self::finish(call, "Calibrate", &request, result)
    }

    async fn report_accuracy(
        &self,
        request: Request<pb::ReportAccuracyRequest>,
    ) -> Result<Response<pb::ReportAccuracyResponse>, Status> {
        let request = request.into_inner();
        let call = self.begin(&request.session_id).await?;
        let result = calibration_rpc::report_accuracy(&self.state, &call.session, &request);
        Self::finish(call, "ReportAccuracy", &request, result)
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
