//! The open server streams, capped per session and per connection, and ended with their
//! session (ARCHITECTURE.md, "Limits").
//!
//! Contract:
//! - [`OpenStreams::open`] admits one more stream of a streaming RPC for a session (if the call
//!   names one) and a connection (its peer address, if known): at most
//!   [`MAX_STREAMS_PER_SCOPE`] of each RPC in each, RESOURCE_EXHAUSTED past it, saying which.
//!   The returned [`StreamPermit`] holds the places until it is dropped (the stream's end, its
//!   last record written).
//! - [`OpenStreams::close_session`] tells every stream of a session that it closed
//!   ([`StreamPermit::session_closed`] resolves), and [`OpenStreams::drained`] waits until they
//!   have all let go.
//! - Counts are plain map entries under one mutex, removed at zero: the map holds only what is
//!   open.

use std::{
    collections::BTreeMap,
    net::SocketAddr,
    sync::{Arc, Mutex, PoisonError},
};

use tokio::sync::watch;

use crate::error::ServiceError;

/// The most open streams of one streaming RPC per session, and per connection.
pub(crate) const MAX_STREAMS_PER_SCOPE: usize = 8;

/// The streaming RPCs.
pub(crate) const STREAMING_RPCS: [&str; 4] = [
    "StreamCandidates",
    "WatchSelection",
    "Execute",
    "WatchRobot",
];

#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Scope {
    Session(String),
    Connection(SocketAddr),
}

/// The registry of open streams.
#[derive(Debug, Default)]
pub(crate) struct OpenStreams {
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    open: BTreeMap<(Scope, &'static str), usize>,
    /// Per session with a stream open: turns true when the session closes.
    closed: BTreeMap<String, watch::Sender<bool>>,
}

/// One admitted stream's places; released when dropped.
#[derive(Debug)]
pub(crate) struct StreamPermit {
    registry: Arc<OpenStreams>,
    keys: Vec<(Scope, &'static str)>,
    session_closed: Option<watch::Receiver<bool>>,
}

impl OpenStreams {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // Plain counters: a panic elsewhere cannot leave them half-updated.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Admits a stream of `rpc` for `session` and `peer` (either may be unknown).
    pub(crate) fn open(
        self: &Arc<Self>,
        rpc: &'static str,
        session: Option<&str>,
        peer: Option<SocketAddr>,
    ) -> Result<StreamPermit, ServiceError> {
        let mut keys = Vec::with_capacity(2);
        if let Some(id) = session.filter(|id| !id.is_empty()) {
            keys.push((Scope::Session(id.to_owned()), rpc));
        }
        if let Some(peer) = peer {
            keys.push((Scope::Connection(peer), rpc));
        }
        let mut inner = self.lock();
        for key in &keys {
            if inner.open.get(key).copied().unwrap_or(0) >= MAX_STREAMS_PER_SCOPE {
                return Err(ServiceError::ResourceExhausted {
                    what: what(rpc, matches!(key.0, Scope::Session(_))),
                    limit: MAX_STREAMS_PER_SCOPE,
                });
            }
        }
        for key in &keys {
            *inner.open.entry(key.clone()).or_insert(0) += 1;
        }
        let session_closed = session.filter(|id| !id.is_empty()).map(|id| {
            inner
                .closed
                .entry(id.to_owned())
                .or_insert_with(|| watch::channel(false).0)
                .subscribe()
        });
        Ok(StreamPermit {
            registry: self.clone(),
            keys,
            session_closed,
        })
    }

    /// Tells the streams of session `id` that it closed.
    pub(crate) fn close_session(&self, id: &str) {
        if let Some(closed) = self.lock().closed.get(id) {
            closed.send_replace(true);
        }
    }

    /// How many streams of session `id` are open.
    pub(crate) fn open_in_session(&self, id: &str) -> usize {
        let inner = self.lock();
        STREAMING_RPCS
            .iter()
            .map(|rpc| {
                inner
                    .open
                    .get(&(Scope::Session(id.to_owned()), *rpc))
                    .copied()
                    .unwrap_or(0)
            })
            .sum()
    }

