//! One client connection of the Kortex simulator: decode requests, answer them from the arm,
//! forward action notifications, enforce the session's inactivity timeouts.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use bytes::BytesMut;
use prost::Message;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::net::tcp::OwnedWriteHalf;
use tokio::sync::broadcast;
use tokio::time::{Duration, Instant};

use super::wire::{self, Kind, SimHeader};
use super::{Injection, Shared};
use crate::angles::{
    degrees_to_radians_near, degrees_to_radians_signed, radians_to_kortex_degrees,
};
use crate::driver::RobotDriver;
use crate::error::{DriverError, TrajectoryIssue};
use crate::pb::kinova::api::base::{
    ActionEvent, ActionHandle, ActionNotification, ActionType, ActuatorInformation, GripperCommand,
    GripperMode, JointAngle, JointAngles, ProtectionZone, ProtectionZoneHandle, ProtectionZoneList,
    TrajectoryErrorElement, TrajectoryErrorReport, TrajectoryErrorType, TrajectoryInfo,
    TrajectoryInfoType, WaypointList, WaypointValidationReport, waypoint::TypeOfWaypoint,
};
use crate::pb::kinova::api::base_cyclic::{ActuatorFeedback, BaseFeedback, Feedback};
use crate::pb::kinova::api::common::{ArmState as KortexArmState, NotificationHandle};
use crate::pb::kinova::api::session::CreateSessionInfo;
use crate::pb::kinova::api::{Error as KortexError, ErrorCodes, SubErrorCodes};
use crate::types::{
    AbortReason, ArmState, Fault, JointTrajectory, ProgressStatus, TrajectoryPoint,
};

// Function uids, restated here (not shared with the client) on purpose.
const CREATE_SESSION: u32 = 0x0001_0001;
const CLOSE_SESSION: u32 = 0x0001_0002;
const KEEP_ALIVE: u32 = 0x0001_0003;
const ACTION_TOPIC: u32 = 0x0002_006A;
const UNSUBSCRIBE: u32 = 0x0002_0061;
const STOP: u32 = 0x0002_0070;
const EMERGENCY_STOP: u32 = 0x0002_0091;
const CLEAR_FAULTS: u32 = 0x0002_0092;
const MEASURED_JOINT_ANGLES: u32 = 0x0002_007E;
const GRIPPER_COMMAND: u32 = 0x0002_0088;
const SET_SERVOING_MODE: u32 = 0x0002_0098;
const ACTUATOR_COUNT: u32 = 0x0002_00AB;
const EXECUTE_WAYPOINTS: u32 = 0x0002_00E2;
const VALIDATE_WAYPOINTS: u32 = 0x0002_00EB;
const CREATE_ZONE: u32 = 0x0002_0014;
const DELETE_ZONE: u32 = 0x0002_0017;
const READ_ALL_ZONES: u32 = 0x0002_0018;
const REFRESH_FEEDBACK: u32 = 0x0003_0003;

/// An error answer: (ErrorCodes, SubErrorCodes, text).
struct Refusal(ErrorCodes, SubErrorCodes, String);

type Answer = Result<Vec<u8>, Refusal>;

struct Session {
    id: u32,
    session_timeout: Option<Duration>,
    connection_timeout: Option<Duration>,
}

struct Conn {
    shared: Arc<Shared>,
    id: u64,
    writer: OwnedWriteHalf,
    session: Option<Session>,
    subscription: Option<u32>,
    last_rx: Instant,
    inactivity_fired: bool,
    /// The delays before each frame sent, when the config asks for jitter.
    jitter: Option<(rand_chacha::ChaCha8Rng, u64)>,
}

async fn sleep_until_opt(deadline: Option<Instant>) {
    match deadline {
        Some(deadline) => tokio::time::sleep_until(deadline).await,
        None => std::future::pending().await,
    }
}

