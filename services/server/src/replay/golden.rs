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
use tokio_stream::StreamExt;
use tonic::{Code, Request, Status};

use crate::{
    config::{Config, RecordClock},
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
    /// The paper's whole flow: create, calibrate, a camera-sized obstacle, PlanCandidates (4
    /// candidates, default budgets) from the arm's tool pose, a selection by hologram motion
    /// (one path dragged), SolveIK of the selected path (100 samples), a complete Execute on the
    /// simulated arm, get, close.
    Full,
    /// Create, UpdateScene (wide bounds), PlanCandidates to a goal out of the arm's reach (OK paths that the reachability
    /// report marks unreachable), SelectPath, a SolveIK answering which samples are unreachable
    /// (no trajectory), an Execute of a trajectory that does not exist (NOT_FOUND), get, close.
    UnreachableGoal,
    /// Create, plan, SelectPath, SolveIK, Execute stopped by Stop after a few progress
    /// messages, get, close.
    StoppedExecution,
}

impl Script {
    /// Every script.
    pub const ALL: [Script; 5] = [
        Script::Calibrate,
        Script::InvalidRequest,
        Script::Full,
        Script::UnreachableGoal,
        Script::StoppedExecution,
    ];

    /// Its file name in `recordings/`.
    pub fn file_name(self) -> &'static str {
        match self {
            Self::Calibrate => "calibrate.mcap",
            Self::InvalidRequest => "invalid_request.mcap",
            Self::Full => "full.mcap",
            Self::UnreachableGoal => "unreachable_goal.mcap",
            Self::StoppedExecution => "stopped_execution.mcap",
        }
    }

    /// Its forced session id.
    pub fn session_id(self) -> &'static str {
        match self {
            Self::Calibrate => "golden-calibrate",
            Self::InvalidRequest => "golden-invalid-request",
            Self::Full => "golden-full",
            Self::UnreachableGoal => "golden-unreachable-goal",
            Self::StoppedExecution => "golden-stopped-execution",
        }
    }

    /// Its fixed session seed.
    pub fn seed(self) -> u64 {
        match self {
            Self::Calibrate => 20_261_213,
            Self::InvalidRequest => 8,
            Self::Full => 1_2024,
            Self::UnreachableGoal => 404,
            Self::StoppedExecution => 77,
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
            .map_err(|s| self.status_error(step, &s))
    }

    fn refused<T>(
        &self,
        step: &'static str,
        code: Code,
        r: Result<tonic::Response<T>, Status>,
    ) -> Result<(), GoldenError> {
        match r {
            Err(s) if s.code() == code => Ok(()),
            Err(s) => Err(self.status_error(step, &s)),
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

    /// The step's error for an answer `status` the script does not expect.
    fn status_error(&self, step: &'static str, status: &Status) -> GoldenError {
        self.step_error(step, format!("{:?}: {}", status.code(), status.message()))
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
        let session_id = id.to_owned();
        let get = pb::GetSessionRequest {
            session_id: session_id.clone(),
        };
        self.ok(
            "GetSession",
            self.service.get_session(Request::new(get)).await,
        )?;
        let close = pb::CloseSessionRequest { session_id };
        self.ok(
            "CloseSession",
            self.service.close_session(Request::new(close)).await,
        )?;
        Ok(())
    }

    /// The arm's tool pose now (BASE frame), from its measured joints.
    async fn tool_pose(&self, step: &'static str) -> Result<pb::Pose, GoldenError> {
        let joints = self
            .robot
            .joint_state()
            .await
            .map_err(|e| self.step_error(step, e.to_string()))?;
        let tool = state::gen3_robotiq_2f85().tool_pose(&joints.positions_rad);
        Ok(holoplan_proto::convert::pose_to_wire(
            &tool,
            pb::Frame::Base,
        ))
    }

    /// Calibrate from the scripted pairs plus the measured tool position.
    async fn calibrate(&self, id: &str) -> Result<(), GoldenError> {
        let tool = self.tool_pose("Calibrate").await?;
        let tool_m = tool.position_m.map_or([0.0; 3], |v| [v.x, v.y, v.z]);
        let mut pairs = calibration_pairs();
        // The operator touches the tool: the recorded request holds where it was.
        let mut touched = point_pair(world_from_base(tool_m), [0.0; 3]);
        touched.base_m = None;
        touched.use_measured_tool_position = true;
        pairs.push(touched);
        self.ok("Calibrate", self.calibrate_with(id, pairs).await)?;
        Ok(())
    }

    /// Calibrate of session `id` from `point_pairs`, as the service answers it.
    async fn calibrate_with(
        &self,
        id: &str,
        point_pairs: Vec<pb::CalibrationPointPair>,
    ) -> Result<tonic::Response<pb::CalibrateResponse>, Status> {
        self.service
            .calibrate(Request::new(pb::CalibrateRequest {
                session_id: id.to_owned(),
                point_pairs,
                ..Default::default()
            }))
            .await
    }

    /// UpdateScene of session `id` to `scene`.
    async fn update_scene(&self, id: &str, scene: pb::Scene) -> Result<(), GoldenError> {
        let request = pb::UpdateSceneRequest {
            session_id: id.to_owned(),
            scene: Some(scene),
        };
        self.ok(
            "UpdateScene",
            self.service.update_scene(Request::new(request)).await,
        )?;
        Ok(())
    }

    /// PlanCandidates from the arm's tool pose to `goal_m` (home tool orientation) with the
    /// default budgets, in the session's scene.
    async fn plan(
        &self,
        id: &str,
        goal_m: [f64; 3],
        candidates: u32,
    ) -> Result<pb::PlanCandidatesResponse, GoldenError> {
        let start = self.tool_pose("PlanCandidates").await?;
        let goal = pb::Pose {
            position_m: Some(vector(goal_m)),
            ..start
        };
        self.ok(
            "PlanCandidates",
            self.service
                .plan_candidates(Request::new(pb::PlanCandidatesRequest {
                    session_id: id.to_owned(),
                    start: Some(start),
                    goal: Some(goal),
                    candidates,
                    ..Default::default()
                }))
                .await,
        )
    }

    /// SelectPath of `candidate_id` in session `id`, as the service answers it.
    async fn select_path(
        &self,
        id: &str,
        candidate_id: &str,
    ) -> Result<tonic::Response<pb::SelectPathResponse>, Status> {
        self.service
            .select_path(Request::new(pb::SelectPathRequest {
                session_id: id.to_owned(),
                candidate_id: candidate_id.to_owned(),
            }))
            .await
    }

    /// SolveIK of the selected candidate from the robot's measured joints, retimed within the
    /// joint limits (the planner times the tool path by tool speed only).
    async fn solve(&self, id: &str) -> Result<pb::SolveIkResponse, GoldenError> {
        self.ok(
            "SolveIK",
            self.service
                .solve_ik(Request::new(pb::SolveIkRequest {
                    session_id: id.to_owned(),
                    time_law: pb::TimeLaw::TimeOptimal as i32,
                    ..Default::default()
                }))
                .await,
        )
    }

    /// Starts Execute of `trajectory_id`, confirmed.
    async fn execute(
        &self,
        id: &str,
        trajectory_id: &str,
    ) -> Result<crate::service::ResponseStream<pb::ExecuteProgress>, Status> {
        self.service
            .execute(Request::new(pb::ExecuteRequest {
                session_id: id.to_owned(),
                trajectory_id: trajectory_id.to_owned(),
                confirm: true,
                ..Default::default()
            }))
            .await
            .map(tonic::Response::into_inner)
    }

    /// Starts Execute of `trajectory_id`, confirmed, where the script expects it to start.
    async fn start_execute(
        &self,
        id: &str,
        trajectory_id: &str,
    ) -> Result<crate::service::ResponseStream<pb::ExecuteProgress>, GoldenError> {
        self.execute(id, trajectory_id)
            .await
            .map_err(|s| self.step_error("Execute", s.message().to_owned()))
    }

    async fn full(&self, id: &str) -> Result<(), GoldenError> {
        self.calibrate(id).await?;
        self.update_scene(id, full_scene()).await?;
        let plan = self.plan(id, FULL_GOAL_M, 4).await?;
        let holograms = holograms_of(&plan);
        let Some(dragged) = holograms.get(1).map(|(c, _)| c.clone()) else {
            return Err(self.step_error("PlanCandidates", "fewer than 2 OK candidates".into()));
        };
        // 10 frames at rest, then path 1's holograms dragged 2 mm per frame along z.
        let frames = (0..20u32)
            .map(|f| pb::HologramFrame {
                time_s: f64::from(f) / 60.0,
                paths: holograms
                    .iter()
                    .map(|(candidate_id, points)| {
                        let dz_m = if *candidate_id == dragged && f >= 10 {
                            0.002 * f64::from(f - 9)
                        } else {
                            0.0
                        };
                        pb::PathHolograms {
                            candidate_id: candidate_id.clone(),
                            positions_m: points
                                .iter()
                                .map(|&[x, y, z]| vector([x, y, z + dz_m]))
                                .collect(),
                        }
                    })
                    .collect(),
                frame: pb::Frame::Base as i32,
            })
            .collect();
        let moved = self.ok(
            "ReportHologramMotion",
            self.service
                .report_hologram_motion(Request::new(pb::ReportHologramMotionRequest {
                    session_id: id.to_owned(),
                    frames,
                }))
                .await,
        )?;
        if moved.selection.map(|s| s.candidate_id) != Some(dragged) {
            return Err(self.step_error(
                "ReportHologramMotion",
                "the dragged path was not selected".into(),
            ));
        }
        let solved = self.solve(id).await?;
        if !solved.valid || solved.trajectory_id.is_empty() {
            return Err(self.step_error(
                "SolveIK",
                format!("not a valid trajectory: {:?}", solved.validation_errors),
            ));
        }
        let mut progress = self.start_execute(id, &solved.trajectory_id).await?;
        let mut last = None;
        while let Some(item) = progress.next().await {
            let item = item.map_err(|s| self.step_error("Execute", s.message().to_owned()))?;
            last = Some(item.status);
        }
        if last != Some(pb::ExecutionStatus::ExecutionDone as i32) {
            return Err(self.step_error("Execute", format!("ended with {last:?}")));
        }
        Ok(())
    }

    async fn unreachable_goal(&self, id: &str) -> Result<(), GoldenError> {
        // Bounds larger than the default 1 m, so the far goal is in bounds.
        let wide = pb::Scene {
            bounds: Some(pb::Bounds {
                low_m: Some(vector([-1.6, -1.6, 0.0])),
                high_m: Some(vector([1.6, 1.6, 1.2])),
            }),
            ..Default::default()
        };
        self.update_scene(id, wide).await?;
        let plan = self.plan(id, UNREACHABLE_GOAL_M, 2).await?;
        // OK means executable: a goal no configuration reaches is a status of every
        // candidate, and no candidate can be selected.
        let unreachable = pb::CandidateStatus::GoalUnreachable as i32;
        if plan.candidates.is_empty() || plan.candidates.iter().any(|c| c.status != unreachable) {
            let statuses: Vec<i32> = plan.candidates.iter().map(|c| c.status).collect();
            return Err(self.step_error(
                "PlanCandidates",
                format!("expected every candidate GOAL_UNREACHABLE, got {statuses:?}"),
            ));
        }
        let first = &plan.candidates[0].candidate_id;
        self.refused(
            "SelectPath",
            Code::FailedPrecondition,
            self.select_path(id, first).await,
        )?;
        self.refused(
            "Execute",
            Code::NotFound,
            self.execute(id, "traj-1").await.map(tonic::Response::new),
        )
    }

    async fn stopped_execution(&self, id: &str) -> Result<(), GoldenError> {
        let plan = self.plan(id, STOPPED_GOAL_M, 2).await?;
        let Some(first) = plan.candidates.first() else {
            return Err(self.step_error("PlanCandidates", "no candidate".into()));
        };
        self.ok(
            "SelectPath",
            self.select_path(id, &first.candidate_id).await,
        )?;
        let solved = self.solve(id).await?;
        if !solved.valid {
            return Err(self.step_error("SolveIK", format!("{:?}", solved.validation_errors)));
        }
        let mut progress = self.start_execute(id, &solved.trajectory_id).await?;
        for _ in 0..4 {
            if progress.next().await.is_none() {
                return Err(self.step_error("Execute", "ended before the Stop".into()));
            }
        }
        self.ok(
            "Stop",
            self.service
                .stop(Request::new(pb::StopRequest {
                    session_id: id.to_owned(),
                }))
                .await,
        )?;
        let mut last = None;
        while let Some(item) = progress.next().await {
            last = Some(item.map(|p| p.status).map_err(|s| s.code()));
        }
        match last {
            Some(Ok(s)) if s == pb::ExecutionStatus::ExecutionAborted as i32 => Ok(()),
            Some(Err(Code::Aborted)) => Ok(()),
            other => Err(self.step_error("Execute", format!("after Stop: {other:?}"))),
        }
    }

    async fn play(&self) -> Result<(), GoldenError> {
        let id = self.create().await?;
        match self.script {
            Script::Calibrate => {
                self.calibrate(&id).await?;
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
            Script::Full => self.full(&id).await?,
            Script::UnreachableGoal => self.unreachable_goal(&id).await?,
            Script::StoppedExecution => self.stopped_execution(&id).await?,
            Script::InvalidRequest => {
                let mut pairs = calibration_pairs();
                if let Some(pair) = pairs.get_mut(1) {
                    pair.weight = Some(-1.0);
                }
                let refused = self.calibrate_with(&id, pairs.clone()).await;
                self.refused("Calibrate", Code::InvalidArgument, refused)?;
                pairs.truncate(2);
                if let Some(pair) = pairs.get_mut(1) {
                    pair.weight = None;
                }
                let refused = self.calibrate_with(&id, pairs).await;
                self.refused("Calibrate", Code::InvalidArgument, refused)?;
            }
        }
        self.get_and_close(&id).await
    }
}

/// Where the full session's arm goes: 0.5 m left of its home tool point, lower (m, BASE).
const FULL_GOAL_M: [f64; 3] = [0.6, 0.5, 0.3];

/// A goal 1.5 m out: inside the script's bounds, beyond the Gen3's reach (m, BASE).
const UNREACHABLE_GOAL_M: [f64; 3] = [1.5, 0.0, 0.4];

/// The stopped session's goal: right of the home tool point (m, BASE).
const STOPPED_GOAL_M: [f64; 3] = [0.6, -0.35, 0.35];

/// The full session's scene: a camera-sized box (0.10 x 0.10 x 0.15 m) across the straight way
/// to the goal, and bounds that keep the tool in front of the robot.
fn full_scene() -> pb::Scene {
    pb::Scene {
        obstacles: vec![pb::Obstacle {
            id: "camera".into(),
            pose: Some(base_pose([0.62, 0.25, 0.3])),
            shape: Some(pb::obstacle::Shape::Box(pb::Box {
                half_extents: Some(vector([0.05, 0.05, 0.075])),
            })),
        }],
        bounds: Some(pb::Bounds {
            low_m: Some(vector([0.5, -0.55, 0.1])),
            high_m: Some(vector([0.9, 0.7, 0.65])),
        }),
        ..Default::default()
    }
}

/// Eight holograms per OK candidate, evenly along its waypoints.
fn holograms_of(plan: &pb::PlanCandidatesResponse) -> Vec<(String, Vec<[f64; 3]>)> {
    const HOLOGRAMS: usize = 8;
    plan.candidates
        .iter()
        .filter(|c| c.status == pb::CandidateStatus::Ok as i32 && c.waypoints.len() > 1)
        .map(|c| {
            let n = c.waypoints.len();
            let points = (0..HOLOGRAMS)
                .filter_map(|h| {
                    let p = c.waypoints.get(h * (n - 1) / (HOLOGRAMS - 1))?;
                    let v = p.pose.as_ref()?.position_m?;
                    Some([v.x, v.y, v.z])
                })
                .collect();
            (c.candidate_id.clone(), points)
        })
        .collect()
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

/// The calibration scripts' pairs: each hologram point with where it truly is in BASE.
fn calibration_pairs() -> Vec<pb::CalibrationPointPair> {
    CALIBRATION_WORLD_M
        .iter()
        .map(|&w| point_pair(w, base_from_world(w)))
        .collect()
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
