//! `KortexDriver`: the Kinova Kortex API client over TCP (port 10000).
//!
//! Connect: TCP, `CreateSession` (credentials and inactivity timeouts from the config),
//! `SetServoingMode(SINGLE_LEVEL_SERVOING)`, and one `OnNotificationActionTopic` subscription
//! for the connection's life. While connected, a poller reads `BaseCyclic.RefreshFeedback`
//! every `state_poll_period` (joint angles/speeds, arm state) into the state watch; the link
//! sends `KeepAlive` whenever no request went out for 150 ms.
//!
//! Execute: structural checks, `ValidateWaypointList` (the robot checks the limits; its report's
//! first element becomes `InvalidTrajectory`), then `ExecuteWaypointTrajectory` with one angular
//! waypoint per point (degrees in [0, 360); waypoint 0's duration is at least
//! `start_waypoint_duration_s`, later ones `Δtime_from_start` floored at
//! `min_waypoint_duration_s`, as Kinova's own ROS driver does). Progress comes from the action
//! notifications (`ACTION_START` -> `Started`, `ACTION_FEEDBACK`/`WAYPOINT_REACHED` ->
//! `WaypointReached`, `ACTION_END` -> `Done`, `ACTION_ABORT` -> `Aborted`/`Faulted`) plus a
//! `Moving` event every `progress_period` carrying the last polled joints (wall-clock timed:
//! recordings store these events, replays re-serve them). Event times and fractions never
//! decrease. The gripper state is the last commanded position (feedback does not carry it here).
//!
//! Safety under faults:
//! * Completion timeout: an execution with no terminal notification by its duration plus
//!   `completion_margin` sends Stop and ends `Aborted { CompletionTimeout }` (a robot that
//!   keeps answering keep-alives but stopped sending action notifications cannot hang it).
//! * Once `ExecuteWaypointTrajectory` went out, any error whose outcome is unknown (timeout,
//!   lost link, undecodable answer) is followed by a Stop; a link lost mid-motion sends Stop as
//!   soon as `connect` brings it back.
//! * The emergency-stop latch is set before the request goes out and survives reconnects;
//!   only `clear_faults` releases it (a reconnect while latched re-applies the e-stop).
//! * Credentials ([`KortexCredentials`]) never appear in `Debug` output or error messages,
//!   and neither does the robot's address (the operator log has it).

mod conn;
mod credentials;
mod uid;
pub(crate) mod wire;
mod zones;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};

use async_trait::async_trait;
use tokio::net::TcpStream;
use tokio::sync::{mpsc, watch};
use tokio::time::{Duration, Instant, MissedTickBehavior};

use self::conn::{ActionSink, Link, LinkTiming};
use self::credentials::REDACTED;
pub(crate) use self::credentials::REDACTED as REDACTED_TEXT;
pub use self::credentials::{KORTEX_PASSWORD_ENV, KORTEX_USER_ENV, KortexCredentials};
use crate::angles::{degrees_to_radians_signed, radians_to_kortex_degrees};
use crate::driver::RobotDriver;
use crate::error::{DriverError, TrajectoryIssue};
use crate::pb::kinova::api::base::{
    ActionEvent, ActionNotification, ActionType, AngularWaypoint, Finger, Gripper, GripperCommand,
    GripperMode, JointAngles, ServoingMode, ServoingModeInformation, TrajectoryInfoType, Waypoint,
    WaypointList, WaypointValidationReport, waypoint::TypeOfWaypoint,
};
use crate::pb::kinova::api::base_cyclic::Feedback;
use crate::pb::kinova::api::common::{
    ArmState as KortexArmState, Empty, NotificationHandle, NotificationOptions,
};
use crate::pb::kinova::api::session::CreateSessionInfo;
use crate::types::{
    AbortReason, ArmState, ConnectionState, Fault, GripperState, JointState, JointTrajectory,
    Progress, ProgressStatus, ProgressStream, ProtectionZone, RobotState,
};
use crate::validate;

/// Kortex sub-error codes the driver interprets.
mod sub {
    pub(super) const ROBOT_MOVEMENT_IN_PROGRESS: u32 = 18;
    pub(super) const ROBOT_NOT_MOVING: u32 = 19;
    pub(super) const ROBOT_IN_FAULT: u32 = 22;
    pub(super) const ROBOT_IN_EMERGENCY_STOP: u32 = 25;
    pub(super) const CONTROL_MANUAL_STOP: u32 = 55;
    pub(super) const CONTROL_ALREADY_RUNNING: u32 = 68;
}

