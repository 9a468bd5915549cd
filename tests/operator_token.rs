//! The operator token: robot-moving RPCs need it when configured; Stop and EmergencyStop never do.

mod support;

use holoplan_proto::pb;
use support::{TestServer, answer, refusal};
use tonic::{Code, Request};

#[tokio::test]
async fn robot_moving_rpcs_need_the_token_stop_never_does() {
    let server = TestServer::start_with(|c| c.operator_token = Some("op-secret".into())).await;
    let mut client = server.client().await;

    let gripper = || pb::CommandGripperRequest {
        session_id: String::new(),
        command: Some(pb::GripperCommand { position: 1.0 }),
    };
    let refused = refusal(client.command_gripper(gripper())).await;
    support::assert_refused(&refused, Code::Unauthenticated, "Bearer");

    let mut wrong = Request::new(gripper());
    wrong
        .metadata_mut()
        .insert("authorization", "Bearer nope".parse().unwrap());
    assert_eq!(
        refusal(client.command_gripper(wrong)).await.code(),
        Code::Unauthenticated
    );

    let mut right = Request::new(gripper());
    right
        .metadata_mut()
        .insert("authorization", "Bearer op-secret".parse().unwrap());
    client.command_gripper(right).await.unwrap();

    let clear = refusal(client.clear_faults(pb::ClearFaultsRequest::default())).await;
    assert_eq!(clear.code(), Code::Unauthenticated);
    let session_id = answer(client.create_session(pb::CreateSessionRequest::default()))
        .await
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

/// A scene with one protection zone: a sphere of `zone_radius_m` beside the base.
fn zoned_scene(zone_radius_m: f64) -> pb::Scene {
    pb::Scene {
        protection_zones: vec![pb::ProtectionZone {
            id: "cart".into(),
            pose: Some(support::pose(0.0, -0.625, 0.25)),
            shape: Some(pb::protection_zone::Shape::Sphere(pb::Sphere {
                radius_m: zone_radius_m,
            })),
        }],
        ..Default::default()
    }
}

fn with_token<T>(message: T) -> Request<T> {
    let mut request = Request::new(message);
    request
        .metadata_mut()
        .insert("authorization", "Bearer op-secret".parse().unwrap());
    request
}

#[tokio::test]
async fn changing_protection_zones_needs_the_token_other_scene_changes_do_not() {
    let server = TestServer::start_with(|c| c.operator_token = Some("op-secret".into())).await;
    let mut client = server.client().await;
    let session = support::TestSession::seeded(&mut client, 9).await;

    // A zone added without the token: refused, saying why.
    let refused = refusal(client.update_scene(session.scene(zoned_scene(0.125)))).await;
    support::assert_refused(
        &refused,
        Code::Unauthenticated,
        "changes the protection zones",
    );
    // With the token it is taken.
    client
        .update_scene(with_token(session.scene(zoned_scene(0.125))))
        .await
        .unwrap();
    // The same zones again, without the token: nothing the robot may do changes.
    client
        .update_scene(session.scene(zoned_scene(0.125)))
        .await
        .unwrap();
    // A plan with an inline scene whose zone grew: refused without the token.
    let plan = pb::PlanCandidatesRequest {
        scene: Some(zoned_scene(0.2)),
        candidates: 1,
        iterations: 50,
        ..session.plan(
            support::home_oriented_pose(0.45, -0.2, 0.35),
            support::home_oriented_pose(0.45, 0.2, 0.35),
        )
    };
    let refused = refusal(client.plan_candidates(plan.clone())).await;
    support::assert_refused(&refused, Code::Unauthenticated, "PlanCandidates");
    client.plan_candidates(with_token(plan)).await.unwrap();
}
