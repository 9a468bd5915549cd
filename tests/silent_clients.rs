//! Silent clients end to end (issue 16, point 3): a client that freezes without closing its
//! connection stops the arm, and the recording says why.
//!
//! - HTTP/2: the client's bytes stop at a loopback TCP proxy that stops forwarding (what a
//!   SIGSTOPped headset process or a dropped Wi-Fi looks like to the server: no FIN, no RST,
//!   unanswered keepalive pings). The keepalive closes the connection, and the arm stops.
//! - gRPC-Web over HTTP/1.1 has no pings: its Execute needs Heartbeat, and stops without one;
//!   with one at 1 Hz it runs to its end.
//! - A Stop with no session id is recorded in the file of the session whose arm it stopped.
//!
//! Figures (how long after the freeze the arm stopped) are printed, not asserted beyond a
//! generous bound that only catches "never".

mod support;

use std::{
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    time::Duration,
};

use holoplan_proto::pb;
use prost::Message;
use support::{Client, TestServer, TestSession, answer, faults::Freeze, web, within};
use tokio::time::Instant;
use tokio_stream::StreamExt;
use tonic::Code;

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

/// A slow 10 s tool rise of 10 cm from the home pose, solved in `session`.
async fn long_trajectory(client: &mut Client, session: &TestSession) -> String {
    support::solved_rise(client, session, 0.10, 10.0).await
}

async fn executing(client: &mut Client) -> bool {
    support::robot_executing(client).await
}

/// The one recording in `dir` with an Execute call, read.
fn recording_with_execute(dir: &std::path::Path) -> holoplan_recorder::Recording {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let recording = holoplan_recorder::read_session(&std::fs::read(&path).unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if recording.calls.iter().any(|c| c.rpc == "Execute") {
            found.push(recording);
        }
    }
    assert_eq!(found.len(), 1, "one recording with an Execute");
    found.pop().unwrap()
}

/// Every recording in `dir` replays OK.
async fn replays_ok(dir: &std::path::Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let shown = path.display().to_string();
        let report =
            tokio::task::spawn_blocking(move || holoplan_server::replay::replay_file(&path))
                .await
                .unwrap()
                .unwrap_or_else(|e| panic!("{shown}: {e}"));
        assert!(report.is_ok(), "{shown}: {report}");
    }
}

