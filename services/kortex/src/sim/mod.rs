//! The simulated arm: holoplan's default robot.
//!
//! It follows a trajectory on `tokio::time` (so tests run under `tokio::time::pause()`), at a
//! configurable speed factor (trajectory time = elapsed time x `speed_factor`). What it streams
//! is [`progress_plan`] of the trajectory, emitted when each event's trajectory time is reached;
//! only an interruption (stop, e-stop, fault, inactivity) depends on when it happens.
//!
//! * Limits: a trajectory over the configured position/velocity limits, or whose first point is
//!   more than `start_tolerance_rad` from the arm, is rejected before any motion.
//! * Stop halts at once: the arm freezes where it is at the moment of the call (velocities 0)
//!   and the stream ends with `Aborted { Stopped }`. No deceleration ramp is simulated.
//! * Emergency stop halts the same way, latches `Fault::EmergencyStop` and refuses motion and
//!   gripper commands until `clear_faults`. [`SimArm::inject_fault`] does the same with any fault.
//! * Measured joints (`joint_state`, the watch) report continuous joints in (-π, π], as the
//!   real arm does through Kortex; progress events carry the trajectory's own (possibly
//!   unwrapped) values. The start check compares continuous joints modulo 2π.
//! * The gripper moves to the commanded position at once.
//! * The sim starts connected; `disconnect` makes every call fail with `Disconnected` until
//!   `connect`.
//! * Stop never waits behind long work: the arm's mutex is only held for constant work (a
//!   state check, one sample, a publish). Validation (proportional to the point count) runs
//!   outside it, and progress is constant work per tick (a [`PlanCursor`] evaluates the
//!   trajectory at each event's time; nothing is built up front in proportion to a duration).

mod motion;

use std::sync::{Arc, Mutex, MutexGuard};

use async_trait::async_trait;
use holoplan_math::GEN3_HOME_RAD;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::{Duration, Instant};

use motion::PlanCursor;
pub use motion::progress_plan;
pub use motion::sample;

use crate::driver::RobotDriver;
use crate::error::DriverError;
use crate::types::{
    AbortReason, ArmState, ConnectionState, Fault, GripperState, JointLimits, JointState,
    JointTrajectory, Progress, ProgressStatus, ProgressStream, RobotState,
};
use crate::validate;

/// Configuration of a [`SimArm`].
#[derive(Clone, Debug, PartialEq)]
pub struct SimArmConfig {
    /// Joint limits enforced on every trajectory (default: Gen3 URDF limits).
    pub limits: JointLimits,
    /// Joint positions at start (rad; default Gen3 home).
    pub start_positions_rad: Vec<f64>,
    /// Trajectory-time period of `Moving` events (s); must be in (0, 0.05] (>= 20 Hz).
    pub progress_period_s: f64,
    /// Trajectory seconds per elapsed second (1 = real time, 2 = twice as fast); > 0.
    pub speed_factor: f64,
    /// How far the first point may be from the arm's position, per joint (rad).
    pub start_tolerance_rad: f64,
    /// Gripper position at start (0 open .. 1 closed).
    pub gripper_start: f64,
}

impl Default for SimArmConfig {
    fn default() -> Self {
        Self {
            limits: JointLimits::gen3(),
            start_positions_rad: GEN3_HOME_RAD.to_vec(),
            progress_period_s: 0.04,
            speed_factor: 1.0,
            start_tolerance_rad: 0.01,
            gripper_start: 0.0,
        }
    }
}

impl SimArmConfig {
    fn check(&self) -> Result<(), DriverError> {
        let n = self.limits.joint_count();
        let bad =
            |field: &'static str, reason: String| Err(DriverError::InvalidConfig { field, reason });
        if self.limits.lower_rad.len() != n || self.limits.upper_rad.len() != n {
            return bad(
                "limits",
                format!("lower/upper/velocity lengths differ from {n}"),
            );
        }
        if self.start_positions_rad.len() != n {
            return bad(
                "start_positions_rad",
                format!("{} entries, expected {n}", self.start_positions_rad.len()),
            );
        }
        if !(self.progress_period_s > 0.0 && self.progress_period_s <= 0.05) {
            return bad(
                "progress_period_s",
                format!("{} not in (0, 0.05]", self.progress_period_s),
            );
        }
        if !(self.speed_factor.is_finite() && self.speed_factor > 0.0) {
            return bad("speed_factor", format!("{} must be > 0", self.speed_factor));
        }
        if self.start_tolerance_rad.is_nan() || self.start_tolerance_rad < 0.0 {
            return bad(
                "start_tolerance_rad",
                format!("{} must be >= 0", self.start_tolerance_rad),
            );
        }
        if !(0.0..=1.0).contains(&self.gripper_start) {
            return bad(
                "gripper_start",
                format!("{} not in [0, 1]", self.gripper_start),
            );
        }
        Ok(())
    }
}