/// Configuration of a [`KortexDriver`]. Its `Debug` redacts the password.
#[derive(Clone, PartialEq)]
pub struct KortexConfig {
    /// `host:port` of the robot (default `192.168.1.10:10000`).
    pub address: String,
    /// Session user name (default `admin`).
    pub username: String,
    /// Session password (default `admin`).
    pub password: String,
    /// Robot closes the session after this much silence (ms; default 60000).
    pub session_inactivity_timeout_ms: u32,
    /// Robot stops motion after this much silence (ms; default 2000).
    pub connection_inactivity_timeout_ms: u32,
    /// TCP connect timeout (default 3 s).
    pub connect_timeout: Duration,
    /// Per-request timeout (default 3 s, the C++ client's).
    pub rpc_timeout: Duration,
    /// Longest a single socket write may take before the link is declared lost (default
    /// 500 ms): a robot that stops reading must not wedge loss detection or Stop.
    pub write_timeout: Duration,
    /// How long past the trajectory's duration an execution waits for its end notification
    /// before it sends Stop and ends aborted (default 5 s).
    pub completion_margin: Duration,
    /// Send KeepAlive after this long without a request (default 150 ms; `None` disables).
    pub keepalive_interval: Option<Duration>,
    /// Declare the link lost after this much silence with a request outstanding (default 600 ms).
    pub loss_timeout: Duration,
    /// Period of the RefreshFeedback poll (default 50 ms; `None` disables polling).
    pub state_poll_period: Option<Duration>,
    /// Period of `Moving` events during an execution (default 50 ms, i.e. 20 Hz).
    pub progress_period: Duration,
    /// Number of actuators (default 7).
    pub joint_count: usize,
    /// Minimum duration of the first waypoint (s; default 0.5).
    pub start_waypoint_duration_s: f64,
    /// Minimum duration of later waypoints (s; default 0.01).
    pub min_waypoint_duration_s: f64,
    /// Finger identifier in gripper commands (default 1).
    pub gripper_finger_id: u32,
}

impl Default for KortexConfig {
    fn default() -> Self {
        Self {
            address: "192.168.1.10:10000".to_owned(),
            username: "admin".to_owned(),
            password: "admin".to_owned(),
            session_inactivity_timeout_ms: 60_000,
            connection_inactivity_timeout_ms: 2_000,
            connect_timeout: Duration::from_secs(3),
            rpc_timeout: Duration::from_secs(3),
            write_timeout: Duration::from_millis(500),
            completion_margin: Duration::from_secs(5),
            keepalive_interval: Some(Duration::from_millis(150)),
            loss_timeout: Duration::from_millis(600),
            state_poll_period: Some(Duration::from_millis(50)),
            progress_period: Duration::from_millis(50),
            joint_count: 7,
            start_waypoint_duration_s: 0.5,
            min_waypoint_duration_s: 0.01,
            gripper_finger_id: 1,
        }
    }
}

impl KortexConfig {
    /// The login as a [`KortexCredentials`] value.
    pub fn credentials(&self) -> KortexCredentials {
        KortexCredentials {
            username: self.username.clone(),
            password: self.password.clone(),
        }
    }

    /// Uses `credentials` for the robot login.
    pub fn with_credentials(self, credentials: KortexCredentials) -> Self {
        Self {
            username: credentials.username,
            password: credentials.password,
            ..self
        }
    }
}

impl std::fmt::Debug for KortexConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KortexConfig")
            .field("address", &self.address)
            .field("username", &self.username)
            .field("password", &REDACTED)
            .field(
                "session_inactivity_timeout_ms",
                &self.session_inactivity_timeout_ms,
            )
            .field(
                "connection_inactivity_timeout_ms",
                &self.connection_inactivity_timeout_ms,
            )
            .field("connect_timeout", &self.connect_timeout)
            .field("rpc_timeout", &self.rpc_timeout)
            .field("write_timeout", &self.write_timeout)
            .field("completion_margin", &self.completion_margin)
            .field("keepalive_interval", &self.keepalive_interval)
            .field("loss_timeout", &self.loss_timeout)
            .field("state_poll_period", &self.state_poll_period)
            .field("progress_period", &self.progress_period)
            .field("joint_count", &self.joint_count)
            .field("start_waypoint_duration_s", &self.start_waypoint_duration_s)
            .field("min_waypoint_duration_s", &self.min_waypoint_duration_s)
            .field("gripper_finger_id", &self.gripper_finger_id)
            .finish()
    }
}

struct Inner {
    config: KortexConfig,
    link: Mutex<Option<Link>>,
    state: watch::Sender<RobotState>,
    actions: ActionSink,
    executing: AtomicBool,
    estopped: AtomicBool,
    /// A motion may still be running on a robot we lost the link to: Stop it on reconnect.
    stop_on_reconnect: AtomicBool,
}

