//! `Recorder`: a [`SessionWriter`] on its own thread, fed by a bounded queue, so recording never
//! blocks an RPC: a record is handed over with `try_send` and the call returns at once.
//!
//! Nothing is lost silently. A full queue drops that record, returns
//! [`RecorderError::QueueFull`] and leaves a sticky [`RecorderFault`] that the server can read
//! with [`RecorderHandle::fault`]; the writer then records a `holoplan.fault` metadata record
//! with the count, so the file itself says it is incomplete. An I/O error (a full disk) stops the
//! writer, is kept as the fault, and every later record returns [`RecorderError::Faulted`].

use crate::contract::{CallTimingRecord, RpcStatusRecord, SessionSchemas};
use crate::error::{RecorderError, RecorderFault, error_chain};
use crate::foxglove;
use crate::metadata::SessionMetadata;
use crate::writer::{SessionWriter, WriterOptions};
use std::collections::BTreeSet;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

/// Options of the threaded recorder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderOptions {
    /// The writer's options.
    pub writer: WriterOptions,
    /// Queue capacity, records.
    pub queue_capacity: usize,
    /// When set, the thread also flushes pending records after this long without a record, so
    /// an idle session still loses at most this much. Chunk boundaries then depend on timing:
    /// leave it `None` where files must be byte-identical (use [`RecorderHandle::tick`]).
    pub idle_flush: Option<Duration>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            writer: WriterOptions::default(),
            queue_capacity: 4096,
            idle_flush: Some(Duration::from_secs(1)),
        }
    }
}

enum Command {
    Request(u64, u32, String, Vec<u8>),
    Response(u64, u32, String, Vec<u8>),
    Status(u64, u32, String, RpcStatusRecord),
    Timing(u64, CallTimingRecord),
    Feedback(u64, u32, Vec<u8>),
    Scene(u64, foxglove::SceneUpdate),
    Tf(u64, foxglove::FrameTransform),
    Tick(u64),
    Flush(SyncSender<Result<(), RecorderFault>>),
    Finish,
}

#[derive(Debug, Default)]
struct Shared {
    fault: Mutex<Option<RecorderFault>>,
    dropped: AtomicU64,
}

impl Shared {
    fn fault(&self) -> Option<RecorderFault> {
        self.fault
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Keeps the first fault, except that one which stops the writer replaces a full queue
    /// (the dropped count stays in `dropped`), so senders learn that nothing more is written.
    fn set_fault(&self, fault: RecorderFault) {
        let mut slot = self.fault.lock().unwrap_or_else(PoisonError::into_inner);
        let replace = match &*slot {
            None => true,
            Some(RecorderFault::QueueFull) => fault != RecorderFault::QueueFull,
            Some(_) => false,
        };
        if replace {
            *slot = Some(fault);
        }
    }
}

/// A cheap, cloneable sender of records to a [`Recorder`]'s thread.
#[derive(Debug, Clone)]
pub struct RecorderHandle {
    tx: SyncSender<Command>,
    shared: Arc<Shared>,
    capacity: usize,
    service: Arc<str>,
    rpcs: Arc<BTreeSet<String>>,
}

impl RecorderHandle {
    /// Refuses an unknown method here, so a caller's typo cannot stop the writer thread.
    fn check_rpc(&self, rpc: &str) -> Result<(), RecorderError> {
        if self.rpcs.contains(rpc) {
            Ok(())
        } else {
            Err(RecorderError::UnknownRpc {
                service: self.service.to_string(),
                rpc: rpc.to_owned(),
            })
        }
    }

