//! Replay (ARCHITECTURE.md, "Recording and replay"): a recorded session's requests fed, in order, to
//! a fresh in-process service configured from the recording's metadata, each response and final
//! status compared with the recorded bytes ([`holoplan_recorder::compare_calls`]).
//!
//! Contract:
//! * The service gets the recorded effective config (limits, budgets, clock), the recorded
//!   session id (forced, so requests naming it find it) and a [`RecordedRobot`]: every driver
//!   call a replayed call makes is answered from the ones recorded for it (joints, states,
//!   motions and their progress, stops, gripper, errors), on a paused clock; no robot, real or
//!   simulated, is asked. A driver call the recording cannot answer ends the replay with
//!   [`ReplayError::Unrecorded`], naming the call.
//! * Streaming calls stay open while later calls run, as they did when recorded: before each
//!   call, every open stream is read up to the responses recorded before that call's request
//!   (by log time). A stream the client cancelled is cancelled after the same responses.
//! * The first difference ends the replay ([`ReplayMode::FirstDifference`]): later calls would
//!   only repeat its consequences. [`ReplayMode::AllDifferences`] (`holoplan replay --diff`)
//!   runs to the end and reports every differing call with its first difference.
//! * A recording this build cannot replay faithfully is refused ([`Refusal`], never a
//!   mismatch): a recorder format version outside [`REPLAYABLE_FORMAT_VERSIONS`], or a robot
//!   model whose digest differs from the recorded one (checked when CreateSession is replayed,
//!   before its answer is compared).
//! * A recording that lost records (`holoplan.fault`) is refused; one cut short by a crash
//!   replays what it holds.
//! * [`rerecord_bytes`] runs the same requests against a recording server instead (the recorded
//!   config, clock and id): what `holoplan replay --update` writes over a golden file.

pub mod batch;
mod calls;
mod error;
pub mod golden;

use std::{
    collections::BTreeMap,
    fmt,
    path::{Path, PathBuf},
    sync::Arc,
    time::Duration,
};

use holoplan_proto::pb;
use holoplan_recorder::{
    Mismatch, RecordedCall, Recording, RpcStatusRecord, SessionMetadata, compare_calls,
    read_session,
};
use prost::Message;
use prost_reflect::DescriptorPool;
use tokio_stream::StreamExt;

pub use crate::robot_tape::{Gap, RecordedRobot};

use crate::{config::Config, service::HoloPlanService, state::ServerState};
use calls::{ByteStream, Started, status_record};
pub use error::{REPLAYABLE_FORMAT_VERSIONS, Refusal, ReplayError};

/// A pause on the replay's paused clock before each call: it ends only once every other task
/// is idle (then the clock moves on by this much), so that the work a call's predecessors
/// started has done what it would.
const SETTLE: Duration = Duration::from_millis(1);

/// How long (on the replay's paused clock) a stream may stay silent before the replay gives up
/// on it: only a stream that diverged from its recording waits that long.
const STREAM_STALL: Duration = Duration::from_secs(3600);

/// How far a replay goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReplayMode {
    /// Stop at the first differing call (`holoplan replay`).
    #[default]
    FirstDifference,
    /// Run every call and report each differing one (`holoplan replay --diff`).
    AllDifferences,
}

/// The outcome of a replay.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayReport {
    /// The recorded session id.
    pub session_id: String,
    /// Calls replayed and compared.
    pub calls: usize,
    /// Responses compared.
    pub responses: usize,
    /// Robot feedback records served.
    pub robot_feedback: usize,
    /// The differing calls in call order, each with its first difference: at most one in
    /// [`ReplayMode::FirstDifference`].
    pub mismatches: Vec<Mismatch>,
}

impl ReplayReport {
    /// Whether every call reproduced its recording.
    pub fn is_ok(&self) -> bool {
        self.mismatches.is_empty()
    }

    /// The first differing call, if any.
    pub fn first_mismatch(&self) -> Option<&Mismatch> {
        self.mismatches.first()
    }
}

/// `call 7 PlanCandidates response[0]: path: expected .. got ..`.
pub fn mismatch_line(m: &Mismatch) -> String {
    format!(
        "call {} {} {}: {}",
        m.call, m.rpc, m.message_index, m.difference
    )
}

impl fmt::Display for ReplayReport {
    /// `N calls, M responses` or the first mismatch (`call 7 PlanCandidates response[0]: ...`),
    /// followed by how many more calls differ.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.mismatches.as_slice() {
            [] => write!(f, "{} calls, {} responses", self.calls, self.responses),
            [m] => f.write_str(&mismatch_line(m)),
            [m, rest @ ..] => write!(
                f,
                "{} (and {} more differing calls)",
                mismatch_line(m),
                rest.len()
            ),
        }
    }
}

