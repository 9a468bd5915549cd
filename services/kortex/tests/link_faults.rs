//! The Kortex client against the Kortex-protocol simulator with faults injected: a robot that
//! never sends ACTION_END, one that stops reading its socket, an oversized frame header, a
//! notification flood, a reconnect after an emergency stop, and an ExecuteWaypointTrajectory
//! whose answer is lost (the motion started; the client cannot know). Over real TCP on 127.0.0.1
//! under tokio's paused clock, so timeouts run on virtual time and the tests are fast.

use holoplan_kortex::{
    AbortReason, DriverError, Fault, JointTrajectory, KortexConfig, KortexDriver, KortexSim,
    KortexSimConfig, ProgressStatus, ProgressStream, RobotDriver, SimArmConfig, TrajectoryPoint,
};
use tokio::net::{TcpListener, TcpSocket};
use tokio::task::JoinHandle;
use tokio::time::{Duration, Instant, timeout};

mod support;
use support::{
    BOUND, Harness, assert_a_move_from_here_is_done, assert_link_up, collect, connected,
    driver_config, move_from_here, serve, start_sim_of_arm, wait_disconnected,
};

fn config(h: &Harness) -> KortexConfig {
    driver_config(h.addr)
}

/// Reconnects, and checks that the Stop the driver owed the robot went out first thing.
async fn reconnect_and_check_the_arm_stopped(h: &Harness, driver: &KortexDriver) {
    timeout(BOUND, driver.connect()).await.unwrap().unwrap();
    assert!(
        !h.sim.arm().is_executing(),
        "reconnect did not stop the arm"
    );
}

/// An arm at quarter speed: the 1.5 s move takes 6 s.
fn quarter_speed() -> SimArmConfig {
    SimArmConfig {
        speed_factor: 0.25,
        ..SimArmConfig::default()
    }
}

/// Starts a move from here whose ExecuteWaypointTrajectory answer the robot withholds, and
/// waits until the robot moves; the execute call is left running.
async fn execute_with_its_answer_lost(
    h: &Harness,
    driver: &KortexDriver,
) -> JoinHandle<Result<ProgressStream, DriverError>> {
    h.sim.set_execute_answer(false);
    let trajectory = move_from_here(driver).await;
    let executing = {
        let driver = driver.clone();
        tokio::spawn(async move { driver.execute(trajectory).await })
    };
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(h.sim.arm().is_executing(), "the robot started the motion");
    executing
}

/// The robot answers keep-alives but never reports the end of the motion: the execution ends
/// `CompletionTimeout` at duration + margin, and the Stop it sent reached the robot (the
/// half-speed arm was still moving then).
#[tokio::test(start_paused = true)]
async fn missing_action_end_times_out_and_stops_the_arm() {
    let h = start_sim_of_arm(quarter_speed()).await;
    h.sim.set_action_end(false);
    let driver = connected(KortexConfig {
        completion_margin: Duration::from_secs(1),
        ..config(&h)
    })
    .await;
    let trajectory = move_from_here(&driver).await;
    let goal = trajectory.points[2].positions_rad[0];
    let started = Instant::now();
    let rx = driver.execute(trajectory).await.unwrap();
    let events = collect(rx).await;
    let waited = Instant::now() - started;
    // 1.5 s on the robot's clock (0.5 s start waypoint + 1 s) plus the 1 s margin.
    assert_eq!(
        events.last().unwrap().status,
        ProgressStatus::Aborted {
            reason: AbortReason::CompletionTimeout { timeout_ms: 2500 }
        }
    );
    assert!(waited >= Duration::from_millis(2500), "{waited:?}");
    // At quarter speed the robot needed 6 s: it was stopped short of the goal.
    assert!(!h.sim.arm().is_executing());
    let here = driver.joint_state().await.unwrap().positions_rad[0];
    assert!((here - goal).abs() > 0.01, "{here} vs goal {goal}");
    // Not left busy: the next motion starts (and is stopped).
    h.sim.set_action_end(true);
    let again = move_from_here(&driver).await;
    let rx = driver.execute(again).await.unwrap();
    driver.stop().await.unwrap();
    assert_eq!(
        collect(rx).await.last().unwrap().status,
        ProgressStatus::Aborted {
            reason: AbortReason::Stopped
        }
    );
}