/// Why a running motion ends early, with the state it froze in.
struct Interrupt {
    status: ProgressStatus,
    t_s: f64,
    fraction: f64,
    joints: JointState,
}

struct Motion {
    id: u64,
    trajectory: Arc<JointTrajectory>,
    started_at: Instant,
    interrupt: Option<oneshot::Sender<Interrupt>>,
}

struct Inner {
    connected: bool,
    rest: JointState,
    motion: Option<Motion>,
    faults: Vec<Fault>,
    gripper: f64,
    next_motion_id: u64,
}

struct Shared {
    config: SimArmConfig,
    inner: Mutex<Inner>,
    state: watch::Sender<RobotState>,
}

/// The simulated arm (cheap to clone: clones share one arm).
#[derive(Clone)]
pub struct SimArm {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for SimArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimArm")
            .field("config", &self.shared.config)
            .finish_non_exhaustive()
    }
}

impl SimArm {
    /// The default arm: Gen3 limits, at home, real time, 25 Hz progress.
    pub fn gen3() -> Self {
        Self::build(SimArmConfig::default())
    }

    /// A connected, idle arm at `config.start_positions_rad`; the configuration is checked.
    pub fn new(config: SimArmConfig) -> Result<Self, DriverError> {
        config.check()?;
        Ok(Self::build(config))
    }

