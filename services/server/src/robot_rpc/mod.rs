//! The robot RPCs: GetRobotState, WatchRobot, Stop, EmergencyStop, ClearFaults, CommandGripper
//! (here) and Execute ([`execute`], with its pre-send checks in [`checks`] and the zones it has the
//! robot enforce in [`zones`]).
//!
//! Contract:
//! - Every robot RPC works in any session state, and `session_id` may be empty. A given session
//!   id must name an open session (NOT_FOUND otherwise), except for Stop and EmergencyStop,
//!   which always act, at once, for anyone: they stop the robot first and record themselves in
//!   the session afterwards (if it is known), without waiting for a call in progress on it.
//! - Robot errors go through `From<DriverError> for ServiceError` (unreachable: UNAVAILABLE,
//!   busy: ABORTED, faulted or refusing: FAILED_PRECONDITION).
//! - Whenever a call reads the robot (GetRobotState, Execute's stale-plan guard, Calibrate's
//!   measured tool position) the state read is recorded as robot feedback of that call, so that
//!   a replay can serve it.
//! - The robot-moving RPCs (Execute, CommandGripper, ClearFaults) pass [`require_operator`].

mod checks;
mod execute;
mod zones;

use std::{sync::Arc, time::Duration};

use holoplan_kortex::{ArmState, ConnectionState, Fault, RobotState};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};
use prost::Message;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, metadata::MetadataMap};

use crate::{
    error::ServiceError,
    service::{HoloPlanService, ResponseStream, SessionCall},
    session::{Session, SessionHandle},
    state::ServerState,
};

pub(crate) use execute::execute;

/// WatchRobot's rate when the request says 0, messages per second.
pub(crate) const DEFAULT_WATCH_RATE_HZ: u32 = 20;
/// WatchRobot's highest rate, messages per second.
pub(crate) const MAX_WATCH_RATE_HZ: u32 = 100;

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

