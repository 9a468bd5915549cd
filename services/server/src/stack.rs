//! The tower stack around every `holoplan.v1.HoloPlan` call, composed once in [`CallStack`].
//!
//! In order, for each call:
//! 1. a `rpc` tracing span with the call's `path`; the handler fills in its `session` once it
//!    has read the id from the message ([`record_session`]);
//! 2. a server-wide concurrency limit with load shedding: past
//!    [`CallLimits::max_concurrent_calls`] a call is answered RESOURCE_EXHAUSTED at once
//!    (tonic's own limit is per connection and queues; a headset retrying on one connection
//!    would never see it). The stop lane ([`STOP_LANE`]: Stop and EmergencyStop) is never shed
//!    and never counted: it must get through whatever else is in flight. A call answered
//!    DEADLINE_EXCEEDED gives its slot back then, while its handler finishes in the background;
//! 3. the deadline: the shorter of the client's `grpc-timeout` and
//!    [`CallLimits::request_timeout`] is written back into `grpc-timeout`, so the handler sees
//!    the effective deadline (planning stops early and answers with its iteration counts), and a
//!    call that has not answered by then is answered DEADLINE_EXCEEDED (ARCHITECTURE.md, "Errors"
//!    table; tonic's own timeout would say CANCELLED).
//!
//! 4. wire refusals: a request tonic could not decode (not protobuf, truncated, over the message
//!    size limit) is answered INVALID_ARGUMENT naming `request` (or the field prost names), as
//!    ARCHITECTURE.md's error table says for malformed input, instead of tonic's INTERNAL / OUT_OF_RANGE
//!    (INTERNAL is kept for bugs).
//!
//! Each handler runs in its own task, to its end: a client that leaves or a deadline that answers
//! first does not cut it off half-way, so every call that took a sequence number is recorded.
//! It is told instead: the request carries an [`Abandoned`] flag, raised when the call's answer
//! is no longer awaited (the client reset the call or closed its connection, or the deadline was
//! answered) before the handler ended, so long work (planning) stops early, answers what it
//! has, and records it, instead of holding its session until its own deadline.
//!
//! Refusals are proper gRPC trailers-only responses (HTTP 200, `grpc-status` in the headers,
//! no body) through [`crate::error`]'s table, never an HTTP error. Message size limits are set
//! on the generated service itself (`max_decoding_message_size`). Health and reflection are
//! outside the stack: they stay answerable under overload.

use std::{
    future::Future,
    pin::Pin,
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    task::{Context, Poll},
    time::Duration,
};

use holoplan_proto::convert::FieldError;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tonic::{Code, Status, server::NamedService};
use tower::Service;
use tracing::Instrument;

use crate::{error::ServiceError, limits::CallLimits};

/// The `grpc-timeout` request header.
const GRPC_TIMEOUT: &str = "grpc-timeout";

/// The calls that are never load-shed nor counted against the concurrency limit.
pub const STOP_LANE: [&str; 2] = [
    "/holoplan.v1.HoloPlan/Stop",
    "/holoplan.v1.HoloPlan/EmergencyStop",
];

/// Raised when nobody awaits the call's answer any more, before its handler ended (see the
/// module doc). A request that did not come through the stack (replay, unit tests) has a flag
/// of its own that nothing raises.
#[derive(Debug, Clone, Default)]
pub(crate) struct Abandoned(Arc<AtomicBool>);

impl Abandoned {
    /// The flag of `extensions`' call, or a fresh one.
    pub(crate) fn of(extensions: &tonic::Extensions) -> Self {
        extensions.get::<Self>().cloned().unwrap_or_default()
    }

    /// The flag itself, for work that polls it (it may be raised for other reasons too).
    pub(crate) fn flag(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }
}

/// Raises an [`Abandoned`] when dropped, unless the handler's answer was taken first.
struct RaiseOnDrop(Option<Arc<AtomicBool>>);

impl RaiseOnDrop {
    fn disarm(&mut self) {
        self.0 = None;
    }
}

impl Drop for RaiseOnDrop {
    fn drop(&mut self) {
        if let Some(flag) = self.0.take() {
            flag.store(true, Ordering::Relaxed);
        }
    }
}

