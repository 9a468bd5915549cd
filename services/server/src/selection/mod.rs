//! A session's selection machinery, apart from the RPCs that drive it: the hologram-motion rule
//! ([`motion`], a pure function of the frames) and the broadcaster of selection events that
//! WatchSelection streams. The session owns one [`SelectionTracker`]; nothing here looks at the
//! session itself, so the session can hold it without a cycle.

pub mod motion;

pub use motion::{
    FRAME_INTERVAL_TOLERANCE_S, MAX_FRAME_RATE_HZ, MIN_FRAME_INTERVAL_S, MotionContext,
    MotionEvent, MotionOutcome, MotionState,
};

use holoplan_proto::pb;
use tokio::sync::broadcast;

/// Selection events kept for watchers that fall behind.
pub const SELECTION_EVENT_BUFFER: usize = 256;

/// A session's selection machinery: the hologram-motion state and the event broadcaster.
#[derive(Debug)]
pub struct SelectionTracker {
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
    pub fn new() -> Self {
        Self {
            motion: MotionState::default(),
            events: broadcast::channel(SELECTION_EVENT_BUFFER).0,
        }
    }

    /// A receiver of the events sent from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<pb::SelectionEvent> {
        self.events.subscribe()
    }

    /// Sends `event` to the watchers (none watching is fine).
    pub fn emit(&self, event: pb::SelectionEvent) {
        let _ = self.events.send(event);
    }
}