    fn build(config: SimArmConfig) -> Self {
        let rest = JointState::at_rest(config.start_positions_rad.clone());
        let inner = Inner {
            connected: true,
            rest,
            motion: None,
            faults: Vec::new(),
            gripper: config.gripper_start,
            next_motion_id: 0,
        };
        let mut rest = inner.rest.clone();
        for (j, q) in rest.positions_rad.iter_mut().enumerate() {
            if config.limits.is_continuous(j) {
                *q = crate::angles::wrap_pi(*q);
            }
        }
        let (state, _) = watch::channel(snapshot(&inner, rest));
        Self {
            shared: Arc::new(Shared {
                config,
                inner: Mutex::new(inner),
                state,
            }),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SimArmConfig {
        &self.shared.config
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A poisoned lock only means a panic elsewhere; the data stays consistent per call.
        self.shared
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn publish(&self, inner: &Inner, joints: JointState) {
        let joints = self.measured(joints);
        self.shared.state.send_replace(snapshot(inner, joints));
    }

    fn trajectory_time_s(&self, motion: &Motion, now: Instant) -> f64 {
        let elapsed_s = now
            .saturating_duration_since(motion.started_at)
            .as_secs_f64();
        (elapsed_s * self.shared.config.speed_factor).min(motion.trajectory.duration_s())
    }

    /// Checks a trajectory against the structure, limits and start-point rules without
    /// executing it (what the Kortex simulator's ValidateWaypointList answers).
    pub fn validate(&self, trajectory: &JointTrajectory) -> Result<(), DriverError> {
        let measured = self.current_joints(&self.lock());
        self.validate_against(trajectory, &measured.positions_rad)
    }

    fn validate_against(
        &self,
        trajectory: &JointTrajectory,
        measured_rad: &[f64],
    ) -> Result<(), DriverError> {
        let config = &self.shared.config;
        validate::check_structure(trajectory, config.limits.joint_count())?;
        validate::check_limits(trajectory, &config.limits)?;
        validate::check_start(
            trajectory,
            &config.limits,
            measured_rad,
            config.start_tolerance_rad,
        )
    }

    /// The measured state: continuous joints wrapped into (-π, π], as a real arm reports them
    /// (the Kortex API speaks [0, 360)); a trajectory may still start from the unwrapped value.
    fn current_joints(&self, inner: &Inner) -> JointState {
        let joints = match &inner.motion {
            Some(motion) => sample(
                &motion.trajectory,
                self.trajectory_time_s(motion, Instant::now()),
            ),
            None => inner.rest.clone(),
        };
        self.measured(joints)
    }

    fn measured(&self, mut joints: JointState) -> JointState {
        let limits = &self.shared.config.limits;
        for (j, q) in joints.positions_rad.iter_mut().enumerate() {
            if limits.is_continuous(j) {
                *q = crate::angles::wrap_pi(*q);
            }
        }
        joints
    }

    /// Ends the running motion (if any) at once with `status` (a terminal status); returns
    /// whether a motion was running.
    fn interrupt(&self, inner: &mut Inner, status: ProgressStatus) -> bool {
        let Some(mut motion) = inner.motion.take() else {
            return false;
        };
        let t_s = self.trajectory_time_s(&motion, Instant::now());
        let duration_s = motion.trajectory.duration_s();
        let fraction = if duration_s > 0.0 {
            (t_s / duration_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut joints = sample(&motion.trajectory, t_s);
        joints.velocities_rad_s.iter_mut().for_each(|v| *v = 0.0);
        inner.rest = joints.clone();
        if let Some(tx) = motion.interrupt.take() {
            // The runner may have just finished on its own; then nobody listens.
            let _ = tx.send(Interrupt {
                status,
                t_s,
                fraction,
                joints,
            });
        }
        true
    }

    /// Aborts the running motion with `reason` (halting at once); a no-op when idle.
    pub fn abort(&self, reason: AbortReason) {
        let mut inner = self.lock();
        if self.interrupt(&mut inner, ProgressStatus::Aborted { reason }) {
            let rest = inner.rest.clone();
            self.publish(&inner, rest);
        }
    }

    /// Latches `fault` (as a real arm's fault would): the running motion halts and its stream
    /// ends with `Faulted { fault }`; motion is refused until `clear_faults`.
    pub fn inject_fault(&self, fault: Fault) {
        let mut inner = self.lock();
        inner.faults.push(fault.clone());
        self.interrupt(&mut inner, ProgressStatus::Faulted { fault });
        let rest = inner.rest.clone();
        self.publish(&inner, rest);
    }

    /// Whether a trajectory is executing.
    pub fn is_executing(&self) -> bool {
        self.lock().motion.is_some()
    }

    fn require_connected(inner: &Inner) -> Result<(), DriverError> {
        if inner.connected {
            Ok(())
        } else {
            Err(DriverError::Disconnected {
                reason: "simulated arm is disconnected".to_owned(),
            })
        }
    }

    fn require_no_fault(inner: &Inner) -> Result<(), DriverError> {
        match inner.faults.first() {
            Some(fault) => Err(DriverError::Faulted {
                fault: fault.clone(),
            }),
            None => Ok(()),
        }
    }

    fn start(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        let config = &self.shared.config;
        {
            let inner = self.lock();
            Self::check_can_start(&inner)?;
        }
        // Proportional to the point count: outside the lock that stop() needs.
        validate::check_structure(&trajectory, config.limits.joint_count())?;
        validate::check_limits(&trajectory, &config.limits)?;
        let trajectory = Arc::new(trajectory);
        let first = sample(&trajectory, 0.0);
        let mut inner = self.lock();
        // Checked again: a fault, a disconnect or another motion may have come in meanwhile.
        Self::check_can_start(&inner)?;
        validate::check_start(
            &trajectory,
            &config.limits,
            &inner.rest.positions_rad,
            config.start_tolerance_rad,
        )?;
        let id = inner.next_motion_id;
        inner.next_motion_id += 1;
        let (interrupt_tx, interrupt_rx) = oneshot::channel();
        let started_at = Instant::now();
        inner.motion = Some(Motion {
            id,
            trajectory: trajectory.clone(),
            started_at,
            interrupt: Some(interrupt_tx),
        });
        self.publish(&inner, first);
        drop(inner);
        let (tx, rx) = mpsc::unbounded_channel();
        let arm = self.clone();
        tokio::spawn(async move {
            arm.run(id, started_at, trajectory, interrupt_rx, tx).await;
        });
        Ok(rx)
    }

    fn check_can_start(inner: &Inner) -> Result<(), DriverError> {
        Self::require_connected(inner)?;
        Self::require_no_fault(inner)?;
        if inner.motion.is_some() {
            return Err(DriverError::Busy);
        }
        Ok(())
    }

    /// Emits the plan on time, one event per tick; hands over to the interrupt when one
    /// arrives.
    async fn run(
        self,
        id: u64,
        started_at: Instant,
        trajectory: Arc<JointTrajectory>,
        mut interrupt_rx: oneshot::Receiver<Interrupt>,
        tx: mpsc::UnboundedSender<Progress>,
    ) {
        let speed = self.shared.config.speed_factor;
        let mut cursor = PlanCursor::new(&trajectory, self.shared.config.progress_period_s);
        let mut seq = 0;
        while let Some(event) = cursor.next_event(&trajectory) {
            // Saturating: an absurd duration waits "forever" instead of panicking the task.
            let offset = Duration::try_from_secs_f64(event.time_from_start_s / speed)
                .unwrap_or(Duration::MAX);
            let due = started_at
                .checked_add(offset)
                .unwrap_or_else(|| started_at + Duration::from_secs(86_400 * 365 * 30));
            tokio::select! {
                biased;
                interrupt = &mut interrupt_rx => {
                    send_interrupt(&tx, seq, interrupt.ok());
                    return;
                }
                () = tokio::time::sleep_until(due) => {}
            }
            let ours = {
                let mut inner = self.lock();
                let ours = inner.motion.as_ref().is_some_and(|m| m.id == id);
                if ours {
                    if event.status.is_terminal() {
                        inner.rest = event.joints.clone();
                        inner.motion = None;
                    }
                    self.publish(&inner, event.joints.clone());
                }
                ours
            };
            if !ours {
                // Interrupted between the sleep and the lock: the interrupt is on its way.
                send_interrupt(&tx, seq, interrupt_rx.await.ok());
                return;
            }
            seq = event.seq + 1;
            // A dropped receiver only means nobody watches; the motion still runs to its end.
            let _ = tx.send(event);
        }
    }
}

fn send_interrupt(tx: &mpsc::UnboundedSender<Progress>, seq: u32, interrupt: Option<Interrupt>) {
    let Some(Interrupt {
        status,
        t_s,
        fraction,
        joints,
    }) = interrupt
    else {
        return;
    };
    let _ = tx.send(Progress {
        seq,
        time_from_start_s: t_s,
        fraction,
        joints,
        status,
    });
}

fn snapshot(inner: &Inner, joints: JointState) -> RobotState {
    let connection = if inner.connected {
        ConnectionState::Connected
    } else {
        ConnectionState::Idle
    };
    let arm = if !inner.faults.is_empty() {
        ArmState::Faulted
    } else if inner.motion.is_some() {
        ArmState::Executing
    } else {
        ArmState::Idle
    };
    RobotState {
        connection,
        joints,
        faults: inner.faults.clone(),
        gripper: GripperState {
            position: inner.gripper,
        },
        arm,
    }
}

#[async_trait]
impl RobotDriver for SimArm {
    async fn connect(&self) -> Result<(), DriverError> {
        let mut inner = self.lock();
        inner.connected = true;
        let joints = self.current_joints(&inner);
        self.publish(&inner, joints);
        Ok(())
    }

    async fn disconnect(&self) -> Result<(), DriverError> {
        let mut inner = self.lock();
        self.interrupt(
            &mut inner,
            ProgressStatus::Aborted {
                reason: AbortReason::Disconnected,
            },
        );
        inner.connected = false;
        let rest = inner.rest.clone();
        self.publish(&inner, rest);
        Ok(())
    }

    async fn joint_state(&self) -> Result<JointState, DriverError> {
        let inner = self.lock();
        Self::require_connected(&inner)?;
        Ok(self.current_joints(&inner))
    }

    async fn execute(&self, trajectory: JointTrajectory) -> Result<ProgressStream, DriverError> {
        self.start(trajectory)
    }

    async fn stop(&self) -> Result<(), DriverError> {
        Self::require_connected(&self.lock())?;
        self.abort(AbortReason::Stopped);
        Ok(())
    }

    async fn emergency_stop(&self) -> Result<(), DriverError> {
        let mut inner = self.lock();
        Self::require_connected(&inner)?;
        if !inner.faults.contains(&Fault::EmergencyStop) {
            inner.faults.push(Fault::EmergencyStop);
        }
        self.interrupt(
            &mut inner,
            ProgressStatus::Aborted {
                reason: AbortReason::EmergencyStop,
            },
        );
        let rest = inner.rest.clone();
        self.publish(&inner, rest);
        Ok(())
    }

    async fn clear_faults(&self) -> Result<(), DriverError> {
        let mut inner = self.lock();
        Self::require_connected(&inner)?;
        inner.faults.clear();
        let joints = self.current_joints(&inner);
        self.publish(&inner, joints);
        Ok(())
    }

    async fn command_gripper(&self, position: f64) -> Result<(), DriverError> {
        if !(0.0..=1.0).contains(&position) {
            return Err(DriverError::InvalidGripperPosition { value: position });
        }
        let mut inner = self.lock();
        Self::require_connected(&inner)?;
        Self::require_no_fault(&inner)?;
        inner.gripper = position;
        let joints = self.current_joints(&inner);
        self.publish(&inner, joints);
        Ok(())
    }

    fn watch_state(&self) -> watch::Receiver<RobotState> {
        self.shared.state.subscribe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::TrajectoryIssue;
    use crate::types::TrajectoryPoint;

    /// A 1 s move of joint 1 by 0.2 rad from home, with a midpoint.
    pub(crate) fn home_move() -> JointTrajectory {
        let home = GEN3_HOME_RAD.to_vec();
        let mut mid = home.clone();
        mid[0] += 0.1;
        let mut end = home.clone();
        end[0] += 0.2;
        JointTrajectory {
            points: vec![point(0.0, home), point(0.5, mid), point(1.0, end)],
        }
    }

    /// A 600 s move of joint 1 by 1 rad from home.
    fn long_move() -> JointTrajectory {
        let home = GEN3_HOME_RAD.to_vec();
        let mut far = home.clone();
        far[0] += 1.0;
        JointTrajectory {
            points: vec![point(0.0, home), point(600.0, far)],
        }
    }

    /// An arm of the default configuration running at `speed_factor`.
    pub(crate) fn arm_at_speed(speed_factor: f64) -> SimArm {
        SimArm::new(SimArmConfig {
            speed_factor,
            ..SimArmConfig::default()
        })
        .unwrap()
    }

    fn point(t: f64, q: Vec<f64>) -> TrajectoryPoint {
        TrajectoryPoint::without_velocities(t, q)
    }

    async fn collect(mut rx: ProgressStream) -> Vec<Progress> {
        let mut out = Vec::new();
        while let Some(p) = rx.recv().await {
            out.push(p);
        }
        out
    }

    #[tokio::test(start_paused = true)]
    async fn execution_streams_exactly_the_plan_and_ends_at_the_goal() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let started = Instant::now();
        let events = collect(arm.execute(home_move()).await.unwrap()).await;
        assert_eq!(events, progress_plan(&home_move(), 0.04));
        assert!(
            events.len() >= 27,
            "25 Hz over 1 s plus start, waypoint, end"
        );
        // Paused clock: the stream took exactly the trajectory's duration.
        assert_eq!(Instant::now() - started, Duration::from_secs(1));
        let state = arm.joint_state().await.unwrap();
        assert_eq!(state.positions_rad, home_move().points[2].positions_rad);
        assert_eq!(arm.watch_state().borrow().arm, ArmState::Idle);
    }

    #[tokio::test(start_paused = true)]
    async fn speed_factor_scales_time_not_content() {
        let arm = arm_at_speed(4.0);
        let started = Instant::now();
        let events = collect(arm.execute(home_move()).await.unwrap()).await;
        assert_eq!(events, progress_plan(&home_move(), 0.04));
        assert_eq!(Instant::now() - started, Duration::from_millis(250));
    }

    #[tokio::test(start_paused = true)]
    async fn busy_while_executing_and_stop_halts_where_it_is() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let mut rx = arm.execute(home_move()).await.unwrap();
        assert_eq!(
            arm.execute(home_move()).await.unwrap_err(),
            DriverError::Busy
        );
        assert_eq!(arm.watch_state().borrow().arm, ArmState::Executing);
        tokio::time::sleep(Duration::from_millis(300)).await;
        arm.stop().await.unwrap();
        let mut last = None;
        while let Some(p) = rx.recv().await {
            last = Some(p);
        }
        let last = last.unwrap();
        assert_eq!(
            last.status,
            ProgressStatus::Aborted {
                reason: AbortReason::Stopped
            }
        );
        assert!((last.time_from_start_s - 0.3).abs() < 1e-9);
        assert!((last.joints.positions_rad[0] - 0.06).abs() < 1e-9);
        assert!(last.joints.velocities_rad_s.iter().all(|v| *v == 0.0));
        // The arm stays where it stopped, and accepts a trajectory from there.
        let state = arm.joint_state().await.unwrap();
        assert_eq!(state.positions_rad, last.joints.positions_rad);
        assert!(
            arm.execute(home_move()).await.is_err(),
            "start is now 0.06 rad away"
        );
        arm.stop().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn emergency_stop_latches_until_clear_faults() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let rx = arm.execute(home_move()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        arm.emergency_stop().await.unwrap();
        let events = collect(rx).await;
        assert_eq!(
            events.last().unwrap().status,
            ProgressStatus::Aborted {
                reason: AbortReason::EmergencyStop
            }
        );
        assert_eq!(arm.watch_state().borrow().arm, ArmState::Faulted);
        let back = JointTrajectory {
            points: vec![point(0.0, arm.joint_state().await.unwrap().positions_rad)],
        };
        assert_eq!(
            arm.execute(back.clone()).await.unwrap_err(),
            DriverError::Faulted {
                fault: Fault::EmergencyStop
            }
        );
        assert!(arm.command_gripper(1.0).await.is_err());
        arm.clear_faults().await.unwrap();
        assert_eq!(collect(arm.execute(back).await.unwrap()).await.len(), 2);
    }

    /// A 600 s trajectory (the longest the server accepts, 15,000 progress ticks): nothing
    /// is built up front, so stop right after execute ends it at once, on the paused clock
    /// without any time passing.
    #[tokio::test(start_paused = true)]
    async fn a_600_s_trajectory_stops_at_once() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let long = long_move();
        let before = Instant::now();
        let rx = arm.execute(long).await.unwrap();
        assert!(arm.is_executing());
        arm.stop().await.unwrap();
        assert!(!arm.is_executing());
        let events = collect(rx).await;
        assert_eq!(Instant::now(), before, "virtual time passed");
        // Stopped before the runner's first tick: the abort is the whole stream.
        let statuses: Vec<_> = events.iter().map(|e| e.status.clone()).collect();
        assert_eq!(
            statuses,
            vec![ProgressStatus::Aborted {
                reason: AbortReason::Stopped
            }]
        );
        assert_eq!(events[0].fraction, 0.0);
        assert_eq!(arm.watch_state().borrow().arm, ArmState::Idle);
    }

    /// Stop and the emergency stop answer while a motion runs deep into a long trajectory:
    /// the runner holds the arm's lock only per tick.
    #[tokio::test(start_paused = true)]
    async fn emergency_stop_mid_way_through_a_long_trajectory() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let long = long_move();
        let mut rx = arm.execute(long.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_secs(300)).await;
        arm.emergency_stop().await.unwrap();
        let mut events = Vec::new();
        while let Some(e) = rx.recv().await {
            events.push(e);
        }
        let last = events.last().unwrap();
        assert_eq!(
            last.status,
            ProgressStatus::Aborted {
                reason: AbortReason::EmergencyStop
            }
        );
        assert!((last.fraction - 0.5).abs() < 1e-3, "{}", last.fraction);
        // Everything before the abort is exactly the plan's prefix.
        let plan = progress_plan(&long, 0.04);
        assert_eq!(events[..events.len() - 1], plan[..events.len() - 1]);
        assert_eq!(
            arm.execute(long).await.unwrap_err(),
            DriverError::Faulted {
                fault: Fault::EmergencyStop
            }
        );
    }

    #[tokio::test(start_paused = true)]
    async fn injected_fault_ends_the_stream_faulted() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let rx = arm.execute(home_move()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let fault = Fault::Robot {
            code: 7,
            description: "overcurrent".to_owned(),
        };
        arm.inject_fault(fault.clone());
        let events = collect(rx).await;
        assert_eq!(
            events.last().unwrap().status,
            ProgressStatus::Faulted {
                fault: fault.clone()
            }
        );
        // Everything before the fault is the plan's prefix.
        let plan = progress_plan(&home_move(), 0.04);
        assert_eq!(events[..events.len() - 1], plan[..events.len() - 1]);
        assert_eq!(arm.watch_state().borrow().faults, vec![fault]);
    }

    #[tokio::test(start_paused = true)]
    async fn limits_are_enforced_before_motion() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let mut over = home_move();
        over.points[2].positions_rad[1] = 2.3; // joint 2 limit is 2.24
        match arm.execute(over).await.unwrap_err() {
            DriverError::InvalidTrajectory {
                index: 2,
                joint: Some(1),
                issue: TrajectoryIssue::PositionLimit { .. },
            } => {}
            other => panic!("unexpected {other:?}"),
        }
        let mut fast = home_move();
        fast.points[2].positions_rad[4] += 1.0; // 2 rad/s over 0.5 s on joint 5
        assert!(matches!(
            arm.execute(fast).await.unwrap_err(),
            DriverError::InvalidTrajectory {
                joint: Some(4),
                issue: TrajectoryIssue::VelocityLimit { .. },
                ..
            }
        ));
        assert!(!arm.is_executing());
    }

    #[tokio::test(start_paused = true)]
    async fn gripper_and_disconnect() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        arm.command_gripper(0.7).await.unwrap();
        assert_eq!(arm.watch_state().borrow().gripper.position, 0.7);
        assert!(matches!(
            arm.command_gripper(1.5).await,
            Err(DriverError::InvalidGripperPosition { .. })
        ));
        arm.disconnect().await.unwrap();
        assert!(matches!(
            arm.joint_state().await,
            Err(DriverError::Disconnected { .. })
        ));
        arm.connect().await.unwrap();
        assert!(arm.joint_state().await.is_ok());
    }

    #[tokio::test(start_paused = true)]
    async fn continuous_joints_are_measured_wrapped_and_start_modulo_two_pi() {
        let arm = SimArm::new(SimArmConfig::default()).unwrap();
        let home = GEN3_HOME_RAD.to_vec();
        let mut past_pi = home.clone();
        past_pi[2] = 3.4; // joint 3 (continuous) from π past π
        let out = JointTrajectory {
            points: vec![point(0.0, home.clone()), point(1.0, past_pi.clone())],
        };
        let events = collect(arm.execute(out).await.unwrap()).await;
        assert_eq!(events.last().unwrap().joints.positions_rad[2], 3.4);
        let measured = arm.joint_state().await.unwrap().positions_rad;
        assert!((measured[2] - (3.4 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
        assert_eq!(arm.watch_state().borrow().joints.positions_rad, measured);
        // Back from the unwrapped value, and from the wrapped one: both start where the arm is.
        for unwrapped in [true, false] {
            let mut start = arm.joint_state().await.unwrap().positions_rad;
            if unwrapped {
                start[2] += 2.0 * std::f64::consts::PI;
            }
            let mut end = start.clone();
            end[2] -= 0.1;
            let back = JointTrajectory {
                points: vec![point(0.0, start), point(0.5, end)],
            };
            let events = collect(arm.execute(back).await.unwrap()).await;
            assert_eq!(events.last().unwrap().status, ProgressStatus::Done);
        }
    }

    #[test]
    fn default_config_is_valid() {
        assert_eq!(SimArmConfig::default().check(), Ok(()));
        assert_eq!(SimArm::gen3().config(), &SimArmConfig::default());
    }

    #[test]
    fn config_is_checked() {
        let bad = SimArmConfig {
            progress_period_s: 0.1,
            ..SimArmConfig::default()
        };
        assert!(matches!(
            SimArm::new(bad),
            Err(DriverError::InvalidConfig {
                field: "progress_period_s",
                ..
            })
        ));
    }
}

/// On the real (jittery) clock: the stream's content still equals the plan exactly.
#[cfg(test)]
mod wall_clock_tests {
    use super::*;

    #[tokio::test]
    async fn content_is_independent_of_wall_clock_jitter() {
        let arm = tests::arm_at_speed(10.0);
        let trajectory = tests::home_move();
        let mut rx = arm.execute(trajectory.clone()).await.unwrap();
        let mut events = Vec::new();
        while let Some(p) = rx.recv().await {
            // Stall the consumer now and then: delivery timing changes, content must not.
            if p.seq % 7 == 0 {
                tokio::time::sleep(Duration::from_millis(3)).await;
            }
            events.push(p);
        }
        assert_eq!(events, progress_plan(&trajectory, 0.04));
    }
}
