//! `ScriptedDriver`: a `RobotDriver` that answers from a queue of expected calls, for server
//! tests (and the shape a recording-backed driver takes: every answer is plain data).
//!
//! Each call is compared with the next expected [`ScriptedCall`]; on a match the paired
//! [`ScriptedReply`] is returned, otherwise the call fails with `DriverError::Protocol` naming
//! both, and the mismatch is kept for [`ScriptedDriver::mismatches`]. An `Execute` reply of
//! `Progress(events)` yields a stream holding exactly those events, then closed.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use async_trait::async_trait;
use tokio::sync::{mpsc, watch};

use crate::driver::RobotDriver;
use crate::error::DriverError;
use crate::types::{JointState, JointTrajectory, Progress, ProgressStream, RobotState};

/// A call the script expects.
#[derive(Clone, Debug, PartialEq)]
pub enum ScriptedCall {
    /// `connect()`.
    Connect,
    /// `disconnect()`.
    Disconnect,
    /// `joint_state()`.
    JointState,
    /// `execute(trajectory)` with exactly this trajectory.
    Execute(JointTrajectory),
    /// `execute(..)` with any trajectory.
    ExecuteAny,
    /// `stop()`.
    Stop,
    /// `emergency_stop()`.
    EmergencyStop,
    /// `clear_faults()`.
    ClearFaults,
    /// `command_gripper(position)` (compared bit for bit).
    CommandGripper(f64),
}

impl ScriptedCall {
    fn matches(&self, actual: &ScriptedCall) -> bool {
        match (self, actual) {
            (ScriptedCall::ExecuteAny, ScriptedCall::Execute(_)) => true,
            (ScriptedCall::CommandGripper(a), ScriptedCall::CommandGripper(b)) => {
                a.to_bits() == b.to_bits()
            }
            (a, b) => a == b,
        }
    }
}

/// The scripted answer to a call.
#[derive(Clone, Debug, PartialEq)]
pub enum ScriptedReply {
    /// `Ok(())` for unit calls.
    Ok,
    /// `Ok(state)` for `joint_state`.
    JointState(JointState),
    /// `Ok(stream)` for `execute`, the stream holding these events.
    Progress(Vec<Progress>),
    /// `Err(error)` for any call.
    Err(DriverError),
}

struct Script {
    expected: VecDeque<(ScriptedCall, ScriptedReply)>,
    mismatches: Vec<String>,
}

/// A driver answering from a script. Cheap to clone (clones share the script).
#[derive(Clone)]
pub struct ScriptedDriver {
    script: Arc<Mutex<Script>>,
    state: Arc<watch::Sender<RobotState>>,
}

impl std::fmt::Debug for ScriptedDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScriptedDriver").finish_non_exhaustive()
    }
}

