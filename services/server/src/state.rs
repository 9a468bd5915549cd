//! State shared by every call: the configuration, the open sessions, the robot models.

use std::sync::{Arc, OnceLock};

use holoplan_planner::model::RobotModel;

use crate::{config::Config, session::Sessions};

/// Everything a call may need, shared behind an `Arc`.
#[derive(Debug)]
pub struct ServerState {
    /// The validated configuration.
    pub config: Config,
    /// The open sessions.
    pub sessions: Sessions,
}

impl ServerState {
    /// State for `config`.
    pub fn new(config: Config) -> Self {
        Self {
            sessions: Sessions::new(config.limits.clone()),
            config,
        }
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
