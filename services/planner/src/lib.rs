//! holoplan's deterministic core.
//!
//! Contract (see the project README, "Determinism"): every public function is
//! `inputs + seed -> output`. No wall clock, no global or thread RNG, no hash-order dependence,
//! no dependence on thread count, and no I/O beyond parsing a URDF string. Units are SI (m, rad,
//! s); quaternions are Hamilton (w, x, y, z). Names carry frames and units (`base_from_tool`,
//! `duration_s`).
//!
//! # Layout
//! - [`math`]: scalar and pose aliases, quaternion validation.
//! - [`seeds`]: seed derivation and the fixed ChaCha8 stream numbers of every consumer.
//! - [`model`]: the robot model (URDF chain, limits, collision bodies), the embedded Gen3.
//! - [`kinematics`]: forward kinematics of every link frame and the geometric Jacobian.
//! - [`ik`]: single-pose inverse kinematics (SQP/BFGS with restarts).
//! - [`path_ik`]: IK along a timed path, limits checks per sample.
//! - [`timing`]: time laws (cosine, time-optimal).
//! - [`scene`]: obstacles, protection zones, bounds, margin.
//! - [`collision`]: whole-arm collision against a scene, along joint paths.
//! - [`rrt`]: seeded RRT* for the tool point, steered by the arm, and the arm's shortcut.
//! - [`smoothing`]: shortcutting, spline resampling, SLERP.
//! - [`candidates`]: N independent candidates in parallel, diversity, metrics.
//! - [`calibration`]: fitting the headset world frame to the robot base.
//! - [`handedness`]: Unity left-handed to right-handed conversion.
//! - [`accuracy`]: hologram-vs-robot accuracy statistics.
#![forbid(unsafe_code)]
#![deny(clippy::disallowed_methods, clippy::disallowed_types)]

pub mod accuracy;
pub mod calibration;
pub mod candidates;
pub mod collision;
mod distance;
pub mod handedness;
pub mod ik;
pub mod kinematics;
pub mod limit;
pub mod math;
pub mod model;
pub mod path_ik;
pub mod posture;
pub mod reach;
pub mod rrt;
pub mod scene;
pub mod seeds;
pub mod smoothing;
#[cfg(any(test, feature = "test-util"))]
pub mod test_util;
pub mod timing;