/// What must hold is in [`support::faults::frozen_client`] (shared with the bench).
async fn frozen(freeze: Freeze) {
    let stopped_after = tokio::time::timeout(BOUND, support::faults::frozen_client(freeze))
        .await
        .expect("the frozen-client test finished within its bound")
        .unwrap_or_else(|broken| panic!("a frozen-client promise broke: {broken}"));
    println!(
        "frozen HTTP/2 client ({freeze:?}): the arm stood still {stopped_after:?} after the freeze"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_http2_client_is_noticed_by_keepalive_and_the_arm_stops() {
    frozen(Freeze::Proxy).await;
}

/// The same with a real client process (grpcurl) frozen by SIGSTOP.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sigstopped_client_process_is_noticed_and_the_arm_stops() {
    frozen(Freeze::Sigstop).await;
}

/// Execute over gRPC-Web (HTTP/1.1), framed by hand; the whole answer once it ends.
async fn web_execute(server: &TestServer, request: &pb::ExecuteRequest) -> (usize, Code, String) {
    let http1 = web::http1();
    let url = format!("{}/holoplan.v1.HoloPlan/Execute", server.url());
    let response = web::web_call(&http1, url, request).await;
    let mut code = response
        .headers()
        .get("grpc-status")
        .map(|v| v.to_str().unwrap().to_owned());
    let mut message = response
        .headers()
        .get("grpc-message")
        .map(|v| v.to_str().unwrap().to_owned());
    let (frames, trailers) = web::web_frames(response.into_body());
    for (name, value) in trailers {
        match name.as_str() {
            "grpc-status" => code = Some(value),
            "grpc-message" => message = Some(value),
            _ => {}
        }
    }
    for frame in &frames {
        pb::ExecuteProgress::decode(frame.clone()).unwrap();
    }
    let code = Code::from_i32(code.expect("a grpc-status").parse().unwrap());
    let message = percent_decode(&message.unwrap_or_default());
    (frames.len(), code, message)
}

/// grpc-message is percent-encoded.
fn percent_decode(text: &str) -> String {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && i + 2 < bytes.len()
            && let Ok(b) = u8::from_str_radix(&text[i + 1..i + 3], 16)
        {
            out.push(b);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_grpc_web_execute_needs_heartbeats() {
    within(BOUND, async {
        let server = TestServer::start_with(|c| c.heartbeat_timeout = Duration::from_secs(1)).await;
        let mut control = server.client().await;
        let session = TestSession::seeded(&mut control, 42).await;

        // No heartbeat: stopped about a second in, the stream ends ABORTED saying why, although
        // the request did not ask for heartbeats (gRPC-Web always needs them).
        let trajectory = long_trajectory(&mut control, &session).await;
        let started = Instant::now();
        let (frames, code, message) = web_execute(&server, &session.execute(&trajectory)).await;
        let ended_after = started.elapsed();
        println!("gRPC-Web Execute without heartbeats ended after {ended_after:?}");
        assert!(frames > 0, "progress came before the stop");
        assert_eq!(code, Code::Aborted, "{message}");
        assert!(message.contains("no Heartbeat"), "{message}");
        assert!(ended_after < Duration::from_secs(8), "{ended_after:?}");
        assert!(!executing(&mut control).await);

        // With a heartbeat every 300 ms from another connection, a short motion runs to its end.
        let state = support::robot_state(&mut control).await;
        let joints = state.joints.unwrap().positions_rad;
        let solved =
            answer(control.solve_ik(session.solve(support::tool_rise(&joints, 0.03, 2.5)))).await;
        assert!(solved.valid, "{:?}", solved.validation_errors);
        let beating = Arc::new(AtomicBool::new(true));
        let beats = tokio::spawn({
            let mut client = server.client().await;
            let beating = beating.clone();
            let session_id = session.id.clone();
            async move {
                let mut sent = 0u32;
                while beating.load(Ordering::SeqCst) {
                    let answer = answer(client.heartbeat(pb::HeartbeatRequest {
                        session_id: session_id.clone(),
                    }))
                    .await;
                    assert_eq!(answer.timeout_ms, 1000);
                    sent += 1;
                    tokio::time::sleep(Duration::from_millis(300)).await;
                }
                sent
            }
        });
        let (_, code, message) =
            web_execute(&server, &session.execute(&solved.trajectory_id)).await;
        beating.store(false, Ordering::SeqCst);
        let sent = beats.await.unwrap();
        assert_eq!(code, Code::Ok, "{message}");
        assert!(sent >= 3, "{sent} heartbeats");

        control.close_session(session.close()).await.unwrap();
        let recording = recording_with_execute(server.sessions_dir.path());
        let heartbeats = recording
            .calls
            .iter()
            .filter(|c| c.rpc == "Heartbeat")
            .count();
        assert!(heartbeats >= 3, "every heartbeat is recorded: {heartbeats}");
        // The heartbeat watchdog's decision is on the tape: the replay, whose clock is not the
        // recorded one, stops the arm where the live session did and ends the same way.
        replays_ok(server.sessions_dir.path()).await;
        server.shutdown().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_without_a_session_is_recorded_in_the_executing_one() {
    within(BOUND, async {
        let server = TestServer::start().await;
        let mut control = server.client().await;
        let session = TestSession::seeded(&mut control, 43).await;
        let trajectory = long_trajectory(&mut control, &session).await;
        let mut progress = answer(control.execute(session.execute(&trajectory))).await;
        progress.next().await.unwrap().unwrap();
        // An operator's Stop from grpcurl: no session id.
        let mut operator = server.client().await;
        let stopped = answer(operator.stop(pb::StopRequest::default())).await;
        assert!(stopped.was_moving);
        let mut end = None;
        while let Some(item) = progress.next().await {
            if let Err(status) = item {
                end = Some(status);
            }
        }
        assert_eq!(end.unwrap().code(), Code::Aborted);
        control.close_session(session.close()).await.unwrap();
        let recording = recording_with_execute(server.sessions_dir.path());
        let stop = recording
            .calls
            .iter()
            .find(|c| c.rpc == "Stop")
            .expect("the Stop is in the executing session's recording");
        let request = pb::StopRequest::decode(&stop.request.data[..]).unwrap();
        assert_eq!(request.session_id, "", "recorded as it was sent");
        let response = pb::StopResponse::decode(&stop.responses[0].data[..]).unwrap();
        assert!(response.was_moving);
        server.shutdown().await;
    })
    .await;
}