/// A concurrency slot, given back by whichever comes first: the handler's end or the deadline
/// answer. `None` for the stop lane.
type Slot = Arc<std::sync::Mutex<Option<OwnedSemaphorePermit>>>;

fn release(slot: &Slot) {
    slot.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .take();
}

/// `inner` behind the call stack (see the module doc).
#[derive(Debug, Clone)]
pub struct CallStack<S> {
    inner: S,
    permits: Arc<Semaphore>,
    limits: CallLimits,
}

impl<S> CallStack<S> {
    /// Wraps `inner` with `limits`.
    pub fn new(inner: S, limits: CallLimits) -> Self {
        Self {
            inner,
            permits: Arc::new(Semaphore::new(limits.max_concurrent_calls)),
            limits,
        }
    }
}

impl<S: NamedService> NamedService for CallStack<S> {
    const NAME: &'static str = S::NAME;
}

impl<S, ReqBody, ResBody> Service<http::Request<ReqBody>> for CallStack<S>
where
    S: Service<http::Request<ReqBody>, Response = http::Response<ResBody>> + Clone + Send + 'static,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    ReqBody: Send + 'static,
    ResBody: Default + Send + 'static,
{
    type Response = http::Response<ResBody>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut request: http::Request<ReqBody>) -> Self::Future {
        let span = tracing::info_span!(
            "rpc",
            path = %request.uri().path(),
            session = tracing::field::Empty,
        );
        let stop_lane = STOP_LANE.contains(&request.uri().path());
        let permit = if stop_lane {
            None
        } else {
            let Ok(permit) = self.permits.clone().try_acquire_owned() else {
                let refusal = ServiceError::ResourceExhausted {
                    what: "concurrent calls",
                    limit: self.limits.max_concurrent_calls,
                };
                tracing::warn!(parent: &span, "load shed: {refusal}");
                return Box::pin(std::future::ready(Ok(trailers_only(refusal.into()))));
            };
            Some(permit)
        };
        let slot: Slot = Arc::new(std::sync::Mutex::new(permit));

        let client_timeout = parse_grpc_timeout(request.headers());
        let timeout = client_timeout.map_or(self.limits.request_timeout, |t| {
            t.min(self.limits.request_timeout)
        });
        if let Ok(value) = http::HeaderValue::from_str(&encode_grpc_timeout(timeout)) {
            request.headers_mut().insert(GRPC_TIMEOUT, value);
        }
        // Created now, before tonic's own timer (outside this service) on the same header, and
        // a little early, so DEADLINE_EXCEEDED reaches the client before its own timer fires
        // and says CANCELLED.
        let answer_by = tokio::time::sleep(timeout.saturating_sub(answer_margin(timeout)));

        let gone = Abandoned::default();
        request.extensions_mut().insert(gone.clone());
        let mut raise_on_drop = RaiseOnDrop(Some(gone.flag()));

        // The clone that was polled ready is the one that must be called.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let response = {
            let _entered = span.enter();
            inner.call(request)
        };
        // The handler runs to its end in a task of its own, even when the client goes away or
        // the deadline answers first: a handler dropped half-way would have taken its call's
        // sequence number and maybe changed the session without recording either, and a replay
        // could not follow. Handlers are bounded (iteration budgets, the planner's stop at the
        // deadline), and the task keeps the concurrency slot while it runs, unless its
        // client was answered DEADLINE_EXCEEDED first (then the slot is the next call's).
        let handler_slot = slot.clone();
        let handler = tokio::spawn(
            async move {
                let answer = response.await;
                release(&handler_slot);
                answer
            }
            .instrument(span.clone()),
        );
        Box::pin(
            async move {
                tokio::select! {
                    biased;
                    joined = handler => match joined {
                        Ok(response) => {
                            // Answered: a stream's body goes on, and watches its own client.
                            raise_on_drop.disarm();
                            response.map(refine_wire_refusal)
                        }
                        Err(e) => {
                            // The panic payload stays in the operator log, out of the status.
                            tracing::error!("the handler task failed: {e}");
                            let failed = ServiceError::Internal(
                                if e.is_panic() { "the handler panicked" } else { "the handler was cancelled" }
                                    .to_owned(),
                            );
                            Ok(trailers_only(failed.into()))
                        }
                    },
                    () = answer_by => {
                        let expired = ServiceError::DeadlineExceeded(format!(
                            "no answer within {timeout:?} ({})",
                            if client_timeout.is_some_and(|t| t <= timeout) {
                                "the call's grpc-timeout"
                            } else {
                                "the server's request timeout"
                            }
                        ));
                        tracing::info!("{expired}");
                        release(&slot);
                        Ok(trailers_only(expired.into()))
                    }
                }
            }
            .instrument(span),
        )
    }
}