/// The Kortex TCP client. Cheap to clone (clones share the connection).
#[derive(Clone)]
pub struct KortexDriver {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for KortexDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KortexDriver")
            .field("address", &self.inner.config.address)
            .finish_non_exhaustive()
    }
}

fn initial_state() -> RobotState {
    RobotState {
        connection: ConnectionState::Idle,
        joints: JointState::default(),
        faults: Vec::new(),
        gripper: GripperState::default(),
        arm: ArmState::Unknown,
    }
}

impl KortexDriver {
    /// A driver for `config.address`; nothing happens until `connect`.
    pub fn new(config: KortexConfig) -> Self {
        let (state, _) = watch::channel(initial_state());
        Self {
            inner: Arc::new(Inner {
                config,
                link: Mutex::new(None),
                state,
                actions: Arc::new(Mutex::new(None)),
                executing: AtomicBool::new(false),
                estopped: AtomicBool::new(false),
                stop_on_reconnect: AtomicBool::new(false),
            }),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &KortexConfig {
        &self.inner.config
    }

    fn link(&self) -> Result<Link, DriverError> {
        self.inner.link()
    }

    async fn connect_link(&self) -> Result<Link, DriverError> {
        let config = &self.inner.config;
        let stream =
            match tokio::time::timeout(config.connect_timeout, TcpStream::connect(&config.address))
                .await
            {
                Ok(Ok(stream)) => stream,
                Ok(Err(e)) => {
                    // The address stays in the operator log, out of client-visible errors.
                    tracing::warn!(address = %config.address, error = %e, "kortex connect failed");
                    return Err(DriverError::Disconnected {
                        reason: format!("TCP connect failed: {e}"),
                    });
                }
                Err(_) => {
                    return Err(DriverError::Timeout {
                        what: "TCP connect",
                        timeout_ms: millis(config.connect_timeout),
                    });
                }
            };
        let timing = LinkTiming {
            keepalive_interval: config.keepalive_interval,
            loss_timeout: config.loss_timeout,
            rpc_timeout: config.rpc_timeout,
            write_timeout: config.write_timeout,
        };
        let link = Link::start(stream, timing, self.inner.actions.clone());
        let session = CreateSessionInfo {
            username: config.username.clone(),
            session_inactivity_timeout: config.session_inactivity_timeout_ms,
            password: config.password.clone(),
            connection_inactivity_timeout: config.connection_inactivity_timeout_ms,
        };
        link.rpc::<Empty>(uid::CREATE_SESSION, "CreateSession", &session)
            .await?;
        let servoing = ServoingModeInformation {
            servoing_mode: ServoingMode::SingleLevelServoing as i32,
        };
        link.rpc::<Empty>(uid::SET_SERVOING_MODE, "SetServoingMode", &servoing)
            .await?;
        let _handle: NotificationHandle = link
            .rpc(
                uid::ON_NOTIFICATION_ACTION_TOPIC,
                "OnNotificationActionTopic",
                &NotificationOptions::default(),
            )
            .await?;
        Ok(link)
    }
}

fn millis(d: Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

/// Stop on `link`; the robot's ROBOT_NOT_MOVING answer is success.
async fn send_stop(link: &Link) -> Result<(), DriverError> {
    match link.call(uid::STOP, "Stop", Vec::new()).await {
        Err(DriverError::Rejected { sub_code, .. }) if sub_code == sub::ROBOT_NOT_MOVING => Ok(()),
        other => other.map(drop),
    }
}

/// Whether the outcome of a request that failed with `error` is unknown (the robot may have
/// acted on it): a timeout, a lost link or an undecodable answer. A refusal is a known outcome.
fn outcome_unknown(error: &DriverError) -> bool {
    matches!(
        error,
        DriverError::Timeout { .. }
            | DriverError::Disconnected { .. }
            | DriverError::Protocol { .. }
    )
}

impl Inner {
    fn link(&self) -> Result<Link, DriverError> {
        let guard = self
            .link
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match guard.as_ref() {
            Some(link) => match link.lost_reason() {
                Some(reason) => Err(DriverError::Disconnected { reason }),
                None => Ok(link.clone()),
            },
            None => Err(DriverError::Disconnected {
                reason: "not connected".to_owned(),
            }),
        }
    }

    fn faults(&self, arm: KortexArmState, fault_bank_a: u32) -> Vec<Fault> {
        let mut faults = Vec::new();
        if self.estopped.load(Ordering::SeqCst) {
            faults.push(Fault::EmergencyStop);
        } else if arm == KortexArmState::ArmstateInFault {
            faults.push(Fault::Robot {
                code: fault_bank_a,
                description: "arm in fault".to_owned(),
            });
        }
        faults
    }

    /// RefreshFeedback -> joint state, and the state watch updated with it.
    async fn refresh(&self) -> Result<JointState, DriverError> {
        let link = self.link()?;
        let feedback: Feedback = link
            .rpc(uid::REFRESH_FEEDBACK, "RefreshFeedback", &Empty {})
            .await?;
        let joints = JointState {
            positions_rad: feedback
                .actuators
                .iter()
                .map(|a| degrees_to_radians_signed(f64::from(a.position)))
                .collect(),
            velocities_rad_s: feedback
                .actuators
                .iter()
                .map(|a| f64::from(a.velocity).to_radians())
                .collect(),
        };
        let base = feedback.base.unwrap_or_default();
        let kortex_arm = KortexArmState::try_from(base.active_state)
            .unwrap_or(KortexArmState::ArmstateUnspecified);
        let faults = self.faults(kortex_arm, base.fault_bank_a);
        let executing = self.executing.load(Ordering::SeqCst);
        self.state.send_modify(|s| {
            s.joints = joints.clone();
            s.arm = arm_state(&faults, executing);
            s.faults = faults;
        });
        Ok(joints)
    }

    fn publish_flags(&self) {
        let executing = self.executing.load(Ordering::SeqCst);
        let estopped = self.estopped.load(Ordering::SeqCst);
        self.state.send_modify(|s| {
            s.faults.retain(|f| *f != Fault::EmergencyStop);
            if estopped {
                s.faults.insert(0, Fault::EmergencyStop);
            }
            s.arm = arm_state(&s.faults, executing);
        });
    }
}

fn arm_state(faults: &[Fault], executing: bool) -> ArmState {
    if !faults.is_empty() {
        ArmState::Faulted
    } else if executing {
        ArmState::Executing
    } else {
        ArmState::Idle
    }
}

/// Robot refusals that have a typed meaning.
fn classify(error: DriverError) -> DriverError {
    match error {
        DriverError::Rejected { sub_code, .. }
            if sub_code == sub::ROBOT_MOVEMENT_IN_PROGRESS
                || sub_code == sub::CONTROL_ALREADY_RUNNING =>
        {
            DriverError::Busy
        }
        DriverError::Rejected { sub_code, .. } if sub_code == sub::ROBOT_IN_EMERGENCY_STOP => {
            DriverError::Faulted {
                fault: Fault::EmergencyStop,
            }
        }
        DriverError::Rejected {
            sub_code, reason, ..
        } if sub_code == sub::ROBOT_IN_FAULT => DriverError::Faulted {
            fault: Fault::Robot {
                code: sub_code,
                description: reason,
            },
        },
        other => other,
    }
}

/// The waypoint list for `trajectory` and each waypoint's time from the start (s).
fn to_waypoints(trajectory: &JointTrajectory, config: &KortexConfig) -> (WaypointList, Vec<f64>) {
    let mut waypoints = Vec::with_capacity(trajectory.points.len());
    let mut times_s = Vec::with_capacity(trajectory.points.len());
    let mut previous_s = 0.0;
    let mut elapsed_s = 0.0;
    for (index, point) in trajectory.points.iter().enumerate() {
        let duration_s = if index == 0 {
            point
                .time_from_start_s
                .max(config.start_waypoint_duration_s)
        } else {
            (point.time_from_start_s - previous_s).max(config.min_waypoint_duration_s)
        };
        previous_s = point.time_from_start_s;
        elapsed_s += duration_s;
        times_s.push(elapsed_s);
        // The robot takes f32 degrees.
        #[allow(clippy::cast_possible_truncation)]
        let angles = point
            .positions_rad
            .iter()
            .map(|&q| radians_to_kortex_degrees(q) as f32)
            .collect();
        #[allow(clippy::cast_possible_truncation)]
        let duration = duration_s as f32;
        waypoints.push(Waypoint {
            name: format!("waypoint_{index}"),
            type_of_waypoint: Some(TypeOfWaypoint::AngularWaypoint(AngularWaypoint {
                angles,
                maximum_velocities: Vec::new(),
                duration,
            })),
        });
    }
    let list = WaypointList {
        waypoints,
        duration: 0.0,
        use_optimal_blending: false,
    };
    (list, times_s)
}

fn report_error(report: &WaypointValidationReport) -> Option<DriverError> {
    let element = report
        .trajectory_error_report
        .as_ref()?
        .trajectory_error_elements
        .first()?;
    let index = usize::try_from(element.waypoint_index).unwrap_or(usize::MAX);
    Some(DriverError::InvalidTrajectory {
        index,
        joint: usize::try_from(element.index).ok(),
        issue: TrajectoryIssue::RobotReport {
            error_type: element.error_type,
            value: f64::from(element.error_value),
            min: f64::from(element.min_value),
            max: f64::from(element.max_value),
            message: element.message.clone(),
        },
    })
}

fn abort_status(notification: &ActionNotification) -> ProgressStatus {
    let sub_code = u32::try_from(notification.abort_details).unwrap_or(0);
    let reason = match sub_code {
        sub::CONTROL_MANUAL_STOP => AbortReason::Stopped,
        sub::ROBOT_IN_EMERGENCY_STOP => AbortReason::EmergencyStop,
        sub::ROBOT_IN_FAULT => {
            return ProgressStatus::Faulted {
                fault: Fault::Robot {
                    code: sub_code,
                    description: "arm in fault".to_owned(),
                },
            };
        }
        _ => AbortReason::Robot {
            sub_code,
            description: format!("action aborted ({:?})", notification.action_event()),
        },
    };
    ProgressStatus::Aborted { reason }
}

struct Execution {
    inner: Arc<Inner>,
    times_s: Vec<f64>,
    tx: mpsc::UnboundedSender<Progress>,
    seq: u32,
    /// Latest event time: wall-timed `Moving` events and table-timed waypoint events are
    /// merged so that time and fraction never go backwards.
    last_t_s: f64,
    /// Waypoints below this index were reported: each is reported at most once and in order,
    /// so a notification flood cannot flood the progress stream.
    next_waypoint: usize,
    /// No terminal notification by then: Stop, and end aborted.
    deadline: Instant,
}

impl Execution {
    fn duration_s(&self) -> f64 {
        self.times_s.last().copied().unwrap_or(0.0)
    }

    fn emit(&mut self, t_s: f64, status: ProgressStatus) {
        let t_s = t_s.max(self.last_t_s);
        self.last_t_s = t_s;
        let duration_s = self.duration_s();
        let fraction = if duration_s > 0.0 {
            (t_s / duration_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let joints = self.inner.state.borrow().joints.clone();
        let _ = self.tx.send(Progress {
            seq: self.seq,
            time_from_start_s: t_s,
            fraction,
            joints,
            status,
        });
        self.seq += 1;
    }

    async fn run(
        mut self,
        mut notes: mpsc::Receiver<ActionNotification>,
        mut lost: watch::Receiver<Option<String>>,
    ) {
        let mut started_at: Option<Instant> = None;
        let mut tick = tokio::time::interval(self.inner.config.progress_period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let disconnected = ProgressStatus::Aborted {
            reason: AbortReason::Disconnected,
        };
        let elapsed = |started_at: Option<Instant>| {
            started_at.map_or(0.0, |s| {
                Instant::now().saturating_duration_since(s).as_secs_f64()
            })
        };
        let (t_s, status) = loop {
            tokio::select! {
                note = notes.recv() => {
                    let Some(note) = note else {
                        break (elapsed(started_at), disconnected.clone());
                    };
                    // Other actions' events (as Kinova's ROS driver, filter on the type when given).
                    let action_type = note.handle.as_ref().map_or(0, |h| h.action_type);
                    if action_type != 0 && action_type != ActionType::ExecuteWaypointList as i32 {
                        continue;
                    }
                    match note.action_event() {
                        ActionEvent::ActionStart if started_at.is_none() => {
                            started_at = Some(Instant::now());
                            tick.reset();
                            self.emit(0.0, ProgressStatus::Started);
                        }
                        ActionEvent::ActionFeedback => {
                            for info in &note.trajectory_info {
                                if info.trajectory_info_type() == TrajectoryInfoType::WaypointReached {
                                    let index = usize::try_from(info.waypoint_index).unwrap_or(usize::MAX);
                                    let Some(&t_s) = self.times_s.get(index) else { continue };
                                    if index < self.next_waypoint {
                                        continue;
                                    }
                                    self.next_waypoint = index + 1;
                                    self.emit(t_s, ProgressStatus::WaypointReached { index });
                                }
                            }
                        }
                        ActionEvent::ActionEnd => {
                            // Final joints: one fresh read; a failure keeps the last polled ones.
                            let _ = self.inner.refresh().await;
                            break (self.duration_s(), ProgressStatus::Done);
                        }
                        ActionEvent::ActionAbort | ActionEvent::ActionPreprocessAbort => {
                            let _ = self.inner.refresh().await;
                            break (elapsed(started_at), abort_status(&note));
                        }
                        _ => {}
                    }
                }
                _ = tick.tick(), if started_at.is_some() => {
                    let t_s = elapsed(started_at).min(self.duration_s());
                    self.emit(t_s, ProgressStatus::Moving);
                }
                changed = lost.changed() => {
                    if changed.is_err() || lost.borrow().is_some() {
                        break (elapsed(started_at), disconnected.clone());
                    }
                }
                () = tokio::time::sleep_until(self.deadline) => {
                    let timeout_ms = millis(self.inner.config.completion_margin).saturating_add(
                        millis(Duration::try_from_secs_f64(self.duration_s()).unwrap_or(Duration::MAX)),
                    );
                    tracing::warn!(timeout_ms, "kortex execution: no end notification in time, stopping");
                    let stopped = match self.inner.link() {
                        Ok(link) => send_stop(&link).await,
                        Err(e) => Err(e),
                    };
                    if stopped.is_err() {
                        self.inner.stop_on_reconnect.store(true, Ordering::SeqCst);
                    }
                    let _ = self.inner.refresh().await;
                    break (
                        elapsed(started_at).min(self.duration_s()),
                        ProgressStatus::Aborted { reason: AbortReason::CompletionTimeout { timeout_ms } },
                    );
                }
            }
        };
        if matches!(
            status,
            ProgressStatus::Aborted {
                reason: AbortReason::Disconnected
            }
        ) {
            // The robot may still be moving: stop it as soon as the link is back.
            self.inner.stop_on_reconnect.store(true, Ordering::SeqCst);
        }
        // Free the driver before the terminal event, so that a caller reacting to it can
        // execute again at once.
        if let Ok(mut sink) = self.inner.actions.lock() {
            sink.take();
        }
        self.inner.executing.store(false, Ordering::SeqCst);
        self.inner.publish_flags();
        self.emit(t_s, status);
    }
}

/// Watches a link and mirrors its loss into the state watch.
async fn monitor(inner: Weak<Inner>, mut lost: watch::Receiver<Option<String>>) {
    let reason = loop {
        if let Some(reason) = lost.borrow().clone() {
            break reason;
        }
        if lost.changed().await.is_err() {
            break "connection closed".to_owned();
        }
    };
    if let Some(inner) = inner.upgrade() {
        inner.state.send_modify(|s| {
            if s.connection == ConnectionState::Connected {
                s.connection = ConnectionState::Disconnected { reason };
                s.arm = ArmState::Unknown;
            }
        });
    }
}

/// Polls RefreshFeedback while the link lives.
async fn poll(inner: Weak<Inner>, period: Duration, mut lost: watch::Receiver<Option<String>>) {
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = lost.changed() => return,
        }
        let Some(inner) = inner.upgrade() else { return };
        if let Err(DriverError::Disconnected { .. }) = inner.refresh().await {
            return;
        }
    }
}

#[async_trait]
impl RobotDriver for KortexDriver {
    async fn connect(&self) -> Result<(), DriverError> {
        if self.link().is_ok() {
            return Ok(());
        }
        self.inner
            .state
            .send_modify(|s| s.connection = ConnectionState::Connecting);
        let link = match self.connect_link().await {
            Ok(link) => link,
            Err(e) => {
                let reason = e.to_string();
                self.inner
                    .state
                    .send_modify(|s| s.connection = ConnectionState::Disconnected { reason });
                return Err(e);
            }
        };
        if let Err(e) = self.restore_safety(&link).await {
            link.close();
            let reason = e.to_string();
            self.inner
                .state
                .send_modify(|s| s.connection = ConnectionState::Disconnected { reason });
            return Err(e);
        }
        let lost = link.lost_watch();
        *self
            .inner
            .link
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(link);
        self.inner
            .state
            .send_modify(|s| s.connection = ConnectionState::Connected);
        self.inner.publish_flags();
        tokio::spawn(monitor(Arc::downgrade(&self.inner), lost.clone()));
        if let Some(period) = self.inner.config.state_poll_period {
            tokio::spawn(poll(Arc::downgrade(&self.inner), period, lost));
        }
        self.inner.refresh().await?;
        Ok(())
    }

    async fn disconnect(&self) -> Result<(), DriverError> {
        let link = self
            .inner
            .link
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take();
        if let Some(link) = link {
            link.close();
        }
        self.inner.state.send_modify(|s| {
            s.connection = ConnectionState::Idle;
            s.arm = ArmState::Unknown;
        });
        Ok(())
    }

    async fn joint_state(&self) -> Result<JointState, DriverError> {
        self.inner.refresh().await
    }

    async fn execute(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        let link = self.link()?;
        validate::check_structure(&trajectory, self.inner.config.joint_count)?;
        if self.inner.estopped.load(Ordering::SeqCst) {
            return Err(DriverError::Faulted {
                fault: Fault::EmergencyStop,
            });
        }
        if self.inner.executing.swap(true, Ordering::SeqCst) {
            return Err(DriverError::Busy);
        }
        let result = self.start_execution(&link, &trajectory).await;
        if result.is_err() {
            if let Ok(mut sink) = self.inner.actions.lock() {
                sink.take();
            }
            self.inner.executing.store(false, Ordering::SeqCst);
        }
        self.inner.publish_flags();
        result
    }

    async fn stop(&self) -> Result<(), DriverError> {
        send_stop(&self.link()?).await
    }

    async fn emergency_stop(&self) -> Result<(), DriverError> {
        // Latched first: whatever the robot answers (or fails to), this gateway starts no
        // motion until clear_faults, and a reconnect applies the e-stop again.
        self.inner.estopped.store(true, Ordering::SeqCst);
        self.inner.publish_flags();
        self.link()?
            .call(uid::APPLY_EMERGENCY_STOP, "ApplyEmergencyStop", Vec::new())
            .await?;
        Ok(())
    }

    async fn clear_faults(&self) -> Result<(), DriverError> {
        self.link()?
            .call(uid::CLEAR_FAULTS, "ClearFaults", Vec::new())
            .await?;
        self.inner.estopped.store(false, Ordering::SeqCst);
        self.inner.stop_on_reconnect.store(false, Ordering::SeqCst);
        self.inner.state.send_modify(|s| s.faults.clear());
        self.inner.publish_flags();
        Ok(())
    }

    async fn command_gripper(&self, position: f64) -> Result<(), DriverError> {
        if !(0.0..=1.0).contains(&position) {
            return Err(DriverError::InvalidGripperPosition { value: position });
        }
        #[allow(clippy::cast_possible_truncation)] // 0..=1 fits f32
        let value = position as f32;
        let command = GripperCommand {
            mode: GripperMode::GripperPosition as i32,
            gripper: Some(Gripper {
                finger: vec![Finger {
                    finger_identifier: self.inner.config.gripper_finger_id,
                    value,
                }],
            }),
            duration: 0,
        };
        self.link()?
            .rpc::<Empty>(uid::SEND_GRIPPER_COMMAND, "SendGripperCommand", &command)
            .await
            .map_err(classify)?;
        self.inner
            .state
            .send_modify(|s| s.gripper.position = position);
        Ok(())
    }

    fn watch_state(&self) -> watch::Receiver<RobotState> {
        self.inner.state.subscribe()
    }

    /// Reads the robot's zones, deletes those named with [`crate::types::GATEWAY_ZONE_PREFIX`] (this
    /// gateway's, from any earlier run too) and creates `zones` under that prefix.
    async fn sync_protection_zones(&self, zones: &[ProtectionZone]) -> Result<(), DriverError> {
        for (identifier, zone) in self.protection_zones().await? {
            if zone.name.starts_with(crate::types::GATEWAY_ZONE_PREFIX) {
                self.delete_protection_zone(identifier).await?;
            }
        }
        for zone in zones {
            let mut named = zone.clone();
            if !named.name.starts_with(crate::types::GATEWAY_ZONE_PREFIX) {
                named.name = format!("{}{}", crate::types::GATEWAY_ZONE_PREFIX, zone.name);
            }
            self.create_protection_zone(&named).await?;
        }
        Ok(())
    }
}

impl KortexDriver {
    /// On a fresh link, before anyone may use it: the e-stop latch survives the reconnect
    /// (only clear_faults releases it), so it is applied again in case the robot forgot; a
    /// motion the lost link left running is stopped.
    async fn restore_safety(&self, link: &Link) -> Result<(), DriverError> {
        if self.inner.estopped.load(Ordering::SeqCst) {
            link.call(uid::APPLY_EMERGENCY_STOP, "ApplyEmergencyStop", Vec::new())
                .await?;
        }
        if self.inner.stop_on_reconnect.load(Ordering::SeqCst) {
            send_stop(link).await?;
            self.inner.stop_on_reconnect.store(false, Ordering::SeqCst);
        }
        Ok(())
    }

    /// Measured joint positions from `Base.GetMeasuredJointAngles` (rad in (-π, π], indexed
    /// by `joint_identifier`); `joint_state` uses RefreshFeedback, which also has velocities.
    pub async fn measured_joint_angles_rad(&self) -> Result<Vec<f64>, DriverError> {
        let angles: JointAngles = self
            .link()?
            .rpc(
                uid::GET_MEASURED_JOINT_ANGLES,
                "GetMeasuredJointAngles",
                &Empty {},
            )
            .await?;
        let mut out = vec![0.0; angles.joint_angles.len()];
        for angle in &angles.joint_angles {
            let slot = usize::try_from(angle.joint_identifier)
                .ok()
                .and_then(|i| out.get_mut(i))
                .ok_or_else(|| DriverError::Protocol {
                    detail: format!("joint_identifier {} out of range", angle.joint_identifier),
                })?;
            *slot = degrees_to_radians_signed(f64::from(angle.value));
        }
        Ok(out)
    }

    async fn start_execution(
        &self,
        link: &Link,
        trajectory: &JointTrajectory,
    ) -> Result<ProgressStream, DriverError> {
        let (list, times_s) = to_waypoints(trajectory, &self.inner.config);
        let report: WaypointValidationReport = link
            .rpc(uid::VALIDATE_WAYPOINT_LIST, "ValidateWaypointList", &list)
            .await
            .map_err(classify)?;
        if let Some(error) = report_error(&report) {
            return Err(error);
        }
        let (notes_tx, notes_rx) = mpsc::channel(conn::NOTIFICATION_QUEUE);
        if let Ok(mut sink) = self.inner.actions.lock() {
            *sink = Some(notes_tx);
        }
        let started = link
            .rpc::<Empty>(
                uid::EXECUTE_WAYPOINT_TRAJECTORY,
                "ExecuteWaypointTrajectory",
                &list,
            )
            .await;
        if let Err(error) = started {
            if outcome_unknown(&error) {
                // The robot may be moving: stop it now, or when the link comes back.
                tracing::warn!(%error, "ExecuteWaypointTrajectory outcome unknown: stopping");
                if send_stop(link).await.is_err() {
                    self.inner.stop_on_reconnect.store(true, Ordering::SeqCst);
                }
            }
            return Err(classify(error));
        }
        let duration = Duration::try_from_secs_f64(times_s.last().copied().unwrap_or(0.0))
            .unwrap_or(Duration::MAX);
        let deadline = Instant::now()
            .checked_add(duration.saturating_add(self.inner.config.completion_margin))
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(86_400 * 365));
        let (tx, rx) = mpsc::unbounded_channel();
        let execution = Execution {
            inner: self.inner.clone(),
            times_s,
            tx,
            seq: 0,
            last_t_s: 0.0,
            next_waypoint: 0,
            deadline,
        };
        tokio::spawn(execution.run(notes_rx, link.lost_watch()));
        Ok(rx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::TrajectoryPoint;

    #[test]
    fn waypoints_are_degrees_in_range_with_floored_durations() {
        let point = |t: f64, q0: f64| TrajectoryPoint {
            time_from_start_s: t,
            positions_rad: vec![q0, -2.2689280275926285],
            velocities_rad_s: Vec::new(),
        };
        let trajectory = JointTrajectory {
            points: vec![point(0.0, 0.0), point(1.0, -0.1), point(1.001, 3.5)],
        };
        let config = KortexConfig::default();
        let (list, times) = to_waypoints(&trajectory, &config);
        assert_eq!(times, vec![0.5, 1.5, 1.51]);
        let angles: Vec<Vec<f32>> = list
            .waypoints
            .iter()
            .map(|w| match &w.type_of_waypoint {
                Some(TypeOfWaypoint::AngularWaypoint(a)) => a.angles.clone(),
                None => panic!("no angular waypoint"),
            })
            .collect();
        for a in angles.iter().flatten() {
            assert!((0.0..360.0).contains(a));
        }
        assert!((angles[1][0] - 354.270_42).abs() < 1e-3);
        assert!((angles[0][1] - 230.0).abs() < 1e-3);
        assert!((angles[2][0] - 200.535_22).abs() < 1e-3);
    }

    #[test]
    fn robot_refusals_become_typed_errors() {
        let rejected = |sub_code| DriverError::Rejected {
            kortex_code: 3,
            sub_code,
            reason: String::new(),
        };
        assert_eq!(classify(rejected(68)), DriverError::Busy);
        assert_eq!(
            classify(rejected(25)),
            DriverError::Faulted {
                fault: Fault::EmergencyStop
            }
        );
        assert!(matches!(
            classify(rejected(3)),
            DriverError::Rejected { sub_code: 3, .. }
        ));
    }
}
