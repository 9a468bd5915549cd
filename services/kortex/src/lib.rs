//! holoplan's robot gateway.
//!
//! * [`RobotDriver`]: the one async interface the server drives a robot through (usable as
//!   `Arc<dyn RobotDriver>`). Everything it reports is plain data (`Clone + PartialEq + Debug`),
//!   so a recording can re-serve it.
//! * [`SimArm`]: the default robot, an in-process simulated arm on `tokio::time`, whose progress
//!   stream is a pure function of the trajectory and the progress period.
//! * [`KortexDriver`]: the Kinova Kortex TCP client (port 10000).
//! * [`serve_kortex_sim`] / [`KortexSim`]: a Kortex-protocol arm simulator over TCP, backed by a
//!   [`SimArm`], with its own framing code (never shared with the client's).
//! * [`ScriptedDriver`]: a fake answering from a queue of expected calls, for server tests.
//!
//! ```
//! use std::sync::Arc;
//! use holoplan_kortex::{JointTrajectory, ProgressStatus, RobotDriver, SimArm, TrajectoryPoint};
//!
//! # #[tokio::main(flavor = "current_thread")]
//! # async fn main() -> Result<(), holoplan_kortex::DriverError> {
//! let robot: Arc<dyn RobotDriver> = Arc::new(SimArm::gen3());
//! let here = robot.joint_state().await?.positions_rad;
//! let mut there = here.clone();
//! there[6] += 0.01;
//! let point = |t, q| TrajectoryPoint { time_from_start_s: t, positions_rad: q, velocities_rad_s: vec![] };
//! let trajectory = JointTrajectory { points: vec![point(0.0, here), point(0.05, there)] };
//! let mut progress = robot.execute(trajectory).await?;
//! let mut last = None;
//! while let Some(event) = progress.recv().await {
//!     last = Some(event.status);
//! }
//! assert_eq!(last, Some(ProgressStatus::Done));
//! # Ok(())
//! # }
//! ```

mod angles;
mod client;
mod driver;
mod error;
pub mod pb;
mod scripted;
mod sim;
mod sim_server;
mod types;
mod validate;

pub use angles::{degrees_to_radians_signed, radians_to_kortex_degrees};
pub use client::{
    KORTEX_PASSWORD_ENV, KORTEX_USER_ENV, KortexConfig, KortexCredentials, KortexDriver,
};
pub use driver::RobotDriver;
pub use error::{DriverError, ErrorClass, TrajectoryIssue};
pub use scripted::{ScriptedCall, ScriptedDriver, ScriptedReply};
pub use sim::{SimArm, SimArmConfig, progress_plan, sample as sim_joint_state_at};
pub use sim_server::{KortexSim, KortexSimConfig, SimJitter, SimServerError, serve_kortex_sim};
pub use types::{
    AbortReason, ArmState, ConnectionState, Fault, GATEWAY_ZONE_PREFIX, GripperState, JointLimits,
    JointState, JointTrajectory, Progress, ProgressStatus, ProgressStream, ProtectionZone,
    RobotState, TrajectoryPoint, ZoneShape,
};
