//! The robot tape: every driver call the server makes for a recorded call, with what the robot
//! answered, is written to the call's recording (`/holoplan/robot/feedback`), and a replay
//! serves those answers back instead of asking a robot.
//!
//! Contract:
//! * Live, [`TapedRobot`] wraps the server's driver (every [`crate::state::ServerState`] has
//!   one). A driver call made inside [`observing`] (set around each handler by the service) is
//!   recorded for that call, in the order made; progress events of a started motion are
//!   recorded as they arrive, per motion ([`pb::RobotFeedback::execution`]), with their
//!   offset from the motion's start. Driver calls made outside any call (the connection
//!   supervisor, a shutdown) are not recorded: no answer depends on them. Nor are reads whose
//!   answer the call keeps in its effective request ([`unobserved`]: the joints a plan or a
//!   SolveIK starts from), which a replay takes from there.
//! * On replay, [`RecordedRobot`] is the driver: it answers each driver call from
//!   the recorded ones of the call being replayed ([`replaying`]), and never asks a robot. A
//!   call that asks for one the recording lacks gets an error, and the replay reports it.
//! * An execution's own timed decisions (a watchdog that stopped the arm) are recorded the same
//!   way ([`record_decision`]), in order with the driver calls; a replay takes them from the
//!   tape at the point they were made instead of judging time on its own clock. So is the
//!   moment an execution set its session's final state ([`record_execution_ended`]), which a
//!   replay does not let happen before the calls recorded before it have been replayed.
//! * Spawned work that drives the robot for a call (an Execute's executor, a WatchRobot stream)
//!   is spawned with [`spawn`], which carries the call's observer and replay key along.

pub(crate) mod codec;
mod recorded;
mod taped;

use std::{
    future::Future,
    sync::{
        Arc, Mutex, PoisonError,
        atomic::{AtomicU32, Ordering},
    },
};

use holoplan_proto::pb;

pub use recorded::{Gap, RecordedRobot};
pub(crate) use taped::TapedRobot;

use crate::recording::CallRecorder;

tokio::task_local! {
    /// The observer of the call running on this task (live: where driver calls are recorded).
    static OBSERVER: Option<Arc<Observer>>;
    /// The recorded call a replay is feeding on this task (which recorded answers to serve).
    static REPLAY_CALL: Option<u32>;
}

/// Where the driver calls of one call go.
#[derive(Debug)]
pub(crate) struct Observer {
    sink: Sink,
    /// Motions started so far by the call (the next one's `execution` index).
    executions: AtomicU32,
}

#[derive(Debug)]
enum Sink {
    /// Written at once to the call's recording.
    Recorder(CallRecorder),
    /// Kept until the call knows its number (Stop, EmergencyStop: recorded after they acted).
    Buffer(Mutex<Vec<pb::RobotFeedback>>),
}

impl Observer {
    /// Records into `recorder` (the call's).
    pub(crate) fn recording(recorder: CallRecorder) -> Arc<Self> {
        Arc::new(Self {
            sink: Sink::Recorder(recorder),
            executions: AtomicU32::new(0),
        })
    }

    /// Keeps the observations for [`Observer::take`].
    pub(crate) fn buffering() -> Arc<Self> {
        Arc::new(Self {
            sink: Sink::Buffer(Mutex::new(Vec::new())),
            executions: AtomicU32::new(0),
        })
    }

    /// The buffered observations (none for a recording observer).
    pub(crate) fn take(&self) -> Vec<pb::RobotFeedback> {
        match &self.sink {
            Sink::Recorder(_) => Vec::new(),
            Sink::Buffer(buffer) => {
                std::mem::take(&mut *buffer.lock().unwrap_or_else(PoisonError::into_inner))
            }
        }
    }

    fn observe(&self, feedback: pb::RobotFeedback) {
        match &self.sink {
            Sink::Recorder(recorder) => recorder.robot_feedback(feedback),
            Sink::Buffer(buffer) => buffer
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .push(feedback),
        }
    }