pub(crate) async fn serve(shared: Arc<Shared>, stream: TcpStream, id: u64) {
    let _ = stream.set_nodelay(true);
    let (mut reader, writer) = stream.into_split();
    let mut control = shared.control.subscribe();
    let generation = control.borrow().generation;
    let mut notes = shared.notifications.subscribe();
    let mut injections = shared.injections.subscribe();
    let mut conn = Conn {
        shared,
        id,
        writer,
        session: None,
        subscription: None,
        last_rx: Instant::now(),
        inactivity_fired: false,
        jitter: None,
    };
    conn.jitter = conn.shared.config.jitter.map(|j| {
        use rand_core::SeedableRng;
        let max_us = u64::try_from(j.max.as_micros()).unwrap_or(u64::MAX);
        (rand_chacha::ChaCha8Rng::seed_from_u64(j.seed ^ id), max_us)
    });
    let mut buffer = BytesMut::with_capacity(4096);
    'connection: loop {
        let connection_deadline = conn
            .session
            .as_ref()
            .and_then(|s| s.connection_timeout)
            .filter(|_| !conn.inactivity_fired)
            .map(|t| conn.last_rx + t);
        let session_deadline = conn
            .session
            .as_ref()
            .and_then(|s| s.session_timeout)
            .map(|t| conn.last_rx + t);
        let reading = control.borrow().reading;
        tokio::select! {
            read = reader.read_buf(&mut buffer), if reading => {
                match read {
                    Ok(0) | Err(_) => break 'connection,
                    Ok(_) => {}
                }
                conn.last_rx = Instant::now();
                conn.inactivity_fired = false;
                loop {
                    match wire::next_frame(&mut buffer) {
                        Ok(Some((header, payload))) => {
                            if !control.borrow().responsive {
                                continue;
                            }
                            if conn.handle(header, payload).await.is_break() {
                                break 'connection;
                            }
                        }
                        Ok(None) => break,
                        Err(e) => {
                            tracing::warn!(error = %e, "kortex sim: dropping connection");
                            break 'connection;
                        }
                    }
                }
            }
            note = notes.recv() => match note {
                Ok(note) => {
                    if conn.notify(note).await.is_break() {
                        break 'connection;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => break 'connection,
            },
            injection = injections.recv() => match injection {
                Ok(injection) => {
                    if conn.inject(injection).await.is_break() {
                        break 'connection;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => break 'connection,
            },
            changed = control.changed() => {
                if changed.is_err() || control.borrow().generation != generation {
                    break 'connection;
                }
            }
            () = sleep_until_opt(connection_deadline) => {
                conn.inactivity_fired = true;
                conn.stop_owned_motion();
            }
            () = sleep_until_opt(session_deadline) => {
                tracing::debug!(id, "kortex sim: session inactivity timeout, closing");
                break 'connection;
            }
        }
    }
    conn.after_close();
}

impl Conn {
    /// Stops the running motion if this connection started it.
    fn stop_owned_motion(&self) {
        let owner = *self
            .shared
            .motion_owner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if owner == Some(self.id) {
            self.shared.arm.abort(AbortReason::ConnectionInactivity);
        }
    }

    /// A closed connection is silent forever: its motion stops after the connection timeout.
    fn after_close(self) {
        let Some(timeout) = self.session.as_ref().and_then(|s| s.connection_timeout) else {
            return;
        };
        let shared = self.shared.clone();
        let id = self.id;
        let due = self.last_rx + timeout;
        tokio::spawn(async move {
            tokio::time::sleep_until(due).await;
            let owner = *shared
                .motion_owner
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if owner == Some(id) {
                shared.arm.abort(AbortReason::ConnectionInactivity);
            }
        });
    }

    async fn write(&mut self, bytes: Vec<u8>) -> ControlFlow<()> {
        if let Some((rng, max_us)) = &mut self.jitter {
            use rand_core::Rng;
            let delay_us = rng.next_u64() % max_us.saturating_add(1);
            tokio::time::sleep(Duration::from_micros(delay_us)).await;
        }
        match self.writer.write_all(&bytes).await {
            Ok(()) => ControlFlow::Continue(()),
            Err(_) => ControlFlow::Break(()),
        }
    }

    async fn inject(&mut self, injection: Injection) -> ControlFlow<()> {
        match injection {
            Injection::OversizedHeader(length) => self.write(wire::prefix_bytes(length)).await,
            Injection::NotificationFlood(count) => {
                let (Some(handle), Some(session)) = (self.subscription, self.session.as_ref())
                else {
                    return ControlFlow::Continue(());
                };
                let payload = ActionNotification {
                    action_event: ActionEvent::ActionFeedback as i32,
                    handle: Some(ActionHandle {
                        identifier: 0,
                        action_type: ActionType::ExecuteWaypointList as i32,
                        permission: 0,
                    }),
                    ..ActionNotification::default()
                }
                .encode_to_vec();
                let header =
                    SimHeader::notification(session.id, handle, ACTION_TOPIC, payload.len());
                let frame = wire::frame_bytes(header, payload);
                let mut bytes = Vec::with_capacity(frame.len() * 64);
                for sent in 0..count {
                    bytes.extend_from_slice(&frame);
                    // In chunks, so the flood needs no buffer of its own size.
                    let full = bytes.len() >= frame.len() * 64 || sent + 1 == count;
                    if full && self.write(std::mem::take(&mut bytes)).await.is_break() {
                        return ControlFlow::Break(());
                    }
                }
                ControlFlow::Continue(())
            }
        }
    }

    async fn notify(&mut self, note: ActionNotification) -> ControlFlow<()> {
        let (Some(handle), Some(session)) = (self.subscription, self.session.as_ref()) else {
            return ControlFlow::Continue(());
        };
        let payload = note.encode_to_vec();
        let header = SimHeader::notification(session.id, handle, ACTION_TOPIC, payload.len());
        self.write(wire::frame_bytes(header, payload)).await
    }

    async fn handle(&mut self, header: SimHeader, payload: Vec<u8>) -> ControlFlow<()> {
        let mut close = false;
        let answer = if header.version != 1 {
            Err(Refusal(
                ErrorCodes::ErrorProtocolServer,
                SubErrorCodes::IncompatibleHeaderVersion,
                format!("header version {}", header.version),
            ))
        } else if header.kind != Kind::Request {
            Err(Refusal(
                ErrorCodes::ErrorProtocolServer,
                SubErrorCodes::UnsupportedFrameType,
                format!("frame type {:?}", header.kind),
            ))
        } else if header.uid == CREATE_SESSION {
            self.create_session(&payload)
        } else {
            match &self.session {
                Some(s) if s.id == header.session => {
                    close = header.uid == CLOSE_SESSION;
                    self.dispatch(header.uid, &payload).await
                }
                _ => Err(Refusal(
                    ErrorCodes::ErrorProtocolServer,
                    SubErrorCodes::InvalidSession,
                    format!("session {} is not open on this connection", header.session),
                )),
            }
        };
        if header.uid == EXECUTE_WAYPOINTS && !self.shared.control.borrow().answer_execute {
            // The motion started (or was refused); the client never hears which.
            return ControlFlow::Continue(());
        }
        let session = self.session.as_ref().map_or(0, |s| s.id);
        let bytes = match answer {
            Ok(body) => wire::frame_bytes(
                SimHeader::response_to(&header, session, 0, 0, body.len()),
                body,
            ),
            Err(Refusal(code, sub, text)) => {
                let body = KortexError {
                    error_code: code as i32,
                    error_sub_code: sub as u32,
                    error_sub_string: text,
                }
                .encode_to_vec();
                let response =
                    SimHeader::response_to(&header, session, code as u32, sub as u32, body.len());
                wire::frame_bytes(response, body)
            }
        };
        let flow = self.write(bytes).await;
        if close {
            self.session = None;
            return ControlFlow::Break(());
        }
        flow
    }

    fn create_session(&mut self, payload: &[u8]) -> Answer {
        let info = CreateSessionInfo::decode(payload).map_err(decode_refusal)?;
        let config = &self.shared.config;
        if info.username != config.username {
            return Err(Refusal(
                ErrorCodes::ErrorProtocolServer,
                SubErrorCodes::UserNotFound,
                format!("unknown user {:?}", info.username),
            ));
        }
        if info.password != config.password {
            return Err(Refusal(
                ErrorCodes::ErrorProtocolServer,
                SubErrorCodes::InvalidPassword,
                "wrong password".to_owned(),
            ));
        }
        let ms = |v: u32| (v > 0).then(|| Duration::from_millis(u64::from(v)));
        // Ids stay within 16 bits and never 0 (0 means "no session yet").
        let id = self.shared.next_session_id.fetch_add(1, Ordering::SeqCst) % 0xFFFF + 1;
        self.session = Some(Session {
            id,
            session_timeout: ms(info.session_inactivity_timeout),
            connection_timeout: ms(info.connection_inactivity_timeout),
        });
        Ok(Vec::new())
    }

    async fn dispatch(&mut self, uid: u32, payload: &[u8]) -> Answer {
        let arm = self.shared.arm.clone();
        match uid {
            CLOSE_SESSION | KEEP_ALIVE | SET_SERVOING_MODE => Ok(Vec::new()),
            ACTION_TOPIC => {
                let identifier = self.shared.next_handle.fetch_add(1, Ordering::SeqCst) & 0xFFFF;
                self.subscription = Some(identifier);
                Ok(NotificationHandle { identifier }.encode_to_vec())
            }
            UNSUBSCRIBE => {
                self.subscription = None;
                Ok(Vec::new())
            }
            STOP => arm.stop().await.map(|()| Vec::new()).map_err(refusal),
            EMERGENCY_STOP => arm
                .emergency_stop()
                .await
                .map(|()| Vec::new())
                .map_err(refusal),
            CLEAR_FAULTS => arm
                .clear_faults()
                .await
                .map(|()| Vec::new())
                .map_err(refusal),
            MEASURED_JOINT_ANGLES => {
                let joints = arm.joint_state().await.map_err(refusal)?;
                let joint_angles = (0u32..)
                    .zip(&joints.positions_rad)
                    .map(|(joint_identifier, &q)| JointAngle {
                        joint_identifier,
                        value: to_f32(radians_to_kortex_degrees(q)),
                    })
                    .collect();
                Ok(JointAngles { joint_angles }.encode_to_vec())
            }
            REFRESH_FEEDBACK => self.feedback().await,
            ACTUATOR_COUNT => {
                let count = u32::try_from(arm.config().limits.joint_count()).unwrap_or(u32::MAX);
                Ok(ActuatorInformation { count }.encode_to_vec())
            }
            GRIPPER_COMMAND => {
                let command = GripperCommand::decode(payload).map_err(decode_refusal)?;
                let finger = command.gripper.as_ref().and_then(|g| g.finger.first());
                match (command.mode(), finger) {
                    (GripperMode::GripperPosition, Some(finger)) => arm
                        .command_gripper(f64::from(finger.value))
                        .await
                        .map(|()| Vec::new())
                        .map_err(refusal),
                    _ => Err(Refusal(
                        ErrorCodes::ErrorDevice,
                        SubErrorCodes::InvalidParam,
                        "only GRIPPER_POSITION with one finger is simulated".to_owned(),
                    )),
                }
            }
            VALIDATE_WAYPOINTS => {
                let list = WaypointList::decode(payload).map_err(decode_refusal)?;
                let errors = match self.trajectory_from(&list).await {
                    Ok(trajectory) => match arm.validate(&trajectory) {
                        Ok(()) => Vec::new(),
                        Err(e) => vec![error_element(&e)],
                    },
                    Err(element) => vec![element],
                };
                Ok(WaypointValidationReport {
                    trajectory_error_report: Some(TrajectoryErrorReport {
                        trajectory_error_elements: errors,
                    }),
                    optimal_waypoint_list: None,
                }
                .encode_to_vec())
            }
            EXECUTE_WAYPOINTS => {
                let list = WaypointList::decode(payload).map_err(decode_refusal)?;
                let trajectory = self.trajectory_from(&list).await.map_err(|e| {
                    Refusal(
                        ErrorCodes::ErrorDevice,
                        SubErrorCodes::InvalidParam,
                        e.message,
                    )
                })?;
                let progress = arm.execute(trajectory).await.map_err(refusal)?;
                *self
                    .shared
                    .motion_owner
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(self.id);
                let action = self.shared.next_action.fetch_add(1, Ordering::SeqCst);
                tokio::spawn(forward(self.shared.clone(), action, progress));
                Ok(Vec::new())
            }
            CREATE_ZONE => {
                let mut zone = ProtectionZone::decode(payload).map_err(decode_refusal)?;
                let identifier = self.shared.next_zone.fetch_add(1, Ordering::SeqCst);
                let handle = ProtectionZoneHandle {
                    identifier,
                    permission: 0,
                };
                zone.handle = Some(handle);
                self.zones().insert(identifier, zone);
                Ok(handle.encode_to_vec())
            }
            DELETE_ZONE => {
                let handle = ProtectionZoneHandle::decode(payload).map_err(decode_refusal)?;
                match self.zones().remove(&handle.identifier) {
                    Some(_) => Ok(Vec::new()),
                    None => Err(Refusal(
                        ErrorCodes::ErrorDevice,
                        SubErrorCodes::EntityNotFound,
                        format!("no protection zone {}", handle.identifier),
                    )),
                }
            }
            READ_ALL_ZONES => {
                let protection_zones = self.zones().values().cloned().collect();
                Ok(ProtectionZoneList { protection_zones }.encode_to_vec())
            }
            other => Err(Refusal(
                ErrorCodes::ErrorProtocolServer,
                SubErrorCodes::UnsupportedMethod,
                format!("function uid {other:#x} is not simulated"),
            )),
        }
    }

    fn zones(&self) -> std::sync::MutexGuard<'_, std::collections::BTreeMap<u32, ProtectionZone>> {
        self.shared
            .zones
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    async fn feedback(&self) -> Answer {
        let arm = &self.shared.arm;
        let joints = arm.joint_state().await.map_err(refusal)?;
        let state = arm.watch_state().borrow().clone();
        let active_state = match state.arm {
            ArmState::Faulted => KortexArmState::ArmstateInFault,
            ArmState::Executing => KortexArmState::ArmstateServoingPlayingSequence,
            ArmState::Idle | ArmState::Unknown => KortexArmState::ArmstateServoingReady,
        };
        let actuators = joints
            .positions_rad
            .iter()
            .zip(&joints.velocities_rad_s)
            .map(|(&q, &v)| ActuatorFeedback {
                position: to_f32(radians_to_kortex_degrees(q)),
                velocity: to_f32(v.to_degrees()),
                ..ActuatorFeedback::default()
            })
            .collect();
        Ok(Feedback {
            frame_id: 0,
            base: Some(BaseFeedback {
                active_state: active_state as i32,
                fault_bank_a: u32::from(!state.faults.is_empty()),
                ..BaseFeedback::default()
            }),
            actuators,
        }
        .encode_to_vec())
    }

    /// The arm trajectory for a waypoint list: the arm's position at t = 0, then waypoint k at
    /// the running sum of durations. Errors are report elements.
    async fn trajectory_from(
        &self,
        list: &WaypointList,
    ) -> Result<JointTrajectory, TrajectoryErrorElement> {
        let arm = &self.shared.arm;
        let limits = &arm.config().limits;
        let current = arm
            .joint_state()
            .await
            .map_err(|e| element(TrajectoryErrorType::Unspecified, 0, 0, e.to_string()))?
            .positions_rad;
        let mut points = Vec::with_capacity(list.waypoints.len() + 1);
        points.push(TrajectoryPoint::without_velocities(0.0, current.clone()));
        let mut previous = current;
        let mut t_s = 0.0;
        for (k, waypoint) in (0u32..).zip(&list.waypoints) {
            let Some(TypeOfWaypoint::AngularWaypoint(angular)) = &waypoint.type_of_waypoint else {
                return Err(element(
                    TrajectoryErrorType::MultipleWaypointTypeList,
                    k,
                    0,
                    "only angular waypoints are simulated".to_owned(),
                ));
            };
            if angular.angles.len() != limits.joint_count() {
                return Err(element(
                    TrajectoryErrorType::ActuatorCountMismatch,
                    k,
                    0,
                    format!(
                        "{} angles for {} actuators",
                        angular.angles.len(),
                        limits.joint_count()
                    ),
                ));
            }
            let duration_s = f64::from(angular.duration);
            if !(duration_s.is_finite() && duration_s > 0.0) {
                return Err(element(
                    TrajectoryErrorType::InvalidDuration,
                    k,
                    0,
                    format!("duration {duration_s} s must be > 0"),
                ));
            }
            t_s += duration_s;
            let positions_rad: Vec<f64> = angular
                .angles
                .iter()
                .enumerate()
                .map(|(j, &deg)| {
                    let deg = f64::from(deg);
                    match previous.get(j) {
                        Some(&near) if limits.is_continuous(j) => {
                            degrees_to_radians_near(deg, near)
                        }
                        _ => degrees_to_radians_signed(deg),
                    }
                })
                .collect();
            previous.clone_from(&positions_rad);
            points.push(TrajectoryPoint::without_velocities(t_s, positions_rad));
        }
        Ok(JointTrajectory { points })
    }
}

fn to_f32(v: f64) -> f32 {
    // Kortex carries f32; the narrowing is the protocol's.
    #[allow(clippy::cast_possible_truncation)]
    let narrowed = v as f32;
    narrowed
}

fn element(
    error_type: TrajectoryErrorType,
    waypoint_index: u32,
    index: u32,
    message: String,
) -> TrajectoryErrorElement {
    TrajectoryErrorElement {
        error_type: error_type as i32,
        error_value: 0.0,
        min_value: 0.0,
        max_value: 0.0,
        index,
        message,
        waypoint_index,
    }
}

/// A SimArm validation error as a Kortex report element. Arm point i is waypoint i - 1 (point
/// 0 is the arm's own position); `index` carries the joint; values are degrees or deg/s.
fn error_element(error: &DriverError) -> TrajectoryErrorElement {
    let DriverError::InvalidTrajectory {
        index,
        joint,
        issue,
    } = error
    else {
        return element(TrajectoryErrorType::Unspecified, 0, 0, error.to_string());
    };
    let waypoint_index = u32::try_from(index.saturating_sub(1)).unwrap_or(u32::MAX);
    let joint_index = joint.and_then(|j| u32::try_from(j).ok()).unwrap_or(0);
    let (error_type, value, min, max) = match issue {
        TrajectoryIssue::PositionLimit {
            value_rad,
            lower_rad,
            upper_rad,
        } => (
            TrajectoryErrorType::InvalidJointPosition,
            value_rad.to_degrees(),
            lower_rad.to_degrees(),
            upper_rad.to_degrees(),
        ),
        TrajectoryIssue::VelocityLimit {
            value_rad_s,
            limit_rad_s,
        } => (
            TrajectoryErrorType::InvalidJointSpeed,
            value_rad_s.to_degrees(),
            0.0,
            limit_rad_s.to_degrees(),
        ),
        TrajectoryIssue::TimeNotIncreasing { .. } => {
            (TrajectoryErrorType::InvalidDuration, 0.0, 0.0, 0.0)
        }
        TrajectoryIssue::JointCount { .. } => {
            (TrajectoryErrorType::ActuatorCountMismatch, 0.0, 0.0, 0.0)
        }
        _ => (TrajectoryErrorType::Unspecified, 0.0, 0.0, 0.0),
    };
    TrajectoryErrorElement {
        error_type: error_type as i32,
        error_value: to_f32(value),
        min_value: to_f32(min),
        max_value: to_f32(max),
        index: joint_index,
        message: issue.to_string(),
        waypoint_index,
    }
}

fn decode_refusal(e: prost::DecodeError) -> Refusal {
    Refusal(
        ErrorCodes::ErrorProtocolServer,
        SubErrorCodes::PayloadDecodingErr,
        e.to_string(),
    )
}

/// The arm's refusals as Kortex errors.
fn refusal(error: DriverError) -> Refusal {
    let (code, sub) = match &error {
        DriverError::Busy => (
            ErrorCodes::ErrorDevice,
            SubErrorCodes::RobotMovementInProgress,
        ),
        DriverError::Faulted {
            fault: Fault::EmergencyStop,
        } => (ErrorCodes::ErrorDevice, SubErrorCodes::RobotInEmergencyStop),
        DriverError::Faulted { .. } => (ErrorCodes::ErrorDevice, SubErrorCodes::RobotInFault),
        DriverError::InvalidTrajectory { .. } | DriverError::InvalidGripperPosition { .. } => {
            (ErrorCodes::ErrorDevice, SubErrorCodes::InvalidParam)
        }
        DriverError::Disconnected { .. } => (ErrorCodes::ErrorDevice, SubErrorCodes::RobotNotReady),
        _ => (ErrorCodes::ErrorInternal, SubErrorCodes::MethodFailed),
    };
    Refusal(code, sub, error.to_string())
}

/// Turns the arm's progress stream into action notifications for every subscriber.
async fn forward(shared: Arc<Shared>, action: u32, mut progress: crate::types::ProgressStream) {
    let note =
        |event: ActionEvent, abort: SubErrorCodes, info: Vec<TrajectoryInfo>| ActionNotification {
            action_event: event as i32,
            handle: Some(ActionHandle {
                identifier: action,
                action_type: ActionType::ExecuteWaypointList as i32,
                permission: 0,
            }),
            abort_details: abort as i32,
            trajectory_info: info,
            ..ActionNotification::default()
        };
    let send = |n: ActionNotification| {
        // No subscriber is fine: nobody listens.
        let _ = shared.notifications.send(n);
    };
    while let Some(event) = progress.recv().await {
        match event.status {
            ProgressStatus::Started => {
                send(note(
                    ActionEvent::ActionPreprocessStart,
                    SubErrorCodes::SubErrorNone,
                    Vec::new(),
                ));
                send(note(
                    ActionEvent::ActionPreprocessEnd,
                    SubErrorCodes::SubErrorNone,
                    Vec::new(),
                ));
                send(note(
                    ActionEvent::ActionStart,
                    SubErrorCodes::SubErrorNone,
                    Vec::new(),
                ));
            }
            ProgressStatus::Moving => {}
            ProgressStatus::WaypointReached { index } => {
                let info = TrajectoryInfo {
                    trajectory_info_type: TrajectoryInfoType::WaypointReached as i32,
                    waypoint_index: u32::try_from(index.saturating_sub(1)).unwrap_or(u32::MAX),
                    joint_index: 0,
                };
                send(note(
                    ActionEvent::ActionFeedback,
                    SubErrorCodes::SubErrorNone,
                    vec![info],
                ));
            }
            ProgressStatus::Done => {
                if shared.control.borrow().action_end {
                    send(note(
                        ActionEvent::ActionEnd,
                        SubErrorCodes::SubErrorNone,
                        Vec::new(),
                    ));
                }
            }
            ProgressStatus::Aborted { reason } => {
                let abort = match reason {
                    AbortReason::Stopped => SubErrorCodes::ControlManualStop,
                    AbortReason::EmergencyStop => SubErrorCodes::RobotInEmergencyStop,
                    _ => SubErrorCodes::ControlWaypointTrajectoryAborted,
                };
                send(note(ActionEvent::ActionAbort, abort, Vec::new()));
            }
            ProgressStatus::Faulted { .. } => {
                send(note(
                    ActionEvent::ActionAbort,
                    SubErrorCodes::RobotInFault,
                    Vec::new(),
                ));
            }
        }
    }
    let mut owner = shared
        .motion_owner
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    *owner = None;
}