    fn send(&self, command: Command) -> Result<(), RecorderError> {
        if let Some(fault @ (RecorderFault::Io { .. } | RecorderFault::Finished)) =
            self.shared.fault()
        {
            return Err(RecorderError::Faulted { fault });
        }
        match self.tx.try_send(command) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                let dropped = self.shared.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                self.shared.set_fault(RecorderFault::QueueFull);
                Err(RecorderError::QueueFull {
                    capacity: self.capacity,
                    dropped,
                })
            }
            Err(TrySendError::Disconnected(_)) => {
                self.shared.set_fault(RecorderFault::Finished);
                Err(RecorderError::Faulted {
                    fault: self.shared.fault().unwrap_or(RecorderFault::Finished),
                })
            }
        }
    }

    /// The first fault, if recording stopped being faithful.
    pub fn fault(&self) -> Option<RecorderFault> {
        self.shared.fault()
    }

    /// Records dropped so far because the queue was full.
    pub fn dropped_records(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Queues a call's request.
    pub fn record_call_request(
        &self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        request: Vec<u8>,
    ) -> Result<(), RecorderError> {
        self.check_rpc(rpc)?;
        self.send(Command::Request(log_time_ns, call, rpc.to_owned(), request))
    }

    /// Queues one response of a call.
    pub fn record_call_response(
        &self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        response: Vec<u8>,
    ) -> Result<(), RecorderError> {
        self.check_rpc(rpc)?;
        self.send(Command::Response(
            log_time_ns,
            call,
            rpc.to_owned(),
            response,
        ))
    }

    /// Queues a call's final status.
    pub fn record_call_status(
        &self,
        log_time_ns: u64,
        call: u32,
        rpc: &str,
        status: RpcStatusRecord,
    ) -> Result<(), RecorderError> {
        self.check_rpc(rpc)?;
        self.send(Command::Status(log_time_ns, call, rpc.to_owned(), status))
    }

    /// Queues a call's timing.
    pub fn record_timing(
        &self,
        log_time_ns: u64,
        timing: CallTimingRecord,
    ) -> Result<(), RecorderError> {
        self.send(Command::Timing(log_time_ns, timing))
    }

    /// Queues one robot feedback message.
    pub fn record_robot_feedback(
        &self,
        log_time_ns: u64,
        sequence: u32,
        feedback: Vec<u8>,
    ) -> Result<(), RecorderError> {
        self.send(Command::Feedback(log_time_ns, sequence, feedback))
    }

    /// Queues a Foxglove scene update.
    pub fn record_foxglove_scene(
        &self,
        log_time_ns: u64,
        update: foxglove::SceneUpdate,
    ) -> Result<(), RecorderError> {
        self.send(Command::Scene(log_time_ns, update))
    }

    /// Queues a Foxglove transform.
    pub fn record_foxglove_tf(
        &self,
        log_time_ns: u64,
        transform: foxglove::FrameTransform,
    ) -> Result<(), RecorderError> {
        self.send(Command::Tf(log_time_ns, transform))
    }

    /// Lets the writer flush if its interval passed at `now_ns` (for a periodic server timer).
    pub fn tick(&self, now_ns: u64) -> Result<(), RecorderError> {
        self.send(Command::Tick(now_ns))
    }

    /// Ends the open chunk and flushes the file, waiting until the writer has done so (it waits
    /// for the queue to drain: for session end or shutdown, not for an RPC's path).
    pub fn flush(&self) -> Result<(), RecorderError> {
        let (ack_tx, ack_rx) = mpsc::sync_channel(1);
        self.send(Command::Flush(ack_tx))?;
        match ack_rx.recv() {
            Ok(Ok(())) => Ok(()),
            Ok(Err(fault)) => Err(RecorderError::Faulted { fault }),
            Err(_) => Err(RecorderError::Faulted {
                fault: self.shared.fault().unwrap_or(RecorderFault::Finished),
            }),
        }
    }
}

/// Owns the writer thread of one session; [`Recorder::handle`] gives senders.
pub struct Recorder<W: Write + Seek + Send + 'static = BufWriter<File>> {
    handle: RecorderHandle,
    thread: Option<JoinHandle<Result<W, RecorderError>>>,
}

/// `session_<id>.mcap`, refusing ids that are not plain file-name characters.
pub fn session_file_name(session_id: &str) -> Result<String, RecorderError> {
    let valid = (1..=128).contains(&session_id.len())
        && session_id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if valid {
        Ok(format!("session_{session_id}.mcap"))
    } else {
        Err(RecorderError::InvalidSessionId {
            session_id: session_id.to_owned(),
        })
    }
}

/// `dir/session_<id>.mcap`.
pub fn session_file_path(dir: &Path, session_id: &str) -> Result<PathBuf, RecorderError> {
    Ok(dir.join(session_file_name(session_id)?))
}

