//! The real `holoplan serve` process under signals (issue 16, points 5 and 7):
//!
//! - SIGTERM while the arm moves: the arm is stopped first, the Execute ends ABORTED (not cut
//!   off as UNAVAILABLE), and the session's recording is finished, with that status in it.
//! - SIGKILL mid-session: the recording is readable by `holoplan inspect` and by the Python
//!   `mcap` streaming reader, and every call answered more than a second before the kill is
//!   in it (the recorder flushes an idle session every second), also when the kill comes in
//!   the middle of a stream of calls.

mod support;

use std::{process::Command, time::Duration};

use holoplan_proto::pb;
use support::{
    TestSession, answer,
    process::{ServeProcess, inspect},
    within,
};
use tokio_stream::StreamExt;
use tonic::Code;

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_while_the_arm_moves_stops_it_and_finishes_the_recording() {
    within(BOUND, async {
        let mut server = ServeProcess::start();
        let mut client = server.client().await;
        let session = TestSession::seeded(&mut client, 51).await;
        let trajectory = support::solved_rise(&mut client, &session, 0.10, 10.0).await;
        let mut progress = answer(client.execute(session.execute(&trajectory))).await;
        progress.next().await.unwrap().unwrap();

        server.signal("-TERM");
        let mut end = None;
        let mut last = None;
        while let Some(item) = progress.next().await {
            match item {
                Ok(message) => last = Some(message),
                Err(status) => end = Some(status),
            }
        }
        let end = end.expect("the Execute ends with a status");
        assert_eq!(end.code(), Code::Aborted, "{end:?}");
        let last = last.unwrap();
        assert_eq!(last.status(), pb::ExecutionStatus::ExecutionAborted);
        assert!(last.fraction < 0.9, "stopped mid-way: {}", last.fraction);
        let status = server.wait().await;
        assert!(status.success(), "{status}");

        let file = server.recording();
        let recording = holoplan_recorder::read_session(&std::fs::read(&file).unwrap()).unwrap();
        assert!(recording.complete, "the recording was finished");
        let execute = recording.calls.iter().find(|c| c.rpc == "Execute").unwrap();
        let recorded = execute.status.as_ref().expect("Execute's status recorded");
        assert_eq!(recorded.code, Code::Aborted as i32, "{recorded:?}");
        assert!(inspect(&file).contains("Execute"));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_sigkill_the_recording_is_readable_and_loses_at_most_the_last_second() {
    within(BOUND, async {
        let mut server = ServeProcess::start();
        let mut client = server.client().await;
        let session = TestSession::seeded(&mut client, 52).await;
        let mut answered = 0u32;
        for _ in 0..5 {
            client.get_session(session.get()).await.unwrap();
            answered += 1;
        }
        let plan = support::plan_simple(&mut client, &session.id, 2).await;
        assert_eq!(plan.candidates.len(), 2);
        // CreateSession, five GetSession, PlanCandidates: then a quiet 1.5 s, then the kill.
        tokio::time::sleep(Duration::from_millis(1500)).await;
        server.signal("-KILL");
        let status = server.wait().await;
        assert!(!status.success(), "killed: {status}");

        let file = server.recording();
        let recording = holoplan_recorder::read_session(&std::fs::read(&file).unwrap())
            .expect("an unfinished recording is still readable");
        assert!(!recording.complete, "no summary was written: it was killed");
        let rpcs: Vec<&str> = recording.calls.iter().map(|c| c.rpc.as_str()).collect();
        assert_eq!(rpcs.len(), 2 + answered as usize, "{rpcs:?}");
        assert_eq!(rpcs[0], "CreateSession");
        assert_eq!(rpcs.last(), Some(&"PlanCandidates"));
        for call in &recording.calls {
            assert!(call.status.is_some(), "{} lost its status", call.rpc);
        }
        assert!(inspect(&file).contains("PlanCandidates"));

        // The Python mcap streaming reader (what an analyst's notebook uses) reads it too.
        let python = support::py_tools().join("bin/python");
        // A killed file has no footer: the reader yields every whole record, then EndOfFile.
        let script = "\
import sys
from mcap.exceptions import EndOfFile
from mcap.records import Message
from mcap.stream_reader import StreamReader
n = 0
with open(sys.argv[1], 'rb') as f:
    try:
        for record in StreamReader(f).records:
            n += isinstance(record, Message)
    except EndOfFile:
        pass
print(n)
";
        let out = Command::new(python)
            .args(["-c", script])
            .arg(&file)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "the Python reader failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let messages: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
        // Each call's request, response and status at least.
        assert!(
            messages >= 3 * rpcs.len(),
            "{messages} messages for {rpcs:?}"
        );
    })
    .await;
}

/// The kill comes while a client keeps calling: nothing answered more than a second before it
/// is lost ([`support::faults::kill9_then_read`], shared with the bench).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_sigkill_mid_stream_of_calls_only_the_last_second_may_be_lost() {
    let figures = tokio::time::timeout(
        BOUND,
        support::faults::kill9_then_read(Duration::from_secs(3)),
    )
    .await
    .expect("the SIGKILL test finished within its bound")
    .unwrap_or_else(|broken| panic!("a kill -9 promise broke: {broken}"));
    println!("kill -9 mid-stream: {figures:?}");
    assert_eq!(figures.lost_older, 0, "{figures:?}");
}
