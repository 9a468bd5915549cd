//! The `RobotDriver` trait: the one interface the server uses to drive a robot (simulated, real
//! Kortex, scripted or replayed). Object safe: use it as `Arc<dyn RobotDriver>`.

use async_trait::async_trait;
use tokio::sync::watch;

use crate::error::DriverError;
use crate::types::{JointState, JointTrajectory, ProgressStream, ProtectionZone, RobotState};

/// A robot arm with a gripper.
///
/// Contract:
/// * `execute` validates the trajectory and starts it, returning at once with the progress
///   stream; errors before motion (busy, faulted, invalid, disconnected) are `Err`. The stream
///   ends with exactly one terminal event (`Done`, `Aborted`, `Faulted`) and then closes.
/// * `stop` ends a running execution (its stream gets `Aborted { Stopped }`); with nothing
///   running it is a no-op.
/// * `emergency_stop` halts at once and latches a fault until `clear_faults`.
/// * `watch_state` never fails: it reflects the connection too.
#[async_trait]
pub trait RobotDriver: Send + Sync + 'static {
    /// Connects (or reconnects) to the robot; a no-op when already connected.
    async fn connect(&self) -> Result<(), DriverError>;
    /// Closes the session and the connection (Kortex: CloseSession).
    async fn disconnect(&self) -> Result<(), DriverError>;
    /// Measured joint positions (rad) and velocities (rad/s).
    async fn joint_state(&self) -> Result<JointState, DriverError>;
    /// Starts executing a joint trajectory; see the trait doc.
    async fn execute(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError>;
    /// Stops the running execution, if any.
    async fn stop(&self) -> Result<(), DriverError>;
    /// Applies the emergency stop.
    async fn emergency_stop(&self) -> Result<(), DriverError>;
    /// Clears faults (the emergency stop included).
    async fn clear_faults(&self) -> Result<(), DriverError>;
    /// Moves the gripper to `position` (0 open .. 1 closed).
    async fn command_gripper(&self, position: f64) -> Result<(), DriverError>;
    /// A watch of the robot state (connection, joints, faults, gripper, arm state).
    fn watch_state(&self) -> watch::Receiver<RobotState>;
    /// The robot state now: what [`RobotDriver::watch_state`] holds. Callers that answer
    /// with the state read it through here (not the watch) so that a recording can observe it
    /// and a replay can serve it back.
    async fn snapshot(&self) -> RobotState {
        self.watch_state().borrow().clone()
    }
    /// Waits until `watch` (one of [`RobotDriver::watch_state`]'s) sees a change and marks it
    /// seen; false once the state can no longer change. Like [`RobotDriver::snapshot`], the
    /// seam a recording observes and a replay serves.
    async fn changed(&self, watch: &mut watch::Receiver<RobotState>) -> bool {
        watch.changed().await.is_ok()
    }
    /// Makes the robot itself enforce `zones` while it moves: the zones this gateway installed
    /// before (named with [`crate::GATEWAY_ZONE_PREFIX`]) are replaced, the robot's other zones
    /// are left alone. The default is for robots without zones of their own (the simulated
    /// arm): nothing to do, since the server checks every trajectory against the zones before
    /// it sends it.
    async fn sync_protection_zones(&self, zones: &[ProtectionZone]) -> Result<(), DriverError> {
        let _ = zones;
        Ok(())
    }
}