/// Replays the recording in `path` up to its first difference.
pub fn replay_file(path: &Path) -> Result<ReplayReport, ReplayError> {
    replay_file_in(path, ReplayMode::FirstDifference)
}

/// Replays the recording in `path` in `mode`.
pub fn replay_file_in(path: &Path, mode: ReplayMode) -> Result<ReplayReport, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
        path: path.to_owned(),
        source,
    })?;
    replay_bytes_in(&bytes, mode)
}

/// Replays a recording from its bytes up to its first difference (see [`replay_bytes_in`]).
pub fn replay_bytes(bytes: &[u8]) -> Result<ReplayReport, ReplayError> {
    replay_bytes_in(bytes, ReplayMode::FirstDifference)
}

/// Replays a recording from its bytes in `mode`, on a runtime of its own with a paused clock
/// (do not call it from inside a runtime; use [`replay_recording_in`] there).
pub fn replay_bytes_in(bytes: &[u8], mode: ReplayMode) -> Result<ReplayReport, ReplayError> {
    let recording = read_session(bytes)?;
    paused_runtime()?.block_on(replay_recording_in(&recording, mode))
}

/// Replays `recording` up to its first difference (see [`replay_recording_in`]).
pub async fn replay_recording(recording: &Recording) -> Result<ReplayReport, ReplayError> {
    replay_recording_in(recording, ReplayMode::FirstDifference).await
}

/// Replays `recording` in `mode` on the current runtime, which should have its clock paused
/// (`tokio::time::pause`) so simulated motion takes no real time and stays reproducible.
pub async fn replay_recording_in(
    recording: &Recording,
    mode: ReplayMode,
) -> Result<ReplayReport, ReplayError> {
    run(recording, None, mode).await
}

/// Runs the recording's requests against a server recording with the recorded config, clock
/// and session id, and returns the new recording's bytes with the comparison of its responses
/// to the old ones.
pub fn rerecord_bytes(bytes: &[u8]) -> Result<(ReplayReport, Vec<u8>), ReplayError> {
    let recording = read_session(bytes)?;
    let dir = scratch_dir()?;
    // Every request runs, whatever differs: stopping at a difference would write a recording
    // cut short at it.
    let result =
        paused_runtime()?.block_on(run(&recording, Some(&dir.path), ReplayMode::AllDifferences));
    let report = result?;
    let file = holoplan_recorder::session_file_path(&dir.path, &report.session_id)?;
    let new = std::fs::read(&file).map_err(|source| ReplayError::Io { path: file, source })?;
    Ok((report, new))
}

/// Rewrites the recording in `path` with what this server answers now (`--update`).
pub fn update_file(path: &Path) -> Result<ReplayReport, ReplayError> {
    let io = |source| ReplayError::Io {
        path: path.to_owned(),
        source,
    };
    let bytes = std::fs::read(path).map_err(io)?;
    let (report, new) = rerecord_bytes(&bytes)?;
    std::fs::write(path, new).map_err(io)?;
    Ok(report)
}

/// What `holoplan inspect` prints about the recording in `path`.
pub fn inspect_file(path: &Path) -> Result<holoplan_recorder::Summary, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
        path: path.to_owned(),
        source,
    })?;
    Ok(holoplan_recorder::summarize(&read_session(&bytes)?))
}

/// A current-thread runtime whose clock starts paused.
pub fn paused_runtime() -> Result<tokio::runtime::Runtime, ReplayError> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .map_err(ReplayError::Runtime)
}

