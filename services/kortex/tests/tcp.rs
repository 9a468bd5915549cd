//! The Kortex client against the Kortex-protocol simulator over real TCP on 127.0.0.1, under
//! tokio's paused clock (timeouts, keep-alives and loss detection run on virtual time, so the
//! assertions about them are exact and independent of machine load).

use holoplan_kortex::{
    AbortReason, ArmState, ConnectionState, DriverError, Fault, KortexConfig, KortexDriver,
    KortexSimConfig, ProgressStatus, RobotDriver, SimJitter, TrajectoryIssue,
};
use tokio::time::{Duration, Instant, timeout};

mod support;
use support::{
    BOUND, Harness, assert_a_move_from_here_is_done, assert_link_up, collect, driver_config,
    move_from_here, start_sim, start_sim_of_arm, wait_disconnected,
};

async fn connected(h: &Harness) -> KortexDriver {
    support::connected(driver_config(h.addr)).await
}

async fn wait_for_state(
    driver: &KortexDriver,
    what: impl Fn(&holoplan_kortex::RobotState) -> bool,
) {
    let mut watch = driver.watch_state();
    timeout(BOUND, watch.wait_for(|s| what(s)))
        .await
        .unwrap()
        .unwrap();
}

#[tokio::test(start_paused = true)]
async fn full_execution_reports_progress_to_done() {
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    let home = driver.joint_state().await.unwrap();
    // Gen3 home joint 4 (-130°) reads back through 230° as -130°.
    assert!((home.positions_rad[3] - (-2.2689280275926285)).abs() < 1e-5);
    let trajectory = move_from_here(&driver).await;
    let goal = trajectory.points[2].positions_rad.clone();
    let events = collect(driver.execute(trajectory).await.unwrap()).await;
    let statuses: Vec<_> = events
        .iter()
        .map(|e| &e.status)
        .filter(|s| **s != ProgressStatus::Moving)
        .cloned()
        .collect();
    assert_eq!(
        statuses,
        vec![
            ProgressStatus::Started,
            ProgressStatus::WaypointReached { index: 0 },
            ProgressStatus::WaypointReached { index: 1 },
            ProgressStatus::Done,
        ]
    );
    // 1.5 s on the robot (0.5 s start waypoint + 1 s), Moving every 50 ms.
    let moving = events
        .iter()
        .filter(|e| e.status == ProgressStatus::Moving)
        .count();
    assert!(moving >= 20, "{moving} Moving events");
    for w in events.windows(2) {
        assert!(w[0].fraction <= w[1].fraction);
        assert_eq!(w[0].seq + 1, w[1].seq);
    }
    let done = events.last().unwrap();
    assert_eq!(done.fraction, 1.0);
    for (q, g) in done.joints.positions_rad.iter().zip(&goal) {
        assert!((q - g).abs() < 1e-4, "{q} vs {g}");
    }
    wait_for_state(&driver, |s| s.arm == ArmState::Idle).await;
    driver.disconnect().await.unwrap();
    assert_eq!(
        driver.watch_state().borrow().connection,
        ConnectionState::Idle
    );
}

/// With the simulator's jitter (a random delay before every frame it sends, up to 20 ms here),
/// a motion still reports every event in order to its end, and a Stop still gets through.
#[tokio::test(start_paused = true)]
async fn a_jittered_robot_keeps_its_order_and_answers() {
    let h = start_sim(KortexSimConfig {
        jitter: Some(SimJitter {
            seed: 7,
            max: Duration::from_millis(20),
        }),
        ..KortexSimConfig::default()
    })
    .await;
    let driver = connected(&h).await;
    let trajectory = move_from_here(&driver).await;
    let events = collect(driver.execute(trajectory).await.unwrap()).await;
    assert_eq!(
        events.first().map(|e| &e.status),
        Some(&ProgressStatus::Started)
    );
    assert_eq!(
        events.last().map(|e| &e.status),
        Some(&ProgressStatus::Done)
    );
    for w in events.windows(2) {
        assert_eq!(w[0].seq + 1, w[1].seq);
        assert!(w[0].fraction <= w[1].fraction);
    }
    let trajectory = move_from_here(&driver).await;
    let mut events = driver.execute(trajectory).await.unwrap();
    events.recv().await.unwrap();
    timeout(BOUND, driver.stop()).await.unwrap().unwrap();
    let rest = collect(events).await;
    assert!(
        matches!(
            rest.last().map(|e| &e.status),
            Some(ProgressStatus::Aborted {
                reason: AbortReason::Stopped
            })
        ),
        "{:?}",
        rest.last()
    );
}

