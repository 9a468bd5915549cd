//! `RecordedRobot`: the robot a replay drives. Joint reads are served from the recording's
//! `/holoplan/robot/feedback` (keyed by the call they were read for); everything else goes to a
//! fresh [`SimArm`] that starts where the recording's first feedback says the arm was.
//!
//! Why a simulated arm for Execute: the SimArm's progress stream is a pure function of the
//! trajectory and its progress period ([`holoplan_kortex::progress_plan`]), emitted on
//! `tokio::time`. The replay runs on a paused clock, so the same trajectory gives the same events
//! (same `time_from_start_s`, joints, fractions) without waiting in real time, and a Stop issued
//! after the same number of progress events freezes the arm at the same trajectory time.

use std::{
    collections::{BTreeMap, VecDeque},
    sync::{
        Mutex, PoisonError,
        atomic::{AtomicU32, Ordering},
    },
};

use async_trait::async_trait;
use holoplan_kortex::{
    DriverError, JointState, JointTrajectory, ProgressStream, RobotDriver, RobotState, SimArm,
    SimArmConfig,
};
use holoplan_proto::pb;
use tokio::sync::watch;

/// A robot that answers joint reads from a recording and executes on a simulated arm.
pub struct RecordedRobot {
    feedback: Mutex<BTreeMap<u32, VecDeque<JointState>>>,
    last_served: Mutex<BTreeMap<u32, JointState>>,
    current_call: AtomicU32,
    sim: SimArm,
}

impl std::fmt::Debug for RecordedRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordedRobot")
            .field("current_call", &self.current_call.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

fn joint_state(state: &pb::RobotState) -> Option<JointState> {
    let joints = state.joints.as_ref()?;
    Some(JointState {
        positions_rad: joints.positions_rad.clone(),
        velocities_rad_s: joints.velocities_rad_s.clone(),
    })
}

impl RecordedRobot {
    /// A robot serving `feedback` (in recorded order); the simulated arm starts at the first
    /// recorded joint positions, or at the Gen3 home when the recording has none.
    pub fn new(feedback: &[pb::RobotFeedback]) -> Result<Self, DriverError> {
        let mut by_call: BTreeMap<u32, VecDeque<JointState>> = BTreeMap::new();
        let mut first = None;
        for f in feedback {
            let Some(joints) = f.state.as_ref().and_then(joint_state) else {
                continue;
            };
            first.get_or_insert_with(|| joints.positions_rad.clone());
            by_call.entry(f.call).or_default().push_back(joints);
        }
        let mut config = SimArmConfig::default();
        if let Some(start) = first
            && start.len() == config.start_positions_rad.len()
        {
            config.start_positions_rad = start;
        }
        Ok(Self {
            feedback: Mutex::new(by_call),
            last_served: Mutex::new(BTreeMap::new()),
            current_call: AtomicU32::new(0),
            sim: SimArm::new(config)?,
        })
    }

    /// Sets the call whose recorded feedback the next joint reads get.
    pub fn set_call(&self, call: u32) {
        self.current_call.store(call, Ordering::Relaxed);
    }
}

#[async_trait]
impl RobotDriver for RecordedRobot {
    async fn connect(&self) -> Result<(), DriverError> {
        self.sim.connect().await
    }

    async fn disconnect(&self) -> Result<(), DriverError> {
        self.sim.disconnect().await
    }

    /// The recorded feedback of the current call, in order (the last one again once they are
    /// used up); the simulated arm's state for a call that recorded none.
    async fn joint_state(&self) -> Result<JointState, DriverError> {
        let call = self.current_call.load(Ordering::Relaxed);
        let next = self
            .feedback
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get_mut(&call)
            .and_then(VecDeque::pop_front);
        let served = {
            let mut last = self
                .last_served
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            match next {
                Some(state) => {
                    last.insert(call, state.clone());
                    Some(state)
                }
                None => last.get(&call).cloned(),
            }
        };
        if let Some(state) = served {
            return Ok(state);
        }
        self.sim.joint_state().await
    }

    async fn execute(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        self.sim.execute(trajectory).await
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.sim.stop().await
    }

    async fn emergency_stop(&self) -> Result<(), DriverError> {
        self.sim.emergency_stop().await
    }

    async fn clear_faults(&self) -> Result<(), DriverError> {
        self.sim.clear_faults().await
    }

    async fn command_gripper(&self, position: f64) -> Result<(), DriverError> {
        self.sim.command_gripper(position).await
    }

    fn watch_state(&self) -> watch::Receiver<RobotState> {
        self.sim.watch_state()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feedback(call: u32, q0: f64) -> pb::RobotFeedback {
        pb::RobotFeedback {
            call,
            state: Some(pb::RobotState {
                joints: Some(pb::JointState {
                    names: vec![],
                    positions_rad: vec![q0, 0.1, 0.2, -1.0, 0.0, 0.5, 0.0],
                    velocities_rad_s: vec![0.0; 7],
                }),
                ..Default::default()
            }),
        }
    }

    #[tokio::test]
    async fn serves_each_calls_feedback_in_order_then_the_sim() {
        let robot =
            RecordedRobot::new(&[feedback(3, 0.5), feedback(3, 0.6), feedback(5, 0.7)]).unwrap();
        robot.set_call(3);
        assert_eq!(robot.joint_state().await.unwrap().positions_rad[0], 0.5);
        assert_eq!(robot.joint_state().await.unwrap().positions_rad[0], 0.6);
        assert_eq!(robot.joint_state().await.unwrap().positions_rad[0], 0.6);
        robot.set_call(5);
        assert_eq!(robot.joint_state().await.unwrap().positions_rad[0], 0.7);
        // A call without feedback reads the simulated arm, which starts at the first feedback.
        robot.set_call(9);
        assert_eq!(robot.joint_state().await.unwrap().positions_rad[0], 0.5);
    }
}
