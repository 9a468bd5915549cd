//! The recorder's one error type. Variants name what failed (topic, call, key) so the server and
//! replay can report it precisely.

/// Everything that can go wrong writing, reading or comparing a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The MCAP library refused a write or a read.
    #[error("mcap: {}", error_chain(.0))]
    Mcap(#[from] mcap::McapError),
    /// The underlying file or stream failed (a full disk arrives here).
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// The caller's FileDescriptorSet (or a schema's data) does not decode.
    #[error("descriptor set does not decode: {reason}")]
    BadDescriptorSet {
        /// The decoder's message.
        reason: String,
    },
    /// A message type the recording contract needs is not in the descriptor set.
    #[error("message type `{name}` is not in the descriptor set")]
    UnknownMessageType {
        /// Fully qualified message name.
        name: String,
    },
    /// A contract message (RpcStatus, CallTiming) lacks a field the recorder encodes.
    #[error("`{message_type}` field {number} must be `{expected}`")]
    SchemaContract {
        /// Fully qualified message name.
        message_type: String,
        /// Field number.
        number: u32,
        /// The field the recorder expects there (name and type).
        expected: &'static str,
    },
    /// The service has no such method.
    #[error("service `{service}` has no method `{rpc}`")]
    UnknownRpc {
        /// Fully qualified service name.
        service: String,
        /// Method name.
        rpc: String,
    },
    /// A session id that cannot name a file (only ASCII letters, digits, `-` and `_`).
    #[error(
        "session id `{session_id}` may only hold ASCII letters, digits, `-` and `_` (1 to 128)"
    )]
    InvalidSessionId {
        /// The refused id.
        session_id: String,
    },
    /// The bytes do not start with the MCAP magic.
    #[error("not an MCAP file (bad magic)")]
    NotMcap,
    /// A complete file (footer and end magic present) failed to read.
    #[error("corrupt recording: {reason}")]
    Corrupt {
        /// The reader's message.
        reason: String,
    },
    /// The `holoplan` metadata record lacks a key.
    #[error("metadata `{key}` is missing")]
    MissingMetadata {
        /// The missing key.
        key: &'static str,
    },
    /// A `holoplan` metadata value does not parse.
    #[error("metadata `{key}` = `{value}`: {reason}")]
    BadMetadata {
        /// The key.
        key: &'static str,
        /// Its value as recorded.
        value: String,
        /// Why it was refused.
        reason: String,
    },
    /// A recorded channel's message or schema encoding is not protobuf.
    #[error("topic `{topic}`: {what} encoding `{encoding}` is not `protobuf`")]
    UnsupportedEncoding {
        /// The channel's topic.
        topic: String,
        /// `message` or `schema`.
        what: &'static str,
        /// The encoding found.
        encoding: String,
    },
    /// A message refers to a channel the file never defined.
    #[error("message on unknown channel id {channel_id}")]
    UnknownChannel {
        /// The channel id.
        channel_id: u16,
    },
    /// A recorded call has a second request.
    #[error("call {call} ({rpc}) has two requests")]
    DuplicateRequest {
        /// Call number.
        call: u32,
        /// Method name.
        rpc: String,
    },
    /// A recorded call has a second status.
    #[error("call {call} ({rpc}) has two statuses")]
    DuplicateStatus {
        /// Call number.
        call: u32,
        /// Method name.
        rpc: String,
    },
    /// A response or status whose call has no request.
    #[error("call {call} ({rpc}) has a {kind} but no request")]
    OrphanRecord {
        /// Call number.
        call: u32,
        /// Method name.
        rpc: String,
        /// `response` or `status`.
        kind: &'static str,
    },
    /// One call number recorded under two methods.
    #[error("call {call} recorded as both `{first}` and `{second}`")]
    RpcConflict {
        /// Call number.
        call: u32,
        /// The method seen first.
        first: String,
        /// The other method.
        second: String,
    },
    /// A record the recorder decodes itself (status, timing) does not decode.
    #[error("topic `{topic}` record {sequence}: {reason}")]
    BadRecord {
        /// The topic.
        topic: String,
        /// The record's MCAP sequence.
        sequence: u32,
        /// The decoder's message.
        reason: String,
    },
    /// The recording queue was full: the record was dropped and the recording is incomplete.
    #[error("recorder queue full ({capacity} records): {dropped} records dropped so far")]
    QueueFull {
        /// Queue capacity.
        capacity: usize,
        /// Records dropped in this session so far.
        dropped: u64,
    },
    /// The recorder stopped earlier (I/O error, full queue or finished); nothing more is written.
    #[error("recorder faulted: {fault}")]
    Faulted {
        /// What stopped it first.
        fault: RecorderFault,
    },
}

impl RecorderError {
    /// Whether the file system ran out of room for the recording (no space, the process's
    /// file-size limit, a disk quota), anywhere in the error's sources: the operator's
    /// problem to solve, not a bug.
    pub fn is_out_of_space(&self) -> bool {
        let mut next: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(error) = next {
            if let Some(io) = error.downcast_ref::<std::io::Error>()
                && matches!(
                    io.kind(),
                    std::io::ErrorKind::StorageFull
                        | std::io::ErrorKind::FileTooLarge
                        | std::io::ErrorKind::QuotaExceeded
                )
            {
                return true;
            }
            next = error.source();
        }
        false
    }
}

/// An error with its sources (mcap's I/O error keeps the OS error only as its source), each
/// said once: a source whose text the chain already holds (an error that prints its sources in
/// its own text, as [`RecorderError::Mcap`] does) adds nothing.
pub(crate) fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        let next = e.to_string();
        if !text.contains(&next) {
            text.push_str(": ");
            text.push_str(&next);
        }
        source = e.source();
    }
    text
}

/// Why a recorder stopped recording faithfully.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RecorderFault {
    /// Records were dropped because the queue was full.
    #[error("queue full, records dropped")]
    QueueFull,
    /// Writing failed (e.g. a full disk); nothing more is written.
    #[error("write failed: {message}")]
    Io {
        /// The error's text.
        message: String,
    },
    /// The writer thread is gone (finished, or it stopped).
    #[error("recorder finished")]
    Finished,
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    /// An error that prints its source in its own text and also returns it as its source.
    #[derive(Debug, thiserror::Error)]
    #[error("I/O error from writing: {0}")]
    struct Says(#[source] std::io::Error);

    /// An error that keeps its source out of its own text.
    #[derive(Debug, thiserror::Error)]
    #[error("writing the chunk")]
    struct Keeps(#[source] std::io::Error);

    fn no_space() -> std::io::Error {
        std::io::Error::from(std::io::ErrorKind::StorageFull)
    }

    #[test]
    fn a_source_the_text_already_says_is_said_once() {
        let text = error_chain(&Says(no_space()));
        assert_eq!(text, format!("I/O error from writing: {}", no_space()));
    }

    /// An error that prints its source's whole chain in its own text (as `RecorderError::Mcap`).
    #[derive(Debug, thiserror::Error)]
    #[error("mcap: {}", error_chain(.0))]
    struct Chains(#[source] Keeps);

    #[test]
    fn a_chain_the_text_already_holds_is_said_once() {
        let text = error_chain(&Chains(Keeps(no_space())));
        assert_eq!(text, format!("mcap: writing the chunk: {}", no_space()));
    }

    #[test]
    fn a_source_kept_out_of_the_text_is_added() {
        let text = error_chain(&Keeps(no_space()));
        assert_eq!(text, format!("writing the chunk: {}", no_space()));
    }
}
