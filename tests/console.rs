//! The operator console in a real browser: headless Chromium, driven by Playwright with real
//! mouse and keyboard events (tests/console/drive.mjs), against the real server on a port-0
//! loopback listener.
//!
//! The page loads from the gRPC port, plans, and a screenshot shows a candidate's colour at its
//! projected hologram; a mouse drag of that hologram is selected by the service's motion rule
//! (seen here on a WatchSelection stream of our own, not in the page); the page solves, previews
//! and executes to DONE on the simulated arm; Space interrupts a second run; and the session's
//! recording replays OK.
//!
//! `.ci/console-tools` installs Chromium and playwright-core (CI runs it); without them this
//! test fails under CI and, elsewhere, says what is missing and passes without a browser.

mod support;

use std::{path::PathBuf, process::Stdio, time::Duration};

use holoplan_proto::pb;
use support::{TestServer, answer};
use tokio::{
    io::{AsyncBufReadExt, AsyncWriteExt, BufReader},
    process::Command,
};
use tokio_stream::StreamExt;

/// The browser tools, or why there are none here: Err fails the test under CI.
fn tools_or_skip() -> Option<PathBuf> {
    match console_tools() {
        Ok(tools) => Some(tools),
        Err(why) if std::env::var_os("CI").is_none() => {
            eprintln!("SKIPPED: no browser tools here ({why}); CI runs this test");
            None
        }
        Err(why) => panic!("{why}"),
    }
}

/// The browser tools, made ready by `.ci/console-tools` (under a lock: test binaries run in
/// parallel); None, with the reason, when they cannot be.
fn console_tools() -> Result<PathBuf, String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    support::ci_tools::ready(root, "console-tools", "HOLOPLAN_CONSOLE_TOOLS")
}

struct Driver {
    child: tokio::process::Child,
    lines: tokio::io::Lines<BufReader<tokio::process::ChildStdout>>,
    stdin: tokio::process::ChildStdin,
}

impl Driver {
    fn start(tools: &std::path::Path, url: &str, extra: &[&str]) -> Self {
        let script =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/console/drive.mjs");
        let mut child = Command::new("node")
            .arg(script)
            .arg(url)
            .args(extra)
            .env("HOLOPLAN_CONSOLE_TOOLS", tools)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .expect("node runs the console driver");
        let lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let stdin = child.stdin.take().unwrap();
        Self {
            child,
            lines,
            stdin,
        }
    }

    /// The next step, which must be `want` (a failure report otherwise).
    async fn expect(&mut self, want: &str) -> serde_json::Map<String, serde_json::Value> {
        let line = tokio::time::timeout(Duration::from_secs(180), self.lines.next_line())
            .await
            .unwrap_or_else(|_| panic!("the driver said nothing for 180 s (waiting for {want})"))
            .unwrap()
            .unwrap_or_else(|| panic!("the driver ended before {want}"));
        eprintln!("console driver: {line}");
        let step: serde_json::Value = serde_json::from_str(&line)
            .unwrap_or_else(|e| panic!("not a driver step ({e}): {line}"));
        assert_eq!(step["step"], want, "the driver: {line}");
        step.as_object().cloned().unwrap_or_default()
    }

    async fn go(&mut self) {
        self.stdin.write_all(b"go\n").await.unwrap();
        self.stdin.flush().await.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_plans_drag_selects_executes_stops_and_replays() {
    let Some(tools) = tools_or_skip() else {
        return;
    };
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let mut driver = Driver::start(&tools, &format!("{}/", server.url()), &[]);

    let ready = driver.expect("ready").await;
    let session_id = ready["session_id"].as_str().unwrap().to_owned();
    // The service's own account of the selection, on a stream of the test's.
    let mut selections = answer(client.watch_selection(pb::WatchSelectionRequest {
        session_id: session_id.clone(),
    }))
    .await;
    driver.go().await;

    let invalid = driver.expect("invalid").await;
    assert_eq!(
        invalid["code"], "StreamCandidates: INVALID_ARGUMENT",
        "{invalid:?}"
    );
    assert_eq!(invalid["field"], "goal.position_m.x", "{invalid:?}");
    assert_eq!(
        invalid["marked"], true,
        "the page marks the field: {invalid:?}"
    );

    let planned = driver.expect("planned").await;
    let target = planned["target"].as_str().unwrap().to_owned();
    let pixel = driver.expect("pixel").await;
    assert_eq!(pixel["candidate_id"], target.as_str());
    driver.expect("dragged").await;
    let event = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            let event = selections.next().await.unwrap().unwrap();
            if event.kind == pb::SelectionEventKind::Selected as i32 {
                return event;
            }
        }
    })
    .await
    .expect("a SELECTED event");
    let selection = event.selection.unwrap();
    assert_eq!(
        selection.candidate_id, target,
        "the dragged candidate is the one selected"
    );
    assert_eq!(selection.source, pb::SelectionSource::HologramMotion as i32);
    assert!(
        event.moved_candidate_ids.contains(&target),
        "{:?}",
        event.moved_candidate_ids
    );
    driver.go().await;

    let executed = driver.expect("executed").await;
    assert!(executed["status"].as_str().unwrap().starts_with("DONE"));
    let stopped = driver.expect("stopped").await;
    let fraction = stopped["fraction"].as_f64().unwrap();
    assert!(fraction < 0.99, "{stopped:?}");
    let stop_log = stopped["stop_log"].as_array().unwrap();
    assert!(
        stop_log
            .iter()
            .any(|l| l.as_str().unwrap().contains("Stop (Space)")),
        "the page sent Stop for Space: {stop_log:?}"
    );
    // The arm stood still after the Stop (the page saw the execution end before this).
    let state = support::robot_state(&mut client).await;
    assert!(!state.executing, "{state:?}");
    driver.expect("done").await;
    drop(driver.stdin);
    let status = driver.child.wait().await.unwrap();
    assert!(status.success(), "the driver exited {status}");

    // The console's session replays bit for bit.
    client
        .close_session(pb::CloseSessionRequest {
            session_id: session_id.clone(),
        })
        .await
        .unwrap();
    let file = server.recording_of(&session_id);
    let report = tokio::task::spawn_blocking(move || holoplan_server::replay::replay_file(&file))
        .await
        .unwrap()
        .unwrap();
    assert!(report.is_ok(), "{report}");
    assert!(report.calls > 10, "{report}");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_asks_for_the_operator_token_and_sends_it() {
    let Some(tools) = tools_or_skip() else {
        return;
    };
    let token = "console-test-token";
    let server = TestServer::start_with(|config| config.operator_token = Some(token.into())).await;
    let mut driver = Driver::start(&tools, &format!("{}/", server.url()), &["token", token]);
    let asked = driver.expect("token").await;
    assert!(
        asked["asked"].as_str().unwrap().contains("operator token"),
        "{asked:?}"
    );
    assert_eq!(
        asked["refused"], "ClearFaults: UNAUTHENTICATED",
        "{asked:?}"
    );
    driver.expect("done").await;
    drop(driver.stdin);
    let status = driver.child.wait().await.unwrap();
    assert!(status.success(), "the driver exited {status}");
    server.shutdown().await;
}