/// Rewrites tonic's own refusal of an undecodable request (a trailers-only response carrying
/// its `Status`) into INVALID_ARGUMENT; any other response passes unchanged.
fn refine_wire_refusal<B: Default>(response: http::Response<B>) -> http::Response<B> {
    match response.extensions().get::<Status>().and_then(wire_refusal) {
        Some(field) => {
            tracing::info!("malformed request: {field}");
            trailers_only(ServiceError::InvalidArgument(field).into())
        }
        None => response,
    }
}

/// The field error for a status tonic's codec produced while decoding the request, if it is one.
/// Handlers never answer OUT_OF_RANGE, and their INTERNAL messages start `internal error:`.
pub fn wire_refusal(status: &Status) -> Option<FieldError> {
    const UNDECODABLE: &str = "failed to decode Protobuf message: ";
    let message = status.message();
    match status.code() {
        Code::OutOfRange if message.starts_with("Error, decoded message length too large") => {
            Some(FieldError {
                path: "request".to_owned(),
                rule: format!("must fit the message size limit ({message})"),
            })
        }
        Code::Internal => {
            if let Some(detail) = message.strip_prefix(UNDECODABLE) {
                Some(FieldError {
                    path: prost_field_path(detail).unwrap_or_else(|| "request".to_owned()),
                    rule: format!("must be a valid protobuf message ({detail})"),
                })
            } else if message.starts_with("Unexpected EOF decoding stream")
                || message.starts_with("protocol error: received message with invalid compression")
            {
                Some(FieldError {
                    path: "request".to_owned(),
                    rule: format!("must be one complete gRPC message ({message})"),
                })
            } else {
                None
            }
        }
        _ => None,
    }
}

/// The proto path of the field prost names in a decode error, if it names one: prost lists the
/// fields innermost first (`Vector3.x: Pose.position_m: PlanCandidatesRequest.start: reason`),
/// the path reads outermost first (`start.position_m.x`).
fn prost_field_path(detail: &str) -> Option<String> {
    let mut fields: Vec<&str> = detail
        .split(": ")
        .map_while(|part| {
            let (message, field) = part.split_once('.')?;
            let ident = |s: &str| {
                !s.is_empty() && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
            };
            (ident(message) && ident(field)).then_some(field)
        })
        .collect();
    fields.reverse();
    (!fields.is_empty()).then(|| fields.join("."))
}

/// Fills in the current call span's session id (called by handlers once they have read it).
pub fn record_session(session_id: &str) {
    tracing::Span::current().record("session", session_id);
}

/// A trailers-only gRPC response carrying `status`.
fn trailers_only<B: Default>(status: Status) -> http::Response<B> {
    status.into_http()
}

/// How much earlier than its deadline a call is answered: a twentieth, at most 20 ms.
fn answer_margin(timeout: Duration) -> Duration {
    (timeout / 20).min(Duration::from_millis(20))
}

/// The call's `grpc-timeout` (e.g. `100m`); absent or malformed means none.
pub fn parse_grpc_timeout(headers: &http::HeaderMap) -> Option<Duration> {
    let text = headers.get(GRPC_TIMEOUT)?.to_str().ok()?;
    let unit_at = text.len().checked_sub(1)?;
    let (digits, unit) = (text.get(..unit_at)?, text.get(unit_at..)?);
    // The gRPC spec allows at most 8 digits.
    if digits.is_empty() || digits.len() > 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let value: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(value * 3600),
        "M" => Duration::from_secs(value * 60),
        "S" => Duration::from_secs(value),
        "m" => Duration::from_millis(value),
        "u" => Duration::from_micros(value),
        "n" => Duration::from_nanos(value),
        _ => return None,
    })
}

