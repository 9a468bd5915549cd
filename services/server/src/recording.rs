//! Recording a session to MCAP (ARCHITECTURE.md, "Recording and replay").
//!
//! Each session owns a [`SessionRecording`]: a threaded recorder writing
//! `<sessions dir>/session_<id>.mcap`. Every call records its *effective* request (server-filled
//! seeds and budgets included) when it is answered, then its responses, then exactly one status
//! record (code 0 for success), all under the call's sequence number in the session. Recording
//! never blocks a call: records go to the recorder thread through a bounded queue, and a full
//! queue or a write error is kept as a fault that the session reports, never ignored.

use std::{
    fmt,
    path::PathBuf,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, AtomicU64, Ordering},
    },
};

use holoplan_proto::pb;
use holoplan_recorder::{
    Recorder, RecorderHandle, RecorderOptions, RpcStatusRecord, SessionMetadata, SessionSchemas,
    WriterOptions,
};
use prost::Message;
use tonic::Status;

use crate::{
    config::{Config, RecordClock},
    error::ServiceError,
};

pub(crate) mod foxglove;

/// The recording format version written into the metadata.
pub(crate) const FORMAT_VERSION: u32 = holoplan_recorder::FORMAT_VERSION;

/// A session's recording.
pub(crate) struct SessionRecording {
    handle: RecorderHandle,
    recorder: Arc<Mutex<Option<Recorder>>>,
    path: PathBuf,
    clock: RecordClock,
    logical_ns: Arc<AtomicU64>,
    fault_log: FaultLog,
}

/// Logs a session's recording fault once: after a full disk every record of the session fails
/// the same way, and a line per record would only fill the log (which may be on that disk).
/// The later failures go to the debug level; the session reports the fault in any case.
#[derive(Debug, Clone, Default)]
struct FaultLog(Arc<AtomicBool>);

impl FaultLog {
    fn report(&self, what: fmt::Arguments<'_>, error: &dyn fmt::Display) {
        if self.0.swap(true, Ordering::Relaxed) {
            tracing::debug!("{what}: {error}");
        } else {
            tracing::error!(
                "{what}: {error} (logged once per session; its later records fail too)"
            );
        }
    }
}

impl fmt::Debug for SessionRecording {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SessionRecording")
            .field("path", &self.path)
            .field("clock", &self.clock)
            .finish_non_exhaustive()
    }
}

/// The recorder's identification of this server build.
pub(crate) fn server_version() -> String {
    format!("holoplan {}", env!("CARGO_PKG_VERSION"))
}

/// The git commit this server was built from (`unknown` outside a checkout).
pub(crate) fn git_commit() -> &'static str {
    env!("HOLOPLAN_GIT_COMMIT")
}

impl SessionRecording {
    /// Starts recording session `session_id` into the configured sessions directory.
    pub(crate) fn start(
        config: &Config,
        session_id: &str,
        session_seed: u64,
        robot_model_digest: &str,
    ) -> Result<Self, ServiceError> {
        let internal = |e: &dyn fmt::Display| {
            ServiceError::Internal(format!("cannot start the session recording: {e}"))
        };
        std::fs::create_dir_all(&config.sessions_dir).map_err(|e| internal(&e))?;
        let metadata = SessionMetadata {
            server_version: server_version(),
            git_commit: git_commit().to_owned(),
            effective_config: serde_json::to_string(config).map_err(|e| internal(&e))?,
            session_seed,
            robot_model_digest: robot_model_digest.to_owned(),
            session_id: session_id.to_owned(),
            format_version: FORMAT_VERSION,
        };
        let options = RecorderOptions {
            writer: if config.record_clock == RecordClock::Logical {
                WriterOptions::golden()
            } else {
                WriterOptions::default()
            },
            idle_flush: match config.record_clock {
                RecordClock::Wall => RecorderOptions::default().idle_flush,
                // Timing-dependent chunk boundaries would break byte-identical files.
                RecordClock::Logical => None,
            },
            ..RecorderOptions::default()
        };
        let schemas = SessionSchemas::holoplan_v1(pb::FILE_DESCRIPTOR_SET);
        let (recorder, path) =
            Recorder::create_in_dir(&config.sessions_dir, &schemas, &metadata, options).map_err(
                |e| {
                    // A full disk is the operator's to fix (RESOURCE_EXHAUSTED, like the quota),
                    // not a bug; the directory is named by its last component only.
                    if e.is_out_of_space() {
                        tracing::error!(dir = %config.sessions_dir.display(), "{e}");
                        ServiceError::SessionsDiskFull {
                            dir: config.sessions_dir.file_name().map_or_else(
                                || ".".to_owned(),
                                |n| n.to_string_lossy().into_owned(),
                            ),
                            reason: e.to_string(),
                        }
                    } else {
                        internal(&e)
                    }
                },
            )?;
        Ok(Self {
            handle: recorder.handle(),
            recorder: Arc::new(Mutex::new(Some(recorder))),
            path,
            clock: config.record_clock,
            logical_ns: Arc::new(AtomicU64::new(0)),
            fault_log: FaultLog::default(),
        })
    }