/// A listener whose accepted sockets have a small receive buffer, so that a robot that stops
/// reading makes the client's writes block soon.
fn small_buffer_listener() -> TcpListener {
    let socket = TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    socket.bind("127.0.0.1:0".parse().unwrap()).unwrap();
    socket.listen(16).unwrap()
}

/// A waypoint list of some megabytes: more than the kernel buffers between the client and a
/// robot that does not read.
fn huge_trajectory(here: &[f64]) -> JointTrajectory {
    let points = (0..160_000u32)
        .map(|i| TrajectoryPoint::without_velocities(f64::from(i) * 0.01, here.to_vec()))
        .collect();
    JointTrajectory { points }
}

/// The robot stops reading: the blocked write times out, the link is declared lost (the
/// execute call fails `Disconnected` instead of hanging), a concurrent Stop answers at once,
/// and the driver reconnects when the robot reads again.
#[tokio::test(start_paused = true)]
async fn robot_that_stops_reading_cannot_wedge_the_link_or_stop() {
    let sim = KortexSim::new(KortexSimConfig::default()).unwrap();
    let h = serve(sim, small_buffer_listener()).await;
    let driver = connected(config(&h)).await;
    let here = driver.joint_state().await.unwrap().positions_rad;
    h.sim.set_reading(false);
    let big = huge_trajectory(&here);
    let executing = {
        let driver = driver.clone();
        tokio::spawn(async move { driver.execute(big).await })
    };
    // Let the big write start and block.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let stop_at = Instant::now();
    let stop = timeout(BOUND, driver.stop()).await.unwrap();
    let stop_took = Instant::now() - stop_at;
    assert!(stop_took < Duration::from_secs(2), "{stop_took:?}");
    assert!(
        matches!(stop, Err(DriverError::Disconnected { .. })),
        "{stop:?}"
    );
    match timeout(BOUND, executing).await.unwrap().unwrap() {
        Err(DriverError::Disconnected { reason }) => {
            assert!(reason.contains("stopped reading"), "{reason}");
        }
        other => panic!("unexpected {other:?}"),
    }
    let reason = wait_disconnected(&driver).await;
    assert!(reason.contains("stopped reading"), "{reason}");
    h.sim.set_reading(true);
    timeout(BOUND, driver.connect()).await.unwrap().unwrap();
    assert_a_move_from_here_is_done(&driver).await;
}

/// A frame header announcing 2 MiB closes the link with an error (no allocation follows);
/// the motion it interrupted is stopped as soon as the link is back.
#[tokio::test(start_paused = true)]
async fn oversized_frame_closes_the_link_and_reconnect_stops_the_motion() {
    let h = start_sim_of_arm(SimArmConfig::default()).await;
    let driver = connected(config(&h)).await;
    let trajectory = move_from_here(&driver).await;
    let rx = driver.execute(trajectory).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    h.sim.send_oversized_frame_header(2 << 20);
    let events = collect(rx).await;
    assert_eq!(
        events.last().unwrap().status,
        ProgressStatus::Aborted {
            reason: AbortReason::Disconnected
        }
    );
    let reason = wait_disconnected(&driver).await;
    assert!(reason.contains("1048576-byte limit"), "{reason}");
    // The robot never heard of the loss yet (its inactivity timeout is 2 s): still moving.
    assert!(h.sim.arm().is_executing());
    reconnect_and_check_the_arm_stopped(&h, &driver).await;
}

/// 100,000 notifications at once: the link stays up, the queues stay bounded, the progress
/// stream is not flooded, and the execution still ends `Done`.
#[tokio::test(start_paused = true)]
async fn notification_flood_is_survived() {
    let h = start_sim_of_arm(SimArmConfig::default()).await;
    let driver = connected(config(&h)).await;
    let trajectory = move_from_here(&driver).await;
    let mut rx = driver.execute(trajectory).await.unwrap();
    let first = timeout(BOUND, rx.recv()).await.unwrap().unwrap();
    assert_eq!(first.status, ProgressStatus::Started);
    h.sim.flood_notifications(100_000);
    let events = collect(rx).await;
    assert_eq!(events.last().unwrap().status, ProgressStatus::Done);
    // 1.5 s at one Moving per 50 ms, two waypoints, the end: nothing from the flood.
    assert!(events.len() < 60, "{} events", events.len());
    assert_link_up(&driver).await;
}

