//! Fault scenarios shared by the end-to-end fault tests and the `fault_harness` bench: each
//! injects one fault family into a real server and checks the promises of issue 16 about it.
//!
//! Contract: a scenario returns `Ok` with its figures when every promise held, and `Err` with
//! the first broken one, in words. Tests unwrap (a broken promise fails them with that text);
//! the bench prints survived / not survived per family. The only timing checks are generous
//! bounds that catch "never" (a hang), not speed: figures are reported, not judged.
#![allow(dead_code, unreachable_pub)]

use std::time::Duration;

use holoplan_proto::pb;
use tokio::time::Instant;
use tokio_stream::StreamExt;
use tonic::{Code, Status};

use super::{
    Client, TestSession,
    disk::SmallDisk,
    process::{ServeProcess, Spawn},
};

/// Fails the scenario with `message` unless `condition` holds.
pub fn ensure(condition: bool, message: impl FnOnce() -> String) -> Result<(), String> {
    if condition { Ok(()) } else { Err(message()) }
}

/// How an Execute stream ended: its last progress message and its error status, if any.
#[derive(Debug, Default)]
pub struct ExecuteEnd {
    pub last: Option<pb::ExecuteProgress>,
    pub error: Option<Status>,
}

/// Reads an Execute's progress stream to its end, within `bound`.
/// The recording that `file` holds.
pub fn read_recording(file: &std::path::Path) -> Result<holoplan_recorder::Recording, String> {
    let bytes = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    holoplan_recorder::read_session(&bytes).map_err(|e| format!("{}: {e}", file.display()))
}

/// Closes `session`, then reads its recording from `file`.
pub async fn close_and_read(
    client: &mut Client,
    session: &TestSession,
    file: &std::path::Path,
) -> Result<holoplan_recorder::Recording, String> {
    client
        .close_session(session.close())
        .await
        .map_err(|e| format!("CloseSession: {e:?}"))?;
    read_recording(file)
}

pub async fn drain_execute(
    mut stream: tonic::Streaming<pb::ExecuteProgress>,
    bound: Duration,
) -> Result<ExecuteEnd, String> {
    let mut end = ExecuteEnd::default();
    tokio::time::timeout(bound, async {
        while let Some(item) = stream.next().await {
            match item {
                Ok(message) => end.last = Some(message),
                Err(status) => end.error = Some(status),
            }
        }
    })
    .await
    .map_err(|_| format!("the Execute did not end within {bound:?}"))?;
    Ok(end)
}

/// Starts an Execute and waits for its first progress message (the arm started).
pub async fn start_execute(
    client: &mut Client,
    request: pb::ExecuteRequest,
) -> Result<tonic::Streaming<pb::ExecuteProgress>, String> {
    let mut stream = client
        .execute(request)
        .await
        .map_err(|e| format!("Execute refused: {e:?}"))?
        .into_inner();
    match stream.next().await {
        Some(Ok(_)) => Ok(stream),
        other => Err(format!("Execute did not start: {other:?}")),
    }
}

/// The status an Execute is refused with (at the call or as its first item), if it is.
pub async fn execute_refusal(client: &mut Client, request: pb::ExecuteRequest) -> Option<Status> {
    match client.execute(request).await {
        Err(status) => Some(status),
        Ok(stream) => {
            let mut stream = stream.into_inner();
            let refusal = match stream.next().await {
                Some(Err(status)) => Some(status),
                _ => None,
            };
            // It started after all: do not leave the arm moving.
            if refusal.is_none() {
                let _ = client.stop(pb::StopRequest::default()).await;
            }
            refusal
        }
    }
}

