//! Execute: a confirmed trajectory of this session (or an automatic program of them) on the
//! robot, with its progress streamed back.
//!
//! Contract:
//! - Under the session lock, before anything moves: the request is checked (INVALID_ARGUMENT),
//!   its trajectories looked up in this session (NOT_FOUND), `confirm` required, and each
//!   trajectory must be valid, of the current calibration and scene, from the selected
//!   candidate when it came from one, within the joint limits and collision-free
//!   ([`super::checks`]); all FAILED_PRECONDITION otherwise. A program's motions must chain (each
//!   starts where the previous ends, the last where the first starts when it cycles). The
//!   robot's measured joints must be within 0.01 rad of the first point (the stale-plan guard),
//!   or, with `approach`, an approach move there is checked the same way and run first. The
//!   first motion is started on the robot, so a busy robot (ABORTED), a faulted or refusing one
//!   (FAILED_PRECONDITION) or an unreachable one (UNAVAILABLE) is the call's status.
//! - Then the session is SESSION_EXECUTING and its lock is released: the motion streams from a
//!   task, so every other call (Stop, GetSession, ...) keeps working. Progress comes at the
//!   robot's rate (the sim's 25 Hz). At the end the session is SESSION_DONE, or SESSION_ABORTED
//!   after a stop, fault or lost connection; then the stream sends an EXECUTION_ABORTED
//!   message with the reason and ends ABORTED (stopped or faulted mid-way) or UNAVAILABLE
//!   (connection lost).
//! - Watchdog: when the client is gone (the stream dropped: closed by the client, or by the
//!   connection's keepalive after unanswered pings) the robot is stopped at once; when it stops
//!   reading (its buffer full) for `Config::execution_watchdog`, too. No new motion of the
//!   execution starts once the client is gone.
//! - Heartbeat: an execution over gRPC-Web (HTTP/1.1 has no pings) or whose request says
//!   `heartbeat` needs a Heartbeat of its session at least every `Config::heartbeat_timeout`
//!   (counted from the start); past it the robot is stopped and the execution ends ABORTED
//!   saying why. The execution is registered in [`crate::executions`] until its last record.
//! - Recording: a fault of the session's recording while the arm moves (disk full, queue full)
//!   stops the robot and ends the execution ABORTED: no motion goes unrecorded.
//! - A Stop or EmergencyStop between two motions (the approach and the trajectory, two program
//!   steps) ends the execution too: the server's stop epoch moved.

use std::sync::{Arc, atomic::Ordering};

use holoplan_kortex::{AbortReason, ArmState, Fault, Progress, ProgressStatus, ProgressStream};
use holoplan_planner::model::RobotModel;
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};
use prost::Message;
use tokio::{
    sync::{OwnedMutexGuard, mpsc, watch},
    time::{Duration, Instant},
};
use tokio_stream::{Stream, wrappers::ReceiverStream};

use super::{
    checks::{self, Problem},
    guards,
};
use crate::{
    call::Call,
    error::ServiceError,
    executions::RunningExecution,
    recording::CallRecorder,
    session::{FlowState, Session, SessionHandle, StoredTrajectory},
    state::ServerState,
};

/// The most cycles an automatic program may run (ARCHITECTURE.md, "Limits").
pub(crate) const MAX_CYCLES: u32 = crate::limits::MAX_PROGRAM_CYCLES;
/// The most steps of an automatic program.
pub(crate) const MAX_PROGRAM_STEPS: usize = 256;
/// Progress messages buffered for a slow client before it counts as not reading (~2.5 s at
/// the sim's 25 Hz).
const PROGRESS_BUFFER: usize = 64;

/// A step, checked.
#[derive(Debug, Clone)]
enum Step {
    /// Run a trajectory.
    Motion {
        /// Its id.
        id: String,
        /// What is sent.
        trajectory: Arc<holoplan_kortex::JointTrajectory>,
    },
    /// Move the gripper.
    Gripper {
        /// 0 open .. 1 closed.
        position: f64,
    },
}

impl Step {
    fn first_point(&self) -> Option<&[f64]> {
        match self {
            Self::Motion { trajectory, .. } => {
                trajectory.points.first().map(|p| &p.positions_rad[..])
            }
            Self::Gripper { .. } => None,
        }
    }

    fn last_point(&self) -> Option<&[f64]> {
        match self {
            Self::Motion { trajectory, .. } => {
                trajectory.points.last().map(|p| &p.positions_rad[..])
            }
            Self::Gripper { .. } => None,
        }
    }
}

/// What an Execute runs.
#[derive(Debug, Clone)]
struct Program {
    steps: Vec<Step>,
    cycles: u32,
    /// A program (progress per step) rather than one trajectory.
    automatic: bool,
}

/// Execute's progress stream. The execution counts as running (in [`crate::executions`]) until
/// both this and its executor are gone, so that "ended" means its last record is queued.
pub(crate) struct ProgressReceiver {
    inner: ReceiverStream<Result<pb::ExecuteProgress, ServiceError>>,
    /// Told when the client has gone (the recorded stream runs on to the execution's end).
    client_left: watch::Sender<bool>,
    _running: RunningExecution,
}

