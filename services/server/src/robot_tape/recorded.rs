//! `RecordedRobot`: the robot a replay drives. It is no robot at all: every driver call the
//! replayed service makes is answered from the recording's `/holoplan/robot/feedback` records
//! of the call being replayed ([`super`]), so nothing a live session got from its
//! robot (simulated or Kortex) is asked of a driver again.
//!
//! Contract:
//! * A call's driver calls are served in the order recorded; each must be the driver call
//!   recorded next for that call. Asking for one the recording lacks (another call, another
//!   operation, one too many) is a *gap*: the driver call fails, and [`RecordedRobot::gap`]
//!   keeps the first one for the replay to report (a replay error that names the call and the
//!   operation, never a silent difference).
//! * A started motion's progress events are delivered in order, each as long after the motion's
//!   start on the replay's clock (paused: no real time passes) as it came after it when
//!   recorded, and not before the replay has started every call recorded before the event
//!   ([`RecordedRobot::release_until`]): the event that a Stop caused comes after the Stop.
//! * An execution's recorded decisions ([`RecordedRobot::decision`]) are served in their place
//!   among the call's driver calls, when the execution has seen as many progress events as
//!   when it made them.
//! * An execution sets its session's final state no sooner than the replay has started every
//!   call recorded before it did ([`RecordedRobot::may_end`]).
//! * WatchRobot's changes are served as recorded; after the last one it waits for ever (the
//!   recorded stream ended when its client left, which the replay repeats).

use std::{
    collections::{BTreeMap, VecDeque},
    fmt,
    sync::{Mutex, PoisonError},
    time::Duration,
};

use async_trait::async_trait;
use holoplan_kortex::{
    ArmState, ConnectionState, DriverError, GripperState, JointState, JointTrajectory, Progress,
    ProgressStream, ProtectionZone, RobotDriver, RobotState,
};
use holoplan_proto::pb;
use tokio::sync::{mpsc, watch};

use super::{codec, current_replay_call};

/// A driver call the recording cannot answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Gap {
    /// The replayed call that made it (None: outside any replayed call).
    pub call: Option<u32>,
    /// What was asked and what the recording has.
    pub what: String,
}

impl fmt::Display for Gap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.call {
            Some(call) => write!(f, "call {call}: {}", self.what),
            None => f.write_str(&self.what),
        }
    }
}

/// A recorded progress event, its offset from the motion's start, and its log time.
type TimedProgress = (Progress, Duration, u64);

#[derive(Default)]
struct Tape {
    /// Each call's driver calls (progress aside), in recorded order.
    calls: BTreeMap<u32, VecDeque<pb::RobotFeedback>>,
    /// Each motion's progress, by (call, execution).
    progress: BTreeMap<(u32, u32), VecDeque<TimedProgress>>,
    /// When each call's execution set its session's final state (format 4 on).
    ends: BTreeMap<u32, u64>,
    gap: Option<Gap>,
}

/// A robot that answers every driver call from a recording.
pub struct RecordedRobot {
    tape: Mutex<Tape>,
    /// What `watch_state` holds: the first recorded state; it never changes (changes are
    /// served by `changed`).
    state: watch::Sender<RobotState>,
    /// Progress recorded before this log time may be delivered (see the module doc).
    released: watch::Sender<u64>,
    /// The log times of started motions' events not delivered yet (with their counts): what
    /// [`RecordedRobot::delivered_before`] waits on.
    undelivered: std::sync::Arc<watch::Sender<BTreeMap<u64, u32>>>,
}

impl fmt::Debug for RecordedRobot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RecordedRobot").finish_non_exhaustive()
    }
}

fn op_name(op: i32) -> String {
    pb::RobotOp::try_from(op).map_or_else(
        |_| format!("operation {op}"),
        |o| {
            o.as_str_name()
                .trim_start_matches("ROBOT_OP_")
                .to_ascii_lowercase()
        },
    )
}

fn idle_state() -> RobotState {
    RobotState {
        connection: ConnectionState::Connected,
        joints: JointState::default(),
        faults: Vec::new(),
        gripper: GripperState::default(),
        arm: ArmState::Idle,
    }
}