/// `timeout` as a `grpc-timeout` value: the finest unit that fits in 8 digits, rounded down.
pub fn encode_grpc_timeout(timeout: Duration) -> String {
    const MAX: u128 = 99_999_999;
    let micros = timeout.as_micros();
    if micros <= MAX {
        return format!("{micros}u");
    }
    let millis = timeout.as_millis();
    if millis <= MAX {
        return format!("{millis}m");
    }
    let secs = u128::from(timeout.as_secs());
    if secs <= MAX {
        return format!("{secs}S");
    }
    format!("{}H", (secs / 3600).min(MAX))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(value: &str) -> http::HeaderMap {
        let mut h = http::HeaderMap::new();
        h.insert(GRPC_TIMEOUT, value.parse().unwrap());
        h
    }

    #[test]
    fn grpc_timeout_parses_every_unit() {
        for (text, expected) in [
            ("2H", Duration::from_secs(7200)),
            ("3M", Duration::from_secs(180)),
            ("4S", Duration::from_secs(4)),
            ("250m", Duration::from_millis(250)),
            ("7u", Duration::from_micros(7)),
            ("99999999n", Duration::from_nanos(99_999_999)),
        ] {
            assert_eq!(parse_grpc_timeout(&headers(text)), Some(expected), "{text}");
        }
        for bad in ["", "m", "100", "100x", "123456789m", "-1m", "1.5S", "+1m"] {
            let h = if bad.is_empty() {
                http::HeaderMap::new()
            } else {
                headers(bad)
            };
            assert_eq!(parse_grpc_timeout(&h), None, "{bad:?}");
        }
    }

    #[test]
    fn encoded_timeouts_read_back_within_their_unit() {
        for timeout in [
            Duration::ZERO,
            Duration::from_micros(1),
            Duration::from_millis(250),
            Duration::from_secs(99),
            Duration::from_secs(101),
            Duration::from_secs(120_000),
            Duration::from_secs(u64::MAX / 4),
        ] {
            let text = encode_grpc_timeout(timeout);
            assert!(text.len() <= 9, "{text}");
            let back = parse_grpc_timeout(&headers(&text)).unwrap();
            assert!(back <= timeout, "{timeout:?} -> {text} -> {back:?}");
        }
        assert_eq!(encode_grpc_timeout(Duration::from_millis(250)), "250000u");
        assert_eq!(encode_grpc_timeout(Duration::from_secs(120)), "120000m");
    }

    #[test]
    fn refusals_are_trailers_only_grpc_responses() {
        let response: http::Response<tonic::body::Body> = trailers_only(
            ServiceError::ResourceExhausted {
                what: "concurrent calls",
                limit: 3,
            }
            .into(),
        );
        assert_eq!(response.status(), http::StatusCode::OK);
        assert_eq!(response.headers()["content-type"], "application/grpc");
        assert_eq!(
            response.headers()["grpc-status"],
            (tonic::Code::ResourceExhausted as i32).to_string().as_str()
        );
        let status = Status::from_header_map(response.headers()).unwrap();
        assert!(status.message().contains("concurrent calls"), "{status:?}");
    }

    /// A service answering with the `grpc-timeout` it was given, after `delay`.
    fn echo_deadline(
        delay: Duration,
    ) -> impl Service<
        http::Request<()>,
        Response = http::Response<String>,
        Error = std::convert::Infallible,
        Future = impl Send,
    > + Clone
    + Send
    + 'static {
        tower::service_fn(move |request: http::Request<()>| async move {
            tokio::time::sleep(delay).await;
            let seen = request
                .headers()
                .get(GRPC_TIMEOUT)
                .map(|v| v.to_str().unwrap().to_owned())
                .unwrap_or_default();
            Ok(http::Response::new(seen))
        })
    }

    fn limits(calls: usize, timeout: Duration) -> CallLimits {
        CallLimits {
            max_concurrent_calls: calls,
            request_timeout: timeout,
        }
    }

    fn call_with(timeout: Option<&str>) -> http::Request<()> {
        let mut request = http::Request::new(());
        if let Some(t) = timeout {
            request
                .headers_mut()
                .insert(GRPC_TIMEOUT, t.parse().unwrap());
        }
        request
    }

    fn code_of<B>(response: &http::Response<B>) -> Option<Code> {
        Status::from_header_map(response.headers()).map(|s| s.code())
    }

    #[tokio::test(start_paused = true)]
    async fn the_effective_deadline_is_passed_on_to_the_handler() {
        use tower::ServiceExt;
        let stack = CallStack::new(
            echo_deadline(Duration::ZERO),
            limits(4, Duration::from_secs(120)),
        );
        // The client's, when shorter than the server's.
        let seen = stack
            .clone()
            .oneshot(call_with(Some("250m")))
            .await
            .unwrap();
        assert_eq!(seen.body(), "250000u");
        // The server's, when the client gave none or a longer one.
        let seen = stack.clone().oneshot(call_with(None)).await.unwrap();
        assert_eq!(seen.body(), "120000m");
        let seen = stack.oneshot(call_with(Some("5H"))).await.unwrap();
        assert_eq!(seen.body(), "120000m");
    }

    #[tokio::test(start_paused = true)]
    async fn a_late_answer_is_deadline_exceeded_before_the_deadline() {
        use tower::ServiceExt;
        let slow = CallStack::new(
            echo_deadline(Duration::from_secs(10)),
            limits(4, Duration::from_secs(2)),
        );
        let started = tokio::time::Instant::now();
        let response = slow.clone().oneshot(call_with(Some("1S"))).await.unwrap();
        assert_eq!(code_of(&response), Some(Code::DeadlineExceeded));
        // On the paused clock: exactly the deadline less the margin.
        assert_eq!(started.elapsed(), Duration::from_millis(980));
        let response = slow.oneshot(call_with(None)).await.unwrap();
        let status = Status::from_header_map(response.headers()).unwrap();
        assert_eq!(status.code(), Code::DeadlineExceeded);
        assert!(status.message().contains("request timeout"), "{status:?}");
        // In time: the handler's own answer passes.
        let quick = CallStack::new(
            echo_deadline(Duration::from_millis(10)),
            limits(4, Duration::from_secs(2)),
        );
        let response = quick.oneshot(call_with(Some("1S"))).await.unwrap();
        assert_eq!(code_of(&response), None);
    }

    #[tokio::test(start_paused = true)]
    async fn past_the_limit_calls_are_shed_at_once_and_slots_come_back() {
        use tower::ServiceExt;
        let stack = CallStack::new(
            echo_deadline(Duration::from_secs(5)),
            limits(2, Duration::from_secs(60)),
        );
        let first = tokio::spawn(stack.clone().oneshot(call_with(None)));
        let second = tokio::spawn(stack.clone().oneshot(call_with(None)));
        tokio::task::yield_now().await;
        let shed = stack.clone().oneshot(call_with(None)).await.unwrap();
        assert_eq!(code_of(&shed), Some(Code::ResourceExhausted));
        assert_eq!(code_of(&first.await.unwrap().unwrap()), None);
        assert_eq!(code_of(&second.await.unwrap().unwrap()), None);
        let again = stack.oneshot(call_with(None)).await.unwrap();
        assert_eq!(code_of(&again), None);
    }

    fn call_to(path: &str) -> http::Request<()> {
        let mut request = call_with(None);
        *request.uri_mut() = path.parse().unwrap();
        request
    }

    /// With every slot taken, Stop and EmergencyStop still run (not shed, not counted: the
    /// slots stay full for everything else meanwhile).
    #[tokio::test(start_paused = true)]
    async fn the_stop_lane_is_never_shed_nor_counted() {
        use tower::ServiceExt;
        let stack = CallStack::new(
            echo_deadline(Duration::from_secs(5)),
            limits(1, Duration::from_secs(60)),
        );
        let busy = tokio::spawn(
            stack
                .clone()
                .oneshot(call_to("/holoplan.v1.HoloPlan/SolveIK")),
        );
        tokio::task::yield_now().await;
        let shed = stack
            .clone()
            .oneshot(call_to("/holoplan.v1.HoloPlan/SolveIK"))
            .await
            .unwrap();
        assert_eq!(code_of(&shed), Some(Code::ResourceExhausted));
        let stops: Vec<_> = STOP_LANE
            .iter()
            .flat_map(|path| [path, path])
            .map(|path| tokio::spawn(stack.clone().oneshot(call_to(path))))
            .collect();
        tokio::task::yield_now().await;
        // While the stops run, the one slot is still the SolveIK's alone.
        let shed = stack
            .clone()
            .oneshot(call_to("/holoplan.v1.HoloPlan/PlanCandidates"))
            .await
            .unwrap();
        assert_eq!(code_of(&shed), Some(Code::ResourceExhausted));
        for stop in stops {
            assert_eq!(code_of(&stop.await.unwrap().unwrap()), None);
        }
        assert_eq!(code_of(&busy.await.unwrap().unwrap()), None);
    }

    /// A call answered DEADLINE_EXCEEDED frees its slot at once, though its handler runs on.
    #[tokio::test(start_paused = true)]
    async fn a_call_past_its_deadline_gives_its_slot_back() {
        use tower::ServiceExt;
        let stack = CallStack::new(
            echo_deadline(Duration::from_secs(30)),
            limits(1, Duration::from_secs(1)),
        );
        let late = stack.clone().oneshot(call_with(None)).await.unwrap();
        assert_eq!(code_of(&late), Some(Code::DeadlineExceeded));
        // The first handler still sleeps (29 s to go); its slot is free for this call.
        let next = tokio::spawn(stack.clone().oneshot(call_with(None)));
        tokio::task::yield_now().await;
        let shed = stack.clone().oneshot(call_with(None)).await.unwrap();
        assert_eq!(
            code_of(&shed),
            Some(Code::ResourceExhausted),
            "the second call should hold the only slot"
        );
        assert_eq!(
            code_of(&next.await.unwrap().unwrap()),
            Some(Code::DeadlineExceeded)
        );
    }

    #[test]
    fn the_margin_is_small_and_never_the_whole_deadline() {
        assert_eq!(
            answer_margin(Duration::from_millis(100)),
            Duration::from_millis(5)
        );
        assert_eq!(
            answer_margin(Duration::from_secs(60)),
            Duration::from_millis(20)
        );
        assert_eq!(answer_margin(Duration::ZERO), Duration::ZERO);
    }
}