impl crate::call::ClientAware for ProgressReceiver {
    fn client_left(&self) {
        self.client_left.send_replace(true);
    }
}

impl Stream for ProgressReceiver {
    type Item = Result<pb::ExecuteProgress, ServiceError>;

    fn poll_next(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Self::Item>> {
        std::pin::Pin::new(&mut self.inner).poll_next(cx)
    }
}

/// Execute: the checks and the start of the first motion, under the session lock; then the
/// stream of its progress.
pub(crate) async fn execute(
    call: &mut Call,
    request: &mut pb::ExecuteRequest,
) -> Result<ProgressReceiver, ServiceError> {
    let state = &call.state.clone();
    let sequence = call.sequence;
    let metadata = &call.metadata.clone();
    let session = &mut call.session;
    let request = &*request;
    guards::require_operator(state, metadata, "Execute")?;
    guards::require_recording(session, "Execute")?;
    let stored = lookup(session, request)?;
    if !request.confirm {
        return Err(ServiceError::precondition(
            "Execute without confirmation",
            session.state.wire_name(),
            "set confirm: true, the operator's confirmation after watching the Preview",
        ));
    }
    let model = session.spec.model.clone();
    let prepared = session
        .scene
        .prepare(state.config.limits.max_scene_objects)
        .map_err(|e| ServiceError::Internal(format!("the session's scene: {e}")))?;
    let mut checked: Vec<&str> = Vec::new();
    for trajectory in stored.iter().filter_map(|s| s.as_ref()) {
        if !checked.contains(&trajectory.id.as_str()) {
            check_trajectory(session, &model, &prepared, trajectory)?;
            checked.push(&trajectory.id);
        }
    }
    let program = program(request, &stored)?;
    check_chain(session, &model, &program)?;

    let first_motion = program.steps.iter().find_map(Step::first_point);
    let mut approach = None;
    if let Some(first) = first_motion {
        let measured = crate::call::measured_joints(state).await?;
        if let Some((joint, distance)) = checks::start_offset(&model, &measured, first)
            .filter(|(_, d)| *d > checks::START_TOLERANCE_RAD)
        {
            let name = joint_name(&model, joint);
            let off = format!(
                "the robot is {distance:.4} rad from the trajectory's first point on joint \
                 {joint} ({name}), more than {} rad",
                checks::START_TOLERANCE_RAD
            );
            if !request.approach {
                return Err(ServiceError::precondition(
                    "Execute of a stale plan",
                    session.state.wire_name(),
                    format!(
                        "{off}; solve again from the measured joints (SolveIK), or ask for an \
                         approach move (approach: true)"
                    ),
                ));
            }
            if distance > checks::MAX_APPROACH_RAD {
                return Err(ServiceError::precondition(
                    "Execute with an approach move",
                    session.state.wire_name(),
                    format!(
                        "{off}, and an approach moves at most {} rad; solve again from the \
                         measured joints (SolveIK)",
                        checks::MAX_APPROACH_RAD
                    ),
                ));
            }
            let move_there = checks::approach(&model, &measured, first);
            checks::check_approach_limits(&model, &move_there, &measured)
                .and_then(|()| {
                    checks::check_collision(&model, &prepared, &checks::joint_path(&move_there))
                })
                .map_err(|p| refusal(session, &model, "the approach move", &p))?;
            approach = Some(checks::to_kortex(&move_there));
        }
    }
    if starts_with_gripper(&program, approach.is_some())
        && state.robot.snapshot().await.arm == ArmState::Executing
    {
        return Err(ServiceError::Aborted(
            "the robot is busy executing another trajectory".to_owned(),
        ));
    }

    // The robot enforces the session's zones itself too (a no-op on the simulated arm).
    state
        .robot
        .sync_protection_zones(&super::zones::robot_zones(&session.scene))
        .await?;

    // Registered before the first motion starts, so a Stop from then on is recorded in this
    // session's file and a Heartbeat counts.
    let heartbeat = state.config.heartbeats_enforced
        && (request.heartbeat || crate::transport::is_grpc_web(metadata));
    let running = state.executions.begin(
        &session.id,
        heartbeat.then_some(state.config.heartbeat_timeout),
    );

    // The first motion starts under the lock, so that its refusal is this call's status.
    let epoch = state.stop_epoch.load(Ordering::SeqCst);
    let first_stream = match (&approach, program.steps.first()) {
        (Some(approach), _) => Some(state.robot.execute(approach.clone()).await?),
        (None, Some(Step::Motion { trajectory, .. })) => {
            Some(state.robot.execute((**trajectory).clone()).await?)
        }
        (None, _) => None,
    };
    if state.stop_epoch.load(Ordering::SeqCst) != epoch {
        // A Stop raced the start: it may have found nothing to stop yet.
        state.robot.stop().await?;
    }
    session.state = FlowState::Executing;

    let (tx, rx) = mpsc::channel(PROGRESS_BUFFER);
    let (client_left, client_left_rx) = watch::channel(false);
    let names: Vec<String> = model.joints().iter().map(|j| j.name.clone()).collect();
    let executor = Executor {
        state: state.clone(),
        session: OwnedMutexGuard::mutex(session).clone(),
        recorder: session
            .recording
            .as_ref()
            .map(|r| r.call(sequence, "Execute")),
        model,
        names,
        tx,
        client_left: client_left_rx,
        watchdog: state.config.execution_watchdog,
        running: running.clone(),
        epoch,
        client_lost_at: None,
        client_closed: false,
        started_sent: false,
        stopped_for: None,
        progress_seen: 0,
        last: pb::ExecuteProgress::default(),
    };
    let on_panic = stop_after_a_panic(state.clone(), executor.session.clone(), executor.tx.clone());
    let work = crate::robot_tape::spawn(executor.run(program, first_stream, approach.is_some()));
    crate::robot_tape::spawn(supervise(work, on_panic));
    Ok(ProgressReceiver {
        inner: ReceiverStream::new(rx),
        client_left,
        _running: running,
    })
}

/// Waits for the executor task `work`; should it panic (a bug), runs `on_panic`. Whatever went
/// wrong, the arm must not go on moving unwatched. A cancelled task (the runtime shutting
/// down) is not a panic: shutdown stops the arm itself.
pub(super) async fn supervise<F>(work: tokio::task::JoinHandle<()>, on_panic: F)
where
    F: Future<Output = ()>,
{
    if let Err(e) = work.await
        && e.is_panic()
    {
        let payload = e.into_panic();
        let text = payload
            .downcast_ref::<&str>()
            .copied()
            .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
            .unwrap_or("a non-text payload");
        // The panic's text is for the operator log only (no panic payload reaches a client).
        tracing::error!("the execution task panicked ({text}): stopping the robot");
        on_panic.await;
    }
}

/// What [`supervise`] does after the executor panicked: the robot is stopped, the session
/// ends SESSION_ABORTED, and the client (and the recording) read INTERNAL, not a clean end.
pub(super) async fn stop_after_a_panic(
    state: Arc<ServerState>,
    session: SessionHandle,
    tx: mpsc::Sender<Result<pb::ExecuteProgress, ServiceError>>,
) {
    if let Err(e) = state.robot.stop().await {
        tracing::error!("stopping the robot after the execution task panicked: {e}");
    }
    end_session_state(&state, &session, FlowState::Aborted).await;
    let ended = ServiceError::Internal(
        "the execution failed on an internal error; the robot was stopped".to_owned(),
    );
    let _ = tokio::time::timeout(state.config.execution_watchdog, tx.send(Err(ended))).await;
}

/// Sets the session's final state after its execution (DONE or ABORTED) and records that it
/// did, under the session lock, so the record orders the change exactly among the session's
/// calls. A replay first waits until every call recorded before the change has been replayed
/// ([`crate::robot_tape::RecordedRobot::may_end`]): a GetSession recorded as EXECUTING just after
/// the robot reported the end still reads EXECUTING.
async fn end_session_state(state: &ServerState, session: &SessionHandle, end: FlowState) {
    if let Some(tape) = &state.replay_tape {
        tape.may_end().await;
    }
    let mut session = session.lock().await;
    session.state = end;
    crate::robot_tape::record_execution_ended();
}

fn starts_with_gripper(program: &Program, approach: bool) -> bool {
    !approach && matches!(program.steps.first(), Some(Step::Gripper { .. }))
}

fn joint_name(model: &RobotModel, joint: usize) -> String {
    model
        .joints()
        .get(joint)
        .map_or_else(|| format!("#{joint}"), |j| j.name.clone())
}

/// The trajectories the request names, in step order (`None` for gripper steps), looked up in
/// this session; the request's shape checked on the way.
fn lookup<'s>(
    session: &'s Session,
    request: &pb::ExecuteRequest,
) -> Result<Vec<Option<&'s StoredTrajectory>>, ServiceError> {
    let root = FieldPath::root();
    let find = |id: &str| {
        session
            .trajectories
            .get(id)
            .ok_or_else(|| ServiceError::not_found("trajectory", id))
    };
    if request.program.is_empty() {
        if request.trajectory_id.is_empty() {
            return Err(root
                .field("trajectory_id")
                .error("is required (or give a program)")
                .into());
        }
        if request.cycles > 1 {
            return Err(root
                .field("cycles")
                .error("applies to a program only; give the trajectory as a program step")
                .into());
        }
        return Ok(vec![Some(find(&request.trajectory_id)?)]);
    }
    if !request.trajectory_id.is_empty() {
        return Err(root
            .field("trajectory_id")
            .error("must be empty when a program is given")
            .into());
    }
    convert::at_most(
        &root.field("program"),
        request.program.len(),
        MAX_PROGRAM_STEPS,
    )?;
    convert::at_most(
        &root.field("cycles"),
        usize::try_from(request.cycles).unwrap_or(usize::MAX),
        MAX_CYCLES as usize,
    )?;
    request
        .program
        .iter()
        .enumerate()
        .map(|(i, step)| {
            let path = root.field("program").index(i);
            match &step.step {
                None => Err(path.field("step").error("is required").into()),
                Some(pb::program_step::Step::TrajectoryId(id)) => find(id).map(Some),
                Some(pb::program_step::Step::Gripper(command)) => {
                    guards::gripper_position(&path.field("gripper"), Some(*command))?;
                    Ok(None)
                }
            }
        })
        .collect()
}