    fn next_execution(&self) -> u32 {
        self.executions.fetch_add(1, Ordering::Relaxed)
    }
}

/// Runs `future` (a call's handler) with its driver calls observed by `observer` (None: not
/// recorded). A replay key set around it stays.
pub(crate) async fn observing<F: Future>(observer: Option<Arc<Observer>>, future: F) -> F::Output {
    OBSERVER.scope(observer, future).await
}

/// Runs `future` with its driver calls not recorded: for a read whose answer the call records in
/// its effective request instead (a replay takes it from there and never makes the read).
pub(crate) async fn unobserved<F: Future>(future: F) -> F::Output {
    OBSERVER.scope(None, future).await
}

/// [`observing`] for a handler that is not async (it spawns the work that drives the robot).
pub(crate) fn observing_sync<R>(observer: Option<Arc<Observer>>, f: impl FnOnce() -> R) -> R {
    OBSERVER.sync_scope(observer, f)
}

/// Records a decision the running call's execution made on the server's clock (a watchdog
/// that fired), before the stop it causes: a replay makes it again at the same point
/// ([`RecordedRobot::decision`]).
pub(crate) fn record_decision(decision: pb::RecordedDecision) {
    if let Some(observer) = current_observer() {
        observer.observe(pb::RobotFeedback {
            op: pb::RobotOp::Decision as i32,
            decision: Some(decision),
            ..Default::default()
        });
    }
}

/// Records that the running call's execution set its session's final state: called with the
/// session lock held, so the record's log time orders the change exactly among the session's
/// calls, and a replay makes it at the same place ([`RecordedRobot::may_end`]).
pub(crate) fn record_execution_ended() {
    if let Some(observer) = current_observer() {
        observer.observe(pb::RobotFeedback {
            op: pb::RobotOp::ExecutionEnded as i32,
            ..Default::default()
        });
    }
}

/// Runs `future` (one replayed call) with its driver calls answered from recorded call `call`.
pub(crate) async fn replaying<F: Future>(call: u32, future: F) -> F::Output {
    REPLAY_CALL.scope(Some(call), future).await
}

/// The observer of the call running on this task, if any.
fn current_observer() -> Option<Arc<Observer>> {
    OBSERVER.try_with(Clone::clone).ok().flatten()
}

/// The recorded call a replay is feeding on this task, if any.
pub(crate) fn current_replay_call() -> Option<u32> {
    REPLAY_CALL.try_with(|c| *c).ok().flatten()
}

/// `tokio::spawn`, carrying the running call's observer and replay key into the new task: for
/// work that drives the robot on the call's behalf after its handler returned.
pub(crate) fn spawn<F>(future: F) -> tokio::task::JoinHandle<F::Output>
where
    F: Future + Send + 'static,
    F::Output: Send + 'static,
{
    let observer = current_observer();
    let replay = current_replay_call();
    tokio::spawn(OBSERVER.scope(observer, REPLAY_CALL.scope(replay, future)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn spawned_work_keeps_the_calls_keys_and_other_tasks_do_not_see_them() {
        let observer = Observer::buffering();
        let seen = observing(
            Some(observer.clone()),
            replaying(7, async {
                spawn(async { (current_observer().is_some(), current_replay_call()) })
                    .await
                    .unwrap()
            }),
        )
        .await;
        assert_eq!(seen, (true, Some(7)));
        let outside = tokio::spawn(async { (current_observer().is_some(), current_replay_call()) })
            .await
            .unwrap();
        assert_eq!(outside, (false, None));
    }

    #[test]
    fn a_buffering_observer_gives_its_observations_once() {
        let observer = Observer::buffering();
        observer.observe(pb::RobotFeedback {
            op: pb::RobotOp::Stop as i32,
            ..Default::default()
        });
        assert_eq!(observer.take().len(), 1);
        assert!(observer.take().is_empty());
        assert_eq!(observer.next_execution(), 0);
        assert_eq!(observer.next_execution(), 1);
    }
}
