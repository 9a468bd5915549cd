//! The operator token: robot-moving RPCs need it when configured; Stop and EmergencyStop never do.

mod support;

use holoplan_proto::pb;
use support::TestServer;
use tonic::{Code, Request};

#[tokio::test]
async fn robot_moving_rpcs_need_the_token_stop_never_does() {
    let server = TestServer::start_with(|c| c.operator_token = Some("op-secret".into())).await;
    let mut client = server.client().await;

    let gripper = || pb::CommandGripperRequest {
        session_id: String::new(),
        command: Some(pb::GripperCommand { position: 1.0 }),
    };
    let refused = client.command_gripper(gripper()).await.unwrap_err();
    assert_eq!(refused.code(), Code::Unauthenticated);
    assert!(
        refused.message().contains("Bearer"),
        "{}",
        refused.message()
    );

    let mut wrong = Request::new(gripper());
    wrong
        .metadata_mut()
        .insert("authorization", "Bearer nope".parse().unwrap());
    assert_eq!(
        client.command_gripper(wrong).await.unwrap_err().code(),
        Code::Unauthenticated
    );

    let mut right = Request::new(gripper());
    right
        .metadata_mut()
        .insert("authorization", "Bearer op-secret".parse().unwrap());
    client.command_gripper(right).await.unwrap();

    let clear = client
        .clear_faults(pb::ClearFaultsRequest::default())
        .await
        .unwrap_err();
    assert_eq!(clear.code(), Code::Unauthenticated);
    let session_id = client
        .create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id;
    let execute = client
        .execute(pb::ExecuteRequest {
            session_id,
            trajectory_id: "traj-1".into(),
            confirm: true,
            ..Default::default()
        })
        .await;
    assert_eq!(execute.err().map(|s| s.code()), Some(Code::Unauthenticated));

    // Stop always works, for anyone.
    client.stop(pb::StopRequest::default()).await.unwrap();
    client
        .emergency_stop(pb::EmergencyStopRequest::default())
        .await
        .unwrap();
}
