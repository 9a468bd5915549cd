//! Typed driver errors. Named fields let the server build a precise gRPC status: trajectory
//! problems carry the point index and joint, robot refusals carry the Kortex codes.

use crate::types::Fault;

/// What is wrong with a trajectory point.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrajectoryIssue {
    /// The trajectory has no points.
    #[error("trajectory has no points")]
    Empty,
    /// A point has the wrong number of positions or velocities.
    #[error("{field} has {got} entries, expected {expected}")]
    JointCount {
        /// `positions_rad` or `velocities_rad_s`.
        field: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("{field} is not finite")]
    NotFinite {
        /// The field (`time_from_start_s`, `positions_rad`, `velocities_rad_s`).
        field: &'static str,
    },
    /// Times must start at >= 0 and strictly increase.
    #[error("time_from_start_s {time_s} must be > {previous_s}")]
    TimeNotIncreasing {
        /// This point's time.
        time_s: f64,
        /// Previous point's time (or 0 for the first, which may equal it).
        previous_s: f64,
    },
    /// A position is outside the joint's limits.
    #[error("position {value_rad} rad outside [{lower_rad}, {upper_rad}]")]
    PositionLimit {
        /// The position.
        value_rad: f64,
        /// Lower limit.
        lower_rad: f64,
        /// Upper limit.
        upper_rad: f64,
    },
    /// A given velocity, or the average velocity of the segment ending at this point, is over
    /// the joint's limit.
    #[error("velocity {value_rad_s} rad/s over limit {limit_rad_s}")]
    VelocityLimit {
        /// The velocity (absolute).
        value_rad_s: f64,
        /// The limit.
        limit_rad_s: f64,
    },
    /// The first point is not where the arm is.
    #[error(
        "first point is {distance_rad} rad from the measured position (tolerance {tolerance_rad})"
    )]
    StartMismatch {
        /// Distance to the measured joint position.
        distance_rad: f64,
        /// Allowed tolerance.
        tolerance_rad: f64,
    },
    /// The robot's trajectory validation refused the point (Kortex `TrajectoryErrorElement`).
    #[error("robot refused: type {error_type} value {value} (min {min}, max {max}) {message}")]
    RobotReport {
        /// `Kinova.Api.Base.TrajectoryErrorType` value.
        error_type: i32,
        /// The offending value (robot units: degrees, deg/s, s).
        value: f64,
        /// Minimum allowed.
        min: f64,
        /// Maximum allowed.
        max: f64,
        /// The robot's text.
        message: String,
    },
}

/// Why a driver call failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// Not connected, or the connection was lost.
    #[error("robot disconnected: {reason}")]
    Disconnected {
        /// What was noticed.
        reason: String,
    },
    /// The robot is in fault (emergency stop included); `clear_faults` first.
    #[error("robot faulted: {fault}")]
    Faulted {
        /// The active fault.
        fault: Fault,
    },
    /// The robot refused the request (a Kortex error frame).
    #[error("robot rejected the request: code {kortex_code} sub-code {sub_code}: {reason}")]
    Rejected {
        /// `Kinova.Api.ErrorCodes` value.
        kortex_code: u32,
        /// `Kinova.Api.SubErrorCodes` value.
        sub_code: u32,
        /// The robot's text.
        reason: String,
    },
    /// A trajectory is already executing.
    #[error("robot is busy executing another trajectory")]
    Busy,
    /// No answer in time.
    #[error("robot did not answer {what} within {timeout_ms} ms")]
    Timeout {
        /// The request.
        what: &'static str,
        /// The timeout.
        timeout_ms: u64,
    },
    /// A trajectory point is invalid.
    #[error("trajectory point {index}{}: {issue}", joint.map(|j| format!(" joint {j}")).unwrap_or_default())]
    InvalidTrajectory {
        /// Point index.
        index: usize,
        /// Joint index, when the issue is about one joint.
        joint: Option<usize>,
        /// The issue.
        issue: TrajectoryIssue,
    },
    /// A gripper position outside 0..=1 (or NaN).
    #[error("gripper position {value} outside [0, 1]")]
    InvalidGripperPosition {
        /// The value.
        value: f64,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration {field}: {reason}")]
    InvalidConfig {
        /// The configuration field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The robot answered something this gateway cannot decode.
    #[error("protocol error: {detail}")]
    Protocol {
        /// What was wrong.
        detail: String,
    },
    /// An error served back from a recording (a replay asks no robot): its class and its text
    /// as the driver said it when recorded.
    #[error("{text}")]
    Recorded {
        /// What kind of failure it was.
        class: ErrorClass,
        /// The recorded error's text.
        text: String,
    },
}

/// What kind of failure a [`DriverError`] is: all a caller decides on (the server's gRPC code),
/// so that a recorded error can be served back as the same decision with the same text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorClass {
    /// The robot cannot be reached now (disconnected, no answer in time).
    Unavailable,
    /// Another trajectory is executing.
    Busy,
    /// The robot is in fault.
    Faulted,
    /// The robot refused the request or the trajectory.
    Refused,
    /// A gripper position outside [0, 1].
    InvalidGripperPosition,
    /// A configuration or protocol problem of the gateway itself.
    Internal,
}

impl ErrorClass {
    /// A stable lower-case name (`unavailable`, `busy`, ...), as recorded.
    pub fn name(self) -> &'static str {
        match self {
            Self::Unavailable => "unavailable",
            Self::Busy => "busy",
            Self::Faulted => "faulted",
            Self::Refused => "refused",
            Self::InvalidGripperPosition => "invalid_gripper_position",
            Self::Internal => "internal",
        }
    }

    /// The class named `name` ([`ErrorClass::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        [
            Self::Unavailable,
            Self::Busy,
            Self::Faulted,
            Self::Refused,
            Self::InvalidGripperPosition,
            Self::Internal,
        ]
        .into_iter()
        .find(|c| c.name() == name)
    }
}

impl DriverError {
    /// This error's class.
    pub fn class(&self) -> ErrorClass {
        match self {
            Self::Disconnected { .. } | Self::Timeout { .. } => ErrorClass::Unavailable,
            Self::Busy => ErrorClass::Busy,
            Self::Faulted { .. } => ErrorClass::Faulted,
            Self::Rejected { .. } | Self::InvalidTrajectory { .. } => ErrorClass::Refused,
            Self::InvalidGripperPosition { .. } => ErrorClass::InvalidGripperPosition,
            Self::InvalidConfig { .. } | Self::Protocol { .. } => ErrorClass::Internal,
            Self::Recorded { class, .. } => *class,
        }
    }
}
