//! Recording faults end to end: a CreateSession refused at the session limit or over the
//! sessions directory's quota leaves no file behind, and the quota's refusal names the
//! directory (its last component only) and the quota.

mod support;

use holoplan_proto::pb;
use support::TestServer;
use tonic::Code;

fn recordings(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .count()
}

#[tokio::test]
async fn a_refused_create_session_leaves_no_file() {
    let server = TestServer::start_with(|c| c.limits.max_sessions = 1).await;
    let mut client = server.client().await;
    client
        .create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap();
    let refused = client
        .create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::ResourceExhausted);
    assert_eq!(recordings(server.sessions_dir.path()), 1);
}

#[tokio::test]
async fn past_the_sessions_quota_create_session_is_resource_exhausted() {
    // 1 byte: an empty directory is under it, the first recording puts it over.
    let server = TestServer::start_with(|c| c.sessions_max_bytes = 1).await;
    let mut client = server.client().await;
    let first = client
        .create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    // The recording's header is on disk once the session is closed (finished).
    client
        .close_session(pb::CloseSessionRequest {
            session_id: first.session_id,
        })
        .await
        .unwrap();
    let refused = client
        .create_session(pb::CreateSessionRequest::default())
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::ResourceExhausted);
    let dir = server.sessions_dir.path();
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    let message = refused.message();
    assert!(message.contains(&format!("{name:?}")), "{message}");
    assert!(message.contains("quota of 1 bytes"), "{message}");
    assert!(message.contains("--sessions-max-bytes"), "{message}");
    // The directory's full path stays in the operator log.
    assert!(!message.contains(&dir.display().to_string()), "{message}");
    assert_eq!(recordings(dir), 1);
}
