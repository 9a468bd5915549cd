//! The golden recordings of `recordings/`: scripted sessions run against an in-process service
//! with the logical record clock, a fixed session seed and a fixed session id, on a paused
//! clock with the simulated arm. The same build writes the same bytes for a script every time
//! (the metadata names the server version and git commit, so another build differs there, and
//! only there: replay never compares metadata).
//!
//! `holoplan record-golden recordings/` writes every script's file.

use std::{
    path::{Path, PathBuf},
    sync::Arc,
};

use holoplan_kortex::{RobotDriver, SimArm};
use holoplan_proto::pb::{self, holo_plan_server::HoloPlan};
use tonic::{Code, Request, Status};

use crate::{
    config::Config,
    recording::RecordClock,
    service::HoloPlanService,
    state::{self, ServerState},
};

/// A scripted session with a golden recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Script {
    /// Create, calibrate (one pair from the measured tool position), report accuracy, get,
    /// close.
    Calibrate,
    /// Create, a Calibrate refused as INVALID_ARGUMENT (a pair with a negative weight), a
    /// Calibrate with too few pairs, get, close.
    InvalidRequest,
}

impl Script {
    /// Every script.
    pub const ALL: [Script; 2] = [Script::Calibrate, Script::InvalidRequest];

    /// Its file name in `recordings/`.
    pub fn file_name(self) -> &'static str {
        match self {
            Self::Calibrate => "calibrate.mcap",
            Self::InvalidRequest => "invalid_request.mcap",
        }
    }

    /// Its forced session id.
    pub fn session_id(self) -> &'static str {
        match self {
            Self::Calibrate => "golden-calibrate",
            Self::InvalidRequest => "golden-invalid-request",
        }
    }

    /// Its fixed session seed.
    pub fn seed(self) -> u64 {
        match self {
            Self::Calibrate => 20_261_213,
            Self::InvalidRequest => 8,
        }
    }
}

