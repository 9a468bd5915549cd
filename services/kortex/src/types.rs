//! Plain data the gateway reports and accepts: joint states, trajectories, progress events and
//! the robot state. All `Clone + PartialEq + Debug` so that a recording can store and re-serve
//! them verbatim. Units: rad, rad/s, s; gripper position 0 (open) .. 1 (closed).

use tokio::sync::mpsc;

/// Measured (or simulated) joint positions and velocities, one entry per joint.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointState {
    /// Joint positions (rad).
    pub positions_rad: Vec<f64>,
    /// Joint velocities (rad/s).
    pub velocities_rad_s: Vec<f64>,
}

impl JointState {
    /// A state at rest at `positions_rad`.
    pub fn at_rest(positions_rad: Vec<f64>) -> Self {
        let velocities_rad_s = vec![0.0; positions_rad.len()];
        Self {
            positions_rad,
            velocities_rad_s,
        }
    }
}

/// One point of a joint trajectory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrajectoryPoint {
    /// Time of this point after the start of the trajectory (s); strictly increasing.
    pub time_from_start_s: f64,
    /// Joint positions (rad), one per joint.
    pub positions_rad: Vec<f64>,
    /// Joint velocities (rad/s): one per joint, or empty when not given (then the sim
    /// interpolates linearly; the Kortex robot plans its own blending anyway).
    pub velocities_rad_s: Vec<f64>,
}

impl TrajectoryPoint {
    /// A point at `time_from_start_s` through `positions_rad` with no velocities given.
    pub fn without_velocities(time_from_start_s: f64, positions_rad: Vec<f64>) -> Self {
        Self {
            time_from_start_s,
            positions_rad,
            velocities_rad_s: Vec::new(),
        }
    }
}

/// A timed joint trajectory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointTrajectory {
    /// The points, in time order.
    pub points: Vec<TrajectoryPoint>,
}

impl JointTrajectory {
    /// Duration of the trajectory: the last point's `time_from_start_s` (0 when empty).
    pub fn duration_s(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.time_from_start_s)
    }
}

/// Per-joint position and velocity limits.
#[derive(Clone, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limit per joint (rad); `f64::NEG_INFINITY` for a continuous joint.
    pub lower_rad: Vec<f64>,
    /// Upper position limit per joint (rad); `f64::INFINITY` for a continuous joint.
    pub upper_rad: Vec<f64>,
    /// Maximum absolute velocity per joint (rad/s).
    pub max_velocity_rad_s: Vec<f64>,
}

impl JointLimits {
    /// The Kinova Gen3 7-DOF limits from its URDF: joints 1, 3, 5, 7 continuous, joint 2
    /// ±2.24, joint 4 ±2.57, joint 6 ±2.09 rad; 1.3963 rad/s (joints 1-4), 1.2218 (5-7).
    pub fn gen3() -> Self {
        let inf = f64::INFINITY;
        Self {
            lower_rad: vec![-inf, -2.24, -inf, -2.57, -inf, -2.09, -inf],
            upper_rad: vec![inf, 2.24, inf, 2.57, inf, 2.09, inf],
            max_velocity_rad_s: vec![1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218],
        }
    }

    /// Number of joints these limits describe.
    pub fn joint_count(&self) -> usize {
        self.max_velocity_rad_s.len()
    }

    /// Whether joint `joint` is continuous (no position limits).
    pub fn is_continuous(&self, joint: usize) -> bool {
        let lower = self
            .lower_rad
            .get(joint)
            .copied()
            .unwrap_or(f64::NEG_INFINITY);
        let upper = self.upper_rad.get(joint).copied().unwrap_or(f64::INFINITY);
        lower == f64::NEG_INFINITY && upper == f64::INFINITY
    }
}

/// A fault the robot reports.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// The emergency stop was applied; `clear_faults` releases it.
    EmergencyStop,
    /// Any other fault, with the robot's code (a Kortex sub-error code or fault bank bit) and text.
    Robot {
        /// Robot-specific fault code.
        code: u32,
        /// Human-readable description.
        description: String,
    },
}

impl std::fmt::Display for Fault {
    /// For messages: the fault's meaning, never a `Debug` dump.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::EmergencyStop => f.write_str("emergency stop"),
            Self::Robot { code, description } => {
                write!(f, "robot fault {code}: {description}")
            }
        }
    }
}

