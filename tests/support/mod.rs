//! Shared end-to-end test plumbing: a real holoplan server on a port-0 loopback listener, and
//! clients for it.
#![allow(dead_code, unreachable_pub)]

#[path = "../../services/planner/tests/support/cells.rs"]
pub mod cells;
pub mod cells_wire;
pub mod ci_tools;
pub mod corpus;
pub mod disk;
pub mod faults;
pub mod kortex;
pub mod load;
pub mod process;
pub mod proxy;
pub mod raw;
pub mod web;
pub mod wire;

// Each test binary uses some of these; the others are not dead, only unused there.
#[allow(unused_imports)]
pub use wire::{at, box_obstacle, create_session, home_oriented_pose, scene_of, vector3};

use std::net::SocketAddr;

use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use holoplan_server::Config;
use tokio::sync::oneshot;
use tonic::transport::Channel;

/// The gRPC client of the tests.
pub type Client = HoloPlanClient<Channel>;

/// A running server; dropping it shuts the server down.
pub struct TestServer {
    pub addr: SocketAddr,
    pub sessions_dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<(), holoplan_server::ServeError>>>,
}

impl TestServer {
    /// Starts a server with the default configuration.
    pub async fn start() -> Self {
        Self::start_with(|_| {}).await
    }

    /// Starts a server after letting `adjust` change the configuration.
    pub async fn start_with(adjust: impl FnOnce(&mut Config)) -> Self {
        Self::start_on(adjust, holoplan_server::ServerState::new).await
    }

    /// Starts a server driving `robot` (a simulated arm with its own speed, say) after letting
    /// `adjust` change the configuration.
    pub async fn start_with_robot(
        adjust: impl FnOnce(&mut Config),
        robot: std::sync::Arc<dyn holoplan_kortex::RobotDriver>,
    ) -> Self {
        Self::start_on(adjust, |config| {
            holoplan_server::ServerState::with_robot(config, robot)
        })
        .await
    }

    /// Starts a server whose robot is the Kortex arm listening on loopback `port`.
    pub async fn start_with_kortex(port: u16) -> Self {
        Self::start_with(|c| {
            c.robot = holoplan_server::RobotSpec::Kortex {
                host: "127.0.0.1".into(),
                port,
            }
        })
        .await
    }

    /// Starts a server over the state `state` makes of the adjusted configuration.
    async fn start_on(
        adjust: impl FnOnce(&mut Config),
        state: impl FnOnce(Config) -> holoplan_server::ServerState,
    ) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let sessions_dir = tempfile::tempdir().unwrap();
        let mut config = Config::new(addr, sessions_dir.path().to_path_buf());
        adjust(&mut config);
        let state = std::sync::Arc::new(state(config));
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(holoplan_server::run_with_state(
            listener,
            state,
            async move {
                let _ = stopped.await;
            },
        ));
        Self {
            addr,
            sessions_dir,
            stop: Some(stop),
            task: Some(task),
        }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The recording of session `session_id` (`session_<id>.mcap` in the sessions dir), which
    /// must exist.
    pub fn recording_of(&self, session_id: &str) -> std::path::PathBuf {
        let name = holoplan_recorder::session_file_name(session_id).unwrap();
        let path = self.sessions_dir.path().join(name);
        assert!(path.exists(), "no recording {}", path.display());
        path
    }

    /// The recording of session `session_id`, read (it must exist and be readable).
    pub fn read_recording(&self, session_id: &str) -> holoplan_recorder::Recording {
        let bytes = std::fs::read(self.recording_of(session_id)).unwrap();
        holoplan_recorder::read_session(&bytes).expect("a readable recording")
    }

    /// The effective request of the first `rpc` call recorded in session `session_id`.
    pub fn recorded_request<M: prost::Message + Default>(&self, session_id: &str, rpc: &str) -> M {
        let recording = self.read_recording(session_id);
        let call = recording
            .calls
            .iter()
            .find(|c| c.rpc == rpc)
            .unwrap_or_else(|| panic!("no {rpc} recorded"));
        M::decode(call.request.data.as_slice()).unwrap()
    }

    /// Replays the recording of session `session_id` and asserts that every call answered as
    /// recorded.
    pub async fn assert_session_replays(&self, session_id: &str) {
        assert_replays_ok(std::fs::read(self.recording_of(session_id)).unwrap()).await;
    }

    /// A connected HTTP/2 gRPC client.
    pub async fn client(&self) -> HoloPlanClient<Channel> {
        HoloPlanClient::new(self.channel().await)
    }