/// The program, from the request and its looked-up trajectories.
fn program(
    request: &pb::ExecuteRequest,
    stored: &[Option<&StoredTrajectory>],
) -> Result<Program, ServiceError> {
    let motion = |t: &StoredTrajectory| Step::Motion {
        id: t.id.clone(),
        trajectory: Arc::new(checks::to_kortex(&t.wire)),
    };
    if request.program.is_empty() {
        let steps = stored.iter().flatten().map(|t| motion(t)).collect();
        return Ok(Program {
            steps,
            cycles: 1,
            automatic: false,
        });
    }
    let steps = request
        .program
        .iter()
        .zip(stored)
        .map(|(step, found)| match (&step.step, found) {
            (_, Some(t)) => Ok(motion(t)),
            (Some(pb::program_step::Step::Gripper(command)), None) => Ok(Step::Gripper {
                position: command.position,
            }),
            _ => Err(ServiceError::Internal("a program step went missing".into())),
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Program {
        steps,
        cycles: request.cycles.max(1),
        automatic: true,
    })
}

/// FAILED_PRECONDITION for a trajectory `what` with `problem`, listing limit violations in the
/// Status details.
fn refusal(session: &Session, model: &RobotModel, what: &str, problem: &Problem) -> ServiceError {
    let details = match problem {
        Problem::Limits(violations) => violations
            .iter()
            .map(|v| prost_types::Any {
                type_url: "type.googleapis.com/holoplan.v1.LimitViolation".into(),
                value: v.to_wire().encode_to_vec(),
            })
            .collect(),
        _ => Vec::new(),
    };
    ServiceError::precondition_with_details(
        format!("Execute refused {what}"),
        session.state.wire_name(),
        format!("{}; {}", problem.describe(model), remedy(problem)),
        details,
    )
}

/// What the operator can do about a refused trajectory, by what was wrong with it.
fn remedy(problem: &Problem) -> String {
    match problem {
        Problem::Limits(violations) => match violations.first().map(|v| v.kind) {
            Some(checks::LimitKind::Position) => format!(
                "no point may come within {} rad of a joint limit; solve again (SolveIK) from \
                 the measured joints",
                holoplan_planner::model::POSITION_MARGIN_RAD
            ),
            _ => "solve again (SolveIK) with a slower speed_fraction, or with TIME_OPTIMAL".into(),
        },
        Problem::Collision { .. } => {
            "solve again (SolveIK) after changing the scene, or select another candidate".into()
        }
        Problem::Empty
        | Problem::Shape { .. }
        | Problem::NotFinite { .. }
        | Problem::Time { .. } => "solve again (SolveIK)".into(),
    }
}

/// A stored trajectory's own checks: valid, current, from the selection, limits, collision.
fn check_trajectory(
    session: &Session,
    model: &RobotModel,
    prepared: &holoplan_planner::scene::PreparedScene,
    trajectory: &StoredTrajectory,
) -> Result<(), ServiceError> {
    let what = format!("Execute of trajectory {:?}", trajectory.id);
    let state = session.state.wire_name();
    if !trajectory.valid {
        return Err(ServiceError::precondition(
            what,
            state,
            format!(
                "it did not pass validation ({}); solve a valid one (SolveIK)",
                trajectory.validation_errors.join("; ")
            ),
        ));
    }
    if trajectory.calibration_version != session.calibration_version
        || trajectory.scene_version != session.scene_version
    {
        return Err(ServiceError::precondition(
            what,
            state,
            format!(
                "it is stale: solved under calibration {} and scene {}, now {} and {}; solve \
                 again (SolveIK)",
                trajectory.calibration_version,
                trajectory.scene_version,
                session.calibration_version,
                session.scene_version
            ),
        ));
    }
    if let Some((plan, candidate)) = &trajectory.source {
        let selected = session
            .selection
            .as_ref()
            .is_some_and(|s| &s.plan_id == plan && &s.candidate_id == candidate);
        if !selected {
            return Err(ServiceError::precondition(
                what,
                state,
                format!(
                    "it was solved from candidate {candidate:?} of plan {plan:?}, which is not \
                     the current selection; solve the selected candidate (SolveIK)"
                ),
            ));
        }
    }
    let label = format!("trajectory {:?}", trajectory.id);
    checks::check_limits(model, &trajectory.wire)
        .and_then(|()| {
            checks::check_collision(model, prepared, &checks::joint_path(&trajectory.wire))
        })
        .map_err(|p| refusal(session, model, &label, &p))
}

/// A program's motions must chain: each starts where the previous one ends (gripper steps do
/// not move the arm), and when it cycles the first starts where the last ends.
fn check_chain(
    session: &Session,
    model: &RobotModel,
    program: &Program,
) -> Result<(), ServiceError> {
    let motions: Vec<(usize, &Step)> = program
        .steps
        .iter()
        .enumerate()
        .filter(|(_, s)| matches!(s, Step::Motion { .. }))
        .collect();
    type Indexed<'a> = &'a (usize, &'a Step);
    let mut pairs: Vec<(Indexed<'_>, Indexed<'_>)> =
        motions.iter().zip(motions.iter().skip(1)).collect();
    if program.cycles > 1
        && let (Some(last), Some(first)) = (motions.last(), motions.first())
    {
        pairs.push((last, first));
    }
    for ((i, before), (k, after)) in pairs {
        let (Some(end), Some(start)) = (before.last_point(), after.first_point()) else {
            continue;
        };
        if let Some((joint, d)) = checks::start_offset(model, end, start)
            .filter(|(_, d)| *d > checks::START_TOLERANCE_RAD)
        {
            return Err(ServiceError::precondition(
                format!("Execute of a program: step {k}"),
                session.state.wire_name(),
                format!(
                    "step {k} starts {d:.4} rad (joint {joint}, {}) from where step {i} ends; \
                     each trajectory must start where the arm is",
                    joint_name(model, joint)
                ),
            ));
        }
    }
    Ok(())
}

/// Where in the execution a motion is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Approach,
    Step { cycle: u32, step: u32 },
}

/// Why the executor itself stopped the robot.
#[derive(Debug, Clone, PartialEq, Eq)]
enum StoppedFor {
    /// The client closed the stream, or did not read it for the watchdog.
    ClientGone,
    /// No Heartbeat for the heartbeat timeout.
    NoHeartbeat(Duration),
    /// The session's recording failed.
    Recording(String),
}

/// Runs an execution after its first motion started, and streams its progress.
struct Executor {
    state: Arc<ServerState>,
    session: SessionHandle,
    recorder: Option<CallRecorder>,
    model: Arc<RobotModel>,
    names: Vec<String>,
    tx: mpsc::Sender<Result<pb::ExecuteProgress, ServiceError>>,
    /// Turns true when the client has gone (the stream itself is read to its end).
    client_left: watch::Receiver<bool>,
    watchdog: Duration,
    /// This execution in the server's registry (its heartbeats).
    running: RunningExecution,
    /// The stop epoch the execution started in.
    epoch: u64,
    /// Since when the client has been gone or not reading.
    client_lost_at: Option<Instant>,
    /// The client dropped the stream.
    client_closed: bool,
    started_sent: bool,
    /// Set once the executor stopped the robot itself, and why.
    stopped_for: Option<StoppedFor>,
    /// Progress events received from the robot so far, over all motions: where a decision
    /// was made, for the tape.
    progress_seen: u32,
    /// The last progress, the base of the final message.
    last: pb::ExecuteProgress,
}

impl Executor {
    async fn run(mut self, program: Program, first: Option<ProgressStream>, approach: bool) {
        let outcome = self.run_program(&program, first, approach).await;
        end_session_state(
            &self.state,
            &self.session,
            if outcome.is_ok() {
                FlowState::Done
            } else {
                FlowState::Aborted
            },
        )
        .await;
        let mut last = std::mem::take(&mut self.last);
        match outcome {
            Ok(()) => {
                last.status = pb::ExecutionStatus::ExecutionDone as i32;
                last.fraction = 1.0;
                last.message = "done".to_owned();
                self.deliver_final(Ok(last)).await;
            }
            Err(error) => {
                tracing::info!("execution ended: {error}");
                last.status = pb::ExecutionStatus::ExecutionAborted as i32;
                last.message = error.to_string();
                self.deliver_final(Ok(last)).await;
                self.deliver_final(Err(error)).await;
            }
        }
    }

    async fn run_program(
        &mut self,
        program: &Program,
        mut first: Option<ProgressStream>,
        approach: bool,
    ) -> Result<(), ServiceError> {
        if approach {
            let stream = first
                .take()
                .ok_or_else(|| ServiceError::Internal("the approach did not start".into()))?;
            self.follow(stream, Phase::Approach).await?;
        }
        for cycle in 0..program.cycles {
            for (index, step) in program.steps.iter().enumerate() {
                let phase = Phase::Step {
                    cycle,
                    step: u32::try_from(index).unwrap_or(u32::MAX),
                };
                self.may_start(phase)?;
                match step {
                    Step::Motion { id, trajectory } => {
                        let stream = match first.take() {
                            Some(stream) => stream,
                            None => self.start_motion(id, trajectory, phase).await?,
                        };
                        self.follow(stream, phase).await?;
                    }
                    Step::Gripper { position } => self.gripper(*position, phase).await?,
                }
                if program.automatic {
                    let mut done = self.last.clone();
                    done.status = pb::ExecutionStatus::ExecutionStepDone as i32;
                    done.message = format!("cycle {cycle} step {index} done");
                    self.deliver(done);
                }
            }
        }
        Ok(())
    }

    fn client_gone(&self) -> bool {
        self.client_closed || self.tx.is_closed() || *self.client_left.borrow()
    }

    /// Refuses to start the next motion after a Stop, or without a client.
    fn may_start(&mut self, phase: Phase) -> Result<(), ServiceError> {
        if self.state.stop_epoch.load(Ordering::SeqCst) != self.epoch {
            return Err(ServiceError::Aborted(format!(
                "execution stopped (Stop or EmergencyStop) before {}",
                describe(phase)
            )));
        }
        if let Some(why) = self.stopped_for.clone().or_else(|| self.decide(true)) {
            return Err(ServiceError::Aborted(format!(
                "{}: {} was not started",
                stop_text(&why),
                describe(phase)
            )));
        }
        // A long program keeps its session from expiring as idle.
        if let Ok(mut session) = self.session.try_lock() {
            session.touch();
        }
        Ok(())
    }

    /// Starts a later motion: the stale-plan guard again (the measured joints recorded), then
    /// the robot.
    async fn start_motion(
        &mut self,
        id: &str,
        trajectory: &holoplan_kortex::JointTrajectory,
        phase: Phase,
    ) -> Result<ProgressStream, ServiceError> {
        let joints = self.state.robot.joint_state().await.map_err(mid_way)?;
        let first = trajectory
            .points
            .first()
            .map(|p| &p.positions_rad[..])
            .unwrap_or_default();
        if let Some((joint, d)) = checks::start_offset(&self.model, &joints.positions_rad, first)
            .filter(|(_, d)| *d > checks::START_TOLERANCE_RAD)
        {
            return Err(ServiceError::Aborted(format!(
                "{} (trajectory {id:?}) starts {d:.4} rad from the measured joint {joint} ({})",
                describe(phase),
                joint_name(&self.model, joint)
            )));
        }
        let stream = self
            .state
            .robot
            .execute(trajectory.clone())
            .await
            .map_err(mid_way)?;
        if self.state.stop_epoch.load(Ordering::SeqCst) != self.epoch {
            self.state.robot.stop().await.map_err(mid_way)?;
        }
        Ok(stream)
    }

    async fn gripper(&mut self, position: f64, phase: Phase) -> Result<(), ServiceError> {
        if self.state.robot.snapshot().await.arm == ArmState::Executing {
            return Err(ServiceError::Aborted(format!(
                "{}: the robot is busy executing another trajectory",
                describe(phase)
            )));
        }
        self.state
            .robot
            .command_gripper(position)
            .await
            .map_err(mid_way)?;
        if let Phase::Step { cycle, step } = phase {
            self.last.cycle = cycle;
            self.last.step = step;
        }
        Ok(())
    }

    /// Streams one motion's progress until its end, minding the watchdog, the heartbeat and the
    /// recording.
    async fn follow(
        &mut self,
        mut stream: ProgressStream,
        phase: Phase,
    ) -> Result<(), ServiceError> {
        let client = self.tx.clone();
        let mut client_left = self.client_left.clone();
        loop {
            if self.stopped_for.is_none()
                && let Some(why) = self.recorded_decision()
            {
                self.stop_robot(why).await;
            }
            let idle_deadline = if self.client_closed {
                self.client_lost_at
            } else {
                self.client_lost_at.map(|t| t + self.watchdog)
            };
            let deadline = [idle_deadline, self.running.heartbeat_deadline()]
                .into_iter()
                .flatten()
                .min()
                // A replay judges no time: its decisions come from the tape (above).
                .filter(|_| self.stopped_for.is_none() && self.state.replay_tape.is_none());
            tokio::select! {
                biased;
                event = stream.recv() => {
                    let Some(event) = event else {
                        return Err(ServiceError::Unavailable(format!(
                            "the robot's progress ended without a result during {}",
                            describe(phase)
                        )));
                    };
                    self.progress_seen = self.progress_seen.saturating_add(1);
                    self.last = self.progress_message(&event, phase);
                    match &event.status {
                        ProgressStatus::Done => return Ok(()),
                        ProgressStatus::Aborted { reason } => {
                            return Err(self.abort_error(reason, &event, phase));
                        }
                        ProgressStatus::Faulted { fault } => {
                            return Err(ServiceError::Aborted(format!(
                                "the robot faulted ({}) at t = {:.3} s of {}; ClearFaults \
                                 before moving again",
                                fault_text(fault),
                                event.time_from_start_s,
                                describe(phase)
                            )));
                        }
                        _ => {
                            let message = self.last.clone();
                            self.deliver(message);
                            if self.stopped_for.is_none()
                                && self.state.replay_tape.is_none()
                                && let Some(fault) = self.recorder.as_ref().and_then(CallRecorder::fault)
                            {
                                self.stop_robot(StoppedFor::Recording(fault)).await;
                            }
                        }
                    }
                }
                () = client.closed(), if !self.client_closed => {
                    self.client_closed = true;
                    self.client_lost_at.get_or_insert_with(Instant::now);
                }
                () = async {
                    // The guard `wait_for` returns must not live across an await.
                    let _ = client_left.wait_for(|gone| *gone).await;
                }, if !self.client_closed => {
                    self.client_closed = true;
                    self.client_lost_at.get_or_insert_with(Instant::now);
                }
                () = tokio::time::sleep_until(deadline.unwrap_or_else(Instant::now)),
                    if deadline.is_some() =>
                {
                    // A heartbeat may have moved its deadline since it was read.
                    if let Some(why) = self.live_reason(false) {
                        self.stop_robot(why).await;
                    }
                }
            }
        }
    }

    /// A new reason to stop, between motions (`between_motions`: a client that is gone at all
    /// counts) or during one: live, judged now ([`Executor::live_reason`]) and recorded; in a
    /// replay, the decision recorded at this point, if any.
    fn decide(&self, between_motions: bool) -> Option<StoppedFor> {
        if self.state.replay_tape.is_some() {
            return self.recorded_decision();
        }
        let why = self.live_reason(between_motions)?;
        crate::robot_tape::record_decision(decision_to_wire(&why, self.progress_seen));
        Some(why)
    }

    /// In a replay, the decision the recorded execution made after as many progress events
    /// as this one has seen (see [`crate::robot_tape::RecordedRobot::decision`]).
    fn recorded_decision(&self) -> Option<StoppedFor> {
        let tape = self.state.replay_tape.as_ref()?;
        tape.decision(self.progress_seen)
            .map(|d| decision_from_wire(&d))
    }

    /// Why the robot must be stopped now on the server's clock, if it must: the client gone
    /// (closed, or not reading for the watchdog; `between_motions`: gone at all), no heartbeat
    /// in time, or a failed recording. Never in a replay, whose clock is not the recorded one:
    /// there the recorded decisions are made again instead.
    fn live_reason(&self, between_motions: bool) -> Option<StoppedFor> {
        if self.state.replay_tape.is_some() {
            return None;
        }
        if between_motions && self.client_gone() {
            return Some(StoppedFor::ClientGone);
        }
        let now = Instant::now();
        let gone = match self.client_lost_at {
            Some(at) if self.client_closed => at <= now,
            Some(at) => at + self.watchdog <= now,
            None => false,
        };
        if gone {
            return Some(StoppedFor::ClientGone);
        }
        if self.running.heartbeat_deadline().is_some_and(|d| d <= now) {
            let timeout = self.running.heartbeat_timeout().unwrap_or_default();
            return Some(StoppedFor::NoHeartbeat(timeout));
        }
        self.recorder
            .as_ref()
            .and_then(CallRecorder::fault)
            .map(StoppedFor::Recording)
    }

    /// Stops the robot on the executor's own account (once); the motion then ends aborted. The
    /// decision goes on the tape first, where a replay (or a re-recording) finds it.
    async fn stop_robot(&mut self, why: StoppedFor) {
        crate::robot_tape::record_decision(decision_to_wire(&why, self.progress_seen));
        tracing::warn!("Execute: {}: stopping the robot", stop_text(&why));
        self.stopped_for = Some(why);
        if let Err(e) = self.state.robot.stop().await {
            tracing::error!("the execution could not stop the robot: {e}");
        }
    }

    fn progress_message(&mut self, event: &Progress, phase: Phase) -> pb::ExecuteProgress {
        let status = match event.status {
            ProgressStatus::Started if !self.started_sent => {
                self.started_sent = true;
                pb::ExecutionStatus::ExecutionStarted
            }
            _ => pb::ExecutionStatus::ExecutionMoving,
        };
        let (cycle, step, message) = match phase {
            Phase::Approach => (0, 0, "approach move to the trajectory's first point"),
            Phase::Step { cycle, step } => (cycle, step, ""),
        };
        pb::ExecuteProgress {
            status: status as i32,
            fraction: event.fraction,
            joint_state: Some(crate::wire::robot::joint_state_to_wire(
                &event.joints,
                &self.names,
            )),
            cycle,
            step,
            time_s: event.time_from_start_s,
            message: message.to_owned(),
        }
    }

    fn abort_error(&self, reason: &AbortReason, event: &Progress, phase: Phase) -> ServiceError {
        let at = format!(
            "at t = {:.3} s of {}",
            event.time_from_start_s,
            describe(phase)
        );
        match reason {
            AbortReason::Stopped if self.stopped_for.is_some() => {
                let why = self.stopped_for.as_ref().map(stop_text).unwrap_or_default();
                ServiceError::Aborted(format!("{why}: the robot was stopped {at}"))
            }
            AbortReason::Stopped => ServiceError::Aborted(format!("execution stopped {at}")),
            AbortReason::EmergencyStop => ServiceError::Aborted(format!(
                "emergency stop {at}; ClearFaults before moving again"
            )),
            AbortReason::ConnectionInactivity => ServiceError::Aborted(format!(
                "the robot stopped the motion {at}: its connection went quiet"
            )),
            AbortReason::Disconnected => {
                ServiceError::Unavailable(format!("the connection to the robot was lost {at}"))
            }
            AbortReason::CompletionTimeout { timeout_ms } => ServiceError::Aborted(format!(
                "the robot reported no end of the motion within {timeout_ms} ms: it was \
                 stopped {at}"
            )),
            AbortReason::Robot {
                sub_code,
                description,
            } => ServiceError::Aborted(format!(
                "the robot aborted the motion {at}: {description} (sub-code {sub_code})"
            )),
        }
    }

    /// Sends a progress message without waiting: a client whose buffer is full is not reading
    /// (the watchdog starts counting) and misses the message.
    fn deliver(&mut self, message: pb::ExecuteProgress) {
        match self.tx.try_send(Ok(message)) {
            Ok(()) => {
                if !self.client_closed {
                    self.client_lost_at = None;
                }
            }
            Err(mpsc::error::TrySendError::Full(_)) => {
                self.client_lost_at.get_or_insert_with(Instant::now);
            }
            Err(mpsc::error::TrySendError::Closed(_)) => {
                self.client_closed = true;
                self.client_lost_at.get_or_insert_with(Instant::now);
            }
        }
    }

    /// Sends a final item, waiting at most the watchdog: it is recorded even when the client
    /// is gone (the recorded stream is read to its end, and never waits longer than that).
    async fn deliver_final(&self, item: Result<pb::ExecuteProgress, ServiceError>) {
        if self.tx.is_closed() {
            return;
        }
        let _ = tokio::time::timeout(self.watchdog, self.tx.send(item)).await;
    }
}

/// `why`, decided after `after_progress` progress events, for the tape.
fn decision_to_wire(why: &StoppedFor, after_progress: u32) -> pb::RecordedDecision {
    let mut decision = pb::RecordedDecision {
        after_progress,
        ..Default::default()
    };
    match why {
        StoppedFor::ClientGone => decision.cause = pb::StopCause::ClientGone as i32,
        StoppedFor::NoHeartbeat(timeout) => {
            decision.cause = pb::StopCause::NoHeartbeat as i32;
            decision.heartbeat_timeout_ms = u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX);
        }
        StoppedFor::Recording(fault) => {
            decision.cause = pb::StopCause::RecordingFailed as i32;
            decision.recording_fault.clone_from(fault);
        }
    }
    decision
}