    /// Waits until session `id` has no stream open.
    pub(crate) async fn drained(&self, id: &str) {
        let Some(mut closed) = self.lock().closed.get(id).map(watch::Sender::subscribe) else {
            return;
        };
        while self.open_in_session(id) > 0 {
            // The sender is dropped (and this ends) when the last stream of the session goes.
            if closed.changed().await.is_err() {
                return;
            }
        }
    }
}

impl StreamPermit {
    /// Resolves when the stream's session closes; never for a stream without a session.
    pub(crate) async fn session_closed(&mut self) {
        match &mut self.session_closed {
            Some(closed) => {
                let _ = closed.wait_for(|c| *c).await;
            }
            None => std::future::pending().await,
        }
    }
}

impl Drop for StreamPermit {
    fn drop(&mut self) {
        let mut inner = self.registry.lock();
        for key in &self.keys {
            if let Some(n) = inner.open.get_mut(key) {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    inner.open.remove(key);
                }
            }
            if let (Scope::Session(id), _) = key {
                let still_open = STREAMING_RPCS
                    .iter()
                    .any(|rpc| inner.open.contains_key(&(Scope::Session(id.clone()), *rpc)));
                if !still_open && let Some(closed) = inner.closed.remove(id) {
                    // Wakes `drained`: its receiver sees the sender gone.
                    drop(closed);
                }
            }
        }
    }
}

/// What ran out, for the RESOURCE_EXHAUSTED message.
fn what(rpc: &str, per_session: bool) -> &'static str {
    match (rpc, per_session) {
        ("StreamCandidates", true) => "open StreamCandidates streams of this session",
        ("StreamCandidates", false) => "open StreamCandidates streams on this connection",
        ("WatchSelection", true) => "open WatchSelection streams of this session",
        ("WatchSelection", false) => "open WatchSelection streams on this connection",
        ("Execute", true) => "open Execute streams of this session",
        ("Execute", false) => "open Execute streams on this connection",
        ("WatchRobot", true) => "open WatchRobot streams of this session",
        ("WatchRobot", false) => "open WatchRobot streams on this connection",
        (_, true) => "open streams of this session",
        (_, false) => "open streams on this connection",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(port: u16) -> Option<SocketAddr> {
        Some(SocketAddr::from(([127, 0, 0, 1], port)))
    }

    #[test]
    fn eight_per_session_and_per_connection_then_resource_exhausted() {
        let streams = Arc::new(OpenStreams::default());
        // Eight on one connection, each of another session: the connection is full.
        let held: Vec<_> = (0..8)
            .map(|i| {
                streams
                    .open("WatchRobot", Some(&format!("s{i}")), peer(1))
                    .unwrap()
            })
            .collect();
        let e = streams.open("WatchRobot", Some("s9"), peer(1)).unwrap_err();
        assert!(
            e.to_string()
                .contains("WatchRobot streams on this connection"),
            "{e}"
        );
        assert!(e.to_string().contains('8'), "{e}");
        // Another RPC, or another connection, is counted apart.
        let _other_rpc = streams.open("WatchSelection", Some("s9"), peer(1)).unwrap();
        drop(held);
        // Eight of one session over several connections: the session is full.
        let held: Vec<_> = (0..8)
            .map(|i| streams.open("WatchRobot", Some("s"), peer(10 + i)).unwrap())
            .collect();
        let e = streams.open("WatchRobot", Some("s"), peer(99)).unwrap_err();
        assert!(
            e.to_string().contains("WatchRobot streams of this session"),
            "{e}"
        );
        drop(held);
        streams.open("WatchRobot", Some("s"), peer(99)).unwrap();
    }

    #[tokio::test]
    async fn closing_a_session_ends_its_streams_and_drained_waits_for_them() {
        let streams = Arc::new(OpenStreams::default());
        let mut a = streams.open("WatchSelection", Some("a"), peer(1)).unwrap();
        let mut b = streams.open("WatchSelection", Some("b"), peer(1)).unwrap();
        streams.close_session("a");
        tokio::time::timeout(std::time::Duration::from_secs(5), a.session_closed())
            .await
            .expect("a's stream is told");
        let b_told =
            tokio::time::timeout(std::time::Duration::from_millis(20), b.session_closed()).await;
        assert!(b_told.is_err(), "b's session is open");
        let waiter = {
            let streams = streams.clone();
            tokio::spawn(async move { streams.drained("a").await })
        };
        tokio::task::yield_now().await;
        assert!(!waiter.is_finished());
        drop(a);
        waiter.await.unwrap();
        assert_eq!(streams.open_in_session("a"), 0);
        assert_eq!(streams.open_in_session("b"), 1);
    }
}
