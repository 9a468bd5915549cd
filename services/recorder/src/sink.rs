//! [`RecordSink`]: what a session's records go into. The file writer ([`SessionWriter`])
//! writes them at once; the threaded recorder's handle ([`RecorderHandle`]) queues them for its
//! writer thread. Code that produces a session's records is written once against the trait and
//! runs through either (today that is the scripted test session, which the writer's and the
//! thread's tests both replay); the server's hot path calls the handle's own methods, which
//! take owned buffers and copy nothing, where this trait's borrowed ones would copy each record.
//!
//! Each method has the contract of the writer's method of the same name; through the handle,
//! an error is the recorder's fault (the thread failed or the queue overflowed) rather than
//! this record's.

use crate::{
    CallTimingRecord, RecorderError, RecorderHandle, RpcStatusRecord, SessionWriter, foxglove,
};
use std::io::{Seek, Write};

/// A destination for one session's records, in log-time order.
pub trait RecordSink {
    /// A call's request (`call` is the per-session call number).
    fn record_call_request(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        request: &[u8],
    ) -> Result<(), RecorderError>;
    /// One response of a call.
    fn record_call_response(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        response: &[u8],
    ) -> Result<(), RecorderError>;
    /// A call's final status.
    fn record_call_status(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        status: &RpcStatusRecord,
    ) -> Result<(), RecorderError>;
    /// A call's timing.
    fn record_timing(
        &mut self,
        log_time_ns: u64,
        timing: &CallTimingRecord,
    ) -> Result<(), RecorderError>;
    /// One robot feedback message.
    fn record_robot_feedback(
        &mut self,
        log_time_ns: u64,
        sequence: u32,
        feedback: &[u8],
    ) -> Result<(), RecorderError>;
    /// A Foxglove scene update.
    fn record_foxglove_scene(
        &mut self,
        log_time_ns: u64,
        update: &foxglove::SceneUpdate,
    ) -> Result<(), RecorderError>;
    /// A Foxglove transform.
    fn record_foxglove_tf(
        &mut self,
        log_time_ns: u64,
        transform: &foxglove::FrameTransform,
    ) -> Result<(), RecorderError>;
}

impl<W: Write + Seek> RecordSink for SessionWriter<W> {
    fn record_call_request(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        request: &[u8],
    ) -> Result<(), RecorderError> {
        SessionWriter::record_call_request(self, log_time_ns, call, rpc, request)
    }
    fn record_call_response(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        response: &[u8],
    ) -> Result<(), RecorderError> {
        SessionWriter::record_call_response(self, log_time_ns, call, rpc, response)
    }
    fn record_call_status(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        status: &RpcStatusRecord,
    ) -> Result<(), RecorderError> {
        SessionWriter::record_call_status(self, log_time_ns, call, rpc, status)
    }
    fn record_timing(
        &mut self,
        log_time_ns: u64,
        timing: &CallTimingRecord,
    ) -> Result<(), RecorderError> {
        SessionWriter::record_timing(self, log_time_ns, timing)
    }
    fn record_robot_feedback(
        &mut self,
        log_time_ns: u64,
        sequence: u32,
        feedback: &[u8],
    ) -> Result<(), RecorderError> {
        SessionWriter::record_robot_feedback(self, log_time_ns, sequence, feedback)
    }
    fn record_foxglove_scene(
        &mut self,
        log_time_ns: u64,
        update: &foxglove::SceneUpdate,
    ) -> Result<(), RecorderError> {
        SessionWriter::record_foxglove_scene(self, log_time_ns, update)
    }
    fn record_foxglove_tf(
        &mut self,
        log_time_ns: u64,
        transform: &foxglove::FrameTransform,
    ) -> Result<(), RecorderError> {
        SessionWriter::record_foxglove_tf(self, log_time_ns, transform)
    }
}

impl RecordSink for RecorderHandle {
    fn record_call_request(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        request: &[u8],
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_call_request(self, log_time_ns, call, rpc, request.to_vec())
    }
    fn record_call_response(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        response: &[u8],
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_call_response(self, log_time_ns, call, rpc, response.to_vec())
    }
    fn record_call_status(
        &mut self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        status: &RpcStatusRecord,
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_call_status(self, log_time_ns, call, rpc, status.clone())
    }
    fn record_timing(
        &mut self,
        log_time_ns: u64,
        timing: &CallTimingRecord,
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_timing(self, log_time_ns, timing.clone())
    }
    fn record_robot_feedback(
        &mut self,
        log_time_ns: u64,
        sequence: u32,
        feedback: &[u8],
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_robot_feedback(self, log_time_ns, sequence, feedback.to_vec())
    }
    fn record_foxglove_scene(
        &mut self,
        log_time_ns: u64,
        update: &foxglove::SceneUpdate,
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_foxglove_scene(self, log_time_ns, update.clone())
    }
    fn record_foxglove_tf(
        &mut self,
        log_time_ns: u64,
        transform: &foxglove::FrameTransform,
    ) -> Result<(), RecorderError> {
        RecorderHandle::record_foxglove_tf(self, log_time_ns, transform.clone())
    }
}
