//! The `holoplan.v1.HoloPlan` service: one short delegation per RPC. Each starts its call
//! ([`Call::begin`]), runs the RPC's handler (`handle(&mut Call, &mut Request)`, in the RPC's
//! module) and ends the call ([`Call::finish`] or [`Call::finish_stream`]), which records it.
//! Handlers return [`crate::error::ServiceError`]; the table in [`crate::error`] picks the code.
//! Stop and EmergencyStop act before anything else and are recorded afterwards
//! ([`call::record_acted`]): they never wait behind a session lock.

use std::{sync::Arc, time::Duration};

use holoplan_proto::pb::{self, holo_plan_server::HoloPlan};
use tonic::{Request, Response, Status};

/// The longest CloseSession waits for the session's streams to end before it closes anyway.
const STREAMS_END_WAIT: Duration = Duration::from_secs(2);

pub(crate) use crate::call::ResponseStream;
use crate::{
    calibration_rpc,
    call::{self, Call},
    kinematics_rpc, model_rpc, planning_rpc, preview_rpc, robot_rpc,
    robot_tape::{Observer, observing, observing_sync},
    selection_rpc, sessions_rpc,
    state::ServerState,
};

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

/// The sessions a Stop or EmergencyStop is recorded in besides the one it names: those whose
/// execution it may stop. On replay, the replayed session, whatever runs when it is replayed:
/// the call is in that session's file because an execution of it ran when it was recorded (it
/// may have ended before the replayed call, whose recorded request was logged after it acted).
fn stopped_sessions(state: &ServerState) -> Vec<String> {
    match (
        crate::robot_tape::current_replay_call(),
        &state.config.forced_session_id,
    ) {
        (Some(_), Some(replayed)) => vec![replayed.clone()],
        _ => state.executions.sessions(),
    }
}

#[tonic::async_trait]
impl HoloPlan for HoloPlanService {
    async fn create_session(
        &self,
        request: Request<pb::CreateSessionRequest>,
    ) -> Result<Response<pb::CreateSessionResponse>, Status> {
        let (metadata, _, mut request) = request.into_parts();
        let handle = sessions_rpc::create_session(&self.state, &mut request)?;
        let mut call = Call::open(&self.state, "CreateSession", metadata, handle).await;
        let result = sessions_rpc::created(&mut call, &mut request);
        call.finish(&request, result)
    }

    async fn close_session(
        &self,
        request: Request<pb::CloseSessionRequest>,
    ) -> Result<Response<pb::CloseSessionResponse>, Status> {
        // An execution of the session is stopped and its last record written before the
        // recording closes under it (the executor needs the session lock to end).
        let id = request.get_ref().session_id.clone();
        // What stopping the arm asked of the robot is recorded with this call.
        let observer = Observer::buffering();
        if self.state.sessions.get(&id).is_ok() {
            observing(
                Some(observer.clone()),
                robot_rpc::stop_executions(&self.state, Some(&id)),
            )
            .await;
            // Its streams end too, each with its last record, before the recording finishes.
            self.state.streams.close_session(&id);
            if tokio::time::timeout(STREAMS_END_WAIT, self.state.streams.drained(&id))
                .await
                .is_err()
            {
                tracing::warn!(session = %id, "a stream of a closing session did not end in time");
            }
        }
        let (mut call, mut request) = Call::begin(&self.state, "CloseSession", request).await?;
        call.record_robot_feedback(observer.take());
        let result = sessions_rpc::close_session(&mut call, &mut request);
        let recording = call.session.recording.as_ref().map(|r| r.finish_handle());
        let answer = call.finish(&request, result)?;
        if let Some(finish) = recording {
            finish.finish()?;
        }
        Ok(answer)
    }

