//! State shared by every call: the configuration, the open sessions, the robot models.

use std::sync::{Arc, OnceLock, atomic::AtomicU64};

use holoplan_planner::model::RobotModel;

use holoplan_kortex::{KortexConfig, KortexDriver, RobotDriver, SimArm, SimArmConfig};

use crate::{
    config::{Config, RobotSpec},
    error::ServiceError,
    robot_tape::TapedRobot,
    session::Sessions,
};

/// Everything a call may need, shared behind an `Arc`.
pub struct ServerState {
    /// The validated configuration.
    pub config: Config,
    /// The open sessions.
    pub(crate) sessions: Sessions,
    /// The robot (one per server: every session drives the same arm).
    pub(crate) robot: Arc<dyn RobotDriver>,
    /// Turns true when the server shuts down, so server streams (which would otherwise keep
    /// graceful shutdown waiting forever) end.
    pub(crate) stopping: tokio::sync::watch::Sender<bool>,
    /// Bumped by every Stop and EmergencyStop, so that an execution of several motions (an
    /// approach, a program) sees a stop that arrived between two of them.
    pub(crate) stop_epoch: AtomicU64,
    /// The executions running on the arm, reachable without a session lock.
    pub(crate) executions: Arc<crate::executions::Executions>,
    /// In a replay, the recorded robot, whose tape also holds the decisions executions made on
    /// the recorded server's clock (made again from there, not judged on the replay's clock).
    pub(crate) replay_tape: Option<Arc<crate::robot_tape::RecordedRobot>>,
    /// The open server streams, capped per session and per connection.
    pub(crate) streams: Arc<crate::streams::OpenStreams>,
}

impl std::fmt::Debug for ServerState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServerState")
            .field("config", &self.config)
            .field("sessions", &self.sessions)
            .finish_non_exhaustive()
    }
}

impl ServerState {
    /// State for `config`, with the robot it names (not yet connected).
    pub fn new(config: Config) -> Self {
        let robot: Arc<dyn RobotDriver> = match &config.robot {
            RobotSpec::Sim => Arc::new(
                SimArm::new(SimArmConfig {
                    speed_factor: config.sim_speed_factor,
                    ..SimArmConfig::default()
                })
                // Config::from_raw keeps the factor in (0, MAX_SIM_SPEED]: nothing else varies.
                .unwrap_or_else(|_| SimArm::gen3()),
            ),
            RobotSpec::Kortex { host, port } => Arc::new(KortexDriver::new(
                KortexConfig {
                    address: format!("{host}:{port}"),
                    ..KortexConfig::default()
                }
                .with_credentials(config.kortex_credentials.clone()),
            )),
        };
        Self::with_robot(config, robot)
    }

    /// State for `config` driving `robot` (tests inject a scripted or simulated arm), through
    /// a [`TapedRobot`]: what it answers for a recorded call is recorded with the call.
    pub fn with_robot(config: Config, robot: Arc<dyn RobotDriver>) -> Self {
        let robot: Arc<dyn RobotDriver> = Arc::new(TapedRobot::new(robot));
        Self {
            stopping: tokio::sync::watch::Sender::new(false),
            sessions: Sessions::new(config.limits.clone()),
            config,
            robot,
            stop_epoch: AtomicU64::new(0),
            executions: Arc::default(),
            streams: Arc::default(),
            replay_tape: None,
        }
    }

    /// State for a replay: `config` driving the recorded robot `tape`.
    pub(crate) fn replaying(config: Config, tape: Arc<crate::robot_tape::RecordedRobot>) -> Self {
        Self {
            replay_tape: Some(tape.clone()),
            ..Self::with_robot(config, tape)
        }
    }

    /// The robot's measured joint positions, rad.
    pub async fn robot_joints(&self) -> Result<Vec<f64>, ServiceError> {
        Ok(self.robot.joint_state().await?.positions_rad)
    }
}

/// The built-in Gen3 with Robotiq 2F-85, parsed once.
pub fn gen3_robotiq_2f85() -> Arc<RobotModel> {
    static MODEL: OnceLock<Arc<RobotModel>> = OnceLock::new();
    MODEL
        .get_or_init(|| Arc::new(RobotModel::gen3_robotiq_2f85()))
        .clone()
}

/// The built-in Gen3 without a gripper, parsed once.
pub fn gen3_no_gripper() -> Arc<RobotModel> {
    static MODEL: OnceLock<Arc<RobotModel>> = OnceLock::new();
    MODEL
        .get_or_init(|| Arc::new(RobotModel::gen3_no_gripper()))
        .clone()
}