    /// A connected channel.
    pub async fn channel(&self) -> Channel {
        Channel::from_shared(self.url())
            .unwrap()
            .connect()
            .await
            .unwrap()
    }

    /// Stops the server gracefully and waits for it.
    pub async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            task.await.unwrap().unwrap();
        }
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}

/// Replays the recording `bytes` (on the blocking pool, as the replay drives its own runtime)
/// and asserts that every call answered as recorded.
pub async fn assert_replays_ok(bytes: Vec<u8>) {
    let report = tokio::task::spawn_blocking(move || holoplan_server::replay::replay_bytes(&bytes))
        .await
        .unwrap()
        .unwrap();
    assert!(report.is_ok(), "{report}");
}

/// The venv of Python test tools (grpcurl, grpcio, mcap), created on first use by
/// `.ci/py-tools` under a file lock, so parallel test binaries install it once.
pub fn py_tools() -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    ci_tools::ready(root, "py-tools", "HOLOPLAN_PY_TOOLS").unwrap_or_else(|why| panic!("{why}"))
}

/// [`home_oriented_pose`]: the pose most tests plan between.
pub fn pose(x: f64, y: f64, z: f64) -> pb::Pose {
    home_oriented_pose(x, y, z)
}

/// A multi-threaded tokio runtime of `workers` threads with IO and time, for the harnesses that
/// drive the server from a plain `main` or a proptest.
pub fn runtime(workers: usize) -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers)
        .enable_all()
        .build()
        .unwrap()
}

/// Runs `test` to its end, failing it when that takes longer than `bound` (a test that hangs
/// is a failure, not a CI timeout).
pub async fn within<T>(
    bound: std::time::Duration,
    test: impl std::future::Future<Output = T>,
) -> T {
    tokio::time::timeout(bound, test)
        .await
        .unwrap_or_else(|_| panic!("the test did not finish within {bound:?}"))
}

