//! Helpers shared by the Kortex client's integration tests (`tcp.rs`, `link_faults.rs`): the
//! bound on every wait, a small joint move from where the arm stands, and a progress collector.
#![allow(dead_code, reason = "each test file uses its own subset")]

use holoplan_kortex::{
    JointTrajectory, KortexDriver, Progress, ProgressStream, RobotDriver, TrajectoryPoint,
};
use tokio::time::{Duration, timeout};

/// The longest any test waits for one event (on the paused clock, virtual time).
pub(crate) const BOUND: Duration = Duration::from_secs(60);

/// From the measured position, joint 1 +0.2 rad over 1 s with a midpoint.
pub(crate) async fn move_from_here(driver: &KortexDriver) -> JointTrajectory {
    let here = driver.joint_state().await.unwrap().positions_rad;
    let mut mid = here.clone();
    mid[0] += 0.1;
    let mut end = here.clone();
    end[0] += 0.2;
    let point = |t: f64, q: Vec<f64>| TrajectoryPoint {
        time_from_start_s: t,
        positions_rad: q,
        velocities_rad_s: Vec::new(),
    };
    JointTrajectory {
        points: vec![point(0.0, here), point(0.5, mid), point(1.0, end)],
    }
}

/// Every progress message of an execution, until its stream ends.
pub(crate) async fn collect(mut rx: ProgressStream) -> Vec<Progress> {
    let mut out = Vec::new();
    while let Some(p) = timeout(BOUND, rx.recv()).await.unwrap() {
        out.push(p);
    }
    out
}