    async fn get_session(
        &self,
        request: Request<pb::GetSessionRequest>,
    ) -> Result<Response<pb::GetSessionResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "GetSession", request).await?;
        let result = sessions_rpc::get_session(&mut call, &mut request);
        call.finish(&request, result)
    }

    async fn get_robot_model(
        &self,
        request: Request<pb::GetRobotModelRequest>,
    ) -> Result<Response<pb::GetRobotModelResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "GetRobotModel", request).await?;
        let result = model_rpc::get_robot_model(&mut call, &mut request);
        call.finish(&request, result)
    }

    async fn calibrate(
        &self,
        request: Request<pb::CalibrateRequest>,
    ) -> Result<Response<pb::CalibrateResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "Calibrate", request).await?;
        let observer = call.observer();
        let result = observing(
            observer,
            calibration_rpc::calibrate(&mut call, &mut request),
        )
        .await;
        call.finish(&request, result)
    }

    async fn report_accuracy(
        &self,
        request: Request<pb::ReportAccuracyRequest>,
    ) -> Result<Response<pb::ReportAccuracyResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "ReportAccuracy", request).await?;
        let result = calibration_rpc::report_accuracy(&mut call, &mut request);
        call.finish(&request, result)
    }

    async fn update_scene(
        &self,
        request: Request<pb::UpdateSceneRequest>,
    ) -> Result<Response<pb::UpdateSceneResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "UpdateScene", request).await?;
        let result = planning_rpc::update_scene(&mut call, &mut request);
        call.finish(&request, result)
    }

    async fn plan_candidates(
        &self,
        request: Request<pb::PlanCandidatesRequest>,
    ) -> Result<Response<pb::PlanCandidatesResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "PlanCandidates", request).await?;
        let observer = call.observer();
        let result = observing(
            observer,
            planning_rpc::plan_candidates(&mut call, &mut request),
        )
        .await;
        call.finish(&request, result)
    }

    type StreamCandidatesStream = ResponseStream<pb::StreamCandidatesResponse>;

    async fn stream_candidates(
        &self,
        request: Request<pb::PlanCandidatesRequest>,
    ) -> Result<Response<Self::StreamCandidatesStream>, Status> {
        let peer = request.remote_addr();
        let (mut call, mut request) = Call::begin(&self.state, "StreamCandidates", request).await?;
        let observer = call.observer();
        let prepared = match call.open_stream(peer) {
            Ok(permit) => observing(
                observer,
                planning_rpc::prepare_stream(&mut call, &mut request),
            )
            .await
            .map(|p| (p, permit)),
            Err(e) => Err(e),
        };
        call.stream_locked(request, prepared, planning_rpc::stream_candidates)
    }

    async fn select_path(
        &self,
        request: Request<pb::SelectPathRequest>,
    ) -> Result<Response<pb::SelectPathResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "SelectPath", request).await?;
        let result = selection_rpc::select_path(&mut call, &mut request);
        call.finish(&request, result)
    }

    async fn report_hologram_motion(
        &self,
        request: Request<pb::ReportHologramMotionRequest>,
    ) -> Result<Response<pb::ReportHologramMotionResponse>, Status> {
        let (mut call, mut request) =
            Call::begin(&self.state, "ReportHologramMotion", request).await?;
        let result = selection_rpc::report_hologram_motion(&mut call, &mut request);
        call.finish(&request, result)
    }

    type WatchSelectionStream = ResponseStream<pb::SelectionEvent>;

    async fn watch_selection(
        &self,
        request: Request<pb::WatchSelectionRequest>,
    ) -> Result<Response<Self::WatchSelectionStream>, Status> {
        let peer = request.remote_addr();
        let (mut call, mut request) = Call::begin(&self.state, "WatchSelection", request).await?;
        let result = call.open_stream(peer).and_then(|permit| {
            selection_rpc::watch_selection(&mut call, &mut request).map(|s| (s, permit))
        });
        call.finish_stream(&request, result)
    }

    async fn solve_ik(
        &self,
        request: Request<pb::SolveIkRequest>,
    ) -> Result<Response<pb::SolveIkResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "SolveIK", request).await?;
        let observer = call.observer();
        let result = observing(observer, kinematics_rpc::solve_ik(&mut call, &mut request)).await;
        call.finish(&request, result)
    }

    async fn preview(
        &self,
        request: Request<pb::PreviewRequest>,
    ) -> Result<Response<pb::PreviewResponse>, Status> {
        let (mut call, mut request) = Call::begin(&self.state, "Preview", request).await?;
        let observer = call.observer();
        let result = observing(observer, preview_rpc::preview(&mut call, &mut request)).await;
        call.finish(&request, result)
    }

    type ExecuteStream = ResponseStream<pb::ExecuteProgress>;

    async fn execute(
        &self,
        request: Request<pb::ExecuteRequest>,
    ) -> Result<Response<Self::ExecuteStream>, Status> {
        let peer = request.remote_addr();
        let (mut call, mut request) = Call::begin(&self.state, "Execute", request).await?;
        let observer = call.observer();
        let result = match call.open_stream(peer) {
            Ok(permit) => observing(observer, robot_rpc::execute(&mut call, &mut request))
                .await
                .map(|s| (s, permit)),
            Err(e) => Err(e),
        };
        // A client that takes no progress for the watchdog is gone: the arm is stopped.
        let patience = self.state.config.execution_watchdog;
        call.finish_stream_to_end(&request, result, patience)
    }

    async fn heartbeat(
        &self,
        request: Request<pb::HeartbeatRequest>,
    ) -> Result<Response<pb::HeartbeatResponse>, Status> {
        let request = request.into_inner();
        let result = robot_rpc::heartbeat(&self.state, &request);
        call::record_acted(&self.state, "Heartbeat", request, result, &[], Vec::new())
    }

    async fn stop(
        &self,
        request: Request<pb::StopRequest>,
    ) -> Result<Response<pb::StopResponse>, Status> {
        let request = request.into_inner();
        // Whose arm this stops: recorded there too, whatever session the request names.
        let running = stopped_sessions(&self.state);
        let observer = Observer::buffering();
        let result = observing(
            Some(observer.clone()),
            robot_rpc::stop(&self.state, &request),
        )
        .await;
        call::record_acted(
            &self.state,
            "Stop",
            request,
            result,
            &running,
            observer.take(),
        )
    }

    async fn emergency_stop(
        &self,
        request: Request<pb::EmergencyStopRequest>,
    ) -> Result<Response<pb::EmergencyStopResponse>, Status> {
        let request = request.into_inner();
        let running = stopped_sessions(&self.state);
        let observer = Observer::buffering();
        let result = observing(
            Some(observer.clone()),
            robot_rpc::emergency_stop(&self.state, &request),
        )
        .await;
        call::record_acted(
            &self.state,
            "EmergencyStop",
            request,
            result,
            &running,
            observer.take(),
        )
    }

    async fn clear_faults(
        &self,
        request: Request<pb::ClearFaultsRequest>,
    ) -> Result<Response<pb::ClearFaultsResponse>, Status> {
        let (mut call, mut request) =
            Call::begin_optional(&self.state, "ClearFaults", request).await?;
        let observer = call.observer();
        let result = observing(observer, robot_rpc::clear_faults(&mut call, &mut request)).await;
        call.finish(&request, result)
    }

    async fn command_gripper(
        &self,
        request: Request<pb::CommandGripperRequest>,
    ) -> Result<Response<pb::CommandGripperResponse>, Status> {
        let (mut call, mut request) =
            Call::begin_optional(&self.state, "CommandGripper", request).await?;
        let observer = call.observer();
        let result = observing(
            observer,
            robot_rpc::command_gripper(&mut call, &mut request),
        )
        .await;
        call.finish(&request, result)
    }

    async fn get_robot_state(
        &self,
        request: Request<pb::GetRobotStateRequest>,
    ) -> Result<Response<pb::GetRobotStateResponse>, Status> {
        let (mut call, mut request) =
            Call::begin_optional(&self.state, "GetRobotState", request).await?;
        let observer = call.observer();
        let result = observing(
            observer,
            robot_rpc::get_robot_state(&mut call, &mut request),
        )
        .await;
        call.finish(&request, result)
    }

    type WatchRobotStream = ResponseStream<pb::RobotState>;

    async fn watch_robot(
        &self,
        request: Request<pb::WatchRobotRequest>,
    ) -> Result<Response<Self::WatchRobotStream>, Status> {
        let peer = request.remote_addr();
        let (mut call, mut request) =
            Call::begin_optional(&self.state, "WatchRobot", request).await?;
        let observer = call.observer();
        // The stream's task is spawned inside and keeps the observer.
        let result = observing_sync(observer, || {
            call.open_stream(peer).and_then(|permit| {
                robot_rpc::watch_robot(&mut call, &mut request).map(|s| (s, permit))
            })
        });
        call.finish_stream(&request, result)
    }
}
