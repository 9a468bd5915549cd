//! One TCP connection to a Kortex robot: request/response matching, session id, keep-alive,
//! loss detection and notification routing. An actor task owns the write half and the pending
//! table; a reader task feeds it decoded frames.
//!
//! * Message ids start at 1 and wrap at 2^16; responses are matched by message id only.
//! * The session id is copied from every response (0 until CreateSession answers).
//! * Keep-alive: when no request went out for `keepalive_interval` (150 ms), a KeepAlive goes out.
//! * Loss: a request outstanding while nothing at all was received for `loss_timeout` since it
//!   (or since the last frame) means the link is dead: everything pending fails `Disconnected`.
//!   With the 150 ms keep-alive and a 600 ms loss timeout a silent link is noticed in < 1 s;
//!   an EOF or socket error is noticed at once.
//! * Writes are bounded by `write_timeout`: a robot that stops reading fills the socket buffer,
//!   and a write that cannot finish in time declares the link lost (a partial frame is on the
//!   wire, so the stream is unusable anyway) instead of wedging the actor, its loss detection
//!   and every Stop behind it.
//! * Every queue is bounded: requests ([`REQUEST_QUEUE`]), decoded frames ([`FRAME_QUEUE`]) and
//!   action notifications ([`NOTIFICATION_QUEUE`]; past it notifications are dropped, which
//!   the execution's completion timeout covers). Stop and ApplyEmergencyStop travel in a lane
//!   of their own that the actor serves first, so a full request queue never holds them up.
//! * A frame header announcing more than [`wire::MAX_FRAME_LEN`] (1 MiB) closes the link with
//!   an error before anything is allocated for it.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use prost::Message;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::net::tcp::OwnedWriteHalf;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::{Duration, Instant, MissedTickBehavior};

use super::uid;
use super::wire::{self, FRAME_NOTIFICATION, FRAME_RESPONSE, ReadError};
use crate::error::DriverError;
use crate::pb::kinova::api::base::ActionNotification;
use crate::pb::kinova::api::{Error as KortexError, Frame};

/// Timing knobs of a connection.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LinkTiming {
    pub(crate) keepalive_interval: Option<Duration>,
    pub(crate) loss_timeout: Duration,
    pub(crate) rpc_timeout: Duration,
    pub(crate) write_timeout: Duration,
}

/// Requests waiting for the actor (beyond it a caller waits, within its rpc timeout).
pub(crate) const REQUEST_QUEUE: usize = 64;
/// Stop / ApplyEmergencyStop requests waiting for the actor.
const URGENT_QUEUE: usize = 8;
/// Decoded frames between the reader and the actor (the reader then stops reading).
const FRAME_QUEUE: usize = 64;
/// Action notifications waiting for the running execution; past it they are dropped.
pub(crate) const NOTIFICATION_QUEUE: usize = 256;

struct Request {
    function_uid: u32,
    what: &'static str,
    payload: Vec<u8>,
    reply: Option<oneshot::Sender<Result<Vec<u8>, DriverError>>>,
}

struct Pending {
    what: &'static str,
    sent_at: Instant,
    reply: Option<oneshot::Sender<Result<Vec<u8>, DriverError>>>,
}

/// Where Base action notifications go (the running execution, if any).
pub(crate) type ActionSink = Arc<Mutex<Option<mpsc::Sender<ActionNotification>>>>;

/// Handle to a live connection; cheap to clone.
#[derive(Clone)]
pub(crate) struct Link {
    requests: mpsc::Sender<Request>,
    urgent: mpsc::Sender<Request>,
    close: Arc<tokio::sync::Notify>,
    lost: watch::Receiver<Option<String>>,
    rpc_timeout: Duration,
}