impl RecordedRobot {
    /// A robot serving `feedback` (in recorded order, each with its log time). A record that
    /// does not decode is refused with its index and why.
    pub fn new(feedback: &[(pb::RobotFeedback, u64)]) -> Result<Self, (usize, String)> {
        let mut tape = Tape::default();
        let mut first_state = None;
        for (index, (record, log_time_ns)) in feedback.iter().enumerate() {
            let bad = |why: String| (index, why);
            match pb::RobotOp::try_from(record.op) {
                Ok(pb::RobotOp::Progress) => {
                    let event = record
                        .progress
                        .as_ref()
                        .ok_or_else(|| bad("a progress record without its event".into()))
                        .and_then(|p| codec::progress_from_wire(p).map_err(bad))?;
                    tape.progress
                        .entry((record.call, record.execution))
                        .or_default()
                        .push_back((event, Duration::from_nanos(record.offset_ns), *log_time_ns));
                }
                Ok(pb::RobotOp::ExecutionEnded) => {
                    if tape.ends.insert(record.call, *log_time_ns).is_some() {
                        return Err(bad("a second end of the same call's execution".into()));
                    }
                }
                Ok(pb::RobotOp::Unspecified) | Err(_) => {
                    return Err(bad(format!("unknown operation {}", record.op)));
                }
                Ok(op) => {
                    if op == pb::RobotOp::Decision {
                        let known = record.decision.as_ref().is_some_and(|d| {
                            !matches!(
                                pb::StopCause::try_from(d.cause),
                                Ok(pb::StopCause::Unspecified) | Err(_)
                            )
                        });
                        if !known {
                            return Err(bad("a decision record without a known cause".into()));
                        }
                    }
                    if let Some(state) = &record.state {
                        let state = codec::state_from_wire(state).map_err(bad)?;
                        first_state.get_or_insert(state);
                    }
                    if let Some(error) = &record.error {
                        codec::error_from_wire(error).map_err(bad)?;
                    }
                    tape.calls
                        .entry(record.call)
                        .or_default()
                        .push_back(record.clone());
                }
            }
        }
        Ok(Self {
            tape: Mutex::new(tape),
            state: watch::Sender::new(first_state.unwrap_or_else(idle_state)),
            released: watch::Sender::new(u64::MAX),
            undelivered: std::sync::Arc::new(watch::Sender::new(BTreeMap::new())),
        })
    }

    /// Waits until every progress event of a started motion that was recorded before
    /// `log_time_ns` has been delivered to its stream (the paused clock runs meanwhile, to the
    /// events' offsets): the replay calls it before each call, so that an execution's reaction
    /// to what the robot reported before that call (a motion ended, the session ABORTED) has
    /// happened by then, as it had when recorded. Whether it had to wait for any.
    pub async fn delivered_before(&self, log_time_ns: u64) -> bool {
        let done = |pending: &BTreeMap<u64, u32>| pending.range(..log_time_ns).next().is_none();
        let mut undelivered = self.undelivered.subscribe();
        if done(&undelivered.borrow_and_update()) {
            return false;
        }
        let _ = undelivered.wait_for(done).await;
        true
    }

    /// Lets what was recorded before `log_time_ns` happen: progress events, and executions'
    /// ends ([`RecordedRobot::may_end`]). The replay passes a call's own request log time
    /// while it makes the call, and the next call's once it has been made (u64::MAX after
    /// the last). Everything flows until the first call.
    pub fn release_until(&self, log_time_ns: u64) {
        self.released.send_replace(log_time_ns);
    }

    /// The first driver call the recording could not answer, if any.
    pub fn gap(&self) -> Option<Gap> {
        self.tape
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .gap
            .clone()
    }

    /// The next recorded driver call of the call being replayed, if it is `op`; otherwise a
    /// gap (kept) and the error the driver call answers.
    fn take(&self, op: pb::RobotOp) -> Result<pb::RobotFeedback, DriverError> {
        let call = current_replay_call();
        let mut tape = self.tape.lock().unwrap_or_else(PoisonError::into_inner);
        let asked = op_name(op as i32);
        let what = match call {
            None => format!("the robot was asked for {asked} outside any replayed call"),
            Some(call) => match tape.calls.get_mut(&call) {
                Some(queue) if queue.front().is_some_and(|f| f.op == op as i32) => {
                    return Ok(queue.pop_front().unwrap_or_default());
                }
                Some(queue) if !queue.is_empty() => format!(
                    "the robot was asked for {asked}; the recording has {} next",
                    op_name(queue.front().map_or(0, |f| f.op))
                ),
                _ => format!("the robot was asked for {asked}; the recording has no more"),
            },
        };
        let gap = Gap { call, what };
        let error = DriverError::Protocol {
            detail: format!("replay: {gap}"),
        };
        tape.gap.get_or_insert(gap);
        Err(error)
    }

