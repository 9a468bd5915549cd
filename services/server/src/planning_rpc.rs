//! UpdateScene, PlanCandidates and StreamCandidates.
//!
//! Requests are validated into planner types here, every field named by its proto path; WORLD
//! poses go through the session's handedness and calibration ([`SessionFrames`]). Planning runs
//! on the blocking pool (it is CPU work of milliseconds), in parallel over candidates; results do
//! not depend on the thread count. A cooperative stop flag is raised when the call's deadline
//! (grpc-timeout) is near or the client goes away; the candidates then say how many iterations
//! they ran, and the recorded (effective) request carries those counts so a replay runs exactly
//! them.

use std::{
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    time::Duration,
};

use holoplan_planner::{
    candidates::{self, PlanLimits, PlanOutcome, PlanRequest},
    math::Pose,
    path_ik::TimedPose,
    scene::Scene,
};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};

use crate::{
    call::{Call, StreamSink},
    error::ServiceError,
    frames::OutputFrame,
    limits::{MAX_MOTION_DURATION_S, MAX_TIME_BUDGET_MS, TOOL_SPEED_RANGE_M_S},
    session::{FlowState, Session, StoredCandidate, StoredPlan},
    stack::Abandoned,
    state::ServerState,
    wire::{self, scene::scene_from_wire},
};

/// Default tool speed limit that sets a path's duration, m/s.
pub(crate) const DEFAULT_MAX_TOOL_SPEED_M_S: f64 = 0.25;
/// Waypoints (candidates x samples per path) one PlanCandidates answer may carry: a waypoint
/// encodes to about 85 bytes, so this keeps the answer under the 4 MiB message limit.
/// StreamCandidates sends one candidate per message and is not bound by it.
pub(crate) const MAX_WAYPOINTS_PER_ANSWER: u64 = 40_000;
/// Longest accepted RRT* step, metres.
const MAX_STEP_M: f64 = 1.0;
/// Largest accepted tool clearance, metres (the scene margin's limit too).
const MAX_TOOL_CLEARANCE_M: f64 = 0.5;

/// Refuses `what` while the session executes: UpdateScene and PlanCandidates act in every other
/// state.
fn require_not_executing(session: &Session, what: &str) -> Result<(), ServiceError> {
    session.require_state(
        what,
        &[
            FlowState::Created,
            FlowState::Planned,
            FlowState::Selected,
            FlowState::Solved,
            FlowState::Done,
            FlowState::Aborted,
        ],
        "wait for the execution to end (or Stop it)",
    )
}

/// UpdateScene.
pub(crate) fn update_scene(
    call: &mut Call,
    request: &mut pb::UpdateSceneRequest,
) -> Result<pb::UpdateSceneResponse, ServiceError> {
    let (state, session) = (&*call.state, &mut *call.session);
    let root = FieldPath::root();
    let wire = convert::required(&root.field("scene"), request.scene.as_ref())?;
    let frames = session.frames();
    let scene = scene_from_wire(&state.config.limits, &frames, &root.field("scene"), wire)?;
    require_token_for_zones(state, &call.metadata, "UpdateScene", session, &scene)?;
    require_not_executing(session, "UpdateScene")?;
    set_scene(session, scene);
    Ok(pb::UpdateSceneResponse {
        scene_version: session.scene_version,
        obstacle_count: u32::try_from(session.scene.obstacles.len()).unwrap_or(u32::MAX),
        protection_zone_count: u32::try_from(session.scene.protection_zones.len())
            .unwrap_or(u32::MAX),
    })
}

/// A scene that changes the protection zones changes what the robot may do (the robot enforces
/// them too): with an operator token configured, that needs the token, like moving the robot.
fn require_token_for_zones(
    state: &ServerState,
    metadata: &tonic::metadata::MetadataMap,
    rpc: &str,
    session: &Session,
    scene: &Scene,
) -> Result<(), ServiceError> {
    if scene.protection_zones == session.scene.protection_zones {
        return Ok(());
    }
    crate::auth::require_operator_for(
        state.config.operator_token.as_deref(),
        metadata,
        rpc,
        &format!("{rpc} changes the protection zones (where the robot may not go)"),
    )
}

fn set_scene(session: &mut Session, scene: Scene) {
    session.scene = scene;
    session.scene_version += 1;
    session.invalidate_and_notify(FlowState::Created, "the scene changed");
}