/// The answer of a call that must succeed: `answer(client.get_session(request)).await`. A
/// refusal panics, showing its status.
pub async fn answer<T>(
    call: impl std::future::Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> T {
    match call.await {
        Ok(response) => response.into_inner(),
        Err(status) => panic!("the call was refused: {status:?}"),
    }
}

/// The refusal of a call that must fail: `refusal(client.get_session(request)).await`. An
/// answer panics, showing it.
pub async fn refusal<T: std::fmt::Debug>(
    call: impl std::future::Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> tonic::Status {
    match call.await {
        Ok(response) => panic!("the call was answered: {:?}", response.get_ref()),
        Err(status) => status,
    }
}

/// A calibration point pair of a hologram at `world_m` (the session's headset coordinates)
/// and the robot point `base_m`, weight and measured tool position left at their defaults.
pub fn point_pair(world_m: [f64; 3], base_m: [f64; 3]) -> pb::CalibrationPointPair {
    pb::CalibrationPointPair {
        world_m: vector3(world_m),
        base_m: vector3(base_m),
        ..Default::default()
    }
}

/// The OK candidates of a plan, in the plan's order.
pub fn ok_candidates(plan: &pb::PlanCandidatesResponse) -> impl Iterator<Item = &pb::Candidate> {
    plan.candidates
        .iter()
        .filter(|c| c.status == pb::CandidateStatus::Ok as i32)
}

/// An open session of a test server, and builders of requests that name it: fill in what a
/// test is about with struct update syntax (`pb::PlanCandidatesRequest { iterations: 1500,
/// ..session.plan(start, goal) }`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TestSession {
    /// The session id.
    pub id: String,
}

impl TestSession {
    /// Opens a session with `request`.
    pub async fn open(client: &mut Client, request: pb::CreateSessionRequest) -> Self {
        let id = answer(client.create_session(request))
            .await
            .session
            .unwrap()
            .session_id;
        Self { id }
    }

    /// Opens a session with `seed`.
    pub async fn seeded(client: &mut Client, seed: u64) -> Self {
        Self {
            id: create_session(client, seed).await,
        }
    }

    /// GetSession.
    pub fn get(&self) -> pb::GetSessionRequest {
        pb::GetSessionRequest {
            session_id: self.id.clone(),
        }
    }

    /// What GetSession says of the session now.
    pub async fn info(&self, client: &mut Client) -> pb::SessionInfo {
        let response = answer(client.get_session(self.get())).await;
        response
            .session
            .expect("GetSession answers with the session")
    }

    /// The session's flow state now.
    pub async fn state(&self, client: &mut Client) -> pb::SessionState {
        self.info(client).await.state()
    }

    /// CloseSession.
    pub fn close(&self) -> pb::CloseSessionRequest {
        pb::CloseSessionRequest {
            session_id: self.id.clone(),
        }
    }

    /// WatchSelection.
    pub fn watch(&self) -> pb::WatchSelectionRequest {
        pb::WatchSelectionRequest {
            session_id: self.id.clone(),
        }
    }

    /// UpdateScene to `scene`.
    pub fn scene(&self, scene: pb::Scene) -> pb::UpdateSceneRequest {
        pb::UpdateSceneRequest {
            session_id: self.id.clone(),
            scene: Some(scene),
        }
    }

    /// Calibrate, with no pairs yet.
    pub fn calibrate(&self) -> pb::CalibrateRequest {
        pb::CalibrateRequest {
            session_id: self.id.clone(),
            ..Default::default()
        }
    }

    /// Calibrate on `point_pairs`, the server's defaults otherwise.
    pub fn calibrate_points(
        &self,
        point_pairs: Vec<pb::CalibrationPointPair>,
    ) -> pb::CalibrateRequest {
        pb::CalibrateRequest {
            point_pairs,
            ..self.calibrate()
        }
    }

    /// PlanCandidates from `start` to `goal`, the server's defaults otherwise.
    pub fn plan(&self, start: pb::Pose, goal: pb::Pose) -> pb::PlanCandidatesRequest {
        pb::PlanCandidatesRequest {
            session_id: self.id.clone(),
            start: Some(start),
            goal: Some(goal),
            ..Default::default()
        }
    }

    /// SelectPath of `candidate_id`.
    pub fn select(&self, candidate_id: &str) -> pb::SelectPathRequest {
        pb::SelectPathRequest {
            session_id: self.id.clone(),
            candidate_id: candidate_id.to_owned(),
        }
    }

    /// SolveIK of explicit `poses`.
    pub fn solve(&self, poses: Vec<pb::TimedPose>) -> pb::SolveIkRequest {
        pb::SolveIkRequest {
            session_id: self.id.clone(),
            poses,
            ..Default::default()
        }
    }

    /// SolveIK with no explicit poses, so the server solves the selected candidate's waypoints.
    pub fn solve_selection(&self) -> pb::SolveIkRequest {
        pb::SolveIkRequest {
            session_id: self.id.clone(),
            ..Default::default()
        }
    }

    /// ReportHologramMotion of `frames`.
    pub fn report_motion(&self, frames: Vec<pb::HologramFrame>) -> pb::ReportHologramMotionRequest {
        pb::ReportHologramMotionRequest {
            session_id: self.id.clone(),
            frames,
        }
    }

    /// Preview of `source` in `samples` samples (0: the server's default), in BASE.
    pub fn preview(&self, source: pb::preview_request::Source, samples: u32) -> pb::PreviewRequest {
        pb::PreviewRequest {
            session_id: self.id.clone(),
            source: Some(source),
            samples,
            ..Default::default()
        }
    }

    /// [`Self::preview`] of the plan's candidate `candidate_id`.
    pub fn preview_candidate(&self, candidate_id: &str, samples: u32) -> pb::PreviewRequest {
        let source = pb::preview_request::Source::CandidateId(candidate_id.to_owned());
        self.preview(source, samples)
    }

    /// [`Self::preview`] of the solved trajectory `trajectory_id`.
    pub fn preview_trajectory(&self, trajectory_id: &str, samples: u32) -> pb::PreviewRequest {
        let source = pb::preview_request::Source::TrajectoryId(trajectory_id.to_owned());
        self.preview(source, samples)
    }

    /// GetRobotState with its poses in `frame`.
    pub fn robot_state(&self, frame: pb::Frame) -> pb::GetRobotStateRequest {
        pb::GetRobotStateRequest {
            session_id: self.id.clone(),
            output_frame: frame as i32,
        }
    }

    /// WatchRobot with its poses in `frame`, at the server's default rate.
    pub fn watch_robot(&self, frame: pb::Frame) -> pb::WatchRobotRequest {
        pb::WatchRobotRequest {
            session_id: self.id.clone(),
            output_frame: frame as i32,
            ..Default::default()
        }
    }

    /// GetRobotModel of the session's arm.
    pub fn robot_model(&self) -> pb::GetRobotModelRequest {
        pb::GetRobotModelRequest {
            session_id: self.id.clone(),
        }
    }

    /// ReportAccuracy of `samples`.
    pub fn accuracy(&self, samples: Vec<pb::AccuracySample>) -> pb::ReportAccuracyRequest {
        pb::ReportAccuracyRequest {
            session_id: self.id.clone(),
            samples,
        }
    }

    /// Execute of `trajectory_id`, confirmed.
    pub fn execute(&self, trajectory_id: &str) -> pb::ExecuteRequest {
        pb::ExecuteRequest {
            session_id: self.id.clone(),
            trajectory_id: trajectory_id.to_owned(),
            confirm: true,
            ..Default::default()
        }
    }
}

/// Asserts that `status` has `code` and that its message contains `part`, showing the message
/// when it does not.
pub fn assert_refused(status: &tonic::Status, code: tonic::Code, part: &str) {
    let message = status.message();
    assert_eq!(status.code(), code, "{message}");
    assert!(message.contains(part), "{part:?} not in {message:?}");
}

/// Asserts that `status` has `code` and that its message starts with `field` (the field path
/// the refusal names).
pub fn assert_refused_at(status: &tonic::Status, code: tonic::Code, field: &str) {
    let message = status.message();
    assert_eq!(status.code(), code, "{message}");
    assert!(
        message.starts_with(field),
        "{field:?} does not start {message:?}"
    );
}

/// What the health service says of the whole server (a `ServingStatus` as i32).
pub async fn health_status(channel: Channel) -> i32 {
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let request = tonic_health::pb::HealthCheckRequest::default();
    answer(health.check(request)).await.status
}

/// Plans `candidates` candidates in the empty scene from (0.6, -0.2, 0.35) to (0.6, 0.2, 0.35)
/// (BASE, home tool orientation, within the arm's reach), seed 1.
pub async fn plan_simple(
    client: &mut HoloPlanClient<Channel>,
    session_id: &str,
    candidates: u32,
) -> holoplan_proto::pb::PlanCandidatesResponse {
    answer(
        client.plan_candidates(holoplan_proto::pb::PlanCandidatesRequest {
            session_id: session_id.to_owned(),
            start: Some(home_oriented_pose(0.6, -0.2, 0.35)),
            goal: Some(home_oriented_pose(0.6, 0.2, 0.35)),
            candidates,
            iterations: 1500,
            seed: Some(1),
            ..Default::default()
        }),
    )
    .await
}

/// Eleven timed BASE poses of a straight tool rise: from the Gen3 + 2F-85 tool pose at
/// `joints_rad` (FK), `rise_m` up along base z over `duration_s`, orientation held.
pub fn tool_rise(
    joints_rad: &[f64],
    rise_m: f64,
    duration_s: f64,
) -> Vec<holoplan_proto::pb::TimedPose> {
    use holoplan_proto::pb;
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let start = model.tool_pose(joints_rad);
    (0..=10)
        .map(|k| {
            let s = f64::from(k) / 10.0;
            let mut pose = start;
            pose.translation.vector.z += rise_m * s;
            pb::TimedPose {
                time_s: duration_s * s,
                pose: Some(holoplan_proto::convert::pose_to_wire(
                    &pose,
                    pb::Frame::Base,
                )),
            }
        })
        .collect()
}

/// [`tool_rise`] from the model's home configuration.
pub fn rise_from_home(rise_m: f64, duration_s: f64) -> Vec<holoplan_proto::pb::TimedPose> {
    let model = holoplan_server::state::gen3_robotiq_2f85();
    tool_rise(model.home_rad(), rise_m, duration_s)
}

/// Whether the robot is executing, as GetRobotState says.
pub async fn robot_executing(client: &mut Client) -> bool {
    robot_state(client).await.executing
}

/// The robot's state, as GetRobotState says (in BASE).
pub async fn robot_state(client: &mut Client) -> pb::RobotState {
    answer(client.get_robot_state(pb::GetRobotStateRequest::default()))
        .await
        .state
        .unwrap()
}

/// A slow tool rise of `rise_m` over `duration_s` from the home pose, solved in `session`: its
/// trajectory id.
pub async fn solved_rise(
    client: &mut Client,
    session: &TestSession,
    rise_m: f64,
    duration_s: f64,
) -> String {
    let solved = answer(client.solve_ik(session.solve(rise_from_home(rise_m, duration_s)))).await;
    assert!(solved.valid, "{:?}", solved.validation_errors);
    solved.trajectory_id
}