impl ScriptedDriver {
    /// An empty script; `watch_state` starts at `state`.
    pub fn new(state: RobotState) -> Self {
        let (tx, _) = watch::channel(state);
        Self {
            script: Arc::new(Mutex::new(Script {
                expected: VecDeque::new(),
                mismatches: Vec::new(),
            })),
            state: Arc::new(tx),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Script> {
        self.script
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends an expected call and its reply; returns `self` for chaining.
    pub fn expect(&self, call: ScriptedCall, reply: ScriptedReply) -> &Self {
        self.lock().expected.push_back((call, reply));
        self
    }

    /// Publishes `state` on the watch.
    pub fn set_state(&self, state: RobotState) {
        self.state.send_replace(state);
    }

    /// Expected calls not made yet.
    pub fn remaining(&self) -> Vec<ScriptedCall> {
        self.lock()
            .expected
            .iter()
            .map(|(c, _)| c.clone())
            .collect()
    }

    /// Calls that did not match the script, described.
    pub fn mismatches(&self) -> Vec<String> {
        self.lock().mismatches.clone()
    }

    fn answer(&self, actual: ScriptedCall) -> Result<ScriptedReply, DriverError> {
        let mut script = self.lock();
        let matched = script
            .expected
            .front()
            .is_some_and(|(expected, _)| expected.matches(&actual));
        if matched && let Some((_, reply)) = script.expected.pop_front() {
            return match reply {
                ScriptedReply::Err(e) => Err(e),
                other => Ok(other),
            };
        }
        let detail = match script.expected.front() {
            Some((expected, _)) => format!("scripted driver expected {expected:?}, got {actual:?}"),
            None => format!("scripted driver got {actual:?} after the end of its script"),
        };
        script.mismatches.push(detail.clone());
        Err(DriverError::Protocol { detail })
    }

    fn unit(&self, call: ScriptedCall) -> Result<(), DriverError> {
        match self.answer(call)? {
            ScriptedReply::Ok => Ok(()),
            other => Err(wrong_reply(&other)),
        }
    }
}

fn wrong_reply(reply: &ScriptedReply) -> DriverError {
    DriverError::Protocol {
        detail: format!("scripted reply {reply:?} does not fit the call"),
    }
}

#[async_trait]
impl RobotDriver for ScriptedDriver {
    async fn connect(&self) -> Result<(), DriverError> {
        self.unit(ScriptedCall::Connect)
    }

    async fn disconnect(&self) -> Result<(), DriverError> {
        self.unit(ScriptedCall::Disconnect)
    }

    async fn joint_state(&self) -> Result<JointState, DriverError> {
        match self.answer(ScriptedCall::JointState)? {
            ScriptedReply::JointState(state) => Ok(state),
            other => Err(wrong_reply(&other)),
        }
    }

    async fn execute(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        match self.answer(ScriptedCall::Execute(trajectory))? {
            ScriptedReply::Progress(events) => {
                let (tx, rx) = mpsc::unbounded_channel();
                for event in events {
                    let _ = tx.send(event);
                }
                Ok(rx)
            }
            other => Err(wrong_reply(&other)),
        }
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.unit(ScriptedCall::Stop)
    }

    async fn emergency_stop(&self) -> Result<(), DriverError> {
        self.unit(ScriptedCall::EmergencyStop)
    }

    async fn clear_faults(&self) -> Result<(), DriverError> {
        self.unit(ScriptedCall::ClearFaults)
    }

    async fn command_gripper(&self, position: f64) -> Result<(), DriverError> {
        self.unit(ScriptedCall::CommandGripper(position))
    }

    fn watch_state(&self) -> watch::Receiver<RobotState> {
        self.state.subscribe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{ArmState, ConnectionState, GripperState, ProgressStatus};

    fn state() -> RobotState {
        RobotState {
            connection: ConnectionState::Connected,
            joints: JointState::at_rest(vec![0.0; 7]),
            faults: Vec::new(),
            gripper: GripperState::default(),
            arm: ArmState::Idle,
        }
    }

    #[tokio::test]
    async fn answers_in_order_and_reports_mismatches() {
        let driver = ScriptedDriver::new(state());
        let done = Progress {
            seq: 0,
            time_from_start_s: 1.0,
            fraction: 1.0,
            joints: JointState::at_rest(vec![0.0; 7]),
            status: ProgressStatus::Done,
        };
        driver
            .expect(
                ScriptedCall::JointState,
                ScriptedReply::JointState(JointState::at_rest(vec![1.0; 7])),
            )
            .expect(
                ScriptedCall::ExecuteAny,
                ScriptedReply::Progress(vec![done.clone()]),
            )
            .expect(ScriptedCall::Stop, ScriptedReply::Err(DriverError::Busy));
        let dyn_driver: Arc<dyn RobotDriver> = Arc::new(driver.clone());
        assert_eq!(
            dyn_driver.joint_state().await.unwrap().positions_rad,
            vec![1.0; 7]
        );
        let mut rx = dyn_driver
            .execute(JointTrajectory::default())
            .await
            .unwrap();
        assert_eq!(rx.recv().await, Some(done));
        assert_eq!(rx.recv().await, None);
        // Out of order: gripper instead of stop.
        assert!(matches!(
            dyn_driver.command_gripper(0.5).await,
            Err(DriverError::Protocol { .. })
        ));
        assert_eq!(driver.remaining(), vec![ScriptedCall::Stop]);
        assert_eq!(dyn_driver.stop().await, Err(DriverError::Busy));
        assert_eq!(driver.mismatches().len(), 1);
        assert!(driver.remaining().is_empty());
        assert_eq!(dyn_driver.watch_state().borrow().arm, ArmState::Idle);
    }
}
