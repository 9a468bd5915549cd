//! The robot RPCs: GetRobotState, WatchRobot, Stop, EmergencyStop, ClearFaults, CommandGripper
//! (here) and Execute ([`execute`], with its pre-send checks in [`checks`] and the zones it has the
//! robot enforce in [`zones`]); the guards both share are in [`guards`].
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
//! - Heartbeat, like Stop, acts without the session lock and is recorded afterwards.

pub(crate) mod checks;
mod execute;
mod guards;
mod zones;

use std::{sync::Arc, time::Duration};

use holoplan_kortex::{ArmState, ConnectionState, RobotState};
use holoplan_proto::{convert::FieldPath, pb};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

use crate::{
    call::{Call, SessionGuard},
    error::ServiceError,
    frames::OutputFrame,
    session::Session,
    state::ServerState,
    wire::robot::StateView,
};

/// A robot RPC's call: its session id may be empty.
pub(crate) type RobotCall = Call<Option<SessionGuard>>;

pub(crate) use execute::execute;
pub(crate) use guards::{gripper_position, require_operator, require_recording};

/// WatchRobot's rate when the request says 0, messages per second.
pub(crate) const DEFAULT_WATCH_RATE_HZ: u32 = 20;
/// WatchRobot's highest rate, messages per second.
pub(crate) const MAX_WATCH_RATE_HZ: u32 = 100;

/// The robot's state now: the watched state with freshly measured joints when connected (the
/// watch may lag a motion by one progress period).
pub(crate) async fn read_robot_state(state: &ServerState) -> RobotState {
    let mut snapshot = state.robot.snapshot().await;
    if snapshot.connection == ConnectionState::Connected
        && let Ok(joints) = state.robot.joint_state().await
    {
        snapshot.joints = joints;
    }
    snapshot
}

/// How `call` reports robot states (its session's model, in `output`).
fn state_view(call: &RobotCall, output: OutputFrame) -> StateView {
    StateView::new(
        call.session.as_deref(),
        output,
        call.state.config.robot.to_uri(),
    )
}

/// The output frame a robot RPC's `output_frame` asks for: WORLD needs a calibrated session.
fn output_frame(call: &RobotCall, value: i32) -> Result<OutputFrame, ServiceError> {
    OutputFrame::of_call(
        call.session.as_deref().map(Session::frames),
        &FieldPath::root().field("output_frame"),
        value,
    )
}

/// The robot's state now on the wire, named for the call's session, its tool pose in `output`.
async fn state_now(call: &RobotCall, output: OutputFrame) -> pb::RobotState {
    let snapshot = read_robot_state(&call.state).await;
    state_view(call, output).to_wire(&snapshot)
}

/// GetRobotState, its tool pose in the request's output frame.
pub(crate) async fn get_robot_state(
    call: &mut RobotCall,
    request: &mut pb::GetRobotStateRequest,
) -> Result<pb::GetRobotStateResponse, ServiceError> {
    let output = output_frame(call, request.output_frame)?;
    Ok(pb::GetRobotStateResponse {
        state: Some(state_now(call, output).await),
    })
}

/// WatchRobot: the state now, then at every change, at most `max_rate_hz` a second, until the
/// client goes away; tool poses in the request's output frame (the calibration of the moment
/// the stream opened).
pub(crate) fn watch_robot(
    call: &mut RobotCall,
    request: &mut pb::WatchRobotRequest,
) -> Result<ReceiverStream<Result<pb::RobotState, ServiceError>>, ServiceError> {
    let rate = watch_rate_hz(request.max_rate_hz)?;
    let output = output_frame(call, request.output_frame)?;
    Ok(watch_stream(&call.state, state_view(call, output), rate))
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
    view: StateView,
    rate_hz: u32,
) -> ReceiverStream<Result<pb::RobotState, ServiceError>> {
    let (tx, rx) = mpsc::channel(4);
    let driver = state.robot.clone();
    let mut watch = driver.watch_state();
    let period = Duration::from_secs(1) / rate_hz.max(1);
    let mut stopping = state.stopping.subscribe();
    crate::robot_tape::spawn(async move {
        loop {
            // Seen before it is read, so that a change while it is sent is not missed.
            watch.borrow_and_update();
            let snapshot = driver.snapshot().await;
            let wire = view.to_wire(&snapshot);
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
                changed = driver.changed(&mut watch) => if !changed { return },
                () = tx.closed() => return,
                _ = stopping.wait_for(|stop| *stop) => return,
            }
        }
    });
    ReceiverStream::new(rx)
}