/// A validated PlanCandidates request, ready to run off the session lock.
pub(crate) struct PreparedPlan {
    request: PlanRequest,
    model: Arc<holoplan_planner::model::RobotModel>,
    /// The planner's limits, from the server's table.
    limits: PlanLimits,
    threads: usize,
    calibration_version: u32,
    scene_version: u32,
    plan_id: String,
    include_joints: bool,
    /// The anytime budget (`time_budget_ms`), if asked.
    time_budget: Option<Duration>,
    /// The frame of the answer's waypoints (`output_frame`); the plan is kept in BASE.
    output: OutputFrame,
}

impl PreparedPlan {
    /// The wire form of candidate `c` of plan `plan_id`, in the answer's frame.
    fn candidate_to_wire(&self, plan_id: &str, c: &candidates::Candidate) -> pb::Candidate {
        wire::plan::candidate_to_wire(plan_id, c, &self.output, self.include_joints)
    }
}

/// Fills the effective request's `start_joints_rad` with the robot's measured joints when the
/// client gave none: the plan starts where the arm stands, and a replay from the recorded
/// request plans from the same joints without asking the robot.
pub(crate) async fn fill_start_joints(
    state: &ServerState,
    request: &mut pb::PlanCandidatesRequest,
) -> Result<(), ServiceError> {
    if request.start_joints_rad.is_empty() {
        // Kept in the effective request, not on the robot tape: a replay never asks for them.
        request.start_joints_rad = crate::robot_tape::unobserved(state.robot_joints()).await?;
    }
    Ok(())
}

/// PlanCandidates: the plan, stored in the session, in one answer.
pub(crate) async fn plan_candidates(
    call: &mut Call,
    request: &mut pb::PlanCandidatesRequest,
) -> Result<pb::PlanCandidatesResponse, ServiceError> {
    let deadline = grpc_timeout(&call.metadata);
    fill_start_joints(&call.state, request).await?;
    let prepared = prepare_plan(call, request, false)?;
    let guard = StopGuard::new(&call.abandoned, deadline, prepared.time_budget);
    let outcome = run_plan(&prepared, guard.flag(), |_| {}).await?;
    Ok(store_plan(&mut call.session, &prepared, &outcome, request))
}

/// StreamCandidates, before its stream: the request checked and its effective values filled in.
pub(crate) async fn prepare_stream(
    call: &mut Call,
    request: &mut pb::PlanCandidatesRequest,
) -> Result<PreparedPlan, ServiceError> {
    fill_start_joints(&call.state, request).await?;
    prepare_plan(call, request, true)
}

/// StreamCandidates' stream: each candidate as it is final, then the plan stored in the session
/// (locked all along: calls on one session are serialised). A client gone away stops the
/// planner; what it found is still stored and recorded.
pub(crate) async fn stream_candidates(
    mut call: Call,
    mut request: pb::PlanCandidatesRequest,
    prepared: PreparedPlan,
    mut sink: StreamSink<pb::StreamCandidatesResponse>,
) -> (Call, pb::PlanCandidatesRequest, Option<tonic::Status>) {
    let guard = StopGuard::new(
        &call.abandoned,
        grpc_timeout(&call.metadata),
        prepared.time_budget,
    );
    let stop = guard.flag();
    let (found_tx, mut found_rx) = tokio::sync::mpsc::unbounded_channel();
    let run = run_plan(&prepared, guard.flag(), move |c| {
        let _ = found_tx.send(c.clone());
    });
    let plan_id = prepared.plan_id.clone();
    let total = prepared.request.candidates;
    let seed = request.seed.unwrap_or_default();
    let forward = async {
        let mut client_gone = false;
        while let Some(c) = found_rx.recv().await {
            let message = pb::StreamCandidatesResponse {
                plan_id: plan_id.clone(),
                seed,
                total,
                candidate: Some(prepared.candidate_to_wire(&plan_id, &c)),
            };
            if !sink.send(message).await && !client_gone {
                client_gone = true;
                stop.store(true, Ordering::Relaxed);
            }
        }
        client_gone
    };
    let (outcome, client_gone) = tokio::join!(run, forward);
    let status = match outcome {
        Ok(outcome) => {
            let answer = store_plan(&mut call.session, &prepared, &outcome, &mut request);
            call.record_side_channels(&answer);
            client_gone.then(|| tonic::Status::cancelled("the client went away"))
        }
        Err(e) => {
            let status = tonic::Status::from(e);
            sink.fail(&status).await;
            Some(status)
        }
    };
    (call, request, status)
}