    /// The decision the call being replayed recorded next, if it was made after
    /// `after_progress` progress events (then taken): the replayed execution makes it now, as
    /// the recorded one did at this point. None when the call's next record is anything else.
    pub fn decision(&self, after_progress: u32) -> Option<pb::RecordedDecision> {
        let call = current_replay_call()?;
        let mut tape = self.tape.lock().unwrap_or_else(PoisonError::into_inner);
        let queue = tape.calls.get_mut(&call)?;
        let due = queue.front().is_some_and(|f| {
            f.op == pb::RobotOp::Decision as i32
                && f.decision
                    .as_ref()
                    .is_some_and(|d| d.after_progress == after_progress)
        });
        if !due {
            return None;
        }
        queue.pop_front().and_then(|f| f.decision)
    }

    /// Waits until the execution of the call being replayed may set its session's final state:
    /// until the replay has started every call recorded before it did
    /// ([`RecordedRobot::release_until`] has passed its log time). At once outside a replayed
    /// call, or for a recording without that record (format 3 and older), whose executions end
    /// as soon as the robot's last event has reached them.
    pub async fn may_end(&self) {
        let Some(call) = current_replay_call() else {
            return;
        };
        let end = self
            .tape
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .ends
            .get(&call)
            .copied();
        if let Some(end) = end {
            let mut released = self.released.subscribe();
            let _ = released.wait_for(|&r| r > end).await;
        }
    }

    /// `take` for a driver call that answers success or the recorded error.
    fn outcome(&self, op: pb::RobotOp) -> Result<(), DriverError> {
        let record = self.take(op)?;
        match &record.error {
            Some(error) => Err(recorded_error(error)),
            None => Ok(()),
        }
    }

    /// Whether the call being replayed has a recorded change next (then taken).
    fn take_change(&self) -> bool {
        let Some(call) = current_replay_call() else {
            return false;
        };
        let mut tape = self.tape.lock().unwrap_or_else(PoisonError::into_inner);
        match tape.calls.get_mut(&call) {
            Some(queue)
                if queue
                    .front()
                    .is_some_and(|f| f.op == pb::RobotOp::StateChanged as i32) =>
            {
                queue.pop_front();
                true
            }
            _ => false,
        }
    }

    fn progress_of(&self, call: u32, execution: u32) -> VecDeque<TimedProgress> {
        self.tape
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .progress
            .remove(&(call, execution))
            .unwrap_or_default()
    }
}

/// A recorded error (checked when the tape was read).
fn recorded_error(error: &pb::RecordedDriverError) -> DriverError {
    codec::error_from_wire(error).unwrap_or_else(|detail| DriverError::Protocol { detail })
}

#[async_trait]
impl RobotDriver for RecordedRobot {
    async fn connect(&self) -> Result<(), DriverError> {
        Ok(())
    }

    async fn disconnect(&self) -> Result<(), DriverError> {
        Ok(())
    }

    async fn joint_state(&self) -> Result<JointState, DriverError> {
        let record = self.take(pb::RobotOp::JointState)?;
        match &record.error {
            Some(error) => Err(recorded_error(error)),
            None => Ok(codec::joints_from_wire(record.joints.as_ref())),
        }
    }

    async fn execute(&self, _trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        let record = self.take(pb::RobotOp::Execute)?;
        if let Some(error) = &record.error {
            return Err(recorded_error(error));
        }
        let events = self.progress_of(record.call, record.execution);
        let (tx, rx) = mpsc::unbounded_channel();
        let start = tokio::time::Instant::now();
        let mut released = self.released.subscribe();
        let undelivered = self.undelivered.clone();
        undelivered.send_modify(|pending| {
            for (_, _, log_time_ns) in &events {
                *pending.entry(*log_time_ns).or_default() += 1;
            }
        });
        let delivered = move |log_time_ns: u64| {
            undelivered.send_modify(|pending| {
                if let Some(count) = pending.get_mut(&log_time_ns) {
                    *count -= 1;
                    if *count == 0 {
                        pending.remove(&log_time_ns);
                    }
                }
            });
        };
        tokio::spawn(async move {
            let mut events = events.into_iter();
            while let Some((event, offset, log_time_ns)) = events.next() {
                tokio::time::sleep_until(start + offset).await;
                let sent =
                    released.wait_for(|&r| r > log_time_ns).await.is_ok() && tx.send(event).is_ok();
                delivered(log_time_ns);
                if !sent {
                    // Nobody waits for the rest: they count as delivered.
                    for (_, _, later) in events.by_ref() {
                        delivered(later);
                    }
                    return;
                }
            }
        });
        Ok(rx)
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.outcome(pb::RobotOp::Stop)
    }