/// Heartbeat: keeps the session's running execution alive (see `execute`'s heartbeat
/// watchdog). It takes no session lock, so a long call on the same session never delays it;
/// [`crate::call::record_acted`] records it afterwards. NOT_FOUND for an unknown session; OK
/// whether or not an execution runs (the client may beat before its Execute starts or after
/// it ended).
pub(crate) fn heartbeat(
    state: &ServerState,
    request: &pb::HeartbeatRequest,
) -> Result<pb::HeartbeatResponse, ServiceError> {
    let id = crate::call::session_id(&request.session_id)?;
    state.sessions.get(id)?;
    state.executions.beat(id);
    let timeout_ms = u32::try_from(state.config.heartbeat_timeout.as_millis()).unwrap_or(u32::MAX);
    Ok(pb::HeartbeatResponse { timeout_ms })
}

/// The longest CloseSession or a shutdown waits for a stopped execution to end (its last
/// record queued) before it goes on regardless.
pub(crate) const EXECUTION_END_WAIT: Duration = Duration::from_secs(5);

/// Stops the arm if an execution of `session_id` (None: of any session) runs, and waits, at most
/// [`EXECUTION_END_WAIT`], until every such execution has ended. Takes no session lock (the
/// executor needs its session's to end). Whether anything was running.
pub(crate) async fn stop_executions(state: &ServerState, session_id: Option<&str>) -> bool {
    let running: Vec<String> = state
        .executions
        .sessions()
        .into_iter()
        .filter(|s| session_id.is_none_or(|id| id == s))
        .collect();
    if running.is_empty() {
        return false;
    }
    bump_stop_epoch(state);
    if let Err(e) = state.robot.stop().await {
        tracing::error!("stopping the arm of a running execution: {e}");
    }
    let ended = async {
        for id in &running {
            state.executions.ended(id).await;
        }
    };
    if tokio::time::timeout(EXECUTION_END_WAIT, ended)
        .await
        .is_err()
    {
        tracing::error!(
            sessions = ?running,
            "a stopped execution did not end within {EXECUTION_END_WAIT:?}; going on"
        );
    }
    true
}

/// Counts a stop in [`ServerState::stop_epoch`], so that an execution of several motions sees a
/// stop that arrives between two of them.
fn bump_stop_epoch(state: &ServerState) {
    state
        .stop_epoch
        .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
}

/// Stop: stops the robot at once (whoever asks, in any state); [`crate::call::record_acted`]
/// records the call afterwards.
pub(crate) async fn stop(
    state: &ServerState,
    _request: &pb::StopRequest,
) -> Result<pb::StopResponse, ServiceError> {
    bump_stop_epoch(state);
    let was_moving = state.robot.snapshot().await.arm == ArmState::Executing;
    state.robot.stop().await?;
    Ok(pb::StopResponse { was_moving })
}

/// EmergencyStop: applies the robot's emergency stop at once; [`crate::call::record_acted`]
/// records the call afterwards.
pub(crate) async fn emergency_stop(
    state: &ServerState,
    _request: &pb::EmergencyStopRequest,
) -> Result<pb::EmergencyStopResponse, ServiceError> {
    bump_stop_epoch(state);
    state.robot.emergency_stop().await?;
    Ok(pb::EmergencyStopResponse {})
}

/// ClearFaults: clears the robot's faults (the emergency stop included) and answers the state.
pub(crate) async fn clear_faults(
    call: &mut RobotCall,
    _request: &mut pb::ClearFaultsRequest,
) -> Result<pb::ClearFaultsResponse, ServiceError> {
    require_operator(&call.state, &call.metadata, "ClearFaults")?;
    call.state.robot.clear_faults().await?;
    Ok(pb::ClearFaultsResponse {
        state: Some(state_now(call, OutputFrame::BASE).await),
    })
}

/// CommandGripper: `command.position` in [0, 1] (0 open, 1 closed).
pub(crate) async fn command_gripper(
    call: &mut RobotCall,
    request: &mut pb::CommandGripperRequest,
) -> Result<pb::CommandGripperResponse, ServiceError> {
    require_operator(&call.state, &call.metadata, "CommandGripper")?;
    if let Some(session) = &call.session {
        require_recording(session, "CommandGripper")?;
    }
    let position = gripper_position(&FieldPath::root().field("command"), request.command)?;
    call.state.robot.command_gripper(position).await?;
    Ok(pb::CommandGripperResponse {
        position: call.state.robot.snapshot().await.gripper.position,
    })
}

#[cfg(test)]
mod tests;
