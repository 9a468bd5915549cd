//! One call on a session, from its start to its answer (ARCHITECTURE.md, "The path of one RPC").
//!
//! Contract:
//! - [`Call::begin`] checks the request's `session_id`, looks the session up (NOT_FOUND for an
//!   unknown id), locks it (calls on one session are serialised), gives the call its sequence
//!   number in the session and marks the session used. [`Call::begin_optional`] does the same
//!   when an id is given and starts a call without a session otherwise (the robot RPCs).
//! - [`Call::finish`] records, in this order, the Foxglove side channels of a successful answer
//!   (the one hook: [`Answer::record_side_channels`]), the effective request, the response and
//!   the status, then answers. A call without a session records nothing.
//! - [`Call::finish_stream`] records the effective request at once, releases the session, then
//!   records each item as it is sent and exactly one final status when the stream ends
//!   (CANCELLED as soon as the client went away, even between items; UNAVAILABLE when the server
//!   shuts down). [`Call::finish_stream_to_end`] instead runs a stream that goes on without its
//!   client (Execute) to its end, recording its items and its own final status.
//! - [`Call::stream_locked`] is the stream that keeps the session locked until it ends because
//!   it stores its outcome there (StreamCandidates); its effective request is only known, and
//!   recorded, at the end. A consumer gone away stops nothing recorded: every item is recorded.
//! - Stop and EmergencyStop never wait behind a session lock: they act first and
//!   [`record_acted`] records them afterwards, at once when the session is free, otherwise as
//!   soon as the call holding it ends.

use std::{future::Future, net::SocketAddr, pin::Pin, sync::Arc};

use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};
use prost::Message;
use tokio::sync::{OwnedMutexGuard, mpsc};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, metadata::MetadataMap};

use crate::{
    error::ServiceError,
    recording::{CallRecorder, SessionRecording},
    robot_tape::Observer,
    session::{Session, SessionHandle},
    stack::Abandoned,
    state::ServerState,
    streams::StreamPermit,
};

/// A server-streaming response.
pub(crate) type ResponseStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// A session locked for the length of a call.
pub(crate) type SessionGuard = OwnedMutexGuard<Session>;

/// A call in progress: the server, the request's metadata, the RPC's name, and the session it
/// runs on (`S`: [`SessionGuard`], or `Option<SessionGuard>` for the robot RPCs, whose session
/// id may be empty).
pub(crate) struct Call<S = SessionGuard> {
    /// The server.
    pub(crate) state: Arc<ServerState>,
    /// The request's metadata (the operator token, `grpc-timeout`).
    pub(crate) metadata: MetadataMap,
    /// The RPC's name, as recorded.
    pub(crate) rpc: &'static str,
    /// The call's sequence number in its session (1-based; 0 without a session).
    pub(crate) sequence: u64,
    /// The locked session.
    pub(crate) session: S,
    /// Raised when the call's answer is no longer awaited (see [`crate::stack::Abandoned`]).
    pub(crate) abandoned: Abandoned,
}

/// The session of a call, if it has one.
pub(crate) trait CallSession {
    /// The session.
    fn get(&self) -> Option<&Session>;
}

impl CallSession for SessionGuard {
    fn get(&self) -> Option<&Session> {
        Some(self)
    }
}

impl CallSession for Option<SessionGuard> {
    fn get(&self) -> Option<&Session> {
        self.as_deref()
    }
}

/// A request that names its session.
pub(crate) trait SessionRequest: Message + Send + 'static {
    /// Its `session_id` field.
    fn session_id(&self) -> &str;
}

macro_rules! session_requests {
    ($($t:ty),* $(,)?) => {$(
        impl SessionRequest for $t {
            fn session_id(&self) -> &str {
                &self.session_id
            }
        }
    )*};
}

