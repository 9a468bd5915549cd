//! The executions running on this server's arm, kept outside every session lock: Heartbeat,
//! Stop and CloseSession find them without waiting behind another call.
//!
//! Contract:
//! - [`Executions::begin`] registers an execution of a session and returns its
//!   [`RunningExecution`]; the execution counts as running until every clone of that is dropped
//!   (the executor and the recorded stream each hold one, so "ended" means the execution's last
//!   record is queued).
//! - [`Executions::beat`] is a heartbeat for a session: it refreshes that session's running
//!   execution, and returns whether there was one.
//! - [`RunningExecution::heartbeat_deadline`] is when the arm must be stopped for want of a
//!   heartbeat (None when the execution does not need them).
//! - [`Executions::sessions`] lists the sessions whose execution runs now (a Stop is recorded in
//!   their files); [`Executions::ended`] waits until a session has none.
//! - Times are tokio's (`tokio::time::Instant`), so a paused-clock test controls them.
//!
//! One arm serves every session and refuses a second motion while one runs, so the registry
//! holds at most a handful of entries (one per execution still winding down).

use std::{
    collections::BTreeMap,
    sync::{
        Arc, Mutex, PoisonError,
        atomic::{AtomicU64, Ordering},
    },
};

use tokio::{
    sync::watch,
    time::{Duration, Instant},
};

/// The registry of running executions.
#[derive(Debug)]
pub(crate) struct Executions {
    running: Mutex<BTreeMap<u64, Entry>>,
    next_id: AtomicU64,
    /// Bumped whenever an execution ends, so that waiters look again.
    ended_tx: watch::Sender<u64>,
}

#[derive(Debug, Clone)]
struct Entry {
    session_id: String,
    /// The heartbeat timeout, when the execution needs heartbeats.
    heartbeat_timeout: Option<Duration>,
    last_heartbeat: Instant,
}

impl Default for Executions {
    fn default() -> Self {
        Self {
            running: Mutex::new(BTreeMap::new()),
            next_id: AtomicU64::new(0),
            ended_tx: watch::channel(0).0,
        }
    }
}

/// One running execution; it ends when the last clone is dropped.
#[derive(Debug, Clone)]
pub(crate) struct RunningExecution {
    inner: Arc<Registration>,
}

#[derive(Debug)]
struct Registration {
    registry: Arc<Executions>,
    id: u64,
}

impl Drop for Registration {
    fn drop(&mut self) {
        self.registry.table().remove(&self.id);
        self.registry
            .ended_tx
            .send_modify(|n| *n = n.wrapping_add(1));
    }
}

impl Executions {
    fn table(&self) -> std::sync::MutexGuard<'_, BTreeMap<u64, Entry>> {
        // The table holds plain data: a panic elsewhere cannot leave it half-written.
        self.running.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Registers an execution of `session_id`, needing a heartbeat at least every
    /// `heartbeat_timeout` when that is given (counted from now).
    pub(crate) fn begin(
        self: &Arc<Self>,
        session_id: &str,
        heartbeat_timeout: Option<Duration>,
    ) -> RunningExecution {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        self.table().insert(
            id,
            Entry {
                session_id: session_id.to_owned(),
                heartbeat_timeout,
                last_heartbeat: Instant::now(),
            },
        );
        RunningExecution {
            inner: Arc::new(Registration {
                registry: self.clone(),
                id,
            }),
        }
    }

    /// A heartbeat for `session_id`: refreshes its running executions; whether it had one.
    pub(crate) fn beat(&self, session_id: &str) -> bool {
        let now = Instant::now();
        let mut found = false;
        for entry in self
            .table()
            .values_mut()
            .filter(|e| e.session_id == session_id)
        {
            entry.last_heartbeat = now;
            found = true;
        }
        found
    }

    /// The sessions with an execution running now, each once, in id order.
    pub(crate) fn sessions(&self) -> Vec<String> {
        let mut ids: Vec<String> = self
            .table()
            .values()
            .map(|e| e.session_id.clone())
            .collect();
        ids.sort();
        ids.dedup();
        ids
    }

    /// Whether `session_id` has an execution running.
    pub(crate) fn is_running(&self, session_id: &str) -> bool {
        self.table().values().any(|e| e.session_id == session_id)
    }

    /// Waits until `session_id` has no execution running.
    pub(crate) async fn ended(&self, session_id: &str) {
        let mut ended = self.ended_tx.subscribe();
        while self.is_running(session_id) {
            if ended.changed().await.is_err() {
                return;
            }
        }
    }
}

impl RunningExecution {
    /// When the arm must be stopped for want of a heartbeat; None when none is needed.
    pub(crate) fn heartbeat_deadline(&self) -> Option<Instant> {
        let table = self.inner.registry.table();
        let entry = table.get(&self.inner.id)?;
        Some(entry.last_heartbeat + entry.heartbeat_timeout?)
    }

    /// The heartbeat timeout, when the execution needs heartbeats.
    pub(crate) fn heartbeat_timeout(&self) -> Option<Duration> {
        self.inner
            .registry
            .table()
            .get(&self.inner.id)
            .and_then(|e| e.heartbeat_timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn a_heartbeat_moves_the_deadline_and_only_for_its_session() {
        let registry = Arc::new(Executions::default());
        let timeout = Duration::from_secs(3);
        let a = registry.begin("a", Some(timeout));
        let b = registry.begin("b", None);
        let start = Instant::now();
        assert_eq!(a.heartbeat_deadline(), Some(start + timeout));
        assert_eq!(b.heartbeat_deadline(), None, "b needs no heartbeat");

        tokio::time::advance(Duration::from_secs(2)).await;
        assert!(registry.beat("a"));
        assert_eq!(
            a.heartbeat_deadline(),
            Some(start + Duration::from_secs(2) + timeout)
        );
        assert!(!registry.beat("c"), "no execution of c runs");
        assert_eq!(registry.sessions(), ["a", "b"]);
    }

    #[tokio::test]
    async fn an_execution_ends_when_its_last_holder_lets_go() {
        let registry = Arc::new(Executions::default());
        let running = registry.begin("s", None);
        let stream_side = running.clone();
        drop(running);
        assert!(registry.is_running("s"), "the stream still holds it");
        let waiter = {
            let registry = registry.clone();
            tokio::spawn(async move { registry.ended("s").await })
        };
        tokio::task::yield_now().await;
        assert!(!waiter.is_finished());
        drop(stream_side);
        waiter.await.unwrap();
        assert!(!registry.is_running("s"));
        assert!(!registry.beat("s"), "an ended execution takes no heartbeat");
        assert!(registry.sessions().is_empty());
    }
}
