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
