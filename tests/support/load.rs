//! CPU load for the stop-lane tests and bench: many SolveIK calls of the largest size, every
//! pose out of reach, each on its own session and connection, re-sent as each answers. They
//! keep the CPU busy (IK restarts that never converge), not asleep.
#![allow(dead_code, unreachable_pub)]

use std::sync::{
    Arc,
    atomic::{AtomicBool, AtomicU64, Ordering},
};

use holoplan_proto::pb;

use super::{Client, TestServer, TestSession};

/// Background load; stopped (and its tasks ended) when dropped or by [`CpuLoad::stop`].
pub struct CpuLoad {
    running: Arc<AtomicBool>,
    /// Calls answered so far (any status).
    pub answered: Arc<AtomicU64>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

/// `count` timed BASE poses 3 m from the base: no arm reaches them.
pub fn unreachable_poses(count: usize) -> Vec<pb::TimedPose> {
    (0..count)
        .map(|k| pb::TimedPose {
            time_s: 0.01 * k as f64,
            pose: Some(super::home_oriented_pose(3.0, 0.001 * k as f64, 0.4)),
        })
        .collect()
}

impl CpuLoad {
    /// Starts `calls` SolveIK calls in flight at all times, each of `poses` unreachable poses.
    pub async fn start(server: &TestServer, calls: usize, poses: usize) -> Self {
        let running = Arc::new(AtomicBool::new(true));
        let answered = Arc::new(AtomicU64::new(0));
        // Every connection and session first, then every call at once: set up under a growing
        // load, the later sessions would take their time.
        let mut ready = Vec::with_capacity(calls);
        for i in 0..calls {
            let mut client: Client = server.client().await;
            let session = TestSession::seeded(&mut client, 10_000 + i as u64).await;
            ready.push((client, session.solve(unreachable_poses(poses))));
        }
        let mut tasks = Vec::with_capacity(calls);
        for (mut client, request) in ready {
            let (running, answered) = (running.clone(), answered.clone());
            tasks.push(tokio::spawn(async move {
                while running.load(Ordering::SeqCst) {
                    // Shed (RESOURCE_EXHAUSTED) or answered: either way it comes back.
                    let _ = client.solve_ik(request.clone()).await;
                    answered.fetch_add(1, Ordering::Relaxed);
                }
            }));
        }
        Self {
            running,
            answered,
            tasks,
        }
    }

    /// Stops sending and waits for the calls in flight to come back.
    pub async fn stop(mut self) {
        self.running.store(false, Ordering::SeqCst);
        for task in self.tasks.drain(..) {
            let _ = task.await;
        }
    }
}

impl Drop for CpuLoad {
    fn drop(&mut self) {
        self.running.store(false, Ordering::SeqCst);
        for task in &self.tasks {
            task.abort();
        }
    }
}

/// What [`stop_rounds`] measured.
#[derive(Debug, Default)]
pub struct StopFigures {
    /// Each Stop's round trip (client to answer), sorted.
    pub round_trips: Vec<std::time::Duration>,
    /// Each Stop call to the arm standing still, sorted.
    pub standstills: Vec<std::time::Duration>,
    /// Stop calls that failed (must be none).
    pub failed_stops: usize,
    /// Load calls answered per second (shed ones included) over the rounds.
    pub load_calls_per_s: f64,
    /// How long the load was held, s.
    pub held_s: f64,
}

/// The `p` quantile (0..=1) of sorted `values` (nearest rank).
pub fn percentile(sorted: &[std::time::Duration], p: f64) -> std::time::Duration {
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// [`stop_rounds`] on a fresh server driving a default simulated arm (room for `calls`
/// sessions), shut down afterwards.
pub async fn stop_rounds_on_a_fresh_server(
    calls: usize,
    poses: usize,
    rounds: usize,
) -> StopFigures {
    use std::sync::Arc;
    let arm = holoplan_kortex::SimArm::new(holoplan_kortex::SimArmConfig::default()).unwrap();
    let server = TestServer::start_with_robot(
        |c| c.limits.max_sessions = calls + 8,
        Arc::new(arm.clone()) as Arc<dyn holoplan_kortex::RobotDriver>,
    )
    .await;
    let figures = stop_rounds(&server, &arm, calls, poses, rounds).await;
    server.shutdown().await;
    figures
}

/// Holds `calls` SolveIK calls of `poses` unreachable poses in flight against `server` (whose
/// robot is `arm`) and, `rounds` times, starts a slow motion, sends Stop after 300 ms and
/// measures the Stop's round trip and the time to standstill (issue 16, points 1 and 10).
pub async fn stop_rounds(
    server: &TestServer,
    arm: &holoplan_kortex::SimArm,
    calls: usize,
    poses: usize,
    rounds: usize,
) -> StopFigures {
    use std::time::Duration;
    use tokio::time::Instant;
    use tokio_stream::StreamExt;

    let mut control = server.client().await;
    let session = TestSession::seeded(&mut control, 81).await;
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let home = model.home_rad().to_vec();
    // Up 10 cm over 10 s: each round starts one (an approach move first when a stop left the
    // arm elsewhere) and stops it after 300 ms.
    let up = control
        .solve_ik(session.solve(super::tool_rise(&home, 0.10, 10.0)))
        .await
        .unwrap()
        .into_inner();
    assert!(up.valid, "{:?}", up.validation_errors);
    let load = CpuLoad::start(server, calls, poses).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let load_started = Instant::now();
    let answered_before = load.answered.load(Ordering::Relaxed);

    let mut operator = server.client().await;
    let mut figures = StopFigures::default();
    for _ in 0..rounds {
        let request = pb::ExecuteRequest {
            approach: true,
            ..session.execute(&up.trajectory_id)
        };
        // The call limit is full: retry a shed Execute (Stop never needs to).
        let mut progress = loop {
            match control.execute(request.clone()).await {
                Ok(stream) => break stream.into_inner(),
                Err(e) if e.code() == tonic::Code::ResourceExhausted => {
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
                Err(e) => panic!("Execute: {e}"),
            }
        };
        progress.next().await.unwrap().unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let asked = Instant::now();
        match operator.stop(pb::StopRequest::default()).await {
            Ok(_) => figures.round_trips.push(asked.elapsed()),
            Err(e) => {
                figures.failed_stops += 1;
                eprintln!("Stop failed: {e}");
            }
        }
        while arm.is_executing() {
            tokio::time::sleep(Duration::from_micros(200)).await;
        }
        figures.standstills.push(asked.elapsed());
        while progress.next().await.is_some() {}
    }
    figures.held_s = load_started.elapsed().as_secs_f64();
    let load_calls = load.answered.load(Ordering::Relaxed) - answered_before;
    figures.load_calls_per_s = load_calls as f64 / figures.held_s;
    load.stop().await;
    figures.round_trips.sort();
    figures.standstills.sort();
    figures
}