/// Why an execution stopped before its end.
#[derive(Clone, Debug, PartialEq)]
pub enum AbortReason {
    /// `stop()` was called (Kortex: CONTROL_MANUAL_STOP).
    Stopped,
    /// The emergency stop was applied.
    EmergencyStop,
    /// The robot stopped because its session went quiet (connection inactivity timeout).
    ConnectionInactivity,
    /// The connection to the robot was lost mid-way.
    Disconnected,
    /// The robot reported no end of the motion within the trajectory's duration plus the
    /// driver's margin; the driver sent Stop.
    CompletionTimeout {
        /// Duration plus margin waited (ms).
        timeout_ms: u64,
    },
    /// The robot aborted for its own reason (Kortex `abort_details` sub-code).
    Robot {
        /// Kortex sub-error code (`Kinova.Api.SubErrorCodes`).
        sub_code: u32,
        /// Human-readable description.
        description: String,
    },
}

/// What a progress event says.
#[derive(Clone, Debug, PartialEq)]
pub enum ProgressStatus {
    /// Motion started (first event).
    Started,
    /// Periodic progress while moving.
    Moving,
    /// Trajectory point `index` was reached.
    WaypointReached {
        /// Index of the point in the executed trajectory.
        index: usize,
    },
    /// The trajectory finished (terminal).
    Done,
    /// The execution stopped early (terminal).
    Aborted {
        /// Why.
        reason: AbortReason,
    },
    /// A fault stopped the execution (terminal).
    Faulted {
        /// The fault.
        fault: Fault,
    },
}

impl ProgressStatus {
    /// Whether this is the last event of an execution.
    pub fn is_terminal(&self) -> bool {
        matches!(
            self,
            Self::Done | Self::Aborted { .. } | Self::Faulted { .. }
        )
    }
}

/// One progress event of an execution.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    /// 0-based index of this event in its stream.
    pub seq: u32,
    /// Trajectory time of the event (s).
    pub time_from_start_s: f64,
    /// Fraction of the trajectory's duration done, 0..=1.
    pub fraction: f64,
    /// Joint state at the event.
    pub joints: JointState,
    /// What happened.
    pub status: ProgressStatus,
}

/// The progress stream `execute` returns: events in order, the last one terminal, then closed.
pub type ProgressStream = mpsc::UnboundedReceiver<Progress>;

/// Connection to the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum ConnectionState {
    /// Not connected yet (or after `disconnect`).
    Idle,
    /// Connecting / creating the session.
    Connecting,
    /// Connected with a live session.
    Connected,
    /// The connection was lost.
    Disconnected {
        /// What was noticed.
        reason: String,
    },
}

/// Coarse arm state.
#[derive(Clone, Debug, PartialEq)]
pub enum ArmState {
    /// Not known (e.g. not connected).
    Unknown,
    /// Ready, not moving.
    Idle,
    /// Executing a trajectory.
    Executing,
    /// In fault (including emergency stop); needs `clear_faults`.
    Faulted,
}

/// Gripper state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GripperState {
    /// Position 0 (open) .. 1 (closed).
    pub position: f64,
}

/// Everything `watch_state` publishes.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotState {
    /// Connection state.
    pub connection: ConnectionState,
    /// Last known joint state.
    pub joints: JointState,
    /// Active faults.
    pub faults: Vec<Fault>,
    /// Gripper.
    pub gripper: GripperState,
    /// Arm state.
    pub arm: ArmState,
}

/// Shape of a robot-side protection zone (metres). The order in which Kortex reads
/// `ZoneShape.dimensions` per shape is not confirmed by the protocol notes; this gateway sends
/// cylinder `[radius, height]`, sphere `[radius]`, box `[x, y, z]` full lengths.
#[derive(Clone, Debug, PartialEq)]
pub enum ZoneShape {
    /// A cylinder along the zone's z axis.
    Cylinder {
        /// Radius (m).
        radius_m: f64,
        /// Height (m).
        height_m: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius_m: f64,
    },
    /// A rectangular prism.
    Box {
        /// Full lengths along the zone's x, y, z (m).
        size_m: [f64; 3],
    },
}

/// The name prefix of the protection zones this gateway installs on a robot
/// ([`crate::RobotDriver::sync_protection_zones`] replaces exactly those).
pub const GATEWAY_ZONE_PREFIX: &str = "holoplan:";

/// A protection zone the robot itself enforces (Kortex `Base.ProtectionZone`).
#[derive(Clone, Debug, PartialEq)]
pub struct ProtectionZone {
    /// Name.
    pub name: String,
    /// Whether the robot enforces it.
    pub enabled: bool,
    /// Shape and size.
    pub shape: ZoneShape,
    /// Zone origin in the base frame (m).
    pub base_from_zone_origin_m: [f64; 3],
    /// Zone orientation in the base frame, rotation matrix rows.
    pub base_from_zone_rotation: [[f64; 3]; 3],
    /// Envelope thickness around the shape (m).
    pub envelope_thickness_m: f64,
}