/// A recorded decision (its cause checked when the tape was read).
fn decision_from_wire(decision: &pb::RecordedDecision) -> StoppedFor {
    match pb::StopCause::try_from(decision.cause) {
        Ok(pb::StopCause::NoHeartbeat) => {
            StoppedFor::NoHeartbeat(Duration::from_millis(decision.heartbeat_timeout_ms))
        }
        Ok(pb::StopCause::RecordingFailed) => {
            StoppedFor::Recording(decision.recording_fault.clone())
        }
        Ok(pb::StopCause::ClientGone | pb::StopCause::Unspecified) | Err(_) => {
            StoppedFor::ClientGone
        }
    }
}

/// Why the executor stopped the robot, for the client.
fn stop_text(why: &StoppedFor) -> String {
    match why {
        StoppedFor::ClientGone => "the client went away".to_owned(),
        StoppedFor::NoHeartbeat(timeout) => format!(
            "no Heartbeat of the session for {} ms (the execution needs one at least every \
             second)",
            timeout.as_millis()
        ),
        StoppedFor::Recording(fault) => {
            format!("the session's recording failed ({fault}) and no motion goes unrecorded")
        }
    }
}

fn describe(phase: Phase) -> String {
    match phase {
        Phase::Approach => "the approach move".to_owned(),
        Phase::Step { cycle, step } => format!("step {step} of cycle {cycle}"),
    }
}

