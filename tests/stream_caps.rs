//! Stream caps end to end (issue 16, point 8): at most 8 open streams of one streaming RPC per
//! session and per connection (RESOURCE_EXHAUSTED past it, recorded in the session), a closed
//! stream gives its place back, and a session's streams end, recorded, when it closes.

mod support;

use std::time::Duration;

use holoplan_proto::pb;
use support::{TestServer, TestSession, answer, refusal, within};
use tokio_stream::StreamExt;
use tonic::Code;

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

fn watch_robot(session_id: &str) -> pb::WatchRobotRequest {
    pb::WatchRobotRequest {
        session_id: session_id.to_owned(),
        max_rate_hz: 1,
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn eight_streams_per_connection_and_session_then_resource_exhausted() {
    within(BOUND, async {
        let server = TestServer::start().await;
        // One connection: its ninth WatchRobot (no session) is refused.
        let mut client = server.client().await;
        let mut open = Vec::new();
        for _ in 0..8 {
            let mut stream = answer(client.watch_robot(watch_robot(""))).await;
            stream.next().await.unwrap().unwrap();
            open.push(stream);
        }
        let refused = refusal(client.watch_robot(watch_robot(""))).await;
        assert_eq!(refused.code(), Code::ResourceExhausted);
        assert!(
            refused
                .message()
                .contains("WatchRobot streams on this connection"),
            "{}",
            refused.message()
        );
        // Another connection is counted apart; a closed stream gives its place back.
        let mut other = server.client().await;
        other.watch_robot(watch_robot("")).await.unwrap();
        drop(open.pop());
        let mut again = None;
        for _ in 0..100 {
            match client.watch_robot(watch_robot("")).await {
                Ok(stream) => {
                    again = Some(stream);
                    break;
                }
                Err(e) => {
                    assert_eq!(e.code(), Code::ResourceExhausted);
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
        }
        assert!(again.is_some(), "the dropped stream's place came back");
        drop(open);

        // One session over many connections: its ninth WatchSelection is refused, and recorded.
        let session = TestSession::seeded(&mut client, 61).await;
        let mut held = Vec::new();
        for _ in 0..8 {
            let mut c = server.client().await;
            held.push(answer(c.watch_selection(session.watch())).await);
        }
        let mut ninth = server.client().await;
        let refused = refusal(ninth.watch_selection(session.watch())).await;
        assert_eq!(refused.code(), Code::ResourceExhausted);
        assert!(
            refused
                .message()
                .contains("WatchSelection streams of this session"),
            "{}",
            refused.message()
        );

        // Closing the session ends its streams (OK), each recorded before the file is finished.
        client.close_session(session.close()).await.unwrap();
        for mut stream in held {
            while let Some(item) = stream.next().await {
                item.expect("a session's stream ends cleanly when it closes");
            }
        }
        let path = std::fs::read_dir(server.sessions_dir.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|x| x == "mcap"))
            .unwrap();
        let recording = holoplan_recorder::read_session(&std::fs::read(&path).unwrap()).unwrap();
        assert!(recording.complete);
        let watches: Vec<_> = recording
            .calls
            .iter()
            .filter(|c| c.rpc == "WatchSelection")
            .collect();
        assert_eq!(watches.len(), 9, "eight streams and the refusal");
        let codes: Vec<i32> = watches
            .iter()
            .map(|c| c.status.as_ref().expect("every stream's status").code)
            .collect();
        assert_eq!(codes.iter().filter(|&&c| c == 0).count(), 8, "{codes:?}");
        assert_eq!(
            codes
                .iter()
                .filter(|&&c| c == Code::ResourceExhausted as i32)
                .count(),
            1,
            "{codes:?}"
        );
        server.shutdown().await;
    })
    .await;
}
