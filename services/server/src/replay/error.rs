//! Why a replay does not run: [`ReplayError`] (the recording cannot be read or driven) and
//! [`Refusal`] (this build will not compare against it). A difference in an answer is neither:
//! it is a [`super::Mismatch`] in the report.

use std::{ops::RangeInclusive, path::PathBuf};

use holoplan_recorder::RecorderError;

use crate::robot_tape::Gap;

/// The recorder format versions this build replays (the policy is in recordings/README.md,
/// "Compatibility"): the layout it writes (3), and 2, which is 3 without executions' recorded
/// decisions (a version-2 file has none to make, and means what it meant).
pub const REPLAYABLE_FORMAT_VERSIONS: RangeInclusive<u32> = 2..=holoplan_recorder::FORMAT_VERSION;

/// Why this build refuses to replay a recording: it was made by a build whose answers this one
/// cannot be expected to reproduce, so a comparison would only report that.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// The recording's layout version is not one this build reads as recorded.
    #[error(
        "recorder format version {recorded}; this build replays format versions {}..={}",
        REPLAYABLE_FORMAT_VERSIONS.start(),
        REPLAYABLE_FORMAT_VERSIONS.end()
    )]
    FormatVersion {
        /// The recorded `format_version`.
        recorded: u32,
    },
    /// The session's robot model in this build is not the one recorded.
    #[error(
        "recorded robot model digest {recorded:?}; this build's model has digest {this_build:?}"
    )]
    RobotModel {
        /// The recorded `robot_model_digest`.
        recorded: String,
        /// The digest of the model this build gives the replayed session.
        this_build: String,
    },
}

impl Refusal {
    /// A short machine-readable name (`format_version`, `robot_model`).
    pub fn kind(&self) -> &'static str {
        match self {
            Self::FormatVersion { .. } => "format_version",
            Self::RobotModel { .. } => "robot_model",
        }
    }
}

/// Why a recording could not be replayed (a difference is not an error: see [`ReplayReport`]).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The recording does not read.
    #[error("reading the recording: {0}")]
    Read(#[from] RecorderError),
    /// No `holoplan` metadata record: nothing to configure the service from.
    #[error("the recording has no `holoplan` metadata record")]
    NoMetadata,
    /// Records were lost while recording.
    #[error("the recording lost {dropped} records while recording: not replayable")]
    Lossy {
        /// How many.
        dropped: u64,
    },
    /// The recorded effective config does not describe this server's config.
    #[error("the recorded config does not apply: {reason}")]
    Config {
        /// Why.
        reason: String,
    },
    /// A recorded request does not decode as its RPC's request type.
    #[error("call {call} {rpc}: the recorded request does not decode: {reason}")]
    BadRequest {
        /// Call number.
        call: u32,
        /// Method.
        rpc: String,
        /// The decode error.
        reason: String,
    },
    /// A call of a method this server does not have.
    #[error("call {call}: unknown method {rpc:?}")]
    UnknownRpc {
        /// Call number.
        call: u32,
        /// Method.
        rpc: String,
    },
    /// A robot feedback record does not decode.
    #[error("robot feedback {index}: {reason}")]
    BadFeedback {
        /// Index among the feedback records.
        index: usize,
        /// The decode error.
        reason: String,
    },
    /// A replayed call asked the robot for something its recording does not hold: this build
    /// drives the robot differently from the one that recorded (not a difference in an answer).
    #[error("unrecorded robot answer: {0}")]
    Unrecorded(Gap),
    /// The replay's runtime did not start.
    #[error("cannot start the replay runtime: {0}")]
    Runtime(std::io::Error),
    /// This build does not replay the recording (not a difference: see [`Refusal`]).
    #[error("refused: {0}")]
    Refused(#[from] Refusal),
    /// Re-recording (`--update`) failed.
    #[error("re-recording: {reason}")]
    Rerecord {
        /// Why.
        reason: String,
    },
}