/// Validates a PlanCandidates request against the session, filling in the effective values
/// (seed, candidates, budgets). An inline scene becomes the session's scene.
fn prepare_plan(
    call: &mut Call,
    request: &mut pb::PlanCandidatesRequest,
    streamed: bool,
) -> Result<PreparedPlan, ServiceError> {
    let (state, sequence, session) = (&*call.state, call.sequence, &mut *call.session);
    let root = FieldPath::root();
    let limits = &state.config.limits;
    require_not_executing(session, "PlanCandidates")?;
    let frames = session.frames();
    let output = frames.output(&root.field("output_frame"), request.output_frame)?;
    let start_path = root.field("start");
    let start = frames.pose_in_base(
        &start_path,
        &convert::required_pose(&start_path, request.start.as_ref())?,
    )?;
    let goal_path = root.field("goal");
    let goal = frames.pose_in_base(
        &goal_path,
        &convert::required_pose(&goal_path, request.goal.as_ref())?,
    )?;
    convert::at_most(&root.field("vias"), request.vias.len(), limits.max_vias)?;
    let vias = request
        .vias
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let p = root.field("vias").index(i);
            frames.pose_in_base(&p, &convert::pose(&p, v)?)
        })
        .collect::<Result<Vec<Pose>, ServiceError>>()?;

    let candidates = match request.candidates {
        0 => limits.default_candidates,
        n if n > limits.max_candidates => {
            return Err(root
                .field("candidates")
                .error(format!(
                    "at most {} allowed, got {n}",
                    limits.max_candidates
                ))
                .into());
        }
        n => n,
    };
    let time_budget = match request.time_budget_ms {
        None => None,
        Some(ms @ 1..=MAX_TIME_BUDGET_MS) => Some(Duration::from_millis(u64::from(ms))),
        Some(ms) => {
            return Err(root
                .field("time_budget_ms")
                .error(format!("must be 1 to {MAX_TIME_BUDGET_MS} ms, got {ms}"))
                .into());
        }
    };
    let iterations = match request.iterations {
        // Anytime: the budget ends the search, up to the most iterations allowed.
        0 if time_budget.is_some() => limits.max_iterations,
        0 => limits.default_iterations,
        n if n > limits.max_iterations => {
            return Err(root
                .field("iterations")
                .error(format!(
                    "at most {} allowed, got {n}",
                    limits.max_iterations
                ))
                .into());
        }
        n => n,
    };
    let per_candidate = |name: &str, list: &[u32], max: u32| -> Result<(), ServiceError> {
        let p = root.field(name);
        if !list.is_empty() && list.len() != candidates as usize {
            return Err(p
                .error(format!(
                    "must be empty or have one entry per candidate ({candidates}), got {}",
                    list.len()
                ))
                .into());
        }
        for (i, v) in list.iter().enumerate() {
            if *v > max {
                return Err(p
                    .index(i)
                    .error(format!("at most {max} allowed, got {v}"))
                    .into());
            }
        }
        Ok(())
    };
    per_candidate(
        "iterations_per_candidate",
        &request.iterations_per_candidate,
        limits.max_iterations,
    )?;
    per_candidate(
        "replacement_tries_per_candidate",
        &request.replacement_tries_per_candidate,
        limits.plan_limits().max_replacement_tries,
    )?;
    let samples_per_path = match request.samples_per_path {
        0 => candidates::DEFAULT_SAMPLES_PER_PATH,
        1 => {
            return Err(root
                .field("samples_per_path")
                .error("must be at least 2")
                .into());
        }
        n if n as usize > limits.max_samples => {
            return Err(root
                .field("samples_per_path")
                .error(format!("at most {} allowed, got {n}", limits.max_samples))
                .into());
        }
        n => n,
    };
    let waypoints = u64::from(candidates) * u64::from(samples_per_path);
    if !streamed && waypoints > MAX_WAYPOINTS_PER_ANSWER {
        return Err(root
            .field("samples_per_path")
            .error(format!(
                "candidates x samples_per_path must be at most {MAX_WAYPOINTS_PER_ANSWER} in one answer \
                 (the message size limit), got {candidates} x {samples_per_path}; use StreamCandidates"
            ))
            .into());
    }
    let duration_s = match request.duration_s {
        0.0 => None,
        d => {
            let path = root.field("duration_s");
            let d = convert::positive(&path, d)?;
            if d > MAX_MOTION_DURATION_S {
                return Err(path
                    .error(format!(
                        "must be at most {MAX_MOTION_DURATION_S} s, got {d}"
                    ))
                    .into());
            }
            Some(d)
        }
    };
    let mut plan = PlanRequest::new(
        session.scene.clone(),
        start,
        goal,
        session.request_seed(request.seed, sequence),
    );
    // Tool paths keep the gripper clear too, not only the tool point (see the planner's doc);
    // the default is dropped when it closes every way, a given value only for the endpoints.
    match request.tool_clearance_m {
        None => {
            plan.tool_clearance_m = session.spec.model.tool_body_reach_m();
            plan.drop_tool_clearance_without_path = true;
        }
        Some(m) => {
            plan.tool_clearance_m = convert::in_range(
                &root.field("tool_clearance_m"),
                m,
                0.0,
                MAX_TOOL_CLEARANCE_M,
            )?;
        }
    }
    if let Some(wire_scene) = &request.scene {
        plan.scene = scene_from_wire(
            &state.config.limits,
            &frames,
            &root.field("scene"),
            wire_scene,
        )?;
    }
    if request.step_m != 0.0 {
        plan.step_m = convert::in_range(&root.field("step_m"), request.step_m, 1e-3, MAX_STEP_M)?;
    }
    if let Some(bias) = request.goal_bias {
        let p = root.field("goal_bias");
        let b = convert::in_range(&p, bias, 0.0, 1.0)?;
        if b >= 1.0 {
            return Err(p.error("must be < 1").into());
        }
        plan.goal_bias = b;
    }
    plan.tuning.tool_limits.max_speed_m_s = match request.max_tool_speed_m_s {
        0.0 => DEFAULT_MAX_TOOL_SPEED_M_S,
        v => convert::in_range(
            &root.field("max_tool_speed_m_s"),
            v,
            TOOL_SPEED_RANGE_M_S.0,
            TOOL_SPEED_RANGE_M_S.1,
        )?,
    };
    plan.vias = vias;
    plan.candidates = candidates;
    plan.iterations = if request.iterations_per_candidate.is_empty() {
        vec![iterations]
    } else {
        request.iterations_per_candidate.clone()
    };
    plan.replacement_tries = request.replacement_tries_per_candidate.clone();
    plan.samples_per_path = samples_per_path;
    plan.duration_s = duration_s;
    plan.joint_limit_fraction = state.config.speed_fraction;
    // The caller fills the measured joints in when the client gave none (see the service).
    if !request.start_joints_rad.is_empty() {
        let p = root.field("start_joints_rad");
        let model = &session.spec.model;
        if request.start_joints_rad.len() != model.dof() {
            return Err(p
                .error(format!(
                    "must have {} values (one per joint), got {}",
                    model.dof(),
                    request.start_joints_rad.len()
                ))
                .into());
        }
        model
            .check_joints("start_joints_rad", &request.start_joints_rad)
            .map_err(|e| p.error(e.to_string()))?;
        plan.start_joints_rad = Some(request.start_joints_rad.clone());
    }

    // Everything is valid: now the inline scene becomes the session's.
    if request.scene.is_some() {
        require_token_for_zones(
            state,
            &call.metadata,
            "PlanCandidates",
            session,
            &plan.scene,
        )?;
        set_scene(session, plan.scene.clone());
    }
    request.seed = Some(plan.seed);
    request.candidates = candidates;
    request.iterations = iterations;
    request.samples_per_path = samples_per_path;
    request.step_m = plan.step_m;
    request.goal_bias = Some(plan.goal_bias);
    request.max_tool_speed_m_s = plan.tuning.tool_limits.max_speed_m_s;
    let plan_id = session.next_plan_id();
    Ok(PreparedPlan {
        request: plan,
        model: session.spec.model.clone(),
        limits: limits.plan_limits(),
        threads: state.config.planning_threads,
        calibration_version: session.calibration_version,
        scene_version: session.scene_version,
        plan_id,
        include_joints: request.include_joints,
        time_budget,
        output,
    })
}

