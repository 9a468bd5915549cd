//! The stop lane under load (issue 16, point 1): with 128 CPU-heavy SolveIK calls in flight
//! (the largest size, every pose out of reach, each on its own session and connection) and an
//! Execute running, Stop answers and the arm stops; EmergencyStop answers too. Latencies are
//! printed (the bench `stop_under_load` measures their percentiles), not asserted beyond "the
//! arm stopped long before its trajectory's end".

mod support;

use std::{sync::Arc, time::Duration};

use holoplan_kortex::{RobotDriver, SimArm, SimArmConfig};
use holoplan_proto::pb;
use support::{TestServer, TestSession, answer, load::CpuLoad, within};
use tokio::time::Instant;
use tokio_stream::StreamExt;

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(180);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_and_emergency_stop_get_through_128_cpu_heavy_calls() {
    within(BOUND, async {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let server = TestServer::start_with_robot(
            |c| c.limits.max_sessions = 256,
            Arc::new(arm.clone()) as Arc<dyn RobotDriver>,
        )
        .await;
        let mut control = server.client().await;
        let session = TestSession::seeded(&mut control, 71).await;
        let trajectory = support::solved_rise(&mut control, &session, 0.10, 30.0).await;
        let mut progress = answer(control.execute(session.execute(&trajectory))).await;
        progress.next().await.unwrap().unwrap();
        let started = Instant::now();
        // The headset reads its progress throughout (one that does not is stopped).
        let reader = tokio::spawn(async move {
            let mut end = None;
            while let Some(item) = progress.next().await {
                if let Err(status) = item {
                    end = Some(status);
                }
            }
            end
        });

        // 1,000 unreachable poses a call: CPU-heavy (IK restarts that never converge) and
        // short enough that the calls in flight drain quickly at the end.
        let load = CpuLoad::start(&server, 128, 1_000).await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        if !arm.is_executing() {
            let end = reader.await.unwrap();
            panic!(
                "the arm stopped under the load after {:?}: {end:?}",
                started.elapsed()
            );
        }

        let mut operator = server.client().await;
        let asked = Instant::now();
        let stopped = operator
            .stop(pb::StopRequest::default())
            .await
            .expect("Stop is never shed")
            .into_inner();
        let answered_after = asked.elapsed();
        assert!(stopped.was_moving);
        while arm.is_executing() {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let still_after = asked.elapsed();
        println!(
            "under load: Stop answered in {answered_after:?}, the arm still {still_after:?} after \
             the call ({} load calls answered meanwhile)",
            load.answered.load(std::sync::atomic::Ordering::Relaxed)
        );
        assert!(
            started.elapsed() < Duration::from_secs(25),
            "stopped before the trajectory's end"
        );

        let asked = Instant::now();
        operator
            .emergency_stop(pb::EmergencyStopRequest::default())
            .await
            .expect("EmergencyStop is never shed");
        println!(
            "under load: EmergencyStop answered in {:?}",
            asked.elapsed()
        );
        load.stop().await;

        let end = reader.await.unwrap();
        assert_eq!(end.unwrap().code(), tonic::Code::Aborted);
        operator
            .clear_faults(pb::ClearFaultsRequest::default())
            .await
            .unwrap();
        server.shutdown().await;
    })
    .await;
}
