//! Sessions over real gRPC (HTTP/2): create with defaults, get, close, limits, bad input.

mod support;

use holoplan_proto::pb;
use support::{TestServer, answer, refusal};
use tonic::Code;

#[tokio::test]
async fn create_session_with_defaults_then_get_and_close() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let created = answer(client.create_session(pb::CreateSessionRequest::default()))
        .await
        .session
        .unwrap();
    assert_eq!(created.session_id.len(), 32);
    assert_eq!(created.state, pb::SessionState::SessionCreated as i32);
    assert_eq!(created.joints.len(), 7);
    assert_eq!(created.robot_model_digest.len(), 64);
    assert_eq!(created.motion_threshold_m, 0.005);

    let got = answer(client.get_session(pb::GetSessionRequest {
        session_id: created.session_id.clone(),
    }))
    .await
    .session
    .unwrap();
    assert_eq!(got.seed, created.seed);
    assert_eq!(got.request_count, 2);

    client
        .close_session(pb::CloseSessionRequest {
            session_id: created.session_id.clone(),
        })
        .await
        .unwrap();
    let gone = refusal(client.get_session(pb::GetSessionRequest {
        session_id: created.session_id,
    }))
    .await;
    assert_eq!(gone.code(), Code::NotFound);
    server.shutdown().await;
}

#[tokio::test]
async fn given_seed_is_kept_including_zero() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    for seed in [0u64, 42, u64::MAX] {
        let s = answer(client.create_session(pb::CreateSessionRequest {
            seed: Some(seed),
            ..Default::default()
        }))
        .await
        .session
        .unwrap();
        assert_eq!(s.seed, seed);
    }
}

#[tokio::test]
async fn bad_input_gets_invalid_argument_naming_the_field() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let cases: Vec<(pb::CreateSessionRequest, &str)> = vec![
        (
            pb::CreateSessionRequest {
                label: "x".repeat(257),
                ..Default::default()
            },
            "label",
        ),
        (
            pb::CreateSessionRequest {
                handedness: 9,
                ..Default::default()
            },
            "handedness",
        ),
        (
            pb::CreateSessionRequest {
                motion_threshold_m: Some(f64::NAN),
                ..Default::default()
            },
            "motion_threshold_m",
        ),
        (
            pb::CreateSessionRequest {
                motion_threshold_m: Some(-1.0),
                ..Default::default()
            },
            "motion_threshold_m",
        ),
        (
            pb::CreateSessionRequest {
                robot_model: Some(pb::RobotModelSpec {
                    model: Some(pb::robot_model_spec::Model::Urdf("<robot/>".into())),
                    base_link: String::new(),
                    tip_link: "tool_frame".into(),
                }),
                ..Default::default()
            },
            "robot_model.base_link",
        ),
        (
            pb::CreateSessionRequest {
                robot_model: Some(pb::RobotModelSpec {
                    model: Some(pb::robot_model_spec::Model::Urdf("not xml".into())),
                    base_link: "base_link".into(),
                    tip_link: "tool_frame".into(),
                }),
                ..Default::default()
            },
            "robot_model.urdf",
        ),
    ];
    for (request, field) in cases {
        let status = refusal(client.create_session(request)).await;
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        assert!(
            status.message().starts_with(&format!("{field}:")),
            "{field}: {}",
            status.message()
        );
    }
    // A label exactly at the limit is fine.
    client
        .create_session(pb::CreateSessionRequest {
            label: "x".repeat(256),
            ..Default::default()
        })
        .await
        .unwrap();
}

#[tokio::test]
async fn session_limit_at_and_one_past() {
    let server = TestServer::start_with(|c| c.limits.max_sessions = 3).await;
    let mut client = server.client().await;
    for _ in 0..3 {
        client
            .create_session(pb::CreateSessionRequest::default())
            .await
            .unwrap();
    }
    let status = refusal(client.create_session(pb::CreateSessionRequest::default())).await;
    support::assert_refused(&status, Code::ResourceExhausted, "3");
}

#[tokio::test]
async fn missing_session_id_is_invalid_unknown_is_not_found() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let missing = refusal(client.get_session(pb::GetSessionRequest::default())).await;
    assert_eq!(missing.code(), Code::InvalidArgument);
    assert!(missing.message().starts_with("session_id:"));
    let unknown = refusal(client.get_session(pb::GetSessionRequest {
        session_id: "0123".into(),
    }))
    .await;
    assert_eq!(unknown.code(), Code::NotFound);
}

#[tokio::test]
async fn a_custom_urdf_model_is_accepted() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let urdf = r#"<robot name="two_link">
  <link name="base"/><link name="l1"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit velocity="2" effort="1"/></joint>
</robot>"#;
    let s = answer(client.create_session(pb::CreateSessionRequest {
        robot_model: Some(pb::RobotModelSpec {
            model: Some(pb::robot_model_spec::Model::Urdf(urdf.into())),
            base_link: "base".into(),
            tip_link: "tip".into(),
        }),
        ..Default::default()
    }))
    .await
    .session
    .unwrap();
    assert_eq!(s.robot_model_name, "two_link");
    assert_eq!(s.joints.len(), 2);
    assert_eq!(s.joints[0].upper_rad, Some(1.0));
    assert_eq!(s.joints[1].upper_rad, None);
}

/// A serial chain of `n` revolute joints as a URDF (links `l0` .. `l{n}`).
fn chain_urdf(n: usize) -> String {
    let mut urdf = String::from(r#"<robot name="chain">"#);
    for i in 0..=n {
        urdf.push_str(&format!(r#"<link name="l{i}"/>"#));
    }
    for i in 0..n {
        urdf.push_str(&format!(
            r#"<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{}"/>
            <origin xyz="0 0 0.05" rpy="0 0 0"/><axis xyz="0 0 1"/>
            <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>"#,
            i + 1
        ));
    }
    urdf.push_str("</robot>");
    urdf
}

#[tokio::test]
async fn a_custom_urdf_has_at_most_16_movable_joints() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let create = |n: usize| pb::CreateSessionRequest {
        robot_model: Some(pb::RobotModelSpec {
            model: Some(pb::robot_model_spec::Model::Urdf(chain_urdf(n))),
            base_link: "l0".into(),
            tip_link: format!("l{n}"),
        }),
        ..Default::default()
    };
    let at = answer(client.create_session(create(16))).await;
    assert_eq!(at.session.unwrap().joints.len(), 16);
    let past = refusal(client.create_session(create(17))).await;
    assert_eq!(past.code(), tonic::Code::InvalidArgument);
    assert_eq!(
        past.message(),
        "robot_model.urdf: at most 16 movable joints allowed, got 17"
    );
}