    /// A handle that streams can keep after the session lock is released.
    pub(crate) fn call(&self, call: u64, rpc: &'static str) -> CallRecorder {
        CallRecorder {
            handle: self.handle.clone(),
            clock: self.clock,
            logical_ns: self.logical_ns.clone(),
            call: u32::try_from(call).unwrap_or(u32::MAX),
            rpc,
            fault_log: self.fault_log.clone(),
        }
    }

    fn now_ns(&self) -> u64 {
        match self.clock {
            RecordClock::Logical => self.logical_ns.fetch_add(1_000_000, Ordering::Relaxed),
            RecordClock::Wall => wall_clock_ns(),
        }
    }

    /// Records the Foxglove picture of the session's planning state on `/foxglove/scene`: the
    /// scene, the plan's candidate paths and the selected one (see [`foxglove::scene_update`]).
    /// Call it after UpdateScene, PlanCandidates and SelectPath.
    pub(crate) fn foxglove_scene(
        &self,
        scene: &holoplan_planner::scene::Scene,
        candidates: &[crate::stored::StoredCandidate],
        selected: Option<&str>,
    ) {
        let t = self.now_ns();
        let update = foxglove::scene_update(t, scene, candidates, selected);
        if let Err(e) = self.handle.record_foxglove_scene(t, update) {
            self.fault_log
                .report(format_args!("recording the Foxglove scene"), &e);
        }
    }

    /// Records a calibration as the transform `world -> base_link` on `/foxglove/tf`.
    pub(crate) fn foxglove_calibration(&self, base_from_world: &holoplan_planner::math::Pose) {
        let t = self.now_ns();
        let transform = foxglove::calibration_transform(t, base_from_world);
        if let Err(e) = self.handle.record_foxglove_tf(t, transform) {
            self.fault_log
                .report(format_args!("recording the Foxglove transform"), &e);
        }
    }

    /// Records the tool's motion along a solved trajectory on `/foxglove/tf`: one transform
    /// `base_link -> tool_frame` per point (FK of its joints), stamped now plus its time from
    /// start, so Foxglove plays the planned motion.
    pub(crate) fn foxglove_tool_path(
        &self,
        model: &holoplan_planner::model::RobotModel,
        trajectory: &pb::JointTrajectory,
    ) {
        let t = self.now_ns();
        for point in &trajectory.points {
            let offset_ns = (point.time_from_start_s.max(0.0) * 1e9) as u64;
            let transform = foxglove::tool_transform(
                t.saturating_add(offset_ns),
                &model.tool_pose(&point.positions_rad),
            );
            if let Err(e) = self.handle.record_foxglove_tf(t, transform) {
                self.fault_log
                    .report(format_args!("recording the Foxglove transform"), &e);
                return;
            }
        }
    }

    /// A fault of the recording (queue full, disk full), if any.
    pub(crate) fn fault(&self) -> Option<String> {
        self.handle.fault().map(|f| f.to_string())
    }

    /// Finishes the file (idempotent).
    pub(crate) fn finish(&self) -> Result<(), ServiceError> {
        self.finish_handle().finish()
    }

    /// Something that finishes the file after the session is released.
    pub(crate) fn finish_handle(&self) -> RecordingFinisher {
        RecordingFinisher {
            recorder: self.recorder.clone(),
            path: self.path.clone(),
        }
    }
}