session_requests!(
    pb::GetSessionRequest,
    pb::CloseSessionRequest,
    pb::GetRobotModelRequest,
    pb::CalibrateRequest,
    pb::ReportAccuracyRequest,
    pb::UpdateSceneRequest,
    pb::PlanCandidatesRequest,
    pb::SelectPathRequest,
    pb::ReportHologramMotionRequest,
    pb::WatchSelectionRequest,
    pb::SolveIkRequest,
    pb::PreviewRequest,
    pb::ExecuteRequest,
    pb::HeartbeatRequest,
    pb::StopRequest,
    pb::EmergencyStopRequest,
    pb::ClearFaultsRequest,
    pb::CommandGripperRequest,
    pb::GetRobotStateRequest,
    pb::WatchRobotRequest,
);

/// A session id field that must be present.
pub(crate) fn session_id(id: &str) -> Result<&str, ServiceError> {
    if id.is_empty() {
        Err(FieldPath::root()
            .field("session_id")
            .error("is required")
            .into())
    } else {
        convert::short_string(&FieldPath::root().field("session_id"), id, 128)?;
        Ok(id)
    }
}

/// Counts a call on a locked session.
fn counted(mut session: SessionGuard) -> (SessionGuard, u64) {
    let sequence = session.next_sequence();
    session.touch();
    (session, sequence)
}

impl Call {
    /// Starts call `rpc` on the session its request names: INVALID_ARGUMENT for a missing or
    /// malformed id, NOT_FOUND for an unknown (or another server's) one.
    pub(crate) async fn begin<Req: SessionRequest>(
        state: &Arc<ServerState>,
        rpc: &'static str,
        request: Request<Req>,
    ) -> Result<(Self, Req), Status> {
        let (metadata, extensions, request) = request.into_parts();
        let id = request.session_id();
        crate::stack::record_session(id);
        let handle = state.sessions.get(session_id(id)?).map_err(Status::from)?;
        let (session, sequence) = counted(handle.lock_owned().await);
        let call = Self {
            state: state.clone(),
            metadata,
            rpc,
            sequence,
            session,
            abandoned: Abandoned::of(&extensions),
        };
        Ok((call, request))
    }

    /// Starts call `rpc` on a session just opened (CreateSession).
    pub(crate) async fn open(
        state: &Arc<ServerState>,
        rpc: &'static str,
        metadata: MetadataMap,
        handle: SessionHandle,
    ) -> Self {
        let session = handle.lock_owned().await;
        crate::stack::record_session(&session.id);
        let (session, sequence) = counted(session);
        Self {
            state: state.clone(),
            metadata,
            rpc,
            sequence,
            session,
            abandoned: Abandoned::default(),
        }
    }

    /// Records the side channels of `answer` now (a stream's answer assembled at its end).
    pub(crate) fn record_side_channels(&self, answer: &impl Answer) {
        if let Some(recording) = &self.session.recording {
            answer.record_side_channels(&self.session, recording);
        }
    }