/// Waits (within `bound`) until GetRobotState says the arm stands still; how long that took.
pub async fn until_still(client: &mut Client, bound: Duration) -> Result<Duration, String> {
    let since = Instant::now();
    while super::robot_executing(client).await {
        if since.elapsed() > bound {
            return Err(format!("the arm still moves {bound:?} later"));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(since.elapsed())
}

/// The recording state GetSession reports for `session`.
pub async fn recording_info(
    client: &mut Client,
    session: &TestSession,
) -> Result<pb::RecordingInfo, String> {
    let info = client
        .get_session(session.get())
        .await
        .map_err(|e| format!("GetSession failed: {e:?}"))?
        .into_inner();
    info.session
        .and_then(|s| s.recording)
        .ok_or_else(|| "GetSession has no recording state".to_owned())
}

/// What the disk-full scenario measured.
#[derive(Debug)]
pub struct DiskFullFigures {
    /// How the disk was made full.
    pub mode: super::disk::DiskMode,
    /// The failure GetSession reported.
    pub failure: String,
    /// From the disk filling up to the Execute's end.
    pub aborted_after: Duration,
    /// How far the motion had got when it was stopped.
    pub fraction: f64,
}

/// The sessions directory runs out of space while the arm moves (issue 16, point 5):
///
/// - the moving Execute ends ABORTED saying the recording failed, and the arm stands still,
///   well short of its goal;
/// - GetSession reports the recording FAILED with a reason that names no server path;
/// - Execute and CommandGripper in that session answer FAILED_PRECONDITION saying so;
/// - Stop still answers;
/// - a CreateSession meanwhile is refused RESOURCE_EXHAUSTED if at all;
/// - the server keeps serving: another session's calls answer, and once there is space again
///   a new session records, executes and closes with a complete, readable recording;
/// - the failed session's file stays readable up to the failure.
pub async fn disk_full(disk: SmallDisk) -> Result<DiskFullFigures, String> {
    const BOUND: Duration = Duration::from_secs(30);
    // The server logs into a file, as under a service manager. Its first 64 KiB are written
    // now, so that under the file-size limit the log's writes fail too (a log on the full
    // disk): a server that cannot log must still stop the arm and say why to its client.
    let log_dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let log = log_dir.path().join("serve.log");
    std::fs::write(&log, "# padding\n".repeat((64 << 10) / 10)).map_err(|e| e.to_string())?;
    // At twice real time (the simulator's time scaling): the 10 s motion takes 5 s, still room
    // for a slow machine to notice the full disk mid-way.
    let server = ServeProcess::spawn(Spawn {
        sessions_dir: Some(disk.path().to_path_buf()),
        ignore_sigxfsz: true,
        log_file: Some(log.clone()),
        args: vec!["--sim-speed".to_owned(), "2".to_owned()],
    });
    let mut client = server.client().await;
    let moving = TestSession::seeded(&mut client, 61).await;
    let bystander = TestSession::seeded(&mut client, 62).await;
    // Slow enough (10 cm over 10 s of trajectory time) that the failure certainly comes
    // mid-way.
    let trajectory = super::solved_rise(&mut client, &moving, 0.10, 10.0).await;
    // A quiet 1.5 s: the recorder writes an idle session out within a second, so the calls so
    // far are on disk before it fills (what was not yet written when it does is lost).
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let stream = start_execute(&mut client, moving.execute(&trajectory)).await?;
    tokio::time::sleep(Duration::from_millis(300)).await;

    let filled = Instant::now();
    disk.fill(server.pid());
    let end = drain_execute(stream, BOUND).await?;
    let aborted_after = filled.elapsed();
    let error = end
        .error
        .ok_or_else(|| format!("the Execute ended without an error: {:?}", end.last))?;
    ensure(error.code() == Code::Aborted, || {
        format!("the Execute ended {error:?}, not ABORTED")
    })?;
    ensure(error.message().contains("recording failed"), || {
        format!("the Execute's end does not say the recording failed: {error:?}")
    })?;
    let fraction = end.last.as_ref().map_or(0.0, |m| m.fraction);
    ensure(fraction < 0.9, || {
        format!("the arm was not stopped mid-way: {fraction}")
    })?;
    until_still(&mut client, Duration::from_secs(3)).await?;

    let info = recording_info(&mut client, &moving).await?;
    ensure(info.state() == pb::RecordingState::RecordingFailed, || {
        format!("GetSession does not report the recording failed: {info:?}")
    })?;
    ensure(!info.failure.is_empty(), || {
        "the failed recording has no reason".to_owned()
    })?;
    let failure = info.failure.clone();
    let dir = disk.path().display().to_string();
    ensure(!info.failure.contains(&dir), || {
        format!("the reason names the server's path: {:?}", info.failure)
    })?;

    let refused = execute_refusal(&mut client, moving.execute(&trajectory)).await;
    ensure(
        refused.as_ref().is_some_and(|s| {
            s.code() == Code::FailedPrecondition && s.message().contains("recording failed")
        }),
        || format!("Execute after the failure: {refused:?}"),
    )?;
    let gripper = client
        .command_gripper(pb::CommandGripperRequest {
            session_id: moving.id.clone(),
            command: Some(pb::GripperCommand { position: 0.5 }),
        })
        .await;
    ensure(
        gripper.as_ref().is_err_and(|s| {
            s.code() == Code::FailedPrecondition && s.message().contains("recording failed")
        }),
        || format!("CommandGripper after the failure: {gripper:?}"),
    )?;
    client
        .stop(pb::StopRequest {
            session_id: moving.id.clone(),
        })
        .await
        .map_err(|e| format!("Stop after the failure: {e:?}"))?;

    // The server serves on: the other session answers, full disk or not.
    client
        .get_session(bystander.get())
        .await
        .map_err(|e| format!("another session's GetSession: {e:?}"))?;
    super::solved_rise(&mut client, &bystander, 0.02, 3.0).await;
    // A CreateSession on a full disk may be refused, as out of space (RESOURCE_EXHAUSTED, like
    // the quota), not as a bug (INTERNAL), without the server's path, and leaving no file.
    let files = server.recordings().len();
    let refused = tokio::time::timeout(
        BOUND,
        client.create_session(pb::CreateSessionRequest::default()),
    )
    .await
    .map_err(|_| "CreateSession on a full disk hung".to_owned())?;
    if let Err(status) = &refused {
        ensure(
            status.code() == Code::ResourceExhausted && !status.message().contains(&dir),
            || format!("CreateSession on a full disk: {status:?}"),
        )?;
        let left = server.recordings().len();
        ensure(left == files, || {
            format!("a refused CreateSession left a file: {files} recordings, then {left}")
        })?;
    }

    // Space again: a new session records a motion and finishes its file.
    disk.free(server.pid());
    let fresh = TestSession::seeded(&mut client, 63).await;
    let short = super::solved_rise(&mut client, &fresh, 0.02, 3.0).await;
    // The stopped arm is off the trajectory's start: an approach move first.
    let request = pb::ExecuteRequest {
        approach: true,
        ..fresh.execute(&short)
    };
    let done = drain_execute(start_execute(&mut client, request).await?, BOUND).await?;
    ensure(done.error.is_none(), || {
        format!("a new session's Execute after the disk was freed: {done:?}")
    })?;
    let info = recording_info(&mut client, &fresh).await?;
    ensure(info.state() == pb::RecordingState::RecordingOk, || {
        format!("a new session's recording after the disk was freed: {info:?}")
    })?;
    let recording = close_and_read(&mut client, &fresh, &server.recording_of(&fresh.id))
        .await
        .map_err(|e| format!("the new session's recording: {e}"))?;
    ensure(recording.complete, || {
        "the new session's recording is not finished".to_owned()
    })?;

    // The failed session's file holds what was written before the failure.
    let recording = read_recording(&server.recording_of(&moving.id))
        .map_err(|e| format!("the failed session's recording is unreadable: {e}"))?;
    let rpcs: Vec<&str> = recording.calls.iter().map(|c| c.rpc.as_str()).collect();
    ensure(rpcs.starts_with(&["CreateSession", "SolveIK"]), || {
        format!("the failed session's recording lost calls written before the failure: {rpcs:?}")
    })?;
    let mode = disk.mode();
    // The server goes before the disk: a mounted directory in use does not unmount.
    drop(server);
    drop(disk);
    // A full disk fails every record after it; the log says so once per session, not once per
    // record (where the log could be written at all: not under the file-size limit).
    let log = std::fs::read_to_string(&log).map_err(|e| e.to_string())?;
    let faults_logged = log
        .lines()
        .filter(|l| l.contains("ERROR") && l.contains("recording"))
        .count();
    ensure(faults_logged <= 3, || {
        format!("{faults_logged} recording errors logged for at most 3 failed sessions:\n{log}")
    })?;
    Ok(DiskFullFigures {
        mode,
        failure,
        aborted_after,
        fraction,
    })
}

/// How the robot link breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkFault {
    /// The robot stops answering but keeps the TCP connection (and reads on): a hung
    /// controller, or a half-open link.
    HalfOpen,
    /// Nothing moves either way and nothing closes: a stalled network.
    Stall,
    /// Every connection closes, and new ones are refused until the link returns.
    Drop,
}

/// What a robot-link scenario measured.
#[derive(Debug)]
pub struct LinkFigures {
    /// From the fault to the Execute's end (UNAVAILABLE).
    pub noticed_after: Duration,
    /// From the link's return to the robot standing still.
    pub stopped_after: Duration,
}

/// Waits (within `bound`) until GetRobotState says the robot is connected.
pub async fn until_connected(client: &mut Client, bound: Duration) -> Result<(), String> {
    let since = Instant::now();
    loop {
        let state = client
            .get_robot_state(pb::GetRobotStateRequest::default())
            .await
            .map_err(|e| format!("GetRobotState: {e:?}"))?
            .into_inner()
            .state
            .unwrap_or_default();
        if state.connection == pb::ConnectionState::Connected as i32 {
            return Ok(());
        }
        if since.elapsed() > bound {
            return Err(format!(
                "the robot did not connect within {bound:?}: {state:?}"
            ));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The server (in process, driving a Kortex arm over TCP as `--robot kortex://` does) runs
/// an Execute against the project's Kortex simulator, through a [`LinkProxy`], and the link
/// breaks as `fault` says (issue 16, point 5):
///
/// - the Execute ends UNAVAILABLE, within a generous 3 s (the driver declares a silent link
///   lost after 0.6 s);
/// - the robot, which heard nothing, is still moving: its own inactivity stop is set to a
///   minute here, so that only the gateway can stop it;
/// - when the link returns, the server reconnects and tells the robot to stop (within 10 s:
///   a reconnect attempt in flight may have to time out first).
///
/// [`LinkProxy`]: super::proxy::LinkProxy
pub async fn robot_link(fault: LinkFault) -> Result<LinkFigures, String> {
    use super::proxy::{LinkMode, LinkProxy};
    use holoplan_kortex::{KortexConfig, KortexDriver, KortexSim, KortexSimConfig, RobotDriver};

    let sim = KortexSim::new(KortexSimConfig::default()).map_err(|e| e.to_string())?;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let served = super::kortex::ServedSim::serve(sim.clone(), listener);
    let sim_addr = served.addr;
    let proxy = LinkProxy::start(sim_addr).await;
    let driver = KortexDriver::new(KortexConfig {
        address: proxy.addr.to_string(),
        // The robot's own stop after a silent minute, not 2 s: only the gateway's Stop on
        // reconnect can stop it within the test's bounds.
        connection_inactivity_timeout_ms: 60_000,
        ..KortexConfig::default()
    });
    let server = super::TestServer::start_with_robot(
        |c| {
            c.robot = holoplan_server::RobotSpec::Kortex {
                host: "127.0.0.1".into(),
                port: proxy.addr.port(),
            }
        },
        std::sync::Arc::new(driver) as std::sync::Arc<dyn RobotDriver>,
    )
    .await;
    let mut client = server.client().await;
    until_connected(&mut client, Duration::from_secs(10)).await?;
    let session = TestSession::seeded(&mut client, 71).await;
    let here = client
        .get_robot_state(pb::GetRobotStateRequest::default())
        .await
        .map_err(|e| format!("GetRobotState: {e:?}"))?
        .into_inner()
        .state
        .and_then(|s| s.joints)
        .ok_or("no joints")?
        .positions_rad;
    // 10 cm over 10 s from where the arm is: it certainly still moves when the link breaks.
    let solved = client
        .solve_ik(session.solve(super::tool_rise(&here, 0.10, 10.0)))
        .await
        .map_err(|e| format!("SolveIK: {e:?}"))?
        .into_inner();
    ensure(solved.valid, || format!("{:?}", solved.validation_errors))?;
    let stream = start_execute(&mut client, session.execute(&solved.trajectory_id)).await?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let arm = sim.arm();
    ensure(arm.is_executing(), || "the robot is not moving".to_owned())?;

    match fault {
        LinkFault::HalfOpen => sim.set_responsive(false),
        LinkFault::Stall => proxy.set(LinkMode::Stalled),
        LinkFault::Drop => proxy.set(LinkMode::Cut),
    }
    let broke = Instant::now();
    let end = drain_execute(stream, Duration::from_secs(30)).await?;
    let noticed_after = broke.elapsed();
    let error = end
        .error
        .ok_or_else(|| format!("the Execute ended without an error: {:?}", end.last))?;
    ensure(error.code() == Code::Unavailable, || {
        format!("the Execute ended {error:?}, not UNAVAILABLE")
    })?;
    ensure(noticed_after < Duration::from_secs(3), || {
        format!("the Execute ended {noticed_after:?} after the link broke")
    })?;
    ensure(arm.is_executing(), || {
        "the robot stopped by itself: the test cannot tell the gateway's Stop".to_owned()
    })?;

    match fault {
        LinkFault::HalfOpen => sim.set_responsive(true),
        LinkFault::Stall | LinkFault::Drop => proxy.set(LinkMode::Forward),
    }
    let back = Instant::now();
    while arm.is_executing() {
        ensure(back.elapsed() < Duration::from_secs(10), || {
            "the robot still moves 10 s after the link returned".to_owned()
        })?;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stopped_after = back.elapsed();
    until_connected(&mut client, Duration::from_secs(10)).await?;
    server.shutdown().await;
    drop(proxy);
    let _ = served.stop().await;
    Ok(LinkFigures {
        noticed_after,
        stopped_after,
    })
}

/// How the headset of [`frozen_client`] freezes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Freeze {
    /// Its bytes stop at a stalled [`LinkProxy`] (a dead Wi-Fi: no FIN, no RST).
    ///
    /// [`LinkProxy`]: super::proxy::LinkProxy
    Proxy,
    /// The client is a real process (grpcurl streaming the Execute) frozen with SIGSTOP: its
    /// kernel still acknowledges TCP, but nothing answers HTTP/2 pings or reads the stream.
    Sigstop,
}

/// The headset's side of a frozen-client run: whatever must live until the end.
enum Headset {
    Proxied {
        _progress: tonic::Streaming<pb::ExecuteProgress>,
        proxy: super::proxy::LinkProxy,
    },
    Process {
        child: tokio::process::Child,
        /// Its output, kept open and never read again, as a frozen process leaves it.
        _output: tokio::io::Lines<tokio::io::BufReader<tokio::process::ChildStdout>>,
    },
}

impl Headset {
    /// Starts the execution through `freeze`'s kind of client; returns once it moves.
    async fn start(
        freeze: Freeze,
        addr: std::net::SocketAddr,
        request: pb::ExecuteRequest,
    ) -> Result<Self, String> {
        match freeze {
            Freeze::Proxy => {
                let proxy = super::proxy::LinkProxy::start(addr).await;
                let channel =
                    tonic::transport::Channel::from_shared(format!("http://{}", proxy.addr))
                        .unwrap()
                        .connect()
                        .await
                        .map_err(|e| format!("connecting through the proxy: {e}"))?;
                let mut headset = pb::holo_plan_client::HoloPlanClient::new(channel);
                let progress = start_execute(&mut headset, request).await?;
                Ok(Self::Proxied {
                    _progress: progress,
                    proxy,
                })
            }
            Freeze::Sigstop => {
                use tokio::io::AsyncBufReadExt;
                let venv = tokio::task::spawn_blocking(super::py_tools)
                    .await
                    .map_err(|e| e.to_string())?;
                let body = format!(
                    r#"{{"session_id": "{}", "trajectory_id": "{}", "confirm": true}}"#,
                    request.session_id, request.trajectory_id
                );
                let mut child = tokio::process::Command::new(venv.join("bin/grpcurl"))
                    .args(["-plaintext", "-d", &body, &addr.to_string()])
                    .arg("holoplan.v1.HoloPlan/Execute")
                    .stdout(std::process::Stdio::piped())
                    .stderr(std::process::Stdio::null())
                    .kill_on_drop(true)
                    .spawn()
                    .map_err(|e| format!("grpcurl does not start: {e}"))?;
                let stdout = child.stdout.take().ok_or("grpcurl has no stdout")?;
                let mut lines = tokio::io::BufReader::new(stdout).lines();
                let started = tokio::time::timeout(Duration::from_secs(30), async {
                    while let Ok(Some(line)) = lines.next_line().await {
                        if line.contains("EXECUTION_STARTED") {
                            return true;
                        }
                    }
                    false
                })
                .await;
                ensure(started == Ok(true), || {
                    "grpcurl's Execute did not start".to_owned()
                })?;
                Ok(Self::Process {
                    child,
                    _output: lines,
                })
            }
        }
    }

    /// Freezes the client.
    fn freeze(&self) -> Result<(), String> {
        match self {
            Self::Proxied { proxy, .. } => {
                proxy.set(super::proxy::LinkMode::Stalled);
                Ok(())
            }
            Self::Process { child, .. } => {
                let pid = child.id().ok_or("grpcurl already ended")?;
                let status = std::process::Command::new("kill")
                    .args(["-STOP", &pid.to_string()])
                    .status()
                    .map_err(|e| e.to_string())?;
                ensure(status.success(), || format!("kill -STOP {pid}: {status}"))
            }
        }
    }
}

/// A client freezes mid-Execute without closing its connection (a SIGSTOPped headset process,
/// a dead Wi-Fi); issue 16, point 3:
///
/// - the keepalive notices (a ping every 1 s, closed after 2 s unanswered) and the arm stops,
///   well before the trajectory's 10 s end (bound: 8 s);
/// - the session ends ABORTED, and its recording says the client went away.
///
/// Returns how long after the freeze the arm stood still.
pub async fn frozen_client(freeze: Freeze) -> Result<Duration, String> {
    let server = super::TestServer::start().await;
    let mut control = server.client().await;
    let session = TestSession::seeded(&mut control, 41).await;
    let trajectory = super::solved_rise(&mut control, &session, 0.10, 10.0).await;
    let headset = Headset::start(freeze, server.addr, session.execute(&trajectory)).await?;
    ensure(super::robot_executing(&mut control).await, || {
        "the arm is not moving".to_owned()
    })?;

    headset.freeze()?;
    let stopped_after = until_still(&mut control, Duration::from_secs(8)).await?;
    let since = Instant::now();
    while session.state(&mut control).await != pb::SessionState::SessionAborted {
        ensure(since.elapsed() < Duration::from_secs(10), || {
            "the session did not end ABORTED".to_owned()
        })?;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let file = server.recording_of(&session.id);
    let recording = close_and_read(&mut control, &session, &file).await?;
    let status = recording
        .calls
        .iter()
        .find(|c| c.rpc == "Execute")
        .and_then(|c| c.status.clone())
        .ok_or("no Execute status recorded")?;
    ensure(status.code == Code::Aborted as i32, || {
        format!("the recorded Execute ended {status:?}, not ABORTED")
    })?;
    ensure(status.message.contains("the client went away"), || {
        format!("the recording does not say why: {status:?}")
    })?;
    // The watchdog's decision is on the tape: the replay (whose client reads everything, on
    // its own clock) stops the arm at the same point and ends the same way.
    let report = tokio::task::spawn_blocking(move || holoplan_server::replay::replay_file(&file))
        .await
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("the replay failed: {e}"))?;
    ensure(report.is_ok(), || format!("the replay differs: {report}"))?;
    // A frozen process dies by SIGKILL (kill_on_drop), which needs no SIGCONT.
    drop(headset);
    server.shutdown().await;
    Ok(stopped_after)
}

/// What the kill -9 scenario measured.
#[derive(Debug)]
pub struct KillFigures {
    /// Calls answered before the kill (CreateSession included).
    pub answered: usize,
    /// Calls found in the recording, each with its status.
    pub recorded: usize,
    /// Calls answered within the last second before the kill and missing: allowed.
    pub lost_last_second: usize,
    /// Calls answered more than a second before the kill and missing: must be none.
    pub lost_older: usize,
}

/// `holoplan serve` is killed with SIGKILL while a client keeps calling (GetSession, one after
/// another, for `calls_for`); issue 16, point 7:
///
/// - the file is read by the recorder's reader and by `holoplan inspect`;
/// - every call answered more than a second before the kill is in it, with its status (the
///   recorder writes out what it holds at least once a second); only the last second may be
///   lost.
pub async fn kill9_then_read(calls_for: Duration) -> Result<KillFigures, String> {
    let mut server = ServeProcess::start();
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 52).await;
    // When each call was answered; CreateSession first.
    let mut answered_at = vec![Instant::now()];
    let started = Instant::now();
    while started.elapsed() < calls_for {
        client
            .get_session(session.get())
            .await
            .map_err(|e| format!("GetSession: {e:?}"))?;
        answered_at.push(Instant::now());
    }
    server.signal("-KILL");
    let killed = Instant::now();
    let status = server.wait().await;
    ensure(!status.success(), || format!("not killed: {status}"))?;

    let file = server.recording();
    let recording =
        read_recording(&file).map_err(|e| format!("the killed recording is unreadable: {e}"))?;
    ensure(!recording.complete, || {
        "a summary was written: it was not killed".to_owned()
    })?;
    let recorded = recording
        .calls
        .iter()
        .take_while(|c| c.status.is_some())
        .count();
    ensure(
        recording
            .calls
            .first()
            .is_some_and(|c| c.rpc == "CreateSession"),
        || "the recording lost its CreateSession".to_owned(),
    )?;
    let inspected = super::process::inspect(&file);
    ensure(inspected.contains("GetSession"), || {
        format!("holoplan inspect does not show the calls: {inspected}")
    })?;
    // Calls are recorded in the order they were answered: the missing ones are the last.
    let answered = answered_at.len();
    let missing = answered.saturating_sub(recorded);
    let older = answered_at
        .iter()
        .filter(|t| killed.duration_since(**t) > Duration::from_secs(1))
        .count();
    let lost_older = older.saturating_sub(recorded);
    Ok(KillFigures {
        answered,
        recorded,
        lost_last_second: missing - lost_older,
        lost_older,
    })
}

/// What the bad-input round measured.
#[derive(Debug, Default)]
pub struct BadInputFigures {
    /// Requests sent.
    pub tried: usize,
    /// Answered OK.
    pub accepted: usize,
    /// Refused, by code.
    pub refused: std::collections::BTreeMap<String, usize>,
    /// Calls in the session's recording once it was closed.
    pub recorded: usize,
}

/// `count` mutated requests of every request RPC (the fuzz corpus, `support::corpus`) sent
/// over a real channel, each naming a live session; issue 16, points 6 and 10:
///
/// - none is answered INTERNAL or UNKNOWN (a bug's codes, a handler's panic among them) or
///   cuts the connection;
/// - the server serves on, and the session's recording neither failed nor lost a call: it
///   closes complete, with every call that reached the session.
pub async fn bad_inputs(count: usize, seed: u64) -> Result<BadInputFigures, String> {
    use super::corpus::{Rpc, generate, with_session};

    // Low planning limits: a mutated plan within them stays cheap, one past them is refused.
    let server = super::TestServer::start_with(|c| {
        c.limits.max_candidates = 4;
        c.limits.max_iterations = 400;
    })
    .await;
    let channel = server.channel().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 91).await;
    let mut figures = BadInputFigures::default();
    for (rpc, bytes) in generate(count, seed) {
        let bytes = match rpc {
            Rpc::CreateSession => bytes,
            _ => with_session(bytes, &session.id),
        };
        let call = async {
            match rpc {
                Rpc::Execute => super::raw::server_streaming(&channel, rpc.name(), bytes)
                    .await
                    .map(|()| None),
                _ => super::raw::unary(&channel, rpc.name(), bytes)
                    .await
                    .map(Some),
            }
        };
        let answer = tokio::time::timeout(Duration::from_secs(30), call)
            .await
            .map_err(|_| format!("{} did not answer a bad input", rpc.name()))?;
        figures.tried += 1;
        match answer {
            Ok(created) => {
                figures.accepted += 1;
                // A mutated CreateSession that succeeded: close it again.
                if let (Rpc::CreateSession, Some(bytes)) = (rpc, created) {
                    use prost::Message;
                    if let Some(s) = pb::CreateSessionResponse::decode(bytes)
                        .ok()
                        .and_then(|r| r.session)
                    {
                        let _ = client
                            .close_session(pb::CloseSessionRequest {
                                session_id: s.session_id,
                            })
                            .await;
                    }
                }
            }
            Err(status) => {
                ensure(
                    !matches!(
                        status.code(),
                        Code::Internal | Code::Unknown | Code::Unavailable
                    ),
                    || format!("{} answered a bad input {status:?}", rpc.name()),
                )?;
                *figures
                    .refused
                    .entry(format!("{:?}", status.code()))
                    .or_default() += 1;
            }
        }
    }
    let _ = client.stop(pb::StopRequest::default()).await;
    let info = recording_info(&mut client, &session).await?;
    ensure(info.state() == pb::RecordingState::RecordingOk, || {
        format!("the recording after the bad inputs: {info:?}")
    })?;
    let recording =
        close_and_read(&mut client, &session, &server.recording_of(&session.id)).await?;
    ensure(recording.complete, || {
        "the recording is not finished".to_owned()
    })?;
    ensure(recording.calls.iter().all(|c| c.status.is_some()), || {
        "a recorded call lost its status".to_owned()
    })?;
    figures.recorded = recording.calls.len();
    server.shutdown().await;
    Ok(figures)
}