/// The e-stop latch survives a reconnect until ClearFaults, and a robot that forgot it (here:
/// cleared behind the driver's back) gets it applied again on reconnect.
#[tokio::test(start_paused = true)]
async fn emergency_stop_latch_survives_a_reconnect() {
    let h = start_sim_of_arm(SimArmConfig::default()).await;
    let driver = connected(config(&h)).await;
    driver.emergency_stop().await.unwrap();
    h.sim.drop_connections();
    wait_disconnected(&driver).await;
    h.sim.arm().clear_faults().await.unwrap();
    timeout(BOUND, driver.connect()).await.unwrap().unwrap();
    assert!(
        driver
            .watch_state()
            .borrow()
            .faults
            .contains(&Fault::EmergencyStop)
    );
    assert!(
        h.sim
            .arm()
            .watch_state()
            .borrow()
            .faults
            .contains(&Fault::EmergencyStop),
        "the e-stop was not applied again"
    );
    let trajectory = move_from_here(&driver).await;
    assert_eq!(
        driver.execute(trajectory.clone()).await.unwrap_err(),
        DriverError::Faulted {
            fault: Fault::EmergencyStop
        }
    );
    driver.clear_faults().await.unwrap();
    let events = collect(driver.execute(trajectory).await.unwrap()).await;
    assert_eq!(events.last().unwrap().status, ProgressStatus::Done);
}

/// ExecuteWaypointTrajectory's answer is lost after the robot started moving: the request
/// times out, its outcome is unknown, and the client sends Stop before it reports the error
/// (a robot left moving by a call that "failed" is the worst outcome).
#[tokio::test(start_paused = true)]
async fn an_execute_whose_answer_is_lost_is_followed_by_stop() {
    // Quarter speed: the 1.5 s move takes 6 s, far longer than the 300 ms request timeout.
    let h = start_sim_of_arm(quarter_speed()).await;
    let driver = connected(KortexConfig {
        rpc_timeout: Duration::from_millis(300),
        ..config(&h)
    })
    .await;
    let executing = execute_with_its_answer_lost(&h, &driver).await;
    let result = timeout(BOUND, executing).await.unwrap().unwrap();
    assert!(
        matches!(result, Err(DriverError::Timeout { .. })),
        "{:?}",
        result.map(drop)
    );
    assert!(!h.sim.arm().is_executing(), "the robot was left moving");
    // Not left busy: with answers again, the next motion runs to its end.
    h.sim.set_execute_answer(true);
    assert_a_move_from_here_is_done(&driver).await;
}

/// The same with the link lost before the answer: the Stop cannot go out on that link, so it
/// goes out first thing on the next one. The robot's own inactivity stop is a minute away,
/// so only the client's Stop can have stopped it.
#[tokio::test(start_paused = true)]
async fn an_execute_whose_answer_is_lost_with_the_link_is_stopped_on_reconnect() {
    let h = start_sim_of_arm(quarter_speed()).await;
    let driver = connected(KortexConfig {
        connection_inactivity_timeout_ms: 60_000,
        ..config(&h)
    })
    .await;
    let executing = execute_with_its_answer_lost(&h, &driver).await;
    h.sim.drop_connections();
    let result = timeout(BOUND, executing).await.unwrap().unwrap();
    assert!(
        matches!(result, Err(DriverError::Disconnected { .. })),
        "{:?}",
        result.map(drop)
    );
    wait_disconnected(&driver).await;
    assert!(h.sim.arm().is_executing(), "nothing reached the robot yet");
    h.sim.set_execute_answer(true);
    reconnect_and_check_the_arm_stopped(&h, &driver).await;
}

/// A failed connect names neither the robot's address nor the credentials.
#[tokio::test(start_paused = true)]
async fn connect_errors_and_debug_output_keep_secrets() {
    let h = start_sim_of_arm(SimArmConfig::default()).await;
    let config = KortexConfig {
        password: "hunter2".to_owned(),
        ..config(&h)
    };
    assert!(!format!("{config:?}").contains("hunter2"));
    let wrong = KortexDriver::new(config);
    let error = timeout(BOUND, wrong.connect()).await.unwrap().unwrap_err();
    assert!(!error.to_string().contains("hunter2"), "{error}");
    // A port nobody listens on.
    let closed = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = closed.local_addr().unwrap();
    drop(closed);
    let nobody = KortexDriver::new(KortexConfig {
        address: addr.to_string(),
        ..KortexConfig::default()
    });
    let error = timeout(BOUND, nobody.connect()).await.unwrap().unwrap_err();
    assert!(!error.to_string().contains(&addr.to_string()), "{error}");
}