/// Why a script could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum GoldenError {
    /// A step did not answer as the script expects.
    #[error("{script:?} step {step}: {reason}")]
    Step {
        /// The script.
        script: Script,
        /// The step (its RPC).
        step: &'static str,
        /// What happened.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The runtime did not start, or another replay-side failure.
    #[error("{0}")]
    Replay(#[from] super::ReplayError),
}

struct Player {
    script: Script,
    service: HoloPlanService,
    robot: Arc<dyn RobotDriver>,
}

impl Player {
    fn ok<T>(
        &self,
        step: &'static str,
        r: Result<tonic::Response<T>, Status>,
    ) -> Result<T, GoldenError> {
        r.map(tonic::Response::into_inner)
            .map_err(|s| GoldenError::Step {
                script: self.script,
                step,
                reason: format!("{:?}: {}", s.code(), s.message()),
            })
    }

    fn refused<T>(
        &self,
        step: &'static str,
        code: Code,
        r: Result<tonic::Response<T>, Status>,
    ) -> Result<(), GoldenError> {
        match r {
            Err(s) if s.code() == code => Ok(()),
            Err(s) => Err(self.step_error(step, format!("{:?}: {}", s.code(), s.message()))),
            Ok(_) => Err(self.step_error(step, format!("answered OK, expected {code:?}"))),
        }
    }

    fn step_error(&self, step: &'static str, reason: String) -> GoldenError {
        GoldenError::Step {
            script: self.script,
            step,
            reason,
        }
    }

    async fn create(&self) -> Result<String, GoldenError> {
        let created = self.ok(
            "CreateSession",
            self.service
                .create_session(Request::new(pb::CreateSessionRequest {
                    label: format!("golden {:?}", self.script),
                    seed: Some(self.script.seed()),
                    ..Default::default()
                }))
                .await,
        )?;
        let id = created.session.map(|s| s.session_id).unwrap_or_default();
        if id != self.script.session_id() {
            return Err(self.step_error("CreateSession", format!("got session id {id:?}")));
        }
        Ok(id)
    }

    async fn get_and_close(&self, id: &str) -> Result<(), GoldenError> {
        self.ok(
            "GetSession",
            self.service
                .get_session(Request::new(pb::GetSessionRequest {
                    session_id: id.to_owned(),
                }))
                .await,
        )?;
        self.ok(
            "CloseSession",
            self.service
                .close_session(Request::new(pb::CloseSessionRequest {
                    session_id: id.to_owned(),
                }))
                .await,
        )?;
        Ok(())
    }

    async fn play(&self) -> Result<(), GoldenError> {
        let id = self.create().await?;
        match self.script {
            Script::Calibrate => {
                let joints = self
                    .robot
                    .joint_state()
                    .await
                    .map_err(|e| self.step_error("Calibrate", e.to_string()))?;
                let tool_m = state::gen3_robotiq_2f85()
                    .tool_pose(&joints.positions_rad)
                    .translation
                    .vector;
                let tool_m = [tool_m.x, tool_m.y, tool_m.z];
                let mut pairs: Vec<_> = CALIBRATION_WORLD_M
                    .iter()
                    .map(|&w| point_pair(w, base_from_world(w)))
                    .collect();
                // The operator touches the tool: the recorded request holds where it was.
                let mut touched = point_pair(world_from_base(tool_m), [0.0; 3]);
                touched.base_m = None;
                touched.use_measured_tool_position = true;
                pairs.push(touched);
                self.ok(
                    "Calibrate",
                    self.service
                        .calibrate(Request::new(pb::CalibrateRequest {
                            session_id: id.clone(),
                            point_pairs: pairs,
                            ..Default::default()
                        }))
                        .await,
                )?;
                let samples = CALIBRATION_WORLD_M
                    .iter()
                    .enumerate()
                    .map(|(i, &w)| {
                        let robot = base_from_world(w);
                        let offset_m = 0.001 * (i as f64 + 1.0);
                        let hologram = [robot[0] + offset_m, robot[1], robot[2] - 0.5 * offset_m];
                        pb::AccuracySample {
                            hologram_tool: Some(base_pose(hologram)),
                            robot_tool: Some(base_pose(robot)),
                        }
                    })
                    .collect();
                self.ok(
                    "ReportAccuracy",
                    self.service
                        .report_accuracy(Request::new(pb::ReportAccuracyRequest {
                            session_id: id.clone(),
                            samples,
                        }))
                        .await,
                )?;
            }
            Script::InvalidRequest => {
                let mut pairs: Vec<_> = CALIBRATION_WORLD_M
                    .iter()
                    .map(|&w| point_pair(w, base_from_world(w)))
                    .collect();
                if let Some(pair) = pairs.get_mut(1) {
                    pair.weight = Some(-1.0);
                }
                let request = pb::CalibrateRequest {
                    session_id: id.clone(),
                    point_pairs: pairs.clone(),
                    ..Default::default()
                };
                self.refused(
                    "Calibrate",
                    Code::InvalidArgument,
                    self.service.calibrate(Request::new(request)).await,
                )?;
                pairs.truncate(2);
                if let Some(pair) = pairs.get_mut(1) {
                    pair.weight = None;
                }
                let request = pb::CalibrateRequest {
                    session_id: id.clone(),
                    point_pairs: pairs,
                    ..Default::default()
                };
                self.refused(
                    "Calibrate",
                    Code::InvalidArgument,
                    self.service.calibrate(Request::new(request)).await,
                )?;
            }
        }
        self.get_and_close(&id).await
    }
}

/// Hologram points of the calibration scripts, world frame (m): spread out, not coplanar.
const CALIBRATION_WORLD_M: [[f64; 3]; 5] = [
    [0.3, 0.0, 0.2],
    [0.0, 0.4, 0.3],
    [0.2, 0.2, 0.6],
    [-0.1, 0.3, 0.1],
    [0.4, -0.2, 0.4],
];

/// The scripts' true calibration: world rotated 90° about z, then shifted (m).
fn base_from_world([x, y, z]: [f64; 3]) -> [f64; 3] {
    [-y + 0.5, x + 0.1, z + 0.05]
}

fn world_from_base([x, y, z]: [f64; 3]) -> [f64; 3] {
    [y - 0.1, -(x - 0.5), z - 0.05]
}

fn vector([x, y, z]: [f64; 3]) -> pb::Vector3 {
    pb::Vector3 { x, y, z }
}

fn point_pair(world_m: [f64; 3], base_m: [f64; 3]) -> pb::CalibrationPointPair {
    pb::CalibrationPointPair {
        world_m: Some(vector(world_m)),
        base_m: Some(vector(base_m)),
        use_measured_tool_position: false,
        weight: None,
    }
}

fn base_pose(position_m: [f64; 3]) -> pb::Pose {
    pb::Pose {
        position_m: Some(vector(position_m)),
        orientation: None,
        frame: pb::Frame::Base as i32,
    }
}

/// Runs `script` against a recording service writing into `sessions_dir`; returns the
/// recording's bytes. Call it on a runtime with a paused clock.
pub async fn record(script: Script, sessions_dir: &Path) -> Result<Vec<u8>, GoldenError> {
    let mut config = Config::new(
        std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        sessions_dir.to_owned(),
    );
    config.record_clock = RecordClock::Logical;
    config.forced_session_id = Some(script.session_id().to_owned());
    // Results never depend on it; pinned so the recorded config is the same on every machine.
    config.planning_threads = 2;
    let robot: Arc<dyn RobotDriver> = Arc::new(SimArm::gen3());
    let state = Arc::new(ServerState::with_robot(config, robot.clone()));
    let player = Player {
        script,
        service: HoloPlanService::new(state),
        robot,
    };
    player.play().await?;
    let path = holoplan_recorder::session_file_path(sessions_dir, script.session_id())
        .map_err(super::ReplayError::from)?;
    std::fs::read(&path).map_err(|source| GoldenError::Io { path, source })
}

/// Records `script` on a paused runtime of its own, in a scratch directory.
pub fn record_blocking(script: Script) -> Result<Vec<u8>, GoldenError> {
    let dir = super::scratch_dir()?;
    super::paused_runtime()?.block_on(record(script, &dir.path))
}

/// Writes every script's recording into `dir` (`<dir>/<file name>`); returns the files.
pub fn write_all(dir: &Path) -> Result<Vec<PathBuf>, GoldenError> {
    std::fs::create_dir_all(dir).map_err(|source| GoldenError::Io {
        path: dir.to_owned(),
        source,
    })?;
    Script::ALL
        .iter()
        .map(|&script| {
            let bytes = record_blocking(script)?;
            let path = dir.join(script.file_name());
            std::fs::write(&path, bytes).map_err(|source| GoldenError::Io {
                path: path.clone(),
                source,
            })?;
            Ok(path)
        })
        .collect()
}