#[cfg(test)]
mod wire_tests {
    use super::*;
    use holoplan_proto::pb;
    use prost::Message;

    /// tonic's status for `bytes` decoded as a PlanCandidatesRequest.
    fn undecodable(bytes: &[u8]) -> Status {
        let error = pb::PlanCandidatesRequest::decode(bytes).unwrap_err();
        Status::internal(error.to_string())
    }

    #[test]
    fn a_nested_decode_error_names_the_field_path() {
        // start { position_m { x: <length-delimited instead of a double> } }
        let status = undecodable(&[0x12, 0x04, 0x0a, 0x02, 0x0a, 0x00]);
        let field = wire_refusal(&status).unwrap();
        assert_eq!(field.path, "start.position_m.x", "{status:?}");
        assert!(field.rule.contains("invalid wire type"), "{field}");
    }

    #[test]
    fn undecodable_and_oversized_requests_are_invalid_arguments_and_bugs_stay_internal() {
        let field = wire_refusal(&undecodable(&[0xff, 0xff, 0xff])).unwrap();
        assert_eq!(field.path, "request");
        let truncated = wire_refusal(&Status::internal("Unexpected EOF decoding stream.")).unwrap();
        assert_eq!(truncated.path, "request");
        let oversized = Status::out_of_range(
            "Error, decoded message length too large: found 5000000 bytes, the limit is: 4194304 bytes",
        );
        let field = wire_refusal(&oversized).unwrap();
        assert!(field.rule.contains("4194304"), "{field}");
        // A handler's own INTERNAL (a bug) is not rewritten.
        let bug: Status =
            ServiceError::Internal("failed to decode Protobuf message: x".into()).into();
        assert_eq!(wire_refusal(&bug), None);
        assert_eq!(wire_refusal(&Status::not_found("session")), None);

        // The rewrite keeps the response a trailers-only gRPC response.
        let refused = refine_wire_refusal::<tonic::body::Body>(oversized.into_http());
        let status = Status::from_header_map(refused.headers()).unwrap();
        assert_eq!(status.code(), Code::InvalidArgument);
        assert!(status.message().starts_with("request: "), "{status:?}");
        let passed = refine_wire_refusal::<tonic::body::Body>(Status::not_found("x").into_http());
        assert_eq!(passed.headers()["grpc-status"], "5");
    }
}