impl Link {
    /// Starts the actor and the reader on `stream`.
    pub(crate) fn start(stream: TcpStream, timing: LinkTiming, actions: ActionSink) -> Self {
        // Small frames, latency matters more than throughput.
        let _ = stream.set_nodelay(true);
        let (read_half, write_half) = stream.into_split();
        let (frames_tx, frames_rx) = mpsc::channel(FRAME_QUEUE);
        tokio::spawn(async move {
            let mut read_half = read_half;
            loop {
                let frame = wire::read_frame(&mut read_half).await;
                let stop = frame.is_err();
                if frames_tx.send(frame).await.is_err() || stop {
                    return;
                }
            }
        });
        let (requests, requests_rx) = mpsc::channel(REQUEST_QUEUE);
        let (urgent, urgent_rx) = mpsc::channel(URGENT_QUEUE);
        let (lost_tx, lost) = watch::channel(None);
        let close = Arc::new(tokio::sync::Notify::new());
        let actor = Actor {
            write_half,
            timing,
            next_message_id: 0,
            session_id: 0,
            pending: BTreeMap::new(),
            last_sent: Instant::now(),
            last_received: Instant::now(),
            actions,
            dropped_notifications: 0,
        };
        let queues = Queues {
            requests: requests_rx,
            urgent: urgent_rx,
            frames: frames_rx,
        };
        tokio::spawn(actor.run(queues, lost_tx, close.clone()));
        Self {
            requests,
            urgent,
            close,
            lost,
            rpc_timeout: timing.rpc_timeout,
        }
    }

    /// Sends CloseSession and closes the socket (other handles then see `Disconnected`).
    pub(crate) fn close(&self) {
        self.close.notify_one();
    }

    /// Why the link died, once it has.
    pub(crate) fn lost_reason(&self) -> Option<String> {
        self.lost.borrow().clone()
    }

    /// A receiver that changes when the link dies.
    pub(crate) fn lost_watch(&self) -> watch::Receiver<Option<String>> {
        self.lost.clone()
    }

    fn disconnected(&self) -> DriverError {
        DriverError::Disconnected {
            reason: self
                .lost_reason()
                .unwrap_or_else(|| "connection closed".to_owned()),
        }
    }

    /// Sends a request and waits for its response payload.
    pub(crate) async fn call(
        &self,
        function_uid: u32,
        what: &'static str,
        payload: Vec<u8>,
    ) -> Result<Vec<u8>, DriverError> {
        let (tx, rx) = oneshot::channel();
        let request = Request {
            function_uid,
            what,
            payload,
            reply: Some(tx),
        };
        let lane = if matches!(function_uid, uid::STOP | uid::APPLY_EMERGENCY_STOP) {
            &self.urgent
        } else {
            &self.requests
        };
        // The actor enforces rpc_timeout once the request is sent; this outer bound covers the
        // wait for room in the queue and a stuck actor.
        let exchange = async {
            if lane.send(request).await.is_err() {
                return Err(self.disconnected());
            }
            rx.await.unwrap_or_else(|_| Err(self.disconnected()))
        };
        match tokio::time::timeout(self.rpc_timeout + Duration::from_secs(1), exchange).await {
            Ok(result) => result,
            Err(_) => Err(DriverError::Timeout {
                what,
                timeout_ms: u64::try_from(self.rpc_timeout.as_millis()).unwrap_or(u64::MAX),
            }),
        }
    }

    /// Typed call: encodes `request`, decodes the response as `R`.
    pub(crate) async fn rpc<R: Message + Default>(
        &self,
        function_uid: u32,
        what: &'static str,
        request: &impl Message,
    ) -> Result<R, DriverError> {
        let payload = self
            .call(function_uid, what, request.encode_to_vec())
            .await?;
        R::decode(payload.as_slice()).map_err(|e| DriverError::Protocol {
            detail: format!("{what} response: {e}"),
        })
    }
}

struct Actor {
    write_half: OwnedWriteHalf,
    timing: LinkTiming,
    next_message_id: u16,
    session_id: u16,
    pending: BTreeMap<u16, Pending>,
    last_sent: Instant,
    last_received: Instant,
    actions: ActionSink,
    /// Action notifications dropped because the execution's queue was full.
    dropped_notifications: u64,
}

/// The actor's inputs.
struct Queues {
    requests: mpsc::Receiver<Request>,
    urgent: mpsc::Receiver<Request>,
    frames: mpsc::Receiver<Result<Frame, ReadError>>,
}