    async fn emergency_stop(&self) -> Result<(), DriverError> {
        self.outcome(pb::RobotOp::EmergencyStop)
    }

    async fn clear_faults(&self) -> Result<(), DriverError> {
        self.outcome(pb::RobotOp::ClearFaults)
    }

    async fn command_gripper(&self, _position: f64) -> Result<(), DriverError> {
        self.outcome(pb::RobotOp::CommandGripper)
    }

    fn watch_state(&self) -> watch::Receiver<RobotState> {
        self.state.subscribe()
    }

    async fn snapshot(&self) -> RobotState {
        match self.take(pb::RobotOp::Snapshot) {
            Ok(record) => record
                .state
                .as_ref()
                .and_then(|s| codec::state_from_wire(s).ok())
                .unwrap_or_else(idle_state),
            // The gap is kept and reported; the answer built on this state is not compared.
            Err(error) => RobotState {
                connection: ConnectionState::Disconnected {
                    reason: error.to_string(),
                },
                ..idle_state()
            },
        }
    }

    async fn changed(&self, _watch: &mut watch::Receiver<RobotState>) -> bool {
        if self.take_change() {
            return true;
        }
        std::future::pending().await
    }

    async fn sync_protection_zones(&self, _zones: &[ProtectionZone]) -> Result<(), DriverError> {
        self.outcome(pb::RobotOp::SyncProtectionZones)
    }
}

#[cfg(test)]
mod tests {
    use holoplan_kortex::ProgressStatus;

    use super::*;
    use crate::robot_tape::{
        codec::{progress_to_wire, state_to_wire},
        replaying,
    };

    /// `records` with log times 1, 2, 3, ... ms.
    fn timed(records: Vec<pb::RobotFeedback>) -> Vec<(pb::RobotFeedback, u64)> {
        records
            .into_iter()
            .zip((1..).map(|ms| ms * 1_000_000))
            .collect()
    }

    fn joints_record(call: u32, q0: f64) -> pb::RobotFeedback {
        pb::RobotFeedback {
            call,
            op: pb::RobotOp::JointState as i32,
            joints: Some(pb::JointState {
                names: vec![],
                positions_rad: vec![q0, 0.1],
                velocities_rad_s: vec![0.0; 2],
            }),
            ..Default::default()
        }
    }

    fn op(call: u32, op: pb::RobotOp) -> pb::RobotFeedback {
        pb::RobotFeedback {
            call,
            op: op as i32,
            ..Default::default()
        }
    }

    fn progress(call: u32, seq: u32, offset_ms: u64, status: ProgressStatus) -> pb::RobotFeedback {
        pb::RobotFeedback {
            call,
            op: pb::RobotOp::Progress as i32,
            progress: Some(progress_to_wire(&Progress {
                seq,
                time_from_start_s: f64::from(seq) * 0.04,
                fraction: f64::from(seq) / 2.0,
                joints: JointState::default(),
                status,
            })),
            offset_ns: offset_ms * 1_000_000,
            ..Default::default()
        }
    }

    fn decision(call: u32, cause: pb::StopCause, after_progress: u32) -> pb::RobotFeedback {
        pb::RobotFeedback {
            decision: Some(pb::RecordedDecision {
                cause: cause as i32,
                after_progress,
                heartbeat_timeout_ms: 3000,
                recording_fault: String::new(),
            }),
            ..op(call, pb::RobotOp::Decision)
        }
    }

