//! Helpers shared by the Kortex client's integration tests (`tcp.rs`, `link_faults.rs`): the
//! bound on every wait, a simulator served on loopback, a connected driver, the wait for its
//! link to drop and the check that it is up, a small joint move from where the arm stands (and
//! the check that it runs to its end), and a progress collector.
#![allow(dead_code, reason = "each test file uses its own subset")]

use std::net::SocketAddr;

use holoplan_kortex::{
    ConnectionState, JointTrajectory, KortexConfig, KortexDriver, KortexSim, KortexSimConfig,
    Progress, ProgressStatus, ProgressStream, RobotDriver, SimArmConfig, TrajectoryPoint,
};
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::time::{Duration, timeout};

/// The longest any test waits for one event (on the paused clock, virtual time).
pub(crate) const BOUND: Duration = Duration::from_secs(60);

/// A simulator serving on loopback until the harness is dropped.
pub(crate) struct Harness {
    pub(crate) sim: KortexSim,
    pub(crate) addr: SocketAddr,
    _shutdown: oneshot::Sender<()>,
}

/// Serves `sim` on `listener` until the harness is dropped.
pub(crate) async fn serve(sim: KortexSim, listener: TcpListener) -> Harness {
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    let server = sim.clone();
    tokio::spawn(async move {
        server
            .serve(listener, async {
                let _ = rx.await;
            })
            .await
            .unwrap();
    });
    Harness {
        sim,
        addr,
        _shutdown: tx,
    }
}

/// A simulator of `config` serving on a port-0 loopback listener.
pub(crate) async fn start_sim(config: KortexSimConfig) -> Harness {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    serve(KortexSim::new(config).unwrap(), listener).await
}

/// A simulator of an `arm` (the rest of its configuration default) serving on loopback.
pub(crate) async fn start_sim_of_arm(arm: SimArmConfig) -> Harness {
    start_sim(KortexSimConfig {
        arm,
        ..KortexSimConfig::default()
    })
    .await
}

/// The client's default configuration, aimed at `addr`.
pub(crate) fn driver_config(addr: SocketAddr) -> KortexConfig {
    KortexConfig {
        address: addr.to_string(),
        ..KortexConfig::default()
    }
}

/// A driver of `config`, connected (within [`BOUND`]).
pub(crate) async fn connected(config: KortexConfig) -> KortexDriver {
    let driver = KortexDriver::new(config);
    timeout(BOUND, driver.connect()).await.unwrap().unwrap();
    driver
}

/// Waits until the driver reports its link lost; returns the reason it reports.
pub(crate) async fn wait_disconnected(driver: &KortexDriver) -> String {
    let mut watch = driver.watch_state();
    let state = timeout(
        BOUND,
        watch.wait_for(|s| matches!(s.connection, ConnectionState::Disconnected { .. })),
    )
    .await
    .unwrap()
    .unwrap()
    .clone();
    match state.connection {
        ConnectionState::Disconnected { reason } => reason,
        _ => unreachable!(),
    }
}

/// The link is up and answers: the driver reports it connected and reads the joints.
pub(crate) async fn assert_link_up(driver: &KortexDriver) {
    assert_eq!(
        driver.watch_state().borrow().connection,
        ConnectionState::Connected
    );
    assert!(driver.joint_state().await.is_ok());
}

/// From the measured position, joint 1 +0.2 rad over 1 s with a midpoint.
pub(crate) async fn move_from_here(driver: &KortexDriver) -> JointTrajectory {
    let here = driver.joint_state().await.unwrap().positions_rad;
    let mut mid = here.clone();
    mid[0] += 0.1;
    let mut end = here.clone();
    end[0] += 0.2;
    let point = TrajectoryPoint::without_velocities;
    JointTrajectory {
        points: vec![point(0.0, here), point(0.5, mid), point(1.0, end)],
    }
}

/// A move from where the arm stands runs to its end (`Done`).
pub(crate) async fn assert_a_move_from_here_is_done(driver: &KortexDriver) {
    let trajectory = move_from_here(driver).await;
    let events = collect(driver.execute(trajectory).await.unwrap()).await;
    assert_eq!(events.last().unwrap().status, ProgressStatus::Done);
}

/// Every progress message of an execution, until its stream ends.
pub(crate) async fn collect(mut rx: ProgressStream) -> Vec<Progress> {
    let mut out = Vec::new();
    while let Some(p) = timeout(BOUND, rx.recv()).await.unwrap() {
        out.push(p);
    }
    out
}