/// A directory removed on drop (the server has no tempfile dependency).
struct ScratchDir {
    path: PathBuf,
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

fn scratch_dir() -> Result<ScratchDir, ReplayError> {
    let mut name = [0u8; 8];
    getrandom::fill(&mut name).map_err(|e| ReplayError::Rerecord {
        reason: format!("OS entropy unavailable: {e}"),
    })?;
    let name: String = name.iter().map(|b| format!("{b:02x}")).collect();
    let path = std::env::temp_dir().join(format!("holoplan-replay-{name}"));
    std::fs::create_dir_all(&path).map_err(|source| ReplayError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(ScratchDir { path })
}

/// The service's config from the recorded effective config: every recorded field over this
/// server's defaults (a field the recording predates keeps its default).
pub fn recorded_config(metadata: &SessionMetadata) -> Result<Config, ReplayError> {
    let bad = |e: &dyn fmt::Display| ReplayError::Config {
        reason: e.to_string(),
    };
    let recorded = metadata.effective_config_json()?;
    let serde_json::Value::Object(recorded) = recorded else {
        return Err(bad(&"the effective config is not a JSON object"));
    };
    let defaults = Config::new(
        std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        PathBuf::new(),
    );
    let mut merged = serde_json::to_value(&defaults).map_err(|e| bad(&e))?;
    if let serde_json::Value::Object(fields) = &mut merged {
        fields.extend(recorded);
    }
    serde_json::from_value(merged).map_err(|e| bad(&e))
}

fn feedback(recording: &Recording) -> Result<Vec<(pb::RobotFeedback, u64)>, ReplayError> {
    recording
        .robot_feedback
        .iter()
        .enumerate()
        .map(|(index, m)| {
            pb::RobotFeedback::decode(m.data.as_slice())
                .map(|f| (f, m.log_time_ns))
                .map_err(|e| ReplayError::BadFeedback {
                    index,
                    reason: e.to_string(),
                })
        })
        .collect()
}

/// A streaming call being read.
struct OpenStream<'a> {
    expected: &'a RecordedCall,
    stream: Option<ByteStream>,
    got: Vec<Vec<u8>>,
    status: Option<RpcStatusRecord>,
}

impl OpenStream<'_> {
    /// Reads one item (or the end); a stall on the paused clock ends the stream.
    async fn next(&mut self) {
        let Some(stream) = &mut self.stream else {
            return;
        };
        match tokio::time::timeout(STREAM_STALL, stream.next()).await {
            Ok(Some(Ok(item))) => self.got.push(item),
            Ok(Some(Err(status))) => self.status = Some(status_record(Some(&status))),
            Ok(None) => self.status = Some(RpcStatusRecord::ok()),
            Err(_) => {
                self.status = Some(RpcStatusRecord {
                    code: tonic::Code::DeadlineExceeded as i32,
                    message: format!(
                        "replay: the stream sent nothing for {} s",
                        STREAM_STALL.as_secs()
                    ),
                    details: Vec::new(),
                })
            }
        }
        if self.status.is_some() {
            self.stream = None;
        }
    }

    /// The end of the stream if it is already there, without letting the paused clock move
    /// (simulated motion would advance with it).
    async fn try_end(&mut self) {
        self.take_ready().await;
    }

    /// Takes the next item (or the end) if the stream has already sent it, without letting the
    /// paused clock move; whether there was one.
    async fn take_ready(&mut self) -> bool {
        for _ in 0..8 {
            tokio::task::yield_now().await;
            let Some(stream) = &mut self.stream else {
                return false;
            };
            let polled =
                std::future::poll_fn(|cx| std::task::Poll::Ready(stream.as_mut().poll_next(cx)))
                    .await;
            match polled {
                std::task::Poll::Pending => continue,
                std::task::Poll::Ready(Some(Ok(item))) => self.got.push(item),
                std::task::Poll::Ready(Some(Err(status))) => {
                    self.status = Some(status_record(Some(&status)));
                }
                std::task::Poll::Ready(None) => self.status = Some(RpcStatusRecord::ok()),
            }
            if self.status.is_some() {
                self.stream = None;
            }
            return true;
        }
        false
    }

    /// Whether only calls make this stream send (WatchSelection: a selection, a new plan), never
    /// time. Before a call, such a stream is given only what it has already sent: its recording
    /// may log an item that the coming call itself caused before that call's own records (a
    /// call's effective request is logged when it ends, and a new plan clears the selection
    /// before), and waiting for it would wait forever.
    fn event_driven(&self) -> bool {
        self.expected.rpc == "WatchSelection"
    }

    /// Reads the responses recorded before `until_ns` (all of them and the end when None).
    async fn advance(&mut self, until_ns: Option<u64>) {
        let target = match until_ns {
            Some(t) => self
                .expected
                .responses
                .iter()
                .filter(|r| r.log_time_ns < t)
                .count(),
            None => self.expected.responses.len(),
        };
        while self.status.is_none() && self.got.len() < target {
            if until_ns.is_some() && self.event_driven() {
                if !self.take_ready().await {
                    break;
                }
            } else {
                self.next().await;
            }
        }
        if self.status.is_some() || self.got.len() < self.expected.responses.len() {
            return;
        }
        let cancelled = tonic::Code::Cancelled as i32;
        match &self.expected.status {
            // The client went away after these responses: its cancel is an input, replayed.
            Some(s) if s.code == cancelled => {
                self.stream = None;
                self.status = Some(s.clone());
            }
            _ if until_ns.is_some() => self.try_end().await,
            // Cut short by a crash: compare what was recorded (compare_calls ignores the status).
            None => {
                self.stream = None;
                self.status = Some(RpcStatusRecord::ok());
            }
            Some(_) => {
                self.next().await;
                if self.status.is_none() {
                    // One response more than recorded: the count comparison reports it.
                    self.stream = None;
                    self.status = self.expected.status.clone();
                }
            }
        }
    }
}

