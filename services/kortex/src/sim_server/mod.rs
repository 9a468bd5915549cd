//! A Kortex-protocol arm simulator: speaks the Kortex TCP API (port 10000 on a real robot),
//! backed by a [`SimArm`]. For tests and demos (`holoplan kortex-sim`).
//!
//! Served: Session (CreateSession, CloseSession, KeepAlive), Base (ValidateWaypointList,
//! ExecuteWaypointTrajectory, OnNotificationActionTopic, Unsubscribe, Stop,
//! ApplyEmergencyStop, ClearFaults, GetMeasuredJointAngles, SendGripperCommand,
//! SetServoingMode, GetActuatorCount, Create/Delete/ReadAll ProtectionZone(s): stored, not
//! enforced) and BaseCyclic.RefreshFeedback over TCP. Anything else
//! answers UNSUPPORTED_METHOD.
//!
//! Behaviour choices (the real robot's are not all documented):
//! * Session ids are assigned 1, 2, 3, ...; a request carrying another session id, or any
//!   request before CreateSession, answers INVALID_SESSION.
//! * Waypoint k is reached `duration_k` after waypoint k-1, waypoint 0 from the arm's position.
//!   Continuous joints are unwrapped next to the previous waypoint; limited joints read in
//!   (-180°, 180°].
//! * Action notifications go to every subscribed connection: PREPROCESS_START, PREPROCESS_END,
//!   START, FEEDBACK (WAYPOINT_REACHED) per waypoint, then END or ABORT (`abort_details`:
//!   CONTROL_MANUAL_STOP on Stop, ROBOT_IN_EMERGENCY_STOP, ROBOT_IN_FAULT,
//!   CONTROL_WAYPOINT_TRAJECTORY_ABORTED otherwise).
//! * `connection_inactivity_timeout`: when nothing arrives for that long, motion this
//!   connection started is stopped (once per quiet period). `session_inactivity_timeout`: the
//!   session is closed and the socket dropped. 0 disables either.
//!
//! Faults a test can inject ([`KortexSim`]): dropped connections, a hung robot that reads
//! but never answers, a robot that stops reading its socket, motions that never send
//! ACTION_END, a frame header announcing an oversized frame, and a notification flood.

mod connection;
mod wire;

use std::collections::BTreeMap;
use std::future::Future;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use tokio::net::TcpListener;
use tokio::sync::{broadcast, watch};

use crate::error::DriverError;
use crate::pb::kinova::api::base::{ActionNotification, ProtectionZone};
use crate::sim::{SimArm, SimArmConfig};

/// Configuration of the simulator server (its `Debug` redacts the password).
#[derive(Clone, PartialEq)]
pub struct KortexSimConfig {
    /// The simulated arm behind the protocol.
    pub arm: SimArmConfig,
    /// Accepted user name (default `admin`).
    pub username: String,
    /// Accepted password (default `admin`).
    pub password: String,
    /// Random delays before each frame the robot sends (answers and notifications), as a real
    /// robot's controller and network add them; none by default.
    pub jitter: Option<SimJitter>,
}

/// Seeded timing jitter: before each frame it sends, a connection waits a delay drawn
/// uniformly from `0..=max` (whole microseconds) from a ChaCha8 stream of `seed` and the
/// connection's number. Reproducible for a seed; the frames' order within a connection is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimJitter {
    /// The stream's seed.
    pub seed: u64,
    /// The longest delay.
    pub max: std::time::Duration,
}

impl Default for KortexSimConfig {
    fn default() -> Self {
        Self {
            arm: SimArmConfig::default(),
            username: "admin".to_owned(),
            password: "admin".to_owned(),
            jitter: None,
        }
    }
}

impl std::fmt::Debug for KortexSimConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KortexSimConfig")
            .field("arm", &self.arm)
            .field("username", &self.username)
            .field("password", &crate::client::REDACTED_TEXT)
            .field("jitter", &self.jitter)
            .finish()
    }
}

/// Why the simulator server stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimServerError {
    /// The arm configuration is invalid.
    #[error(transparent)]
    Config(#[from] DriverError),
    /// Accepting connections failed.
    #[error("accept failed: {0}")]
    Io(#[from] std::io::Error),
}

/// Test controls shared with every connection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Control {
    /// Bumped to drop every open connection.
    pub(crate) generation: u64,
    /// When false, requests are read but never answered (a hung robot).
    pub(crate) responsive: bool,
    /// When false, connections stop reading their sockets (a robot whose buffers fill).
    pub(crate) reading: bool,
    /// When false, motions end without their ACTION_END notification.
    pub(crate) action_end: bool,
    /// When false, ExecuteWaypointTrajectory starts the motion but its answer is never sent.
    pub(crate) answer_execute: bool,
}

/// A one-off write a test injects into every open connection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Injection {
    /// A frame prefix whose length word announces this many bytes (and nothing after it).
    OversizedHeader(u32),
    /// This many action notifications (ACTION_FEEDBACK, no trajectory info) at once, to
    /// subscribed connections.
    NotificationFlood(u32),
}

