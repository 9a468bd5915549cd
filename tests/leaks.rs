//! Nothing internal leaks into client-visible status messages: with a Kortex robot that cannot
//! be reached, the robot calls answer without the robot's address (the operator log has it;
//! `RobotState.robot` may still name the robot for the operator).

mod support;

use holoplan_proto::pb;
use support::{TestServer, refusal};

#[tokio::test]
async fn robot_errors_carry_no_robot_address() {
    // A port nobody listens on.
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = closed.local_addr().unwrap().port();
    drop(closed);
    let address = format!("127.0.0.1:{port}");
    let server = TestServer::start_with_kortex(port).await;
    let mut client = server.client().await;
    let id = support::create_session(&mut client, 5).await;
    let mut messages = Vec::new();
    messages.push(
        client
            .stop(pb::StopRequest::default())
            .await
            .map(|_| String::new())
            .unwrap_or_else(|s| s.message().to_owned()),
    );
    messages.push(
        client
            .emergency_stop(pb::EmergencyStopRequest::default())
            .await
            .map(|_| String::new())
            .unwrap_or_else(|s| s.message().to_owned()),
    );
    let gripper = refusal(client.command_gripper(pb::CommandGripperRequest {
        session_id: id.clone(),
        command: Some(pb::GripperCommand { position: 0.5 }),
    }))
    .await;
    assert_eq!(gripper.code(), tonic::Code::Unavailable, "{gripper:?}");
    messages.push(gripper.message().to_owned());
    let solve = refusal(client.solve_ik(pb::SolveIkRequest {
        session_id: id,
        poses: support::rise_from_home(0.05, 0.5),
        ..Default::default()
    }))
    .await;
    messages.push(solve.message().to_owned());
    let state = support::robot_state(&mut client).await;
    for message in &messages {
        assert!(!message.contains(&address), "{message}");
        assert!(!message.contains("{ "), "a Debug dump: {message}");
    }
    // The connection's reason, shown to clients in the robot state, names no address either.
    let shown = format!("{state:?}");
    assert!(
        !shown
            .replace(&format!("kortex://{address}"), "")
            .contains(&address),
        "{shown}"
    );
}