/// Counts what was compared and keeps the differences; holds the descriptor pools of the
/// response types (each schema record carries only its own type's files).
struct Tally<'a> {
    recording: &'a Recording,
    mode: ReplayMode,
    pools: BTreeMap<String, DescriptorPool>,
    calls: usize,
    responses: usize,
    mismatches: Vec<Mismatch>,
}

/// Whether the replay goes on after a comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Next {
    Continue,
    Stop,
}

impl Tally<'_> {
    /// Compares one call; a difference stops the replay in [`ReplayMode::FirstDifference`].
    fn compare(
        &mut self,
        expected: &RecordedCall,
        responses: &[Vec<u8>],
        status: &RpcStatusRecord,
    ) -> Result<Next, ReplayError> {
        let message_type = expected
            .responses
            .first()
            .map_or(expected.request.message_type.as_str(), |r| {
                r.message_type.as_str()
            });
        if !self.pools.contains_key(message_type) {
            let pool = self.recording.pool_for(message_type)?;
            self.pools.insert(message_type.to_owned(), pool);
        }
        let Some(pool) = self.pools.get(message_type) else {
            return Ok(Next::Continue);
        };
        if let Err(m) = compare_calls(pool, expected, responses, status) {
            self.mismatches.push(m);
            return Ok(match self.mode {
                ReplayMode::FirstDifference => Next::Stop,
                ReplayMode::AllDifferences => {
                    self.calls += 1;
                    Next::Continue
                }
            });
        }
        self.calls += 1;
        self.responses += expected.responses.len();
        Ok(Next::Continue)
    }
}

async fn run(
    recording: &Recording,
    record_into: Option<&Path>,
    mode: ReplayMode,
) -> Result<ReplayReport, ReplayError> {
    let metadata = recording.metadata.as_ref().ok_or(ReplayError::NoMetadata)?;
    if !REPLAYABLE_FORMAT_VERSIONS.contains(&metadata.format_version) {
        return Err(Refusal::FormatVersion {
            recorded: metadata.format_version,
        }
        .into());
    }
    let dropped = recording.dropped_records();
    if dropped > 0 {
        return Err(ReplayError::Lossy { dropped });
    }
    let mut config = recorded_config(metadata)?;
    config.forced_session_id = Some(metadata.session_id.clone());
    // A replay feeds calls at its own pace, not the recorded one: a recorded execution's
    // heartbeats are replayed as calls, but their absence in between must not stop the arm.
    config.heartbeats_enforced = false;
    match record_into {
        Some(dir) => {
            config.record_sessions = true;
            config.sessions_dir = dir.to_owned();
        }
        None => config.record_sessions = false,
    }
    let robot = Arc::new(
        RecordedRobot::new(&feedback(recording)?)
            .map_err(|(index, reason)| ReplayError::BadFeedback { index, reason })?,
    );
    let state = Arc::new(ServerState::replaying(config, robot.clone()));
    let service = HoloPlanService::new(state.clone());
    let mut report = ReplayReport {
        session_id: metadata.session_id.clone(),
        calls: 0,
        responses: 0,
        robot_feedback: recording.robot_feedback.len(),
        mismatches: Vec::new(),
    };
    if recording.calls.is_empty() {
        return Ok(report);
    }
    let mut tally = Tally {
        recording,
        mode,
        pools: BTreeMap::new(),
        calls: 0,
        responses: 0,
        mismatches: Vec::new(),
    };
    let outcome = feed(recording, metadata, &state, &service, &robot, &mut tally).await;
    report.calls = tally.calls;
    report.responses = tally.responses;
    // Streams end in their own order: report the differing calls in call order.
    tally.mismatches.sort_by_key(|m| m.call);
    report.mismatches = tally.mismatches;
    // The session's recording (when re-recording) is finished whatever the outcome.
    if let Ok(handle) = state.sessions.remove(&metadata.session_id) {
        let session = handle.lock().await;
        if let Some(recording) = &session.recording {
            recording.finish().map_err(|e| ReplayError::Rerecord {
                reason: e.to_string(),
            })?;
        }
    }
    // A driver call the recording could not answer explains any difference it caused.
    if let Some(gap) = robot.gap() {
        return Err(ReplayError::Unrecorded(gap));
    }
    outcome?;
    Ok(report)
}