    #[tokio::test]
    async fn a_decision_is_served_at_its_point_and_only_there() {
        let robot = RecordedRobot::new(&timed(vec![
            op(3, pb::RobotOp::Execute),
            decision(3, pb::StopCause::NoHeartbeat, 2),
            op(3, pb::RobotOp::Stop),
        ]))
        .unwrap();
        replaying(3, async {
            // Not before the motion started, nor before 2 events were seen.
            assert!(robot.decision(0).is_none());
            robot.execute(JointTrajectory::default()).await.unwrap();
            assert!(robot.decision(1).is_none());
            let made = robot.decision(2).expect("due after 2 events");
            assert_eq!(made.cause, pb::StopCause::NoHeartbeat as i32);
            assert_eq!(made.heartbeat_timeout_ms, 3000);
            // Taken once; the stop it caused comes next.
            assert!(robot.decision(2).is_none());
            robot.stop().await.unwrap();
        })
        .await;
        // Another call never sees it.
        assert!(replaying(4, async { robot.decision(2) }).await.is_none());
        assert!(robot.gap().is_none());
    }

    #[test]
    fn a_decision_without_a_known_cause_is_refused() {
        for bad in [
            op(3, pb::RobotOp::Decision),
            decision(3, pb::StopCause::Unspecified, 0),
        ] {
            let (index, why) = RecordedRobot::new(&timed(vec![bad])).unwrap_err();
            assert_eq!(index, 0);
            assert!(why.contains("decision"), "{why}");
        }
    }

    #[tokio::test]
    async fn each_call_gets_its_own_answers_in_order_whatever_runs_between() {
        let robot = RecordedRobot::new(&timed(vec![
            joints_record(3, 0.5),
            joints_record(5, 0.7),
            joints_record(3, 0.6),
        ]))
        .unwrap();
        let q = |call| {
            let robot = &robot;
            replaying(call, async move {
                robot.joint_state().await.unwrap().positions_rad[0]
            })
        };
        assert_eq!(q(5).await.to_bits(), 0.7f64.to_bits());
        assert_eq!(q(3).await.to_bits(), 0.5f64.to_bits());
        assert_eq!(q(3).await.to_bits(), 0.6f64.to_bits());
        assert!(robot.gap().is_none());
    }

    #[tokio::test]
    async fn asking_for_what_was_not_recorded_is_a_gap_that_names_the_call() {
        let robot = RecordedRobot::new(&timed(vec![joints_record(3, 0.5)])).unwrap();
        // Another operation than the one recorded next.
        let stop = replaying(3, robot.stop()).await;
        assert!(stop.is_err());
        let gap = robot.gap().unwrap();
        assert_eq!(gap.call, Some(3));
        assert!(
            gap.what.contains("stop") && gap.what.contains("joint_state"),
            "{gap}"
        );
        // One too many, and outside any call: the first gap is the one kept.
        assert!(replaying(9, robot.joint_state()).await.is_err());
        assert!(robot.joint_state().await.is_err());
        assert_eq!(robot.gap().unwrap().call, Some(3));
    }

    #[tokio::test]
    async fn recorded_errors_and_states_are_served_as_recorded() {
        let mut failed = op(4, pb::RobotOp::CommandGripper);
        failed.error = Some(pb::RecordedDriverError {
            class: "faulted".into(),
            text: "robot faulted: emergency stop".into(),
        });
        let mut snapshot = op(4, pb::RobotOp::Snapshot);
        let executing = RobotState {
            arm: ArmState::Executing,
            gripper: GripperState { position: 0.25 },
            ..idle_state()
        };
        snapshot.state = Some(state_to_wire(&executing));
        let robot = RecordedRobot::new(&timed(vec![failed, snapshot])).unwrap();
        let error = replaying(4, robot.command_gripper(1.0)).await.unwrap_err();
        assert_eq!(error.class(), holoplan_kortex::ErrorClass::Faulted);
        assert_eq!(error.to_string(), "robot faulted: emergency stop");
        assert_eq!(replaying(4, robot.snapshot()).await, executing);
        assert!(robot.gap().is_none());
    }

    #[tokio::test(start_paused = true)]
    async fn progress_comes_at_its_recorded_offsets_per_motion() {
        let mut second = op(6, pb::RobotOp::Execute);
        second.execution = 1;
        let mut late = progress(6, 0, 500, ProgressStatus::Done);
        late.execution = 1;
        let robot = RecordedRobot::new(&timed(vec![
            op(6, pb::RobotOp::Execute),
            progress(6, 0, 0, ProgressStatus::Started),
            progress(6, 1, 40, ProgressStatus::Done),
            second,
            late,
        ]))
        .unwrap();
        let trajectory = JointTrajectory { points: vec![] };
        let mut first = replaying(6, robot.execute(trajectory.clone()))
            .await
            .unwrap();
        let start = tokio::time::Instant::now();
        assert_eq!(first.recv().await.unwrap().status, ProgressStatus::Started);
        let done = first.recv().await.unwrap();
        assert_eq!((done.seq, done.status), (1, ProgressStatus::Done));
        assert_eq!(start.elapsed(), Duration::from_millis(40));
        assert!(first.recv().await.is_none());
        let mut next = replaying(6, robot.execute(trajectory)).await.unwrap();
        let start = tokio::time::Instant::now();
        assert_eq!(next.recv().await.unwrap().status, ProgressStatus::Done);
        assert_eq!(start.elapsed(), Duration::from_millis(500));
        assert!(robot.gap().is_none());
    }