fn fault_text(fault: &Fault) -> String {
    crate::wire::robot::fault_text(fault)
}

/// A robot error after the stream started: a lost connection stays UNAVAILABLE; anything else
/// stopped the execution mid-way (ABORTED).
fn mid_way(error: holoplan_kortex::DriverError) -> ServiceError {
    match ServiceError::from(error) {
        e @ ServiceError::Unavailable(_) => e,
        other => ServiceError::Aborted(format!("the execution stopped mid-way: {other}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn violation(kind: checks::LimitKind) -> checks::Violation {
        checks::Violation {
            sample: 0,
            joint: 3,
            kind,
            value: -2.5696,
            limit: -2.569,
        }
    }

    #[test]
    fn a_refusal_names_the_remedy_for_what_was_wrong() {
        let position = Problem::Limits(vec![violation(checks::LimitKind::Position)]);
        assert!(
            remedy(&position).contains("0.001 rad"),
            "{}",
            remedy(&position)
        );
        assert!(!remedy(&position).contains("speed_fraction"));
        let velocity = Problem::Limits(vec![violation(checks::LimitKind::Velocity)]);
        assert!(remedy(&velocity).contains("speed_fraction"));
        let collision = Problem::Collision {
            sample: 1,
            t: 0.5,
            body: "forearm".into(),
            with: "post".into(),
        };
        assert!(remedy(&collision).contains("scene"));
        assert_eq!(remedy(&Problem::Empty), "solve again (SolveIK)");
    }
}