/// Refuses the replay when the session the replayed CreateSession opened plans with another
/// robot model than the recorded one (this build's built-in model changed, say): every answer
/// would differ for that reason alone.
async fn check_robot_model(
    state: &ServerState,
    metadata: &SessionMetadata,
) -> Result<(), ReplayError> {
    // No session: CreateSession failed, and comparing its answer reports that.
    let Ok(handle) = state.sessions.get(&metadata.session_id) else {
        return Ok(());
    };
    let this_build = handle.lock().await.spec.model.digest_hex().to_owned();
    if this_build == metadata.robot_model_digest {
        return Ok(());
    }
    Err(Refusal::RobotModel {
        recorded: metadata.robot_model_digest.clone(),
        this_build,
    }
    .into())
}

async fn feed(
    recording: &Recording,
    metadata: &SessionMetadata,
    state: &ServerState,
    service: &HoloPlanService,
    robot: &RecordedRobot,
    tally: &mut Tally<'_>,
) -> Result<(), ReplayError> {
    let mut open: Vec<OpenStream<'_>> = Vec::new();
    let calls = &recording.calls;
    for (i, expected) in calls.iter().enumerate() {
        let next_request_ns = calls.get(i + 1).map(|c| c.request.log_time_ns);
        for stream in &mut open {
            stream.advance(Some(expected.request.log_time_ns)).await;
        }
        if close_finished(&mut open, tally)? == Next::Stop {
            return Ok(());
        }
        // What the robot reported before this call has reached the executions, and they have
        // acted on it (a session ABORTED, a motion ended), as they had when the call came:
        // after a wait for late events, every task runs until idle before the (paused) clock
        // moves on. (No wait, no pause: the clock is where the recording's pace put it.)
        if robot.delivered_before(expected.request.log_time_ns).await {
            tokio::time::sleep(SETTLE).await;
        }
        // Until the call has been made, only what was recorded before it happens (a first
        // call, too): an execution that set its session's final state after this call was
        // recorded must not do so while the call reads the session.
        robot.release_until(expected.request.log_time_ns);
        // The call's driver calls (and those of the work it spawns) are answered from its own
        // recorded ones, whatever other call runs meanwhile.
        let started = crate::robot_tape::replaying(
            expected.call,
            calls::start(
                service,
                expected.call,
                &expected.rpc,
                &expected.request.data,
            ),
        )
        .await?;
        // The call has been made (a unary one answered, a stream set up): what was recorded
        // before the next call may happen from now on (progress, an execution's end).
        robot.release_until(next_request_ns.unwrap_or(u64::MAX));
        if expected.rpc == "CreateSession" {
            check_robot_model(state, metadata).await?;
        }
        let (responses, status) = match started {
            Started::Unary(Ok(response)) => (vec![response], RpcStatusRecord::ok()),
            Started::Unary(Err(status)) | Started::Stream(Err(status)) => {
                (Vec::new(), status_record(Some(&status)))
            }
            Started::Stream(Ok(stream)) => {
                let mut stream = OpenStream {
                    expected,
                    stream: Some(stream),
                    got: Vec::new(),
                    status: None,
                };
                // A streamed plan is read to its end at once: it holds its session's lock all
                // along, so no call of the session came in between, and what it causes (a new
                // plan clears the selection, which watchers hear) is there for the next call.
                let until = (expected.rpc != "StreamCandidates").then_some(next_request_ns);
                stream.advance(until.flatten()).await;
                open.push(stream);
                if close_finished(&mut open, tally)? == Next::Stop {
                    return Ok(());
                }
                continue;
            }
        };
        if tally.compare(expected, &responses, &status)? == Next::Stop {
            return Ok(());
        }
    }
    for stream in &mut open {
        stream.advance(None).await;
    }
    close_finished(&mut open, tally).map(|_| ())
}

/// Compares and drops the streams that ended (in the first-difference mode, the first
/// difference ends the replay).
fn close_finished(
    open: &mut Vec<OpenStream<'_>>,
    tally: &mut Tally<'_>,
) -> Result<Next, ReplayError> {
    let mut i = 0;
    while i < open.len() {
        let stream = &open[i];
        let Some(status) = &stream.status else {
            i += 1;
            continue;
        };
        let next = tally.compare(stream.expected, &stream.got, status)?;
        open.remove(i);
        if next == Next::Stop {
            return Ok(next);
        }
    }
    Ok(Next::Continue)
}