impl Actor {
    async fn run(
        mut self,
        queues: Queues,
        lost: watch::Sender<Option<String>>,
        close: Arc<tokio::sync::Notify>,
    ) {
        let Queues {
            mut requests,
            mut urgent,
            mut frames,
        } = queues;
        let mut tick = tokio::time::interval(Duration::from_millis(25));
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let reason = loop {
            // Stops first: whatever else is queued or flooding in waits behind them.
            if let Ok(request) = urgent.try_recv() {
                if let Err(reason) = self.send(request).await {
                    break reason;
                }
                continue;
            }
            tokio::select! {
                Some(request) = urgent.recv() => {
                    if let Err(reason) = self.send(request).await {
                        break reason;
                    }
                }
                request = requests.recv() => match request {
                    Some(request) => {
                        if let Err(reason) = self.send(request).await {
                            break reason;
                        }
                    }
                    None => break self.close_session().await,
                },
                () = close.notified() => break self.close_session().await,
                frame = frames.recv() => match frame {
                    Some(Ok(frame)) => self.received(frame),
                    Some(Err(e)) => break e.to_string(),
                    None => break "reader stopped".to_owned(),
                },
                _ = tick.tick() => {
                    if let Err(reason) = self.on_tick().await {
                        break reason;
                    }
                }
            }
        };
        tracing::debug!(%reason, "kortex link down");
        let _ = lost.send(Some(reason.clone()));
        for (_, pending) in std::mem::take(&mut self.pending) {
            if let Some(reply) = pending.reply {
                let _ = reply.send(Err(DriverError::Disconnected {
                    reason: reason.clone(),
                }));
            }
        }
        // Dropping the sink ends the running execution's notification stream.
        if let Ok(mut sink) = self.actions.lock() {
            sink.take();
        }
    }

    /// CloseSession (answer not awaited, as the official client), then the socket.
    async fn close_session(&mut self) -> String {
        let _ = self
            .send(Request {
                function_uid: uid::CLOSE_SESSION,
                what: "CloseSession",
                payload: Vec::new(),
                reply: None,
            })
            .await;
        let _ = self.write_half.shutdown().await;
        "connection closed by the client".to_owned()
    }

    async fn send(&mut self, request: Request) -> Result<(), String> {
        self.next_message_id = self.next_message_id.wrapping_add(1);
        let message_id = self.next_message_id;
        let bytes = wire::encode_request(
            self.session_id,
            message_id,
            request.function_uid,
            &request.payload,
        );
        let now = Instant::now();
        self.pending.insert(
            message_id,
            Pending {
                what: request.what,
                sent_at: now,
                reply: request.reply,
            },
        );
        self.last_sent = now;
        let timeout = self.timing.write_timeout;
        match tokio::time::timeout(timeout, self.write_half.write_all(&bytes)).await {
            Ok(result) => result.map_err(|e| format!("send failed: {e}")),
            Err(_) => Err(format!(
                "the robot stopped reading: a {} write did not complete within {} ms",
                request.what,
                timeout.as_millis()
            )),
        }
    }

    fn received(&mut self, frame: Frame) {
        self.last_received = Instant::now();
        let Some(header) = frame.header.as_ref() else {
            tracing::warn!("kortex frame without header");
            return;
        };
        let fields = wire::parse_header(header);
        match fields.frame_type {
            FRAME_RESPONSE => {
                self.session_id = fields.session_id;
                let Some(pending) = self.pending.remove(&fields.message_id) else {
                    tracing::warn!(
                        message_id = fields.message_id,
                        "unregistered kortex response"
                    );
                    return;
                };
                let result = if fields.error_code != 0 {
                    Err(error_from_frame(&fields, &frame.payload))
                } else {
                    Ok(frame.payload)
                };
                if let Some(reply) = pending.reply {
                    let _ = reply.send(result);
                } else if let Err(e) = result {
                    tracing::debug!(what = pending.what, error = %e, "fire-and-forget request failed");
                }
            }
            FRAME_NOTIFICATION if fields.service_id() == uid::BASE_SERVICE_ID => {
                match ActionNotification::decode(frame.payload.as_slice()) {
                    Ok(notification) => {
                        let full = self.actions.lock().ok().is_some_and(|sink| {
                            sink.as_ref().is_some_and(|sink| {
                                matches!(
                                    sink.try_send(notification),
                                    Err(mpsc::error::TrySendError::Full(_))
                                )
                            })
                        });
                        if full {
                            // A flood: the execution's completion timeout covers a lost end.
                            self.dropped_notifications += 1;
                            if self.dropped_notifications.is_power_of_two() {
                                tracing::warn!(
                                    dropped = self.dropped_notifications,
                                    "kortex action notifications dropped: queue full"
                                );
                            }
                        }
                    }
                    Err(e) => tracing::warn!(error = %e, "undecodable action notification"),
                }
            }
            other => tracing::debug!(frame_type = other, "ignored kortex frame"),
        }
    }