impl Recorder<BufWriter<File>> {
    /// Creates `dir` if needed and records into a new `dir/session_<metadata.session_id>.mcap`
    /// (never overwriting an existing file). Returns the recorder and the file's path.
    pub fn create_in_dir(
        dir: &Path,
        schemas: &SessionSchemas,
        metadata: &SessionMetadata,
        options: RecorderOptions,
    ) -> Result<(Self, PathBuf), RecorderError> {
        let path = session_file_path(dir, &metadata.session_id)?;
        std::fs::create_dir_all(dir)?;
        let file = File::create_new(&path)?;
        match Self::spawn(BufWriter::new(file), schemas, metadata, options) {
            Ok(recorder) => Ok((recorder, path)),
            Err(e) => {
                // The file is ours (create_new) and holds no session: a recording that never
                // started (a full disk, say) leaves nothing behind.
                let _ = std::fs::remove_file(&path);
                Err(e)
            }
        }
    }
}

impl<W: Write + Seek + Send + 'static> Recorder<W> {
    /// Starts the writer (header and metadata are written before this returns, so schema and
    /// metadata errors arrive here) and its thread.
    pub fn spawn(
        writer: W,
        schemas: &SessionSchemas,
        metadata: &SessionMetadata,
        options: RecorderOptions,
    ) -> Result<Self, RecorderError> {
        let session = SessionWriter::new(writer, schemas, metadata, options.writer)?;
        let service: Arc<str> = session.service().into();
        let rpcs = Arc::new(session.rpc_names());
        let capacity = options.queue_capacity.max(1);
        let (tx, rx) = mpsc::sync_channel(capacity);
        let shared = Arc::new(Shared::default());
        let thread_shared = Arc::clone(&shared);
        let idle_flush = options.idle_flush;
        let thread = std::thread::Builder::new()
            .name("holoplan-recorder".to_owned())
            .spawn(move || run(session, rx, &thread_shared, idle_flush))?;
        Ok(Self {
            handle: RecorderHandle {
                tx,
                shared,
                capacity,
                service,
                rpcs,
            },
            thread: Some(thread),
        })
    }

    /// A sender for this recorder.
    pub fn handle(&self) -> RecorderHandle {
        self.handle.clone()
    }

    /// Writes what is queued, then the summary and footer, and hands back the stream. Fails with
    /// the fault if records were lost or writing failed (the file is still finished if it can be).
    pub fn finish(mut self) -> Result<W, RecorderError> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<W, RecorderError> {
        let Some(thread) = self.thread.take() else {
            return Err(RecorderError::Faulted {
                fault: RecorderFault::Finished,
            });
        };
        // A blocking send: finishing waits for the queue to drain, it is not on an RPC's path.
        let _ = self.handle.tx.send(Command::Finish);
        let result = thread.join().unwrap_or_else(|_| {
            Err(RecorderError::Faulted {
                fault: RecorderFault::Io {
                    message: "recorder thread panicked".to_owned(),
                },
            })
        });
        let fault = self.handle.shared.fault();
        self.handle.shared.set_fault(RecorderFault::Finished);
        match (result, fault) {
            (Ok(_), Some(fault @ RecorderFault::QueueFull)) => {
                Err(RecorderError::Faulted { fault })
            }
            (result, _) => result,
        }
    }
}

impl<W: Write + Seek + Send + 'static> Drop for Recorder<W> {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.finish_inner();
        }
    }
}

