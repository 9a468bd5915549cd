//! `TapedRobot`: a driver that records, for the call running on its task, every driver call
//! and its answer (see the module above), then answers as the driver it wraps did.

use std::sync::Arc;

use async_trait::async_trait;
use holoplan_kortex::{
    DriverError, JointState, JointTrajectory, ProgressStream, ProtectionZone, RobotDriver,
    RobotState,
};
use holoplan_proto::pb;
use tokio::sync::{mpsc, watch};

use super::{Observer, codec, current_observer};

/// A driver whose answers are recorded for the calls they are made for.
pub(crate) struct TapedRobot {
    inner: Arc<dyn RobotDriver>,
}

impl std::fmt::Debug for TapedRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TapedRobot").finish_non_exhaustive()
    }
}

impl TapedRobot {
    /// Records what `inner` answers.
    pub(crate) fn new(inner: Arc<dyn RobotDriver>) -> Self {
        Self { inner }
    }
}

fn feedback(op: pb::RobotOp) -> pb::RobotFeedback {
    pb::RobotFeedback {
        op: op as i32,
        ..Default::default()
    }
}

/// Records the outcome of a driver call that answers nothing but success or an error.
fn record_outcome(op: pb::RobotOp, result: &Result<(), DriverError>) {
    if let Some(observer) = current_observer() {
        let mut record = feedback(op);
        if let Err(e) = result {
            record.error = Some(codec::error_to_wire(e));
        }
        observer.observe(record);
    }
}

/// Forwards a motion's progress, recording each event (with its offset from the start) for
/// `observer`'s call as motion `execution`.
fn forward_progress(
    observer: Arc<Observer>,
    execution: u32,
    mut events: ProgressStream,
) -> ProgressStream {
    let (tx, rx) = mpsc::unbounded_channel();
    let started = tokio::time::Instant::now();
    tokio::spawn(async move {
        while let Some(event) = events.recv().await {
            let offset = started.elapsed();
            let mut record = feedback(pb::RobotOp::Progress);
            record.execution = execution;
            record.progress = Some(codec::progress_to_wire(&event));
            record.offset_ns = u64::try_from(offset.as_nanos()).unwrap_or(u64::MAX);
            observer.observe(record);
            if tx.send(event).is_err() {
                // Nobody follows the motion any more; the driver's stream still ends it.
                continue;
            }
        }
    });
    rx
}

#[async_trait]
impl RobotDriver for TapedRobot {
    async fn connect(&self) -> Result<(), DriverError> {
        self.inner.connect().await
    }

    async fn disconnect(&self) -> Result<(), DriverError> {
        self.inner.disconnect().await
    }

    async fn joint_state(&self) -> Result<JointState, DriverError> {
        let result = self.inner.joint_state().await;
        if let Some(observer) = current_observer() {
            let mut record = feedback(pb::RobotOp::JointState);
            match &result {
                Ok(joints) => record.joints = Some(codec::joints_to_wire(joints)),
                Err(e) => record.error = Some(codec::error_to_wire(e)),
            }
            observer.observe(record);
        }
        result
    }

    async fn execute(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        let result = self.inner.execute(trajectory).await;
        let Some(observer) = current_observer() else {
            return result;
        };
        let execution = observer.next_execution();
        let mut record = feedback(pb::RobotOp::Execute);
        record.execution = execution;
        match result {
            Ok(events) => {
                observer.observe(record);
                Ok(forward_progress(observer, execution, events))
            }
            Err(e) => {
                record.error = Some(codec::error_to_wire(&e));
                observer.observe(record);
                Err(e)
            }
        }
    }

    async fn stop(&self) -> Result<(), DriverError> {
        let result = self.inner.stop().await;
        record_outcome(pb::RobotOp::Stop, &result);
        result
    }

    async fn emergency_stop(&self) -> Result<(), DriverError> {
        let result = self.inner.emergency_stop().await;
        record_outcome(pb::RobotOp::EmergencyStop, &result);
        result
    }

    async fn clear_faults(&self) -> Result<(), DriverError> {
        let result = self.inner.clear_faults().await;
        record_outcome(pb::RobotOp::ClearFaults, &result);
        result
    }

    async fn command_gripper(&self, position: f64) -> Result<(), DriverError> {
        let result = self.inner.command_gripper(position).await;
        record_outcome(pb::RobotOp::CommandGripper, &result);
        result
    }

    fn watch_state(&self) -> watch::Receiver<RobotState> {
        self.inner.watch_state()
    }

    async fn snapshot(&self) -> RobotState {
        let state = self.inner.snapshot().await;
        if let Some(observer) = current_observer() {
            let mut record = feedback(pb::RobotOp::Snapshot);
            record.state = Some(codec::state_to_wire(&state));
            observer.observe(record);
        }
        state
    }

    async fn changed(&self, watch: &mut watch::Receiver<RobotState>) -> bool {
        let changed = self.inner.changed(watch).await;
        // Only a change is recorded: the end of the robot's state (its sender dropped) is the
        // end of the server, which a replay does not reach.
        if changed && let Some(observer) = current_observer() {
            observer.observe(feedback(pb::RobotOp::StateChanged));
        }
        changed
    }

    async fn sync_protection_zones(&self, zones: &[ProtectionZone]) -> Result<(), DriverError> {
        let result = self.inner.sync_protection_zones(zones).await;
        record_outcome(pb::RobotOp::SyncProtectionZones, &result);
        result
    }
}