    async fn on_tick(&mut self) -> Result<(), String> {
        let now = Instant::now();
        if let Some(oldest) = self.pending.values().map(|p| p.sent_at).min() {
            let quiet_since = oldest.max(self.last_received);
            if now.saturating_duration_since(quiet_since) >= self.timing.loss_timeout {
                return Err(format!(
                    "no frame from the robot for {} ms with a request outstanding",
                    self.timing.loss_timeout.as_millis()
                ));
            }
        }
        let rpc_timeout = self.timing.rpc_timeout;
        let expired: Vec<u16> = self
            .pending
            .iter()
            .filter(|(_, p)| now.saturating_duration_since(p.sent_at) >= rpc_timeout)
            .map(|(id, _)| *id)
            .collect();
        for id in expired {
            if let Some(p) = self.pending.remove(&id)
                && let Some(reply) = p.reply
            {
                let _ = reply.send(Err(DriverError::Timeout {
                    what: p.what,
                    timeout_ms: u64::try_from(rpc_timeout.as_millis()).unwrap_or(u64::MAX),
                }));
            }
        }
        if let Some(interval) = self.timing.keepalive_interval
            && now.saturating_duration_since(self.last_sent) >= interval
        {
            self.send(Request {
                function_uid: uid::KEEP_ALIVE,
                what: "KeepAlive",
                payload: Vec::new(),
                reply: None,
            })
            .await?;
        }
        Ok(())
    }
}

