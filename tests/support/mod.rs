//! Shared end-to-end test plumbing: a real holoplan server on a port-0 loopback listener, and
//! clients for it.
#![allow(dead_code, unreachable_pub)]

use std::net::SocketAddr;

use holoplan_proto::pb::holo_plan_client::HoloPlanClient;
use holoplan_server::Config;
use tokio::sync::oneshot;
use tonic::transport::Channel;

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
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let sessions_dir = tempfile::tempdir().unwrap();
        let mut config = Config::new(addr, sessions_dir.path().to_path_buf());
        adjust(&mut config);
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(holoplan_server::run(listener, config, async move {
            let _ = stopped.await;
        }));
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

/// The venv of Python test tools (grpcurl, grpcio, mcap), created on first use by
/// `.ci/py-tools` under a file lock, so parallel test binaries install it once.
pub fn py_tools() -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let venv = std::env::var_os("HOLOPLAN_PY_TOOLS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| root.join("target/py-tools"));
    std::fs::create_dir_all(root.join("target")).unwrap();
    let lock = std::fs::File::create(root.join("target/py-tools.lock")).unwrap();
    lock.lock().unwrap();
    let status = std::process::Command::new("bash")
        .arg(root.join(".ci/py-tools"))
        .env("HOLOPLAN_PY_TOOLS", &venv)
        .status()
        .expect("bash runs .ci/py-tools");
    assert!(status.success(), ".ci/py-tools failed: {status}");
    venv
}

impl TestServer {
    /// Starts a server driving `robot` (a simulated arm with its own speed, say) after letting
    /// `adjust` change the configuration.
    pub async fn start_with_robot(
        adjust: impl FnOnce(&mut Config),
        robot: std::sync::Arc<dyn holoplan_kortex::RobotDriver>,
    ) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let sessions_dir = tempfile::tempdir().unwrap();
        let mut config = Config::new(addr, sessions_dir.path().to_path_buf());
        adjust(&mut config);
        let state = std::sync::Arc::new(holoplan_server::ServerState::with_robot(config, robot));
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
}

/// A BASE-frame pose with the Gen3 home tool orientation (w, x, y, z) = (0.5, 0.5, 0.5, 0.5).
pub fn home_oriented_pose(x: f64, y: f64, z: f64) -> holoplan_proto::pb::Pose {
    use holoplan_proto::pb;
    pb::Pose {
        position_m: Some(pb::Vector3 { x, y, z }),
        orientation: Some(pb::Quaternion {
            w: 0.5,
            x: 0.5,
            y: 0.5,
            z: 0.5,
        }),
        frame: pb::Frame::Base as i32,
    }
}

/// Creates a session with `seed` and returns its id.
pub async fn create_session(client: &mut HoloPlanClient<Channel>, seed: u64) -> String {
    client
        .create_session(holoplan_proto::pb::CreateSessionRequest {
            seed: Some(seed),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id
}

/// Plans `candidates` candidates in the empty scene from (0.6, -0.2, 0.35) to (0.6, 0.2, 0.35)
/// (BASE, home tool orientation, within the arm's reach), seed 1.
pub async fn plan_simple(
    client: &mut HoloPlanClient<Channel>,
    session_id: &str,
    candidates: u32,
) -> holoplan_proto::pb::PlanCandidatesResponse {
    client
        .plan_candidates(holoplan_proto::pb::PlanCandidatesRequest {
            session_id: session_id.to_owned(),
            start: Some(home_oriented_pose(0.6, -0.2, 0.35)),
            goal: Some(home_oriented_pose(0.6, 0.2, 0.35)),
            candidates,
            iterations: 1500,
            seed: Some(1),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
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