#[tokio::test(start_paused = true)]
async fn stop_mid_way_is_a_typed_abort() {
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    let trajectory = move_from_here(&driver).await;
    let mut rx = driver.execute(trajectory.clone()).await.unwrap();
    // A second trajectory while the first runs is refused.
    assert_eq!(
        driver.execute(trajectory).await.unwrap_err(),
        DriverError::Busy
    );
    let mut seen = Vec::new();
    while let Some(p) = timeout(BOUND, rx.recv()).await.unwrap() {
        let waypoint = p.status == ProgressStatus::WaypointReached { index: 0 };
        seen.push(p);
        if waypoint {
            break;
        }
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    driver.stop().await.unwrap();
    seen.extend(collect(rx).await);
    let last = seen.last().unwrap();
    assert_eq!(
        last.status,
        ProgressStatus::Aborted {
            reason: AbortReason::Stopped
        }
    );
    assert!(
        last.fraction > 0.3 && last.fraction < 1.0,
        "{}",
        last.fraction
    );
    assert!(!h.sim.arm().is_executing());
    // The arm stayed where it stopped; a new trajectory from there runs.
    assert_a_move_from_here_is_done(&driver).await;
}

#[tokio::test(start_paused = true)]
async fn trajectory_over_a_joint_limit_is_rejected_by_validation() {
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    let mut trajectory = move_from_here(&driver).await;
    trajectory.points[2].positions_rad[1] = 2.3; // joint 2 limit ±2.24 rad
    match driver.execute(trajectory).await.unwrap_err() {
        DriverError::InvalidTrajectory {
            index: 2,
            joint: Some(1),
            issue:
                TrajectoryIssue::RobotReport {
                    error_type,
                    value,
                    max,
                    ..
                },
        } => {
            assert_eq!(
                error_type, 11,
                "TRAJECTORY_ERROR_TYPE_INVALID_JOINT_POSITION"
            );
            assert!((value - 2.3f64.to_degrees()).abs() < 1e-3);
            assert!((max - 2.24f64.to_degrees()).abs() < 1e-3);
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(!h.sim.arm().is_executing());
    // Not busy afterwards.
    let ok = move_from_here(&driver).await;
    assert!(driver.execute(ok).await.is_ok());
}

#[tokio::test(start_paused = true)]
async fn dropped_socket_is_reported_disconnected_within_a_second() {
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    let trajectory = move_from_here(&driver).await;
    let rx = driver.execute(trajectory).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let dropped_at = Instant::now();
    h.sim.drop_connections();
    wait_disconnected(&driver).await;
    assert!(Instant::now() - dropped_at < Duration::from_secs(1));
    let events = collect(rx).await;
    assert_eq!(
        events.last().unwrap().status,
        ProgressStatus::Aborted {
            reason: AbortReason::Disconnected
        }
    );
    assert!(matches!(
        driver.joint_state().await,
        Err(DriverError::Disconnected { .. })
    ));
    // Reconnecting works.
    timeout(BOUND, driver.connect()).await.unwrap().unwrap();
    assert!(driver.joint_state().await.is_ok());
}

#[tokio::test(start_paused = true)]
async fn silent_robot_is_noticed_within_a_second() {
    let h = start_sim(KortexSimConfig::default()).await;
    // No polling: the keep-alive alone must notice the silence.
    let driver = support::connected(KortexConfig {
        state_poll_period: None,
        ..driver_config(h.addr)
    })
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        driver.watch_state().borrow().connection,
        ConnectionState::Connected
    );
    let hung_at = Instant::now();
    h.sim.set_responsive(false);
    wait_disconnected(&driver).await;
    let noticed = Instant::now() - hung_at;
    assert!(noticed < Duration::from_secs(1), "{noticed:?}");
}

#[tokio::test(start_paused = true)]
async fn session_timeouts_stop_motion_then_close_the_session() {
    let h = start_sim(KortexSimConfig::default()).await;
    // A client that goes quiet: no keep-alive, no polling.
    let driver = support::connected(KortexConfig {
        keepalive_interval: None,
        state_poll_period: None,
        connection_inactivity_timeout_ms: 200,
        session_inactivity_timeout_ms: 800,
        ..driver_config(h.addr)
    })
    .await;
    let trajectory = move_from_here(&driver).await;
    let started = Instant::now();
    let events = collect(driver.execute(trajectory).await.unwrap()).await;
    match &events.last().unwrap().status {
        ProgressStatus::Aborted {
            reason: AbortReason::Robot { sub_code, .. },
        } => assert_eq!(*sub_code, 140, "CONTROL_WAYPOINT_TRAJECTORY_ABORTED"),
        other => panic!("unexpected {other:?}"),
    }
    // Stopped by the inactivity timeout, long before the 1.5 s trajectory's end.
    assert!(Instant::now() - started < Duration::from_millis(1000));
    assert!(!h.sim.arm().is_executing());
    wait_disconnected(&driver).await;
}

#[tokio::test(start_paused = true)]
async fn emergency_stop_gripper_and_credentials() {
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    driver.command_gripper(0.8).await.unwrap();
    assert_eq!(
        h.sim.arm().watch_state().borrow().gripper.position,
        0.8f32 as f64
    );
    let trajectory = move_from_here(&driver).await;
    let rx = driver.execute(trajectory).await.unwrap();
    tokio::time::sleep(Duration::from_millis(700)).await;
    driver.emergency_stop().await.unwrap();
    let events = collect(rx).await;
    assert_eq!(
        events.last().unwrap().status,
        ProgressStatus::Aborted {
            reason: AbortReason::EmergencyStop
        }
    );
    wait_for_state(&driver, |s| s.arm == ArmState::Faulted).await;
    let here = move_from_here(&driver).await;
    assert_eq!(
        driver.execute(here.clone()).await.unwrap_err(),
        DriverError::Faulted {
            fault: Fault::EmergencyStop
        }
    );
    assert!(matches!(
        driver.command_gripper(0.0).await.unwrap_err(),
        DriverError::Faulted { .. }
    ));
    driver.clear_faults().await.unwrap();
    let events = collect(driver.execute(here).await.unwrap()).await;
    assert_eq!(events.last().unwrap().status, ProgressStatus::Done);

    let wrong = KortexDriver::new(KortexConfig {
        password: "nope".to_owned(),
        ..driver_config(h.addr)
    });
    match timeout(BOUND, wrong.connect()).await.unwrap().unwrap_err() {
        DriverError::Rejected { sub_code, .. } => assert_eq!(sub_code, 15, "INVALID_PASSWORD"),
        other => panic!("unexpected {other:?}"),
    }
}

#[tokio::test(start_paused = true)]
async fn protection_zones_and_measured_angles_round_trip() {
    use holoplan_kortex::{ProtectionZone, ZoneShape};
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    let zone = ProtectionZone {
        name: "table".to_owned(),
        enabled: true,
        shape: ZoneShape::Box {
            size_m: [1.0, 0.5, 0.25],
        },
        base_from_zone_origin_m: [0.5, 0.0, -0.125],
        base_from_zone_rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        envelope_thickness_m: 0.0,
    };
    let sphere = ProtectionZone {
        name: "head".to_owned(),
        shape: ZoneShape::Sphere { radius_m: 0.25 },
        ..zone.clone()
    };
    let a = driver.create_protection_zone(&zone).await.unwrap();
    let b = driver.create_protection_zone(&sphere).await.unwrap();
    assert_ne!(a, b);
    assert_eq!(
        driver.protection_zones().await.unwrap(),
        vec![(a, zone.clone()), (b, sphere)]
    );
    driver.delete_protection_zone(b).await.unwrap();
    assert_eq!(driver.protection_zones().await.unwrap(), vec![(a, zone)]);
    match driver.delete_protection_zone(b).await.unwrap_err() {
        DriverError::Rejected { sub_code, .. } => assert_eq!(sub_code, 17, "ENTITY_NOT_FOUND"),
        other => panic!("unexpected {other:?}"),
    }
    let measured = driver.measured_joint_angles_rad().await.unwrap();
    let state = driver.joint_state().await.unwrap();
    assert_eq!(measured, state.positions_rad);
}

#[tokio::test(start_paused = true)]
async fn syncing_zones_replaces_the_gateways_own_and_keeps_the_rest() {
    use holoplan_kortex::{GATEWAY_ZONE_PREFIX, ProtectionZone, ZoneShape};
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = connected(&h).await;
    let zone = |name: &str, radius_m: f64| ProtectionZone {
        name: name.to_owned(),
        enabled: true,
        shape: ZoneShape::Sphere { radius_m },
        base_from_zone_origin_m: [0.5, 0.0, 0.25],
        base_from_zone_rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        envelope_thickness_m: 0.0,
    };
    // A zone someone set up on the robot by hand stays.
    let theirs = zone("operator wall", 0.5);
    driver.create_protection_zone(&theirs).await.unwrap();
    driver
        .sync_protection_zones(&[zone("head", 0.25), zone("cart", 0.375)])
        .await
        .unwrap();
    let names = |zones: Vec<(u32, ProtectionZone)>| -> Vec<String> {
        zones.into_iter().map(|(_, z)| z.name).collect()
    };
    assert_eq!(
        names(driver.protection_zones().await.unwrap()),
        [
            "operator wall".to_owned(),
            format!("{GATEWAY_ZONE_PREFIX}head"),
            format!("{GATEWAY_ZONE_PREFIX}cart"),
        ]
    );
    // The next sync replaces the gateway's zones, whatever they were.
    // (Sizes exact in f32, the wire's float.)
    driver
        .sync_protection_zones(&[zone("cart", 0.125)])
        .await
        .unwrap();
    let zones = driver.protection_zones().await.unwrap();
    assert_eq!(
        names(zones.clone()),
        [
            "operator wall".to_owned(),
            format!("{GATEWAY_ZONE_PREFIX}cart")
        ]
    );
    assert_eq!(zones[1].1.shape, ZoneShape::Sphere { radius_m: 0.125 });
    driver.sync_protection_zones(&[]).await.unwrap();
    assert_eq!(
        names(driver.protection_zones().await.unwrap()),
        ["operator wall"]
    );
}

#[tokio::test(start_paused = true)]
async fn keepalive_keeps_a_quiet_client_in_control() {
    let h = start_sim(KortexSimConfig::default()).await;
    // No polling, short robot-side timeouts: only the 150 ms keep-alive holds the session.
    let driver = support::connected(KortexConfig {
        state_poll_period: None,
        connection_inactivity_timeout_ms: 300,
        session_inactivity_timeout_ms: 600,
        ..driver_config(h.addr)
    })
    .await;
    assert_a_move_from_here_is_done(&driver).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_link_up(&driver).await;
}

#[tokio::test(start_paused = true)]
async fn unanswered_request_times_out_when_loss_detection_is_slower() {
    let h = start_sim(KortexSimConfig::default()).await;
    let driver = support::connected(KortexConfig {
        state_poll_period: None,
        rpc_timeout: Duration::from_millis(300),
        loss_timeout: Duration::from_secs(5),
        ..driver_config(h.addr)
    })
    .await;
    h.sim.set_responsive(false);
    assert!(matches!(
        driver.joint_state().await.unwrap_err(),
        DriverError::Timeout {
            what: "RefreshFeedback",
            timeout_ms: 300
        }
    ));
}

/// The same path on the real clock and a multi-threaded runtime (nothing may depend on the
/// paused clock). The only wall-clock bound is the generous overall timeout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_clock_execution_and_stop() {
    let h = start_sim_of_arm(holoplan_kortex::SimArmConfig {
        speed_factor: 4.0,
        ..holoplan_kortex::SimArmConfig::default()
    })
    .await;
    let run = async {
        let driver = connected(&h).await;
        let trajectory = move_from_here(&driver).await;
        let goal = trajectory.points[2].positions_rad.clone();
        let events = collect(driver.execute(trajectory).await.unwrap()).await;
        assert_eq!(events.first().unwrap().status, ProgressStatus::Started);
        assert_eq!(events.last().unwrap().status, ProgressStatus::Done);
        for w in events.windows(2) {
            assert!(w[0].fraction <= w[1].fraction);
        }
        let here = driver.joint_state().await.unwrap().positions_rad;
        assert!((here[0] - goal[0]).abs() < 1e-4);
        // Immediately again, then stop it.
        let back = move_from_here(&driver).await;
        let mut rx = driver.execute(back).await.unwrap();
        assert_eq!(rx.recv().await.unwrap().status, ProgressStatus::Started);
        driver.stop().await.unwrap();
        let events = collect(rx).await;
        assert!(matches!(
            events.last().unwrap().status,
            ProgressStatus::Aborted {
                reason: AbortReason::Stopped
            } | ProgressStatus::Done
        ));
        driver.disconnect().await.unwrap();
    };
    tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .unwrap();
}