/// Maps an error response to `Rejected`, preferring the payload's codes (the header's when the
/// payload carries none, as the official client does).
fn error_from_frame(fields: &wire::HeaderFields, payload: &[u8]) -> DriverError {
    let decoded = KortexError::decode(payload).ok();
    match decoded {
        Some(e) if e.error_code != 0 => DriverError::Rejected {
            kortex_code: u32::try_from(e.error_code).unwrap_or(0),
            sub_code: e.error_sub_code,
            reason: e.error_sub_string,
        },
        _ => DriverError::Rejected {
            kortex_code: u32::from(fields.error_code),
            sub_code: u32::from(fields.error_sub_code),
            reason: "error details were not received from the robot".to_owned(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncWriteExt;
    use tokio::net::TcpListener;

    use crate::client::wire::tests::hex;

    fn prefixed(frame: &[u8]) -> Vec<u8> {
        let mut out = wire::MAGIC.to_vec();
        out.extend_from_slice(&u32::try_from(frame.len()).unwrap().to_be_bytes());
        out.extend_from_slice(frame);
        out
    }

    /// The TCP bytes of a response frame with these header words and no payload.
    fn payloadless_reply(frame_info: u32, message_info: u32) -> Vec<u8> {
        let frame = Frame {
            header: Some(crate::pb::kinova::api::Header {
                frame_info,
                message_info,
                service_info: 0,
                payload_info: 0,
            }),
            payload: Vec::new(),
        }
        .encode_to_vec();
        prefixed(&frame)
    }

    fn timing() -> LinkTiming {
        LinkTiming {
            keepalive_interval: None,
            loss_timeout: Duration::from_millis(600),
            rpc_timeout: Duration::from_secs(3),
            write_timeout: Duration::from_millis(500),
        }
    }

    /// Message ids start at 1; the session id the robot assigns (the spec's success vector,
    /// session 5) is carried by the next request; an error frame becomes `Rejected`.
    #[tokio::test(start_paused = true)]
    async fn ids_session_copy_and_error_frames() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let robot = tokio::spawn(async move {
            let (mut socket, _) = listener.accept().await.unwrap();
            let first = wire::read_frame(&mut socket).await.unwrap();
            let h = wire::parse_header(&first.header.unwrap());
            assert_eq!(
                (h.session_id, h.message_id, h.function_uid),
                (0, 1, 0x10001)
            );
            // Section 1.7's success response, verbatim: session 5, message 1.
            let success = hex("0a 0f 0d 00 00 00 13 15 01 00 05 00 1d 01 00 01 10");
            socket.write_all(&prefixed(&success)).await.unwrap();
            let second = wire::read_frame(&mut socket).await.unwrap();
            let h = wire::parse_header(&second.header.unwrap());
            assert_eq!(
                (h.session_id, h.message_id, h.function_uid),
                (5, 2, 0x20070)
            );
            // Error response: ERROR_DEVICE (3) / ROBOT_NOT_MOVING (19) with an Error payload.
            let error = KortexError {
                error_code: 3,
                error_sub_code: 19,
                error_sub_string: "not moving".to_owned(),
            }
            .encode_to_vec();
            let frame = Frame {
                header: Some(crate::pb::kinova::api::Header {
                    frame_info: (1 << 28) | (3 << 24) | (3 << 12) | 19,
                    message_info: (5 << 16) | 2,
                    service_info: (1 << 28) | 0x20070,
                    payload_info: u32::try_from(error.len()).unwrap(),
                }),
                payload: error,
            }
            .encode_to_vec();
            socket.write_all(&prefixed(&frame)).await.unwrap();
            // Header-only error (no payload): codes from the header.
            let third = wire::read_frame(&mut socket).await.unwrap();
            let h = wire::parse_header(&third.header.unwrap());
            let reply = payloadless_reply(
                (1 << 28) | (3 << 24) | (1 << 12) | 12,
                (5 << 16) | u32::from(h.message_id),
            );
            socket.write_all(&reply).await.unwrap();
            socket
        });
        let stream = TcpStream::connect(addr).await.unwrap();
        let link = Link::start(stream, timing(), Arc::new(Mutex::new(None)));
        assert_eq!(
            link.call(0x10001, "CreateSession", Vec::new()).await,
            Ok(Vec::new())
        );
        assert_eq!(
            link.call(0x20070, "Stop", Vec::new()).await,
            Err(DriverError::Rejected {
                kortex_code: 3,
                sub_code: 19,
                reason: "not moving".to_owned()
            })
        );
        assert!(matches!(
            link.call(0x2007E, "GetMeasuredJointAngles", Vec::new())
                .await,
            Err(DriverError::Rejected {
                kortex_code: 1,
                sub_code: 12,
                ..
            })
        ));
        let _socket = robot.await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn message_ids_wrap_to_zero_after_65535() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let robot = tokio::spawn(async move {
            let (mut socket, _) = listener.accept().await.unwrap();
            let mut ids = Vec::new();
            for _ in 0..65_537u32 {
                let frame = wire::read_frame(&mut socket).await.unwrap();
                let h = wire::parse_header(&frame.header.unwrap());
                ids.push(h.message_id);
                let reply = payloadless_reply((1 << 28) | (3 << 24), u32::from(h.message_id));
                socket.write_all(&reply).await.unwrap();
            }
            ids
        });
        let stream = TcpStream::connect(addr).await.unwrap();
        let link = Link::start(stream, timing(), Arc::new(Mutex::new(None)));
        for _ in 0..65_537u32 {
            link.call(0x10003, "KeepAlive", Vec::new()).await.unwrap();
        }
        let ids = robot.await.unwrap();
        assert_eq!(ids[0], 1);
        assert_eq!(ids[65_534], 65_535);
        assert_eq!(ids[65_535], 0);
        assert_eq!(ids[65_536], 1);
    }
}