/// The planner's stop flag: the call's [`Abandoned`] (raised when nobody awaits the answer),
/// raised too when the guard is dropped, when `deadline` is near or when the anytime `budget`
/// is spent, whichever comes first.
struct StopGuard {
    stop: Arc<AtomicBool>,
    timer: Option<tokio::task::JoinHandle<()>>,
}

impl StopGuard {
    /// A guard raising `gone`'s flag at 80% of `deadline`, if any (the rest is left for
    /// smoothing, reachability and the answer), or at `budget`, if sooner.
    fn new(gone: &Abandoned, deadline: Option<Duration>, budget: Option<Duration>) -> Self {
        let stop = gone.flag();
        let at = match (deadline.map(|d| d.mul_f64(0.8)), budget) {
            (Some(d), Some(b)) => Some(d.min(b)),
            (d, b) => d.or(b),
        };
        let timer = at.map(|d| {
            let stop = stop.clone();
            tokio::spawn(async move {
                tokio::time::sleep(d).await;
                stop.store(true, Ordering::Relaxed);
            })
        });
        Self { stop, timer }
    }

    /// The flag the planner polls.
    fn flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }
}

impl Drop for StopGuard {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.timer.take() {
            t.abort();
        }
    }
}

/// The call's deadline from its `grpc-timeout` header (e.g. `100m`), if any: the one parser
/// the call stack uses too ([`crate::stack::parse_grpc_timeout`]).
pub(crate) fn grpc_timeout(metadata: &tonic::metadata::MetadataMap) -> Option<Duration> {
    crate::stack::parse_grpc_timeout(metadata.as_ref())
}