    /// Answers a server stream that holds the session until it ends: `run` gets the call, the
    /// effective request, `input` and the sink, and returns the call, the final effective
    /// request and the final status (None: OK). A refused `input` is recorded and answered as
    /// the call's status.
    pub(crate) fn stream_locked<Req, P, T, F, Fut>(
        self,
        request: Req,
        input: Result<(P, StreamPermit), ServiceError>,
        run: F,
    ) -> Result<Response<ResponseStream<T>>, Status>
    where
        Req: Message + Send + 'static,
        P: Send + 'static,
        T: Message + Send + 'static,
        F: FnOnce(Self, Req, P, StreamSink<T>) -> Fut + Send + 'static,
        Fut: Future<Output = (Self, Req, Option<Status>)> + Send + 'static,
    {
        let recorder = self.recorder();
        let (input, permit) = match input {
            Ok(input) => input,
            Err(error) => return Err(refuse(recorder.as_ref(), &request, error)),
        };
        let (tx, rx) = mpsc::channel(32);
        let sink = StreamSink {
            tx,
            recorder: recorder.clone(),
            client_gone: false,
            patience: None,
        };
        crate::robot_tape::spawn(async move {
            let (call, request, status) = run(self, request, input, sink).await;
            if let Some(recorder) = &recorder {
                // The reader groups a call's records by call number, in any order.
                recorder.request(&request);
                recorder.status(status.as_ref());
            }
            drop(call);
            drop(permit);
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

impl Call<Option<SessionGuard>> {
    /// Starts call `rpc` on the session its request names, if it names one (a robot RPC).
    pub(crate) async fn begin_optional<Req: SessionRequest>(
        state: &Arc<ServerState>,
        rpc: &'static str,
        request: Request<Req>,
    ) -> Result<(Self, Req), Status> {
        if request.get_ref().session_id().is_empty() {
            let (metadata, extensions, request) = request.into_parts();
            let call = Self {
                state: state.clone(),
                metadata,
                rpc,
                sequence: 0,
                session: None,
                abandoned: Abandoned::of(&extensions),
            };
            return Ok((call, request));
        }
        let (call, request) = Call::begin(state, rpc, request).await?;
        let call = Self {
            state: call.state,
            metadata: call.metadata,
            rpc: call.rpc,
            sequence: call.sequence,
            session: Some(call.session),
            abandoned: call.abandoned,
        };
        Ok((call, request))
    }
}

impl<S: CallSession> Call<S> {
    /// Admits this call's stream: at most [`crate::streams::MAX_STREAMS_PER_SCOPE`] of its RPC
    /// per session and per connection (`peer`), RESOURCE_EXHAUSTED past it.
    pub(crate) fn open_stream(
        &self,
        peer: Option<SocketAddr>,
    ) -> Result<StreamPermit, ServiceError> {
        let session = self.session.get().map(|s| s.id.as_str());
        self.state.streams.open(self.rpc, session, peer)
    }

    /// The call's recorder, when its session records.
    fn recorder(&self) -> Option<CallRecorder> {
        let recording = self.session.get()?.recording.as_ref()?;
        Some(recording.call(self.sequence, self.rpc))
    }

    /// Where this call's driver calls are recorded (None when its session does not record):
    /// the service runs the call's handler under it ([`crate::robot_tape::observing`]).
    pub(crate) fn observer(&self) -> Option<Arc<Observer>> {
        self.recorder().map(Observer::recording)
    }

    /// Records `feedback` (driver calls made for this call before it began: see
    /// [`record_acted`]) as this call's, if its session records.
    pub(crate) fn record_robot_feedback(&self, feedback: Vec<pb::RobotFeedback>) {
        if let Some(recorder) = self.recorder() {
            for record in feedback {
                recorder.robot_feedback(record);
            }
        }
    }

    /// The robot's measured joints (recorded with the call's other driver calls, so that a
    /// replay serves them). UNAVAILABLE when the robot cannot be read.
    pub(crate) async fn measured_joints(&self) -> Result<Vec<f64>, ServiceError> {
        measured_joints(&self.state).await
    }

    /// Ends a unary call: records its side channels, effective request, response or status,
    /// and answers.
    pub(crate) fn finish<Req: Message, Resp: Answer>(
        self,
        request: &Req,
        result: Result<Resp, ServiceError>,
    ) -> Result<Response<Resp>, Status> {
        let result = result.map_err(Status::from);
        if let Some(session) = self.session.get()
            && let Some(recording) = &session.recording
        {
            if let Ok(answer) = &result {
                answer.record_side_channels(session, recording);
            }
            let recorder = recording.call(self.sequence, self.rpc);
            recorder.request(request);
            match &result {
                Ok(response) => {
                    recorder.response(response);
                    recorder.status(None);
                }
                Err(status) => recorder.status(Some(status)),
            }
        }
        result.map(Response::new)
    }

    /// Ends the setup of a server-streaming call: records its effective request now, releases
    /// the session, then records each item as it is sent and the final status when the stream
    /// ends, and answers with the stream. Without a session the stream is answered as it is.
    pub(crate) fn finish_stream<Req, T, St>(
        self,
        request: &Req,
        result: Result<(St, StreamPermit), ServiceError>,
    ) -> Result<Response<ResponseStream<T>>, Status>
    where
        Req: Message,
        T: Message + Send + 'static,
        St: Stream<Item = Result<T, ServiceError>> + Send + 'static,
    {
        self.finish_stream_with(request, result, ClientGone::EndsTheCall, |_| {})
    }

    /// [`Self::finish_stream`] for a stream that goes on without its client (Execute: the arm
    /// still has to be stopped): its items and its own final status are recorded to its end,
    /// so the recording says why the motion ended. A client that takes no item for `patience`
    /// (frozen, its connection still open) counts as gone, and the stream is told so.
    pub(crate) fn finish_stream_to_end<Req, T, St>(
        self,
        request: &Req,
        result: Result<(St, StreamPermit), ServiceError>,
        patience: std::time::Duration,
    ) -> Result<Response<ResponseStream<T>>, Status>
    where
        Req: Message,
        T: Message + Send + 'static,
        St: Stream<Item = Result<T, ServiceError>> + ClientAware + Send + 'static,
    {
        self.finish_stream_with(
            request,
            result,
            ClientGone::RecordToTheEnd { patience },
            |stream| {
                stream.client_left();
            },
        )
    }

    fn finish_stream_with<Req, T, St>(
        self,
        request: &Req,
        result: Result<(St, StreamPermit), ServiceError>,
        client_gone: ClientGone,
        client_left: fn(&St),
    ) -> Result<Response<ResponseStream<T>>, Status>
    where
        Req: Message,
        T: Message + Send + 'static,
        St: Stream<Item = Result<T, ServiceError>> + Send + 'static,
    {
        let to_end = client_gone != ClientGone::EndsTheCall;
        if self.session.get().is_none() {
            let (stream, permit) = result.map_err(Status::from)?;
            // The permit goes with the stream: dropped when the client lets go of it.
            let stream: ResponseStream<T> = Box::pin(stream.map(move |item| {
                let _held = &permit;
                item.map_err(Status::from)
            }));
            return Ok(Response::new(stream));
        }
        let recorder = self.recorder();
        if let Some(recorder) = &recorder {
            recorder.request(request);
        }
        let (stream, mut permit) = match result {
            Ok(stream) => stream,
            Err(error) => {
                let status = Status::from(error);
                if let Some(recorder) = &recorder {
                    recorder.status(Some(&status));
                }
                return Err(status);
            }
        };
        let mut stopping = self.state.stopping.subscribe();
        drop(self);
        let (tx, rx) = mpsc::channel(16);
        let mut sink = StreamSink {
            tx,
            recorder,
            client_gone: false,
            patience: match client_gone {
                ClientGone::EndsTheCall => None,
                ClientGone::RecordToTheEnd { patience } => Some(patience),
            },
        };
        crate::robot_tape::spawn(async move {
            let mut stream = std::pin::pin!(stream);
            let end = loop {
                let shutting_down = async {
                    let _ = stopping.wait_for(|stop| *stop).await;
                };
                let item = tokio::select! {
                    item = stream.next() => item,
                    // A stream ends with its session; an execution runs to its own end (the
                    // close stopped it first).
                    () = permit.session_closed(), if !to_end => break None,
                    // A client gone from a quiet stream (no item to fail sending) still ends
                    // the call, so its recording gets its status.
                    () = sink.tx.closed(), if !(to_end && sink.client_gone) => {
                        if to_end {
                            sink.client_gone = true;
                            client_left(stream.as_ref().get_ref());
                            continue;
                        }
                        break Some(Status::cancelled("the client went away"));
                    }
                    () = shutting_down => {
                        let status = Status::unavailable("the server is shutting down");
                        sink.fail(&status).await;
                        break Some(status);
                    }
                };
                match item {
                    None => break None,
                    Some(Ok(message)) => {
                        if !sink.send(message).await {
                            if !to_end {
                                break Some(Status::cancelled("the client went away"));
                            }
                            client_left(stream.as_ref().get_ref());
                        }
                    }
                    Some(Err(error)) => {
                        let status = Status::from(error);
                        sink.fail(&status).await;
                        break Some(status);
                    }
                }
            };
            if let Some(recorder) = &sink.recorder {
                recorder.status(end.as_ref());
            }
            // Released after the last record: CloseSession waits for this before it finishes
            // the recording.
            drop(permit);
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

/// The robot's measured joints. UNAVAILABLE when the robot cannot be read.
pub(crate) async fn measured_joints(state: &ServerState) -> Result<Vec<f64>, ServiceError> {
    Ok(state.robot.joint_state().await?.positions_rad)
}

/// Records a refused request (its effective request, then its status) and returns the status.
fn refuse(recorder: Option<&CallRecorder>, request: &impl Message, error: ServiceError) -> Status {
    let status = Status::from(error);
    if let Some(recorder) = recorder {
        recorder.request(request);
        recorder.status(Some(&status));
    }
    status
}

/// A server stream that wants to know when its client has gone (it runs on without it).
pub(crate) trait ClientAware {
    /// The client has gone away; called again harmlessly.
    fn client_left(&self);
}

/// What a client gone from a server stream does to the call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ClientGone {
    /// The call ends CANCELLED at once.
    EndsTheCall,
    /// The stream runs to its end, every item and the final status recorded; a client that
    /// takes no item for `patience` is gone.
    RecordToTheEnd { patience: std::time::Duration },
}

/// The sending end of a server stream: records each item it sends.
pub(crate) struct StreamSink<T> {
    tx: mpsc::Sender<Result<T, Status>>,
    recorder: Option<CallRecorder>,
    client_gone: bool,
    /// How long a send may wait for the client before it counts as gone; None: for ever
    /// (backpressure, the streams that end with their client).
    patience: Option<std::time::Duration>,
}

impl<T: Message> StreamSink<T> {
    /// Records `message` and sends it; false once the client has gone away (a message after
    /// that is still recorded, not sent).
    pub(crate) async fn send(&mut self, message: T) -> bool {
        if let Some(recorder) = &self.recorder {
            recorder.response(&message);
        }
        if !self.client_gone && !self.deliver(Ok(message)).await {
            self.client_gone = true;
        }
        !self.client_gone
    }

    /// Sends the final error `status` (not recorded here: the call's end records it). A client
    /// that was only too slow (its stream still open) gets one more chance: the status is what
    /// it most needs to read.
    pub(crate) async fn fail(&mut self, status: &Status) {
        if !self.tx.is_closed() && !self.deliver(Err(status.clone())).await {
            self.client_gone = true;
        }
    }

    /// Whether the client took `item` (within the patience, if any).
    async fn deliver(&self, item: Result<T, Status>) -> bool {
        match self.patience {
            None => self.tx.send(item).await.is_ok(),
            Some(patience) => matches!(
                tokio::time::timeout(patience, self.tx.send(item)).await,
                Ok(Ok(()))
            ),
        }
    }
}

/// Records a call that already acted (Stop, EmergencyStop, Heartbeat) in the session its
/// request names, if that is known, and in each of `also` (the sessions whose execution it may
/// have stopped, whatever id the request carried): at once when a session is free, otherwise
/// as soon as the call holding it ends, so that the answer never waits for another call.
/// `feedback` is what the call asked of the robot as it acted, recorded with it in each.
pub(crate) fn record_acted<Req, Resp>(
    state: &Arc<ServerState>,
    rpc: &'static str,
    request: Req,
    result: Result<Resp, ServiceError>,
    also: &[String],
    feedback: Vec<pb::RobotFeedback>,
) -> Result<Response<Resp>, Status>
where
    Req: SessionRequest + Clone,
    Resp: Answer + Clone + Send + 'static,
{
    let mut targets: Vec<&str> = Vec::with_capacity(also.len() + 1);
    for id in std::iter::once(request.session_id()).chain(also.iter().map(String::as_str)) {
        if !targets.contains(&id) {
            targets.push(id);
        }
    }
    for handle in targets
        .into_iter()
        .filter_map(|id| known_session(state, id))
    {
        let (request, result, feedback) = (request.clone(), result.clone(), feedback.clone());
        match handle.clone().try_lock_owned() {
            Ok(session) => {
                let call = acted_call(state.clone(), rpc, session);
                call.record_robot_feedback(feedback);
                let _ = call.finish(&request, result);
            }
            Err(_) => {
                let state = state.clone();
                tokio::spawn(async move {
                    let session = handle.lock_owned().await;
                    let call = acted_call(state, rpc, session);
                    call.record_robot_feedback(feedback);
                    let _ = call.finish(&request, result);
                });
            }
        }
    }
    result.map(Response::new).map_err(Status::from)
}

/// The call that records an acted call on its session, once that is locked.
fn acted_call(state: Arc<ServerState>, rpc: &'static str, session: SessionGuard) -> Call {
    let (session, sequence) = counted(session);
    Call {
        state,
        metadata: MetadataMap::new(),
        rpc,
        sequence,
        session,
        abandoned: Abandoned::default(),
    }
}

fn known_session(state: &ServerState, id: &str) -> Option<SessionHandle> {
    if id.is_empty() || session_id(id).is_err() {
        return None;
    }
    state.sessions.get(id).ok()
}

/// An RPC's answer, and what a successful one adds to the session's Foxglove channels
/// (nothing, by default). The one place that decides them.
pub(crate) trait Answer: Message {
    /// Records the side channels of this answer on `session`'s `recording`.
    fn record_side_channels(&self, _session: &Session, _recording: &SessionRecording) {}
}

/// Records the session's Foxglove picture: its scene, the plan's candidates, the selected one.
fn record_scene(session: &Session, recording: &SessionRecording) {
    let candidates = session.plan.as_ref().map_or(&[][..], |p| &p.candidates[..]);
    let selected = session.selection.as_ref().map(|s| s.candidate_id.as_str());
    recording.foxglove_scene(&session.scene, candidates, selected);
}

impl Answer for pb::CalibrateResponse {
    fn record_side_channels(&self, session: &Session, recording: &SessionRecording) {
        if let Some(calibration) = &session.calibration {
            recording.foxglove_calibration(&calibration.base_from_world);
            record_scene(session, recording);
        }
    }
}

impl Answer for pb::UpdateSceneResponse {
    fn record_side_channels(&self, session: &Session, recording: &SessionRecording) {
        record_scene(session, recording);
    }
}

impl Answer for pb::PlanCandidatesResponse {
    fn record_side_channels(&self, session: &Session, recording: &SessionRecording) {
        record_scene(session, recording);
    }
}

impl Answer for pb::SelectPathResponse {
    fn record_side_channels(&self, session: &Session, recording: &SessionRecording) {
        record_scene(session, recording);
    }
}

impl Answer for pb::ReportHologramMotionResponse {
    fn record_side_channels(&self, session: &Session, recording: &SessionRecording) {
        if self
            .events
            .iter()
            .any(|e| e.kind == pb::SelectionEventKind::Selected as i32)
        {
            record_scene(session, recording);
        }
    }
}

impl Answer for pb::SolveIkResponse {
    fn record_side_channels(&self, session: &Session, recording: &SessionRecording) {
        if let Some(trajectory) = &self.trajectory
            && !self.trajectory_id.is_empty()
        {
            recording.foxglove_tool_path(&session.spec.model, trajectory);
        }
    }
}

macro_rules! plain_answers {
    ($($t:ty),* $(,)?) => {$( impl Answer for $t {} )*};
}

plain_answers!(
    pb::CreateSessionResponse,
    pb::GetSessionResponse,
    pb::CloseSessionResponse,
    pb::GetRobotModelResponse,
    pb::ReportAccuracyResponse,
    pb::PreviewResponse,
    pb::HeartbeatResponse,
    pb::StopResponse,
    pb::EmergencyStopResponse,
    pb::ClearFaultsResponse,
    pb::CommandGripperResponse,
    pb::GetRobotStateResponse,
);