impl Drop for SessionRecording {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::error!("{e}");
        }
    }
}

/// Finishes a session's recording file.
#[derive(Clone)]
pub(crate) struct RecordingFinisher {
    recorder: Arc<Mutex<Option<Recorder>>>,
    path: PathBuf,
}

impl fmt::Debug for RecordingFinisher {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RecordingFinisher")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl RecordingFinisher {
    /// Finishes the file (idempotent): every queued record is written, then the summary, and
    /// the file is synced to disk.
    pub(crate) fn finish(&self) -> Result<(), ServiceError> {
        let recorder = self
            .recorder
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
        let Some(recorder) = recorder else {
            return Ok(());
        };
        let failed = |e: &dyn fmt::Display| {
            // The path is for the operator log only: no file path reaches a client.
            tracing::error!(path = %self.path.display(), "finishing a session recording: {e}");
            ServiceError::Internal(format!("finishing the session recording: {e}"))
        };
        let file = recorder.finish().map_err(|e| failed(&e))?;
        // On disk before the session counts as closed: a power cut after CloseSession (or
        // SIGTERM) must not lose the recording.
        let file = file.into_inner().map_err(|e| failed(&e.into_error()))?;
        file.sync_all().map_err(|e| failed(&e))
    }
}

/// Records one call: its request, its responses, its status.
#[derive(Debug, Clone)]
pub(crate) struct CallRecorder {
    handle: RecorderHandle,
    clock: RecordClock,
    logical_ns: Arc<AtomicU64>,
    call: u32,
    rpc: &'static str,
    fault_log: FaultLog,
}

impl CallRecorder {
    /// A fault of the recording this call writes to (queue full, disk full, finished), if any:
    /// records of this call may be lost from then on.
    pub(crate) fn fault(&self) -> Option<String> {
        self.handle.fault().map(|f| f.to_string())
    }

    fn now_ns(&self) -> u64 {
        match self.clock {
            RecordClock::Logical => self.logical_ns.fetch_add(1_000_000, Ordering::Relaxed),
            RecordClock::Wall => wall_clock_ns(),
        }
    }

    fn report(&self, result: Result<(), holoplan_recorder::RecorderError>) {
        if let Err(e) = result {
            self.fault_log.report(
                format_args!("recording call {} ({})", self.call, self.rpc),
                &e,
            );
        }
    }

    /// Records the effective request.
    pub(crate) fn request(&self, request: &impl Message) {
        let t = self.now_ns();
        self.report(self.handle.record_call_request(
            t,
            self.call,
            self.rpc,
            request.encode_to_vec(),
        ));
    }

    /// Records one response.
    pub(crate) fn response(&self, response: &impl Message) {
        let t = self.now_ns();
        self.report(self.handle.record_call_response(
            t,
            self.call,
            self.rpc,
            response.encode_to_vec(),
        ));
    }

    /// Records the final status (OK when `status` is None).
    pub(crate) fn status(&self, status: Option<&Status>) {
        let record = status_record(status);
        let t = self.now_ns();
        self.report(
            self.handle
                .record_call_status(t, self.call, self.rpc, record),
        );
    }

    /// Records one driver call made for this call (see [`crate::robot_tape`]).
    pub(crate) fn robot_feedback(&self, mut feedback: pb::RobotFeedback) {
        feedback.call = self.call;
        let t = self.now_ns();
        self.report(
            self.handle
                .record_robot_feedback(t, self.call, feedback.encode_to_vec()),
        );
    }
}

/// The recorded form of a final status (OK when `status` is None).
pub(crate) fn status_record(status: Option<&Status>) -> RpcStatusRecord {
    match status {
        None => RpcStatusRecord::ok(),
        Some(s) => RpcStatusRecord {
            code: s.code() as i32,
            message: s.message().to_owned(),
            details: s.details().to_vec(),
        },
    }
}

/// The wall clock, for log times of a live session and for the timing channel.
#[expect(
    clippy::disallowed_methods,
    clippy::disallowed_types,
    reason = "the one wall-clock adapter: log times of live recordings; never reaches a response"
)]
fn wall_clock_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