/// Runs a prepared plan on the blocking pool, calling `on_candidate` (from that thread) with
/// each candidate in order as it is final.
async fn run_plan(
    prepared: &PreparedPlan,
    stop: Arc<AtomicBool>,
    mut on_candidate: impl FnMut(&candidates::Candidate) + Send + 'static,
) -> Result<PlanOutcome, ServiceError> {
    let model = prepared.model.clone();
    let request = prepared.request.clone();
    let threads = prepared.threads;
    let limits = prepared.limits;
    crate::blocking::cpu("planning", move || {
        candidates::plan_candidates_streaming(
            &model,
            &request,
            &limits,
            threads,
            &stop,
            &mut on_candidate,
        )
    })
    .await?
    .map_err(|e| crate::wire::plan::plan_error(&e))
}

/// Stores a finished plan in the session and fills the effective request's per-candidate
/// counts (what actually ran, so a replay runs exactly that).
fn store_plan(
    session: &mut Session,
    prepared: &PreparedPlan,
    outcome: &PlanOutcome,
    request: &mut pb::PlanCandidatesRequest,
) -> pb::PlanCandidatesResponse {
    request.iterations_per_candidate = outcome
        .candidates
        .iter()
        .map(|c| c.iterations_run)
        .collect();
    request.replacement_tries_per_candidate = outcome
        .candidates
        .iter()
        .map(|c| c.replacement_tries_run)
        .collect();
    // The counts that ran stand for the anytime budget: a replay runs exactly them.
    request.time_budget_ms = None;
    // The clearance used, given: a replay plans in the same scene without probing again.
    request.tool_clearance_m = Some(outcome.tool_clearance_m);
    let plan_id = prepared.plan_id.clone();
    let wire: Vec<pb::Candidate> = outcome
        .candidates
        .iter()
        .map(|c| prepared.candidate_to_wire(&plan_id, c))
        .collect();
    let stored = outcome
        .candidates
        .iter()
        .zip(&wire)
        .map(|(c, w)| StoredCandidate {
            id: w.candidate_id.clone(),
            wire: w.clone(),
            path: c
                .waypoints
                .iter()
                .map(|p| TimedPose {
                    time_s: p.time_s,
                    base_from_tool: holoplan_planner::math::pose_from_parts(
                        p.position_m.coords,
                        p.orientation,
                    ),
                })
                .collect(),
        })
        .collect();
    session.invalidate_and_notify(FlowState::Created, "a new plan");
    session.plan = Some(StoredPlan {
        id: plan_id.clone(),
        candidates: stored,
    });
    session.state = FlowState::Planned;
    pb::PlanCandidatesResponse {
        plan_id,
        seed: prepared.request.seed,
        candidates: wire,
        calibration_version: prepared.calibration_version,
        scene_version: prepared.scene_version,
        iterations: request.iterations,
        diversity_threshold_m: prepared.request.tuning.diversity.threshold_m,
        tool_clearance_m: outcome.tool_clearance_m,
        candidates_asked: outcome.asked(),
        candidates_tried: outcome.tried(),
        candidates_found: outcome.found(),
        start_offset: outcome
            .start_offset
            .as_ref()
            .map(wire::plan::start_offset_to_wire),
    }
}
