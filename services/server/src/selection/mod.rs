//! A session's selection machinery, apart from the RPCs that drive it: the hologram-motion rule
//! ([`motion`], a pure function of the frames) and the broadcaster of selection events that
//! WatchSelection streams. The session owns one [`SelectionTracker`]; nothing here looks at the
//! session itself, so the session can hold it without a cycle.

pub(crate) mod motion;

pub(crate) use motion::{MotionContext, MotionEvent, MotionState};

use holoplan_proto::pb;
use tokio::sync::broadcast;

/// Selection events kept for watchers that fall behind.
pub(crate) const SELECTION_EVENT_BUFFER: usize = 256;

/// A session's selection machinery: the hologram-motion state and the event broadcaster.
#[derive(Debug)]
pub(crate) struct SelectionTracker {
    /// The hologram-motion rule's memory.
    pub motion: MotionState,
    events: broadcast::Sender<pb::SelectionEvent>,
}

impl Default for SelectionTracker {
    fn default() -> Self {
        Self::new()
    }
}

impl SelectionTracker {
    /// No frames seen, no watchers.
    pub(crate) fn new() -> Self {
        Self {
            motion: MotionState::default(),
            events: broadcast::channel(SELECTION_EVENT_BUFFER).0,
        }
    }

    /// A receiver of the events sent from now on.
    pub(crate) fn subscribe(&self) -> broadcast::Receiver<pb::SelectionEvent> {
        self.events.subscribe()
    }

    /// Sends `event` to the watchers (none watching is fine).
    pub(crate) fn emit(&self, event: pb::SelectionEvent) {
        let _ = self.events.send(event);
    }
}
