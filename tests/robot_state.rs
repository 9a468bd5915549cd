//! The robot RPCs over gRPC: GetRobotState, WatchRobot, Stop, CommandGripper on the embedded
//! simulated arm, and the same through the Kortex protocol against an in-process Kortex
//! simulator (`holoplan kortex-sim`), including a robot that is unreachable at start.

mod support;

use holoplan_kortex::{KortexSim, KortexSimConfig};
use holoplan_proto::pb;
use support::{
    TestServer, answer,
    kortex::{ServedSim, until_connected},
    refusal, robot_state,
};
use tokio_stream::StreamExt;
use tonic::Code;

#[tokio::test]
async fn robot_rpcs_work_without_a_session_on_the_sim() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let state = robot_state(&mut client).await;
    assert_eq!(state.connection, pb::ConnectionState::Connected as i32);
    assert_eq!(state.robot, "sim");
    assert_eq!(state.joints.as_ref().unwrap().positions_rad.len(), 7);
    assert_eq!(state.joints.as_ref().unwrap().names[6], "joint_7");

    let stopped = client.stop(pb::StopRequest::default()).await.unwrap();
    assert!(!stopped.into_inner().was_moving);

    let e = refusal(client.command_gripper(pb::CommandGripperRequest {
        session_id: String::new(),
        command: Some(pb::GripperCommand { position: 1.5 }),
    }))
    .await;
    support::assert_refused_at(&e, Code::InvalidArgument, "command.position:");
    let closed = answer(client.command_gripper(pb::CommandGripperRequest {
        session_id: String::new(),
        command: Some(pb::GripperCommand { position: 1.0 }),
    }))
    .await;
    assert_eq!(closed.position, 1.0);

    let mut watch = answer(client.watch_robot(pb::WatchRobotRequest::default())).await;
    let first = watch.next().await.unwrap().unwrap();
    assert_eq!(first.gripper_position, 1.0);
    drop(watch);

    client
        .emergency_stop(pb::EmergencyStopRequest::default())
        .await
        .unwrap();
    assert!(robot_state(&mut client).await.faulted);
    let cleared = answer(client.clear_faults(pb::ClearFaultsRequest::default())).await;
    assert!(!cleared.state.unwrap().faulted);
    let e = refusal(client.get_robot_state(pb::GetRobotStateRequest {
        session_id: "unknown".into(),
        ..Default::default()
    }))
    .await;
    assert_eq!(e.code(), Code::NotFound);
    server.shutdown().await;
}

#[tokio::test]
async fn the_server_drives_a_kortex_simulator_over_tcp() {
    let sim = ServedSim::start(KortexSimConfig::default()).await;
    let port = sim.addr.port();
    let server = TestServer::start_with_kortex(port).await;
    let mut client = server.client().await;
    let state = until_connected(&mut client).await;
    assert_eq!(state.robot, format!("kortex://127.0.0.1:{port}"));
    assert_eq!(state.joints.unwrap().positions_rad.len(), 7);
    assert!(!state.faulted);
    let stopped = client.stop(pb::StopRequest::default()).await.unwrap();
    assert!(!stopped.into_inner().was_moving);
    server.shutdown().await;
    sim.stop().await.unwrap();
}

#[tokio::test]
async fn execute_on_a_kortex_robot_installs_the_sessions_protection_zones() {
    let sim = ServedSim::start(KortexSimConfig::default()).await;
    let addr = sim.addr;
    let server = TestServer::start_with_kortex(addr.port()).await;
    let mut client = server.client().await;
    let state = until_connected(&mut client).await;
    let session = support::TestSession::seeded(&mut client, 3).await;
    let v = |x, y, z| Some(pb::Vector3 { x, y, z });
    client
        .update_scene(session.scene(pb::Scene {
            protection_zones: vec![pb::ProtectionZone {
                id: "cart".into(),
                pose: Some(pb::Pose {
                    position_m: v(0.0, -0.625, 0.25),
                    orientation: None,
                    frame: pb::Frame::Base as i32,
                }),
                shape: Some(pb::protection_zone::Shape::Sphere(pb::Sphere {
                    radius_m: 0.125,
                })),
            }],
            ..Default::default()
        }))
        .await
        .unwrap();
    // A 2 cm rise of the tool from where the arm is, solved from its measured joints.
    let poses = support::tool_rise(&state.joints.unwrap().positions_rad, 0.02, 1.0);
    let solved = answer(client.solve_ik(pb::SolveIkRequest {
        time_law: pb::TimeLaw::TimeOptimal as i32,
        ..session.solve(poses)
    }))
    .await;
    assert!(solved.valid, "{:?}", solved.validation_errors);
    let mut progress = answer(client.execute(session.execute(&solved.trajectory_id))).await;
    let mut last = None;
    while let Some(item) = progress.next().await {
        last = Some(item.unwrap().status);
    }
    assert_eq!(last, Some(pb::ExecutionStatus::ExecutionDone as i32));

    // The robot now enforces the session's zone itself, under the gateway's name (the sizes
    // are exact in f32, the wire's float).
    let inspector = holoplan_kortex::KortexDriver::new(holoplan_kortex::KortexConfig {
        address: addr.to_string(),
        ..holoplan_kortex::KortexConfig::default()
    });
    holoplan_kortex::RobotDriver::connect(&inspector)
        .await
        .unwrap();
    let zones = inspector.protection_zones().await.unwrap();
    assert_eq!(zones.len(), 1, "{zones:?}");
    let zone = &zones[0].1;
    assert_eq!(
        zone.name,
        format!("{}cart", holoplan_kortex::GATEWAY_ZONE_PREFIX)
    );
    assert_eq!(
        zone.shape,
        holoplan_kortex::ZoneShape::Sphere { radius_m: 0.125 }
    );
    assert_eq!(zone.base_from_zone_origin_m, [0.0, -0.625, 0.25]);
    let _ = holoplan_kortex::RobotDriver::disconnect(&inspector).await;
    server.shutdown().await;
    sim.stop().await.unwrap();
}

#[tokio::test]
async fn an_unreachable_kortex_robot_does_not_stop_the_server() {
    // A listener that accepts nothing yet: connecting times out until the simulator serves it.
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let server = TestServer::start_with_kortex(port).await;
    let mut client = server.client().await;
    let state = robot_state(&mut client).await;
    assert_ne!(state.connection, pb::ConnectionState::Connected as i32);
    let e = refusal(client.stop(pb::StopRequest::default())).await;
    assert_eq!(e.code(), Code::Unavailable, "{}", e.message());
    // The robot comes up: the server connects in the background.
    let sim = ServedSim::serve(
        KortexSim::new(KortexSimConfig::default()).unwrap(),
        listener,
    );
    until_connected(&mut client).await;
    client.stop(pb::StopRequest::default()).await.unwrap();
    server.shutdown().await;
    sim.stop().await.unwrap();
}