fn fault_text(fault: &Fault) -> String {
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

/// The robot's state now: the watched state with freshly measured joints when connected (the
/// watch may lag a motion by one progress period).
pub(crate) async fn read_robot_state(state: &ServerState) -> RobotState {
    let mut snapshot = state.robot.watch_state().borrow().clone();
    if snapshot.connection == ConnectionState::Connected
        && let Ok(joints) = state.robot.joint_state().await
    {
        snapshot.joints = joints;
    }
    snapshot
}

/// Records `state` as robot feedback of call `sequence` (`rpc`) of `session`, if it records.
pub(crate) fn record_feedback(
    session: &Session,
    sequence: u64,
    rpc: &'static str,
    state: &pb::RobotState,
) {
    if let Some(recording) = &session.recording {
        recording.call(sequence, rpc).robot_feedback(state);
    }
}

/// The robot's measured joints for call `sequence` (`rpc`) of `session`, recorded as robot
/// feedback. UNAVAILABLE when the robot cannot be read.
pub(crate) async fn measured_joints(
    state: &ServerState,
    session: &Session,
    sequence: u64,
    rpc: &'static str,
) -> Result<Vec<f64>, ServiceError> {
    let joints = state.robot.joint_state().await?;
    let mut snapshot = state.robot.watch_state().borrow().clone();
    snapshot.joints = joints;
    let names = joint_names(Some(session), snapshot.joints.positions_rad.len());
    let wire = robot_state_to_wire(&snapshot, &names, &state.config.robot.to_uri());
    record_feedback(session, sequence, rpc, &wire);
    Ok(snapshot.joints.positions_rad)
}

/// Starts a call on the session `id` if one is given (NOT_FOUND when unknown).
async fn begin_optional(
    service: &HoloPlanService,
    id: &str,
) -> Result<Option<SessionCall>, Status> {
    if id.is_empty() {
        Ok(None)
    } else {
        service.begin(id).await.map(Some)
    }
}

/// Ends a unary call, recorded when it has a session.
fn answer<Req: Message, Resp: Message>(
    call: Option<SessionCall>,
    rpc: &'static str,
    request: &Req,
    result: Result<Resp, ServiceError>,
) -> Result<Response<Resp>, Status> {
    match call {
        Some(call) => HoloPlanService::finish(call, rpc, request, result),
        None => result.map(Response::new).map_err(Status::from),
    }
}

/// Records a call that already acted (Stop, EmergencyStop) in session `id` if it is known:
/// at once when the session is free, otherwise as soon as the call holding it ends, so that
/// the answer never waits for another call.
fn record_after_acting<Req, Resp>(
    state: &ServerState,
    id: &str,
    rpc: &'static str,
    request: Req,
    result: Result<Resp, ServiceError>,
) -> Result<Response<Resp>, Status>
where
    Req: Message + Send + 'static,
    Resp: Message + Clone + Send + 'static,
{
    let Some(handle) = known_session(state, id) else {
        return result.map(Response::new).map_err(Status::from);
    };
    match handle.clone().try_lock_owned() {
        Ok(session) => HoloPlanService::finish(session_call(session), rpc, &request, result),
        Err(_) => {
            let answer = result.clone();
            tokio::spawn(async move {
                let session = handle.lock_owned().await;
                let _ = HoloPlanService::finish(session_call(session), rpc, &request, result);
            });
            answer.map(Response::new).map_err(Status::from)
        }
    }
}

fn known_session(state: &ServerState, id: &str) -> Option<SessionHandle> {
    if id.is_empty() || crate::service::session_id(id).is_err() {
        return None;
    }
    state.sessions.get(id).ok()
}

fn session_call(mut session: tokio::sync::OwnedMutexGuard<Session>) -> SessionCall {
    let sequence = session.next_sequence();
    session.last_used = tokio::time::Instant::now();
    SessionCall {
        session,
        sequence,
        stopping: None,
    }
}

/// GetRobotState.
pub(crate) async fn get_robot_state(
    service: &HoloPlanService,
    state: &ServerState,
    request: Request<pb::GetRobotStateRequest>,
) -> Result<Response<pb::GetRobotStateResponse>, Status> {
    let request = request.into_inner();
    let call = begin_optional(service, &request.session_id).await?;
    let snapshot = read_robot_state(state).await;
    let session = call.as_ref().map(|c| &*c.session);
    let names = joint_names(session, snapshot.joints.positions_rad.len());
    let wire = robot_state_to_wire(&snapshot, &names, &state.config.robot.to_uri());
    if let Some(call) = &call {
        record_feedback(&call.session, call.sequence, "GetRobotState", &wire);
    }
    let result = Ok(pb::GetRobotStateResponse { state: Some(wire) });
    answer(call, "GetRobotState", &request, result)
}

/// WatchRobot: the state now, then at every change, at most `max_rate_hz` a second, until the
/// client goes away.
pub(crate) async fn watch_robot(
    service: &HoloPlanService,
    state: &Arc<ServerState>,
    request: Request<pb::WatchRobotRequest>,
) -> Result<Response<ResponseStream<pb::RobotState>>, Status> {
    let request = request.into_inner();
    let call = begin_optional(service, &request.session_id).await?;
    let rate = watch_rate_hz(request.max_rate_hz);
    let names = call
        .as_ref()
        .map(|c| joint_names(Some(&c.session), c.session.spec.model.dof()));
    let stream = rate.map(|rate| watch_stream(state, names, rate));
    match call {
        Some(call) => HoloPlanService::finish_stream(call, "WatchRobot", &request, stream),
        None => {
            let stream = stream.map_err(Status::from)?;
            let stream: ResponseStream<pb::RobotState> =
                Box::pin(tokio_stream::StreamExt::map(stream, |item| {
                    item.map_err(Status::from)
                }));
            Ok(Response::new(stream))
        }
    }
}

fn watch_rate_hz(max_rate_hz: u32) -> Result<u32, ServiceError> {
    match max_rate_hz {
        0 => Ok(DEFAULT_WATCH_RATE_HZ),
        r if r <= MAX_WATCH_RATE_HZ => Ok(r),
        r => Err(FieldPath::root()
            .field("max_rate_hz")
            .error(format!("must be at most {MAX_WATCH_RATE_HZ}, got {r}"))
            .into()),
    }
}

fn watch_stream(
    state: &Arc<ServerState>,
    names: Option<Vec<String>>,
    rate_hz: u32,
) -> ReceiverStream<Result<pb::RobotState, ServiceError>> {
    let (tx, rx) = mpsc::channel(4);
    let mut watch = state.robot.watch_state();
    let robot = state.config.robot.to_uri();
    let period = Duration::from_secs(1) / rate_hz.max(1);
    let mut stopping = state.stopping.subscribe();
    tokio::spawn(async move {
        loop {
            let snapshot = watch.borrow_and_update().clone();
            let names = names
                .clone()
                .filter(|n| n.len() == snapshot.joints.positions_rad.len())
                .unwrap_or_else(|| joint_names(None, snapshot.joints.positions_rad.len()));
            let wire = robot_state_to_wire(&snapshot, &names, &robot);
            if tx.send(Ok(wire)).await.is_err() {
                return;
            }
            let next = tokio::time::Instant::now() + period;
            // Rate limit, then wait for a change; either way give up when the client leaves.
            tokio::select! {
                () = tokio::time::sleep_until(next) => {}
                () = tx.closed() => return,
                _ = stopping.wait_for(|stop| *stop) => return,
            }
            tokio::select! {
                changed = watch.changed() => if changed.is_err() { return },
                () = tx.closed() => return,
                _ = stopping.wait_for(|stop| *stop) => return,
            }
        }
    });
    ReceiverStream::new(rx)
}

/// Stop: stops the robot at once (whoever asks, in any state), then records the call.
pub(crate) async fn stop(
    state: &ServerState,
    request: Request<pb::StopRequest>,
) -> Result<Response<pb::StopResponse>, Status> {
    let request = request.into_inner();
    state
        .stop_epoch
        .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let was_moving = state.robot.watch_state().borrow().arm == ArmState::Executing;
    let result = state
        .robot
        .stop()
        .await
        .map(|()| pb::StopResponse { was_moving })
        .map_err(ServiceError::from);
    let id = request.session_id.clone();
    record_after_acting(state, &id, "Stop", request, result)
}

/// EmergencyStop: applies the robot's emergency stop at once, then records the call.
pub(crate) async fn emergency_stop(
    state: &ServerState,
    request: Request<pb::EmergencyStopRequest>,
) -> Result<Response<pb::EmergencyStopResponse>, Status> {
    let request = request.into_inner();
    state
        .stop_epoch
        .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let result = state
        .robot
        .emergency_stop()
        .await
        .map(|()| pb::EmergencyStopResponse {})
        .map_err(ServiceError::from);
    let id = request.session_id.clone();
    record_after_acting(state, &id, "EmergencyStop", request, result)
}

/// ClearFaults: clears the robot's faults (the emergency stop included) and answers the state.
pub(crate) async fn clear_faults(
    service: &HoloPlanService,
    state: &ServerState,
    request: Request<pb::ClearFaultsRequest>,
) -> Result<Response<pb::ClearFaultsResponse>, Status> {
    let metadata = request.metadata().clone();
    let request = request.into_inner();
    let call = begin_optional(service, &request.session_id).await?;
    let result = async {
        require_operator(state, &metadata, "ClearFaults")?;
        state.robot.clear_faults().await?;
        let snapshot = read_robot_state(state).await;
        let session = call.as_ref().map(|c| &*c.session);
        let names = joint_names(session, snapshot.joints.positions_rad.len());
        let wire = robot_state_to_wire(&snapshot, &names, &state.config.robot.to_uri());
        if let Some(call) = &call {
            record_feedback(&call.session, call.sequence, "ClearFaults", &wire);
        }
        Ok(pb::ClearFaultsResponse { state: Some(wire) })
    }
    .await;
    answer(call, "ClearFaults", &request, result)
}

/// CommandGripper: `command.position` in [0, 1] (0 open, 1 closed).
pub(crate) async fn command_gripper(
    service: &HoloPlanService,
    state: &ServerState,
    request: Request<pb::CommandGripperRequest>,
) -> Result<Response<pb::CommandGripperResponse>, Status> {
    let metadata = request.metadata().clone();
    let request = request.into_inner();
    let call = begin_optional(service, &request.session_id).await?;
    let result = async {
        require_operator(state, &metadata, "CommandGripper")?;
        if let Some(call) = &call {
            require_recording(&call.session, "CommandGripper")?;
        }
        let position = gripper_position(&FieldPath::root().field("command"), request.command)?;
        state.robot.command_gripper(position).await?;
        Ok(pb::CommandGripperResponse {
            position: state.robot.watch_state().borrow().gripper.position,
        })
    }
    .await;
    answer(call, "CommandGripper", &request, result)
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

#[cfg(test)]
mod tests;
