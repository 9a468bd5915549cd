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
    calibration_rpc, error::ServiceError, kinematics_rpc, planning_rpc, preview_rpc, robot_rpc,
    selection_rpc, session::Session, sessions_rpc, state::ServerState,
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
    /// Turns true when the server shuts down (streams end then); None for unary-only calls.
    pub(crate) stopping: Option<tokio::sync::watch::Receiver<bool>>,
}

impl HoloPlanService {
    /// Starts a call on session `id`: NOT_FOUND for an unknown (or another session's) id.
    pub(crate) async fn begin(&self, id: &str) -> Result<SessionCall, Status> {
        crate::stack::record_session(id);
        let handle = self
            .state
            .sessions
            .get(session_id(id)?)
            .map_err(Status::from)?;
        let mut session = handle.lock_owned().await;
        let sequence = session.next_sequence();
        session.last_used = tokio::time::Instant::now();
        Ok(SessionCall {
            session,
            sequence,
            stopping: Some(self.state.stopping.subscribe()),
        })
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
    /// item as it is sent and the final status when the stream ends (CANCELLED as soon as the
    /// client went away, even between items), and answers with the stream.
    #[allow(
        dead_code,
        reason = "WatchSelection and Execute use it; they are being wired"
    )]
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
        let mut stopping = call.stopping.clone();
        drop(call);
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            let mut stream = std::pin::pin!(stream);
            let mut end: Option<Status> = None;
            loop {
                let shutting_down = async {
                    match stopping.as_mut() {
                        Some(s) => {
                            let _ = s.wait_for(|stop| *stop).await;
                        }
                        None => std::future::pending::<()>().await,
                    }
                };
                let item = tokio::select! {
                    item = stream.next() => item,
                    // A client gone from a quiet stream (no item to fail sending) still ends
                    // the call, so its recording gets its status.
                    () = tx.closed() => {
                        end = Some(Status::cancelled("the client went away"));
                        break;
                    }
                    () = shutting_down => {
                        let status = Status::unavailable("the server is shutting down");
                        end = Some(status.clone());
                        let _ = tx.send(Err(status)).await;
                        break;
                    }
                };
                let Some(item) = item else { break };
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
        crate::stack::record_session(&session.id);
        let sequence = session.next_sequence();
        let result = Ok(pb::CreateSessionResponse {
            session: Some(sessions_rpc::session_info(&session)),
        });
        Self::finish(
            SessionCall {
                session,
                sequence,
                stopping: None,
            },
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
            record_foxglove_scene(&call.session);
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
        request: Request<pb::UpdateSceneRequest>,
    ) -> Result<Response<pb::UpdateSceneResponse>, Status> {
        let request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let result = planning_rpc::update_scene(&self.state, &mut call.session, &request);
        if result.is_ok() {
            record_foxglove_scene(&call.session);
        }
        Self::finish(call, "UpdateScene", &request, result)
    }

    async fn plan_candidates(
        &self,
        request: Request<pb::PlanCandidatesRequest>,
    ) -> Result<Response<pb::PlanCandidatesResponse>, Status> {
        let deadline = planning_rpc::grpc_timeout(request.metadata());
        let mut request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let result = async {
            planning_rpc::fill_start_joints(&self.state, &mut request).await?;
            let prepared = planning_rpc::prepare_plan(
                &self.state,
                &mut call.session,
                call.sequence,
                &mut request,
                false,
            )?;
            let guard = planning_rpc::StopGuard::new(deadline);
            let outcome = planning_rpc::run_plan(&prepared, guard.flag(), |_| {}).await?;
            Ok(planning_rpc::store_plan(
                &mut call.session,
                &prepared,
                &outcome,
                &mut request,
            ))
        }
        .await;
        if result.is_ok() {
            record_foxglove_scene(&call.session);
        }
        Self::finish(call, "PlanCandidates", &request, result)
    }

    type StreamCandidatesStream = ResponseStream<pb::StreamCandidatesResponse>;

    async fn stream_candidates(
        &self,
        request: Request<pb::PlanCandidatesRequest>,
    ) -> Result<Response<Self::StreamCandidatesStream>, Status> {
        const RPC: &str = "StreamCandidates";
        let deadline = planning_rpc::grpc_timeout(request.metadata());
        let mut request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let recorder = call
            .session
            .recording
            .as_ref()
            .map(|r| r.call(call.sequence, RPC));
        let prepared = match async {
            planning_rpc::fill_start_joints(&self.state, &mut request).await?;
            planning_rpc::prepare_plan(
                &self.state,
                &mut call.session,
                call.sequence,
                &mut request,
                true,
            )
        }
        .await
        {
            Ok(p) => p,
            Err(e) => {
                let status = Status::from(e);
                if let Some(r) = &recorder {
                    r.request(&request);
                    r.status(Some(&status));
                }
                return Err(status);
            }
        };
        let (tx, rx) = tokio::sync::mpsc::channel(32);
        // The session stays locked until the plan is stored: calls on one session are serialised.
        tokio::spawn(async move {
            let guard = planning_rpc::StopGuard::new(deadline);
            let stop = guard.flag();
            let (found_tx, mut found_rx) = tokio::sync::mpsc::unbounded_channel();
            let run = planning_rpc::run_plan(&prepared, guard.flag(), move |c| {
                let _ = found_tx.send(c.clone());
            });
            let plan_id = planning_rpc::plan_id(&prepared);
            let total = planning_rpc::candidate_count(&prepared);
            let seed = request.seed.unwrap_or_default();
            let forward = async {
                let mut client_gone = false;
                while let Some(c) = found_rx.recv().await {
                    let message = pb::StreamCandidatesResponse {
                        plan_id: plan_id.clone(),
                        seed,
                        total,
                        candidate: Some(planning_rpc::candidate_to_wire(&prepared, &plan_id, &c)),
                    };
                    if let Some(r) = &recorder {
                        r.response(&message);
                    }
                    if !client_gone && tx.send(Ok(message)).await.is_err() {
                        client_gone = true;
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    }
                }
                client_gone
            };
            let (outcome, client_gone) = tokio::join!(run, forward);
            let status = match outcome {
                Ok(outcome) => {
                    planning_rpc::store_plan(&mut call.session, &prepared, &outcome, &mut request);
                    record_foxglove_scene(&call.session);
                    client_gone.then(|| Status::cancelled("the client went away"))
                }
                Err(e) => {
                    let status = Status::from(e);
                    let _ = tx.send(Err(status.clone())).await;
                    Some(status)
                }
            };
            if let Some(r) = &recorder {
                // The effective request (with the iterations each candidate ran) is only known
                // now; the reader groups a call's records by call number, in any order.
                r.request(&request);
                r.status(status.as_ref());
            }
            drop(call);
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn select_path(
        &self,
        request: Request<pb::SelectPathRequest>,
    ) -> Result<Response<pb::SelectPathResponse>, Status> {
        let request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let result = selection_rpc::select_path(&mut call.session, &request);
        if result.is_ok() {
            record_foxglove_scene(&call.session);
        }
        Self::finish(call, "SelectPath", &request, result)
    }

    async fn report_hologram_motion(
        &self,
        request: Request<pb::ReportHologramMotionRequest>,
    ) -> Result<Response<pb::ReportHologramMotionResponse>, Status> {
        let request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let result =
            selection_rpc::report_hologram_motion(&self.state, &mut call.session, &request);
        if let Ok(r) = &result
            && r.events
                .iter()
                .any(|e| e.kind == pb::SelectionEventKind::Selected as i32)
        {
            record_foxglove_scene(&call.session);
        }
        Self::finish(call, "ReportHologramMotion", &request, result)
    }

    type WatchSelectionStream = ResponseStream<pb::SelectionEvent>;

    async fn watch_selection(
        &self,
        request: Request<pb::WatchSelectionRequest>,
    ) -> Result<Response<Self::WatchSelectionStream>, Status> {
        let request = request.into_inner();
        let call = self.begin(&request.session_id).await?;
        // Subscribed under the session lock, so no event after this call is missed;
        // finish_stream releases the lock before streaming.
        let stream = Ok(selection_rpc::watch_selection(&call.session));
        Self::finish_stream(call, "WatchSelection", &request, stream)
    }

    async fn solve_ik(
        &self,
        request: Request<pb::SolveIkRequest>,
    ) -> Result<Response<pb::SolveIkResponse>, Status> {
        let mut request = request.into_inner();
        let mut call = self.begin(&request.session_id).await?;
        let result =
            kinematics_rpc::solve_ik(&self.state, &mut call.session, call.sequence, &mut request)
                .await;
        if let (Ok(r), Some(recording)) = (&result, &call.session.recording)
            && let Some(trajectory) = &r.trajectory
            && !r.trajectory_id.is_empty()
        {
            recording.foxglove_tool_path(&call.session.spec.model, trajectory);
        }
        Self::finish(call, "SolveIK", &request, result)
    }

    async fn preview(
        &self,
        request: Request<pb::PreviewRequest>,
    ) -> Result<Response<pb::PreviewResponse>, Status> {
        let request = request.into_inner();
        let call = self.begin(&request.session_id).await?;
        let result =
            preview_rpc::preview(&self.state, &call.session, call.sequence, &request).await;
        Self::finish(call, "Preview", &request, result)
    }

    type ExecuteStream = ResponseStream<pb::ExecuteProgress>;

    async fn execute(
        &self,
        request: Request<pb::ExecuteRequest>,
    ) -> Result<Response<Self::ExecuteStream>, Status> {
        robot_rpc::execute(self, &self.state, request).await
    }

    async fn stop(
        &self,
        request: Request<pb::StopRequest>,
    ) -> Result<Response<pb::StopResponse>, Status> {
        robot_rpc::stop(&self.state, request).await
    }

    async fn emergency_stop(
        &self,
        request: Request<pb::EmergencyStopRequest>,
    ) -> Result<Response<pb::EmergencyStopResponse>, Status> {
        robot_rpc::emergency_stop(&self.state, request).await
    }

    async fn clear_faults(
        &self,
        request: Request<pb::ClearFaultsRequest>,
    ) -> Result<Response<pb::ClearFaultsResponse>, Status> {
        robot_rpc::clear_faults(self, &self.state, request).await
    }

    async fn command_gripper(
        &self,
        request: Request<pb::CommandGripperRequest>,
    ) -> Result<Response<pb::CommandGripperResponse>, Status> {
        robot_rpc::command_gripper(self, &self.state, request).await
    }

    async fn get_robot_state(
        &self,
        request: Request<pb::GetRobotStateRequest>,
    ) -> Result<Response<pb::GetRobotStateResponse>, Status> {
        robot_rpc::get_robot_state(self, &self.state, request).await
    }

    type WatchRobotStream = ResponseStream<pb::RobotState>;

    async fn watch_robot(
        &self,
        request: Request<pb::WatchRobotRequest>,
    ) -> Result<Response<Self::WatchRobotStream>, Status> {
        robot_rpc::watch_robot(self, &self.state, request).await
    }
}

/// Records the session's Foxglove picture (its scene, the plan's candidates, the selected one)
/// after any of them changed.
fn record_foxglove_scene(session: &crate::session::Session) {
    if let Some(recording) = &session.recording {
        let candidates = session.plan.as_ref().map_or(&[][..], |p| &p.candidates[..]);
        let selected = session.selection.as_ref().map(|s| s.candidate_id.as_str());
        recording.foxglove_scene(&session.scene, candidates, selected);
    }
}
