//! Recording faults end to end: a CreateSession refused at the session limit or over the
//! sessions directory's quota leaves no file behind, and the quota's refusal names the
//! directory (its last component only) and the quota.

mod support;

use holoplan_proto::pb;
use support::{TestServer, answer, refusal};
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
    let refused = refusal(client.create_session(pb::CreateSessionRequest::default())).await;
    assert_eq!(refused.code(), Code::ResourceExhausted);
    assert_eq!(recordings(server.sessions_dir.path()), 1);
}

#[tokio::test]
async fn past_the_sessions_quota_create_session_is_resource_exhausted() {
    // 1 byte: an empty directory is under it, the first recording puts it over.
    let server = TestServer::start_with(|c| c.sessions_max_bytes = 1).await;
    let mut client = server.client().await;
    let first = answer(client.create_session(pb::CreateSessionRequest::default()))
        .await
        .session
        .unwrap();
    // The recording's header is on disk once the session is closed (finished).
    client
        .close_session(pb::CloseSessionRequest {
            session_id: first.session_id,
        })
        .await
        .unwrap();
    let refused = refusal(client.create_session(pb::CreateSessionRequest::default())).await;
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

#[tokio::test]
async fn sessions_rotate_deletes_the_oldest_closed_recordings_only() {
    // 100 bytes: any finished recording (its schemas alone are kilobytes) is over it, a small
    // file of the operator's is not.
    let server = TestServer::start_with(|c| {
        c.sessions_max_bytes = 100;
        c.sessions_rotate = true;
    })
    .await;
    let dir = server.sessions_dir.path();
    let file = |s: &support::TestSession| dir.join(format!("session_{}.mcap", s.id));
    let mut client = server.client().await;
    let first = support::TestSession::seeded(&mut client, 1).await;
    client.close_session(first.close()).await.unwrap();
    std::fs::write(dir.join("notes.txt"), b"operator notes").unwrap();
    // The closed recording makes room for the next session; the operator's file stays.
    let second = support::TestSession::seeded(&mut client, 2).await;
    assert!(
        !file(&first).exists(),
        "the oldest closed recording was rotated out"
    );
    assert!(
        dir.join("notes.txt").exists(),
        "only recordings are rotated"
    );
    // An open session's recording is never deleted: once its first chunk is on disk (the
    // recorder flushes an idle session within a second), nothing can make room.
    tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
    let refused = refusal(client.create_session(pb::CreateSessionRequest::default())).await;
    assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
    assert!(file(&second).exists());
    client.close_session(second.close()).await.unwrap();
}