    #[tokio::test(start_paused = true)]
    async fn progress_recorded_after_a_later_call_waits_for_that_call() {
        // The Stop (call 8) was recorded at 3 ms; the abort it caused at 4 ms.
        let robot = RecordedRobot::new(&timed(vec![
            op(7, pb::RobotOp::Execute),
            progress(7, 0, 0, ProgressStatus::Started),
            op(8, pb::RobotOp::Stop),
            progress(
                7,
                1,
                0,
                ProgressStatus::Aborted {
                    reason: holoplan_kortex::AbortReason::Stopped,
                },
            ),
        ]))
        .unwrap();
        // Replaying call 7: the next call's request was logged at 3 ms.
        robot.release_until(3_000_000);
        let mut events = replaying(7, robot.execute(JointTrajectory { points: vec![] }))
            .await
            .unwrap();
        assert_eq!(events.recv().await.unwrap().status, ProgressStatus::Started);
        let held = tokio::time::timeout(Duration::from_secs(3600), events.recv()).await;
        assert!(held.is_err(), "the abort must wait for the Stop");
        robot.release_until(u64::MAX);
        assert!(events.recv().await.unwrap().status.is_terminal());
    }

    #[tokio::test(start_paused = true)]
    async fn an_execution_ends_only_once_the_calls_recorded_before_its_end_were_made() {
        // Call 3's execution set its session's final state at 2 ms; another call was logged
        // at 1 ms (before it) and one at 3 ms (after it).
        let robot = RecordedRobot::new(&timed(vec![
            op(3, pb::RobotOp::Execute),
            op(3, pb::RobotOp::ExecutionEnded),
        ]))
        .unwrap();
        // Making the call logged at 1 ms: not yet. Nor while making one logged at 2 ms.
        for making in [1_000_000, 2_000_000] {
            robot.release_until(making);
            let ended =
                tokio::time::timeout(Duration::from_secs(3600), replaying(3, robot.may_end()));
            assert!(
                ended.await.is_err(),
                "the end must wait (released {making})"
            );
        }
        // Once that call was made, the next one (at 3 ms) comes after the end.
        robot.release_until(3_000_000);
        replaying(3, robot.may_end()).await;
        // Other calls have no end to wait for, nor does a recording without the record.
        robot.release_until(0);
        replaying(4, robot.may_end()).await;
        robot.may_end().await;
        let (index, why) = RecordedRobot::new(&timed(vec![
            op(3, pb::RobotOp::ExecutionEnded),
            op(3, pb::RobotOp::ExecutionEnded),
        ]))
        .unwrap_err();
        assert_eq!(index, 1);
        assert!(why.contains("second end"), "{why}");
    }

    #[tokio::test(start_paused = true)]
    async fn changes_are_served_as_recorded_then_none_come() {
        let robot = RecordedRobot::new(&timed(vec![
            op(2, pb::RobotOp::StateChanged),
            op(2, pb::RobotOp::StateChanged),
        ]))
        .unwrap();
        let mut watch = robot.watch_state();
        replaying(2, async {
            assert!(robot.changed(&mut watch).await);
            assert!(robot.changed(&mut watch).await);
            let more = tokio::time::timeout(Duration::from_secs(3600), robot.changed(&mut watch));
            assert!(more.await.is_err(), "no recorded change is left");
        })
        .await;
    }

    #[test]
    fn a_record_that_does_not_decode_is_refused_with_its_index() {
        let mut bad = op(1, pb::RobotOp::Snapshot);
        bad.state = Some(pb::RecordedRobotState {
            connection: "sideways".into(),
            ..Default::default()
        });
        let (index, why) =
            RecordedRobot::new(&timed(vec![joints_record(1, 0.0), bad])).unwrap_err();
        assert_eq!(index, 1);
        assert!(why.contains("sideways"), "{why}");
    }
}