fn run<W: Write + Seek>(
    mut session: SessionWriter<W>,
    rx: Receiver<Command>,
    shared: &Shared,
    idle_flush: Option<Duration>,
) -> Result<W, RecorderError> {
    let mut failed = false;
    loop {
        let command = match idle_flush {
            Some(wait) => match rx.recv_timeout(wait) {
                Ok(command) => command,
                Err(RecvTimeoutError::Timeout) => {
                    if !failed && let Err(e) = session.flush() {
                        shared.set_fault(RecorderFault::Io {
                            message: error_chain(&e),
                        });
                        failed = true;
                    }
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => Command::Finish,
            },
            None => rx.recv().unwrap_or(Command::Finish),
        };
        if let Command::Finish = command {
            break;
        }
        if let Command::Flush(ack) = command {
            let result = if failed {
                Err(shared.fault().unwrap_or(RecorderFault::Finished))
            } else {
                session.flush().map_err(|e| RecorderFault::Io {
                    message: error_chain(&e),
                })
            };
            if let Err(fault) = &result {
                shared.set_fault(fault.clone());
                failed = true;
            }
            let _ = ack.send(result);
            continue;
        }
        if failed {
            continue; // drain: the first error is kept, nothing more is written
        }
        if let Err(e) = apply(&mut session, command) {
            shared.set_fault(RecorderFault::Io {
                message: error_chain(&e),
            });
            failed = true;
        }
    }
    if failed {
        return Err(RecorderError::Faulted {
            fault: shared.fault().unwrap_or(RecorderFault::Finished),
        });
    }
    let dropped = shared.dropped.load(Ordering::Relaxed);
    if dropped > 0 {
        session.record_fault(dropped, "recorder queue full")?;
    }
    session.finish()
}

fn apply<W: Write + Seek>(
    session: &mut SessionWriter<W>,
    command: Command,
) -> Result<(), RecorderError> {
    match command {
        Command::Request(t, call, rpc, data) => session.record_call_request(t, call, &rpc, &data),
        Command::Response(t, call, rpc, data) => session.record_call_response(t, call, &rpc, &data),
        Command::Status(t, call, rpc, status) => session.record_call_status(t, call, &rpc, &status),
        Command::Timing(t, timing) => session.record_timing(t, &timing),
        Command::Feedback(t, sequence, data) => session.record_robot_feedback(t, sequence, &data),
        Command::Scene(t, update) => session.record_foxglove_scene(t, &update),
        Command::Tf(t, transform) => session.record_foxglove_tf(t, &transform),
        Command::Tick(now) => session.flush_if_due(now).map(|_| ()),
        Command::Flush(_) | Command::Finish => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reader::read_session;
    use crate::test_api::{self, scripted_bytes, scripted_calls};
    use std::io::{Cursor, SeekFrom};
    use std::sync::Condvar;

    fn no_idle(writer: WriterOptions) -> RecorderOptions {
        RecorderOptions {
            writer,
            queue_capacity: 1024,
            idle_flush: None,
        }
    }

    /// Replays the scripted session through a handle, as the server would: the same records
    /// as through the sync writer ([`test_api::write_scripted`]), through the queue.
    fn send_scripted(h: &RecorderHandle) {
        test_api::write_scripted(&mut h.clone());
    }

    #[test]
    fn the_thread_writes_the_same_bytes_as_the_sync_writer() {
        for opts in [WriterOptions::default(), WriterOptions::golden()] {
            let recorder = Recorder::spawn(
                Cursor::new(Vec::new()),
                &test_api::schemas(),
                &test_api::metadata(),
                no_idle(opts),
            )
            .unwrap();
            let h = recorder.handle();
            send_scripted(&h);
            h.flush().unwrap();
            let bytes = recorder.finish().unwrap().into_inner();
            assert_eq!(bytes, scripted_bytes(opts));
            assert_eq!(h.fault(), Some(RecorderFault::Finished));
            assert!(matches!(
                h.record_robot_feedback(0, 0, vec![]),
                Err(RecorderError::Faulted {
                    fault: RecorderFault::Finished
                })
            ));
        }
    }

    #[test]
    fn an_unknown_rpc_is_refused_without_stopping_the_writer() {
        let recorder = Recorder::spawn(
            Cursor::new(Vec::new()),
            &test_api::schemas(),
            &test_api::metadata(),
            no_idle(WriterOptions::default()),
        )
        .unwrap();
        let h = recorder.handle();
        assert!(matches!(
            h.record_call_request(0, 0, "Nope", vec![]),
            Err(RecorderError::UnknownRpc { .. })
        ));
        h.record_call_request(0, 0, "SelectPath", vec![]).unwrap();
        assert_eq!(h.fault(), None);
        let rec = read_session(&recorder.finish().unwrap().into_inner()).unwrap();
        assert_eq!(rec.calls.len(), 1);
    }

    /// A stream whose writes wait while the gate is closed, to fill the queue.
    #[derive(Clone, Default)]
    struct Gated {
        bytes: Arc<Mutex<Cursor<Vec<u8>>>>,
        closed: Arc<(Mutex<bool>, Condvar)>,
    }

    impl Gated {
        fn set_closed(&self, closed: bool) {
            *self.closed.0.lock().unwrap() = closed;
            self.closed.1.notify_all();
        }
    }

    impl Write for Gated {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let (lock, cvar) = &*self.closed;
            let mut closed = lock.lock().unwrap();
            while *closed {
                closed = cvar.wait(closed).unwrap();
            }
            self.bytes.lock().unwrap().write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for Gated {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.bytes.lock().unwrap().seek(pos)
        }
    }

    #[test]
    fn a_full_queue_is_reported_and_recorded_never_silent() {
        let gated = Gated::default();
        let recorder = Recorder::spawn(
            gated.clone(),
            &test_api::schemas(),
            &test_api::metadata(),
            RecorderOptions {
                queue_capacity: 2,
                ..no_idle(WriterOptions::golden())
            },
        )
        .unwrap();
        gated.set_closed(true);
        let h = recorder.handle();
        let mut full = 0;
        for i in 0..10 {
            match h.record_robot_feedback(i, i as u32, test_api::feedback(0)) {
                Ok(()) => {}
                Err(RecorderError::QueueFull {
                    capacity: 2,
                    dropped,
                }) => {
                    full += 1;
                    assert_eq!(dropped, full);
                }
                Err(e) => panic!("{e}"),
            }
        }
        // At most the queue plus the one record the blocked thread holds got through.
        assert!(full >= 7, "{full}");
        assert_eq!(h.fault(), Some(RecorderFault::QueueFull));
        assert_eq!(h.dropped_records(), full);
        gated.set_closed(false);
        assert!(matches!(
            recorder.finish(),
            Err(RecorderError::Faulted {
                fault: RecorderFault::QueueFull
            })
        ));
        let bytes = gated.bytes.lock().unwrap().get_ref().clone();
        let rec = read_session(&bytes).unwrap();
        assert!(rec.complete);
        assert_eq!(rec.dropped_records(), full);
        assert_eq!(rec.robot_feedback.len() as u64, 10 - full);
    }

    /// A stream that fails like a full disk after `limit` bytes.
    struct DiskFull {
        inner: Cursor<Vec<u8>>,
        limit: u64,
    }

    impl Write for DiskFull {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.inner.position() + buf.len() as u64 > self.limit {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::StorageFull,
                    "disk full",
                ));
            }
            self.inner.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for DiskFull {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(pos)
        }
    }

    #[test]
    fn a_write_error_faults_the_recorder_without_a_panic() {
        let recorder = Recorder::spawn(
            DiskFull {
                inner: Cursor::new(Vec::new()),
                limit: 4096,
            },
            &test_api::schemas(),
            &test_api::metadata(),
            no_idle(WriterOptions::golden()),
        )
        .unwrap();
        let h = recorder.handle();
        let mut faulted = None;
        for i in 0..10_000u32 {
            match h.record_robot_feedback(u64::from(i), i, test_api::feedback(i)) {
                Ok(()) => {}
                Err(e) => {
                    faulted = Some(e);
                    break;
                }
            }
            if i % 16 == 0 {
                let _ = h.flush();
            }
        }
        assert!(
            matches!(
                faulted,
                Some(RecorderError::Faulted {
                    fault: RecorderFault::Io { .. }
                })
            ),
            "{faulted:?}"
        );
        let fault = h.fault();
        assert!(
            matches!(&fault, Some(RecorderFault::Io { message }) if message.contains("disk full")),
            "{fault:?}"
        );
        assert!(matches!(
            recorder.finish(),
            Err(RecorderError::Faulted { .. })
        ));
    }

    #[test]
    fn files_are_named_after_the_session_and_never_overwritten() {
        assert_eq!(session_file_name("a-B_9").unwrap(), "session_a-B_9.mcap");
        for bad in ["", "../x", "a/b", "a.b", "é", &"x".repeat(129)] {
            assert!(matches!(
                session_file_name(bad),
                Err(RecorderError::InvalidSessionId { .. })
            ));
        }
        let dir =
            std::env::temp_dir().join(format!("holoplan-recorder-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (recorder, path) = Recorder::create_in_dir(
            &dir,
            &test_api::schemas(),
            &test_api::metadata(),
            RecorderOptions::default(),
        )
        .unwrap();
        assert_eq!(path, dir.join("session_test-session.mcap"));
        send_scripted(&recorder.handle());
        drop(recorder); // dropping finishes the file
        let rec = read_session(&std::fs::read(&path).unwrap()).unwrap();
        assert!(rec.complete);
        assert_eq!(rec.calls.len(), scripted_calls().len());
        assert!(matches!(
            Recorder::create_in_dir(&dir, &test_api::schemas(), &test_api::metadata(), RecorderOptions::default()),
            Err(RecorderError::Io(e)) if e.kind() == std::io::ErrorKind::AlreadyExists
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