pub(crate) struct Shared {
    pub(crate) config: KortexSimConfig,
    pub(crate) arm: SimArm,
    pub(crate) control: watch::Sender<Control>,
    pub(crate) notifications: broadcast::Sender<ActionNotification>,
    pub(crate) injections: broadcast::Sender<Injection>,
    pub(crate) next_session_id: AtomicU32,
    pub(crate) next_handle: AtomicU32,
    pub(crate) next_action: AtomicU32,
    pub(crate) next_connection: AtomicU64,
    /// Connection that started the running motion.
    pub(crate) motion_owner: Mutex<Option<u64>>,
    /// Protection zones by handle (stored and listed; not enforced on motion: the planner
    /// validates trajectories against zones before they reach the robot).
    pub(crate) zones: Mutex<BTreeMap<u32, ProtectionZone>>,
    pub(crate) next_zone: AtomicU32,
}

/// A Kortex-protocol simulator with handles for tests (drop connections, hang, reach the arm).
#[derive(Clone)]
pub struct KortexSim {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for KortexSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KortexSim")
            .field("config", &self.shared.config)
            .finish_non_exhaustive()
    }
}

impl KortexSim {
    /// A simulator with a fresh arm from `config.arm`.
    pub fn new(config: KortexSimConfig) -> Result<Self, DriverError> {
        let arm = SimArm::new(config.arm.clone())?;
        let (control, _) = watch::channel(Control {
            generation: 0,
            responsive: true,
            reading: true,
            action_end: true,
            answer_execute: true,
        });
        let (notifications, _) = broadcast::channel(1024);
        let (injections, _) = broadcast::channel(16);
        Ok(Self {
            shared: Arc::new(Shared {
                config,
                arm,
                control,
                notifications,
                injections,
                next_session_id: AtomicU32::new(1),
                next_handle: AtomicU32::new(1),
                next_action: AtomicU32::new(1),
                next_connection: AtomicU64::new(0),
                motion_owner: Mutex::new(None),
                zones: Mutex::new(BTreeMap::new()),
                next_zone: AtomicU32::new(1),
            }),
        })
    }

    /// The arm behind the protocol (for fault injection and checks).
    pub fn arm(&self) -> SimArm {
        self.shared.arm.clone()
    }

    /// Drops every open connection at once (the sockets close without a goodbye).
    pub fn drop_connections(&self) {
        self.shared.control.send_modify(|c| c.generation += 1);
    }

    /// When `false`, the simulator keeps reading but answers nothing (a hung robot or a dead
    /// link that TCP has not noticed).
    pub fn set_responsive(&self, responsive: bool) {
        self.shared
            .control
            .send_modify(|c| c.responsive = responsive);
    }

    /// When `false`, every connection stops reading its socket (requests pile up in the
    /// kernel buffers until the client's writes block); notifications still go out.
    pub fn set_reading(&self, reading: bool) {
        self.shared.control.send_modify(|c| c.reading = reading);
    }

    /// When `false`, motions end (and stop) without sending ACTION_END: a robot whose action
    /// notifications stopped while it still answers requests and keep-alives.
    pub fn set_action_end(&self, action_end: bool) {
        self.shared
            .control
            .send_modify(|c| c.action_end = action_end);
    }

    /// When `false`, ExecuteWaypointTrajectory starts the motion and its answer is lost (a
    /// reply dropped on the way, a controller that hangs right after acting): the client
    /// cannot know that the robot moves.
    pub fn set_execute_answer(&self, answer: bool) {
        self.shared
            .control
            .send_modify(|c| c.answer_execute = answer);
    }

    /// Writes, to every open connection, a frame prefix announcing a `length`-byte frame (and
    /// nothing after it).
    pub fn send_oversized_frame_header(&self, length: u32) {
        let _ = self
            .shared
            .injections
            .send(Injection::OversizedHeader(length));
    }

    /// Writes `count` action notifications at once to every subscribed connection.
    pub fn flood_notifications(&self, count: u32) {
        let _ = self
            .shared
            .injections
            .send(Injection::NotificationFlood(count));
    }

    /// Accepts connections on `listener` until `shutdown` completes, then drops them all.
    pub async fn serve(
        &self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()>,
    ) -> Result<(), SimServerError> {
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                () = &mut shutdown => break,
                accepted = listener.accept() => {
                    let (stream, peer) = accepted?;
                    let id = self.shared.next_connection.fetch_add(1, Ordering::SeqCst);
                    tracing::debug!(%peer, id, "kortex sim: connection");
                    tokio::spawn(connection::serve(self.shared.clone(), stream, id));
                }
            }
        }
        self.drop_connections();
        Ok(())
    }
}

/// Serves the Kortex protocol on `listener`, backed by a fresh [`SimArm`], until `shutdown`.
pub async fn serve_kortex_sim(
    listener: TcpListener,
    config: KortexSimConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<(), SimServerError> {
    KortexSim::new(config)?.serve(listener, shutdown).await
}
