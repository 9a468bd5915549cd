//! [`RecordSink`]: what a session's records go into. The file writer ([`SessionWriter`])
//! writes them at once; the threaded recorder's handle ([`RecorderHandle`]) queues them for its
//! writer thread. Code that produces a session's records is written once against the trait and
//! runs through either (today that is the scripted test session, which the writer's and the
//! thread's tests both replay); the server's hot path calls the handle's own methods, which
//! take owned buffers and copy nothing, where this trait's borrowed ones would copy each record.
//!
//! Each kind of [`Record`] has the contract of the writer's method of the same name
//! (`Record::CallRequest`, `SessionWriter::record_call_request`); through the handle, an error
//! is the recorder's fault (the thread failed or the queue overflowed) rather than this
//! record's.

use crate::{
    CallTimingRecord, RecorderError, RecorderHandle, RpcStatusRecord, SessionWriter, foxglove,
};
use std::io::{Seek, Write};

/// One record of a session, borrowed from its producer.
#[derive(Debug, Clone, Copy)]
pub enum Record<'a> {
    /// A call's request.
    CallRequest {
        /// The per-session call number.
        call: u32,
        /// The RPC's name.
        rpc: &'a str,
        /// The encoded (effective) request.
        request: &'a [u8],
    },
    /// One response of a call.
    CallResponse {
        /// The per-session call number.
        call: u32,
        /// The RPC's name.
        rpc: &'a str,
        /// The encoded response.
        response: &'a [u8],
    },
    /// A call's final status.
    CallStatus {
        /// The per-session call number.
        call: u32,
        /// The RPC's name.
        rpc: &'a str,
        /// The status.
        status: &'a RpcStatusRecord,
    },
    /// A call's timing.
    Timing(&'a CallTimingRecord),
    /// One robot feedback message.
    RobotFeedback {
        /// The feedback's sequence number.
        sequence: u32,
        /// The encoded feedback.
        feedback: &'a [u8],
    },
    /// A Foxglove scene update.
    FoxgloveScene(&'a foxglove::SceneUpdate),
    /// A Foxglove transform.
    FoxgloveTf(&'a foxglove::FrameTransform),
}

/// A destination for one session's records, in log-time order.
pub trait RecordSink {
    /// Takes `record`, logged at `log_time_ns`.
    fn record(&mut self, log_time_ns: u64, record: Record<'_>) -> Result<(), RecorderError>;
}

impl<W: Write + Seek> RecordSink for SessionWriter<W> {
    fn record(&mut self, t: u64, record: Record<'_>) -> Result<(), RecorderError> {
        match record {
            Record::CallRequest { call, rpc, request } => {
                self.record_call_request(t, call, rpc, request)
            }
            Record::CallResponse {
                call,
                rpc,
                response,
            } => self.record_call_response(t, call, rpc, response),
            Record::CallStatus { call, rpc, status } => {
                self.record_call_status(t, call, rpc, status)
            }
            Record::Timing(timing) => self.record_timing(t, timing),
            Record::RobotFeedback { sequence, feedback } => {
                self.record_robot_feedback(t, sequence, feedback)
            }
            Record::FoxgloveScene(update) => self.record_foxglove_scene(t, update),
            Record::FoxgloveTf(transform) => self.record_foxglove_tf(t, transform),
        }
    }
}

impl RecordSink for RecorderHandle {
    fn record(&mut self, t: u64, record: Record<'_>) -> Result<(), RecorderError> {
        match record {
            Record::CallRequest { call, rpc, request } => {
                self.record_call_request(t, call, rpc, request.to_vec())
            }
            Record::CallResponse {
                call,
                rpc,
                response,
            } => self.record_call_response(t, call, rpc, response.to_vec()),
            Record::CallStatus { call, rpc, status } => {
                self.record_call_status(t, call, rpc, status.clone())
            }
            Record::Timing(timing) => self.record_timing(t, timing.clone()),
            Record::RobotFeedback { sequence, feedback } => {
                self.record_robot_feedback(t, sequence, feedback.to_vec())
            }
            Record::FoxgloveScene(update) => self.record_foxglove_scene(t, update.clone()),
            Record::FoxgloveTf(transform) => self.record_foxglove_tf(t, transform.clone()),
        }
    }
}
