//! N independent candidate tool paths for one request: seeded RRT* runs in parallel, made into
//! real alternatives, smoothed, timed and assessed.
//!
//! Contract:
//! - Candidate `i` runs RRT* on `seeds::rng(seed, RRT_CANDIDATE_BASE + i)` with its own iteration
//!   budget, then shortcuts: with the arm steering, only by cuts the arm follows
//!   ([`crate::rrt::arm_shortcut`], no randomness); for the tool point alone, on
//!   `seeds::rng(seed, SHORTCUT_BASE + i)` ([`crate::smoothing::shortcut`]). Work is handed out to a
//!   bounded pool of scoped std threads, but every candidate is a pure function of the request and
//!   its index, and results are assembled and emitted in candidate order: the outcome is bit for
//!   bit the same for any thread count.
//! - Replacement tries (below) are decided in candidate order by one thread, but each try is a
//!   pure function of its key (candidate, try number, iterations, keep-out centres), so threads
//!   with no primary left run likely tries ahead on a board (`speculate.rs`): reruns of a primary
//!   that found nothing (certain work) and the next tries of the candidate being decided (guesses,
//!   cancelled when they turn out wrong). A result computed ahead is the one the deciding thread
//!   would have computed; only the wall time changes.
//! - Diversity: paths are compared by the discrete Frechet distance between their resamplings to
//!   [`DiversityConfig::resample_points`] points evenly spaced in arc length. A candidate closer
//!   than [`DiversityConfig::threshold_m`] to an earlier accepted one is rerun on
//!   `seeds::rng(seed, CANDIDATE_REPLACEMENT_BASE + i * 1024 + k)` (try `k`), with a temporary
//!   spherical keep-out placed on the detour apex of each earlier path it resembled, so the rerun
//!   is pushed into a different route; the rerun's path is still checked against the real scene
//!   only. After the allowed tries the best-separated path is kept and flagged (`similar_to`).
//! - A candidate whose primary run found no path within its full budget is rerun on the same
//!   replacement streams (same try counter), before any diversity tries. A rerun, or an arm
//!   repair, that follows `n >= 2` runs of its candidate in a row that found no path runs
//!   `min(n, 3)` times its primary's iterations (`tries::NO_PATH_GROWTH_MAX`): a budget that
//!   twice found nothing is short for the scene.
//! - Budgets: the stop flag ends primary runs early (the candidate reports the iterations it ran)
//!   and prevents further replacement tries (each reports how many ran). Replacement runs use the
//!   iteration count their primary actually ran (grown as above). Replaying with the reported
//!   `iterations` and `replacement_tries` reproduces the outcome exactly.
//! - OK means executable ([`assess`]): with a model-backed [`Reachability`], a candidate is OK
//!   only if the arm can follow its path from the start configuration (IK-continuous, joint
//!   turns bounded, limits met at the execution fraction, whole arm, gripper and self pairs
//!   clear along the executor's interpolation). A path the arm cannot follow is repaired: the
//!   candidate's next try (same try counter and streams) replans with a keep-out sphere on the
//!   tool position where the arm failed, accumulated over its repairs, which binds the smoothing
//!   too; diversity tries keep those keep-outs and accept only executable paths. A candidate
//!   with no executable path after its tries is `ArmBlocked` (its path, `blocked_by` and the
//!   first failing sample are reported).
//! - Tool orientation law: SLERP between consecutive waypoint orientations (start, vias, goal)
//!   by the arc-length fraction of the leg ([`crate::smoothing`]). The tool-point search does
//!   not see orientations; the arm's assessment runs on the final timed path, so the
//!   orientations checked are those the candidate will have.
//! - Start, via or goal in collision or out of bounds, an endpoint the arm cannot stand at
//!   ([`Reachability::endpoint`]: 64 seeded IK restarts find no collision-free configuration),
//!   and no path within the budget, are statuses of the candidates, not errors. Errors are for
//!   malformed requests.
//!
//! Layout: [`request`] (the request, limits and validation), `pool` (the worker pool), `tries`
//! and `diversity` (replacement tries and route comparison), [`assess`] (the arm's assessment of
//! a path), `speculate` (the board of tries run ahead).

use crate::math::{Point, Real};
use crate::model::RobotModel;
use crate::path_ik::PathIkOptions;
use crate::rrt::RrtConfig;
use crate::scene::{PreparedScene, Scene};
use crate::smoothing::TimedWaypoint;
use std::sync::atomic::AtomicBool;

pub mod assess;
mod diversity;
mod pool;
pub mod request;
mod speculate;
mod tries;

pub use assess::{
    ArmReachability, MAX_APPROACH_RAD, NoReachability, REACH_PROBE_SAMPLES, Reachability,
    ReachabilityReport, StartOffset,
};
pub use diversity::discrete_frechet;
use pool::run_pipeline;
use request::validate;
pub use request::{
    DEFAULT_CANDIDATES, DEFAULT_ITERATIONS, DEFAULT_REPLACEMENT_TRIES, DEFAULT_SAMPLES_PER_PATH,
    DiversityConfig, PerCandidate, PlanError, PlanField, PlanLimits, PlanRequest, PlanTuning,
};
use tries::Shared;

/// The result of one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CandidateStatus {
    /// A path was found.
    Ok,
    /// No path within the iteration budget.
    NoPath,
    /// The start is inside an (inflated) obstacle or zone.
    StartInCollision,
    /// The goal is inside an (inflated) obstacle or zone.
    GoalInCollision,
    /// A via is inside an (inflated) obstacle or zone.
    ViaInCollision,
    /// The start, a via or the goal is outside the workspace bounds.
    OutOfBounds,
    /// A tool path was found but the arm cannot follow it (see the reachability report).
    ArmBlocked,
    /// The arm has no collision-free configuration at the start pose.
    StartUnreachable,
    /// The arm has no collision-free configuration at the goal pose.
    GoalUnreachable,
    /// The arm has no collision-free configuration at a via pose.
    ViaUnreachable,
}

/// One candidate path and its metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Candidate index.
    pub index: u32,
    /// Outcome.
    pub status: CandidateStatus,
    /// For collision statuses: the object id; for `OutOfBounds`: empty.
    pub blocked_by: Option<String>,
    /// Timed waypoints (empty unless `Ok`).
    pub waypoints: Vec<TimedWaypoint>,
    /// Path length (m).
    pub length_m: Real,
    /// Minimum distance from the tool path to any raw obstacle or zone (m; infinite for an
    /// empty scene).
    pub min_clearance_m: Real,
    /// Duration (s).
    pub duration_s: Real,
    /// Whether the spline was kept (false: polyline fallback).
    pub used_spline: bool,
    /// RRT* iterations the primary run ran (replay passes this back).
    pub iterations_run: u32,
    /// Whether the stop flag cut the primary run short.
    pub stopped: bool,
    /// Tree size (nodes) of the run whose path was kept.
    pub tree_size: u32,
    /// Iteration at which the kept run first had a solution.
    pub first_solution_iteration: Option<u32>,
    /// Replacement tries run (replay passes this back).
    pub replacement_tries_run: u32,
    /// The replacement try whose path was kept, if not the primary.
    pub replaced_by_try: Option<u32>,
    /// An earlier candidate this one is still closer than the threshold to, if any.
    pub similar_to: Option<u32>,
    /// Reachability by the arm.
    pub reachability: ReachabilityReport,
}

/// All candidates of a request.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOutcome {
    /// In candidate order.
    pub candidates: Vec<Candidate>,
    /// The seed used.
    pub seed: u64,
    /// The tool clearance the tool point kept (m): the request's, or 0 when it was dropped
    /// (see [`PlanRequest::tool_clearance_m`]). A recorder passes this back, with
    /// [`PlanRequest::drop_tool_clearance_without_path`] unset, so that a replay plans in the
    /// scene that was used.
    pub tool_clearance_m: Real,
    /// Where the plan starts relative to the start joints, with a model-backed reachability,
    /// when no endpoint failed first. It reports and changes nothing: a plan may be made from a
    /// start the arm is not at yet (Execute then refuses it, or approaches when close enough).
    pub start_offset: Option<StartOffset>,
}

impl PlanOutcome {
    /// Candidates asked for.
    pub fn asked(&self) -> u32 {
        self.candidates.len() as u32
    }

    /// Tool-path runs made: each planned candidate's primary and its replacement tries (none
    /// for candidates refused at their endpoints).
    pub fn tried(&self) -> u32 {
        self.candidates
            .iter()
            .filter(|c| {
                matches!(
                    c.status,
                    CandidateStatus::Ok | CandidateStatus::NoPath | CandidateStatus::ArmBlocked
                )
            })
            .map(|c| 1 + c.replacement_tries_run)
            .sum()
    }

    /// Candidates found executable (status OK).
    pub fn found(&self) -> u32 {
        self.candidates
            .iter()
            .filter(|c| c.status == CandidateStatus::Ok)
            .count() as u32
    }
}

/// Why every candidate fails before planning: an endpoint is out of bounds or in collision.
struct EndpointBlock {
    status: CandidateStatus,
    /// The object the endpoint is in (`None` for out of bounds).
    blocked_by: Option<String>,
}

/// Status shared by every candidate when an endpoint is unusable.
fn endpoint_status(scene: &PreparedScene, waypoints: &[Point]) -> Option<EndpointBlock> {
    let last = waypoints.len().saturating_sub(1);
    for (k, p) in waypoints.iter().enumerate() {
        if !scene.bounds().contains(p) {
            return Some(EndpointBlock {
                status: CandidateStatus::OutOfBounds,
                blocked_by: None,
            });
        }
        if let Some(o) = scene.point_hit(p) {
            let status = if k == 0 {
                CandidateStatus::StartInCollision
            } else if k == last {
                CandidateStatus::GoalInCollision
            } else {
                CandidateStatus::ViaInCollision
            };
            return Some(EndpointBlock {
                status,
                blocked_by: scene.object_id(o).map(str::to_owned),
            });
        }
    }
    None
}

/// Status shared by every candidate when the arm cannot stand at an endpoint (start, then vias
/// in order, then goal).
fn arm_endpoint_status(
    scene: &PreparedScene,
    reach: &dyn Reachability,
    start: &crate::math::Pose,
    vias: &[crate::math::Pose],
    goal: &crate::math::Pose,
    seed: u64,
) -> Option<EndpointBlock> {
    let last = vias.len() + 1;
    std::iter::once(start)
        .chain(vias)
        .chain(std::iter::once(goal))
        .enumerate()
        .find_map(|(k, pose)| {
            let failure = reach.endpoint(scene, k, pose, seed)?;
            let status = if k == 0 {
                CandidateStatus::StartUnreachable
            } else if k == last {
                CandidateStatus::GoalUnreachable
            } else {
                CandidateStatus::ViaUnreachable
            };
            Some(EndpointBlock {
                status,
                blocked_by: failure.blocked_by,
            })
        })
}

/// Plans the request's candidates with reachability by `model` (IK along each path from
/// `request.start_joints_rad`, or the model's home, then the whole-arm check), on up to
/// `threads` threads, with the default [`PlanLimits`]. See [`plan_candidates_streaming`].
pub fn plan_candidates(
    model: &RobotModel,
    request: &PlanRequest,
    threads: usize,
    stop: &AtomicBool,
) -> Result<PlanOutcome, PlanError> {
    plan_candidates_streaming(
        model,
        request,
        &PlanLimits::default(),
        threads,
        stop,
        &mut |_| {},
    )
}

/// [`plan_candidates`] with explicit limits, calling `on_candidate` for each candidate in
/// candidate order as soon as it is final (for a streaming RPC).
pub fn plan_candidates_streaming(
    model: &RobotModel,
    request: &PlanRequest,
    limits: &PlanLimits,
    threads: usize,
    stop: &AtomicBool,
    on_candidate: &mut dyn FnMut(&Candidate),
) -> Result<PlanOutcome, PlanError> {
    let start_rad = match &request.start_joints_rad {
        Some(q) => {
            if q.len() != model.dof() {
                return Err(PlanError::StartJoints {
                    reason: format!(
                        "has {} values, the model has {} joints",
                        q.len(),
                        model.dof()
                    ),
                });
            }
            q.clone()
        }
        None => model.home_rad().to_vec(),
    };
    let reach = ArmReachability {
        model,
        start_rad,
        options: PathIkOptions {
            velocity_scale: request.joint_limit_fraction,
            acceleration_scale: request.joint_limit_fraction,
            ..PathIkOptions::default()
        },
    };
    plan_candidates_with(request, limits, threads, stop, &reach, on_candidate)
}

/// Plans the request's candidates on up to `threads` threads (0 counts as 1), calling
/// `on_candidate` for each candidate in candidate order as soon as it and all earlier ones are
/// final (for a streaming RPC), and returning them all. `reach` assesses each kept path.
pub fn plan_candidates_with(
    request: &PlanRequest,
    limits: &PlanLimits,
    threads: usize,
    stop: &AtomicBool,
    reach: &dyn Reachability,
    on_candidate: &mut dyn FnMut(&Candidate),
) -> Result<PlanOutcome, PlanError> {
    let resolved = validate(request, limits)?;
    let scene = PreparedScene::new_unchecked(&request.scene);
    let mut waypoints = Vec::with_capacity(request.vias.len() + 2);
    let mut orientations = Vec::with_capacity(request.vias.len() + 2);
    for p in std::iter::once(&request.start)
        .chain(request.vias.iter())
        .chain(std::iter::once(&request.goal))
    {
        waypoints.push(Point::from(p.translation.vector));
        orientations.push(p.rotation);
    }
    let n = request.candidates;
    let mut start_offset = None;
    let blocked = endpoint_status(&scene, &waypoints)
        .or_else(|| {
            arm_endpoint_status(
                &scene,
                reach,
                &request.start,
                &request.vias,
                &request.goal,
                request.seed,
            )
        })
        .or_else(|| {
            // The arm can stand at every endpoint: how far is the start from where it stands?
            start_offset = reach.start_offset(&scene, &request.start);
            None
        });
    if let Some(EndpointBlock { status, blocked_by }) = blocked {
        let mut out = Vec::with_capacity(n as usize);
        for i in 0..n {
            let c = Candidate {
                index: i,
                status,
                blocked_by: blocked_by.clone(),
                waypoints: Vec::new(),
                length_m: 0.0,
                min_clearance_m: Real::INFINITY,
                duration_s: 0.0,
                used_spline: false,
                iterations_run: 0,
                stopped: false,
                tree_size: 0,
                first_solution_iteration: None,
                replacement_tries_run: 0,
                replaced_by_try: None,
                similar_to: None,
                reachability: ReachabilityReport::default(),
            };
            on_candidate(&c);
            out.push(c);
        }
        return Ok(PlanOutcome {
            candidates: out,
            seed: request.seed,
            tool_clearance_m: 0.0,
            start_offset,
        });
    }
    // The tool point plans with the tool clearance when its endpoints allow it.
    // With the arm steering the search the gripper is inside it, and the clearance decides
    // nothing (the field is documented as ignored then).
    let inflated = (request.tool_clearance_m > 0.0 && reach.steer().is_none())
        .then(|| {
            PreparedScene::new_unchecked(&Scene {
                margin_m: request.scene.margin_m + request.tool_clearance_m,
                ..request.scene.clone()
            })
        })
        .filter(|tool_scene| endpoint_status(tool_scene, &waypoints).is_none());
    let cfg = RrtConfig {
        step_m: request.step_m,
        goal_bias: request.goal_bias,
        ..request.tuning.rrt
    };
    let shared = |tool_scene| Shared {
        request,
        scene: tool_scene,
        arm_scene: &scene,
        waypoints: waypoints.clone(),
        orientations: orientations.clone(),
        resolved: resolved.clone(),
        cfg,
        reach,
        stop,
    };
    if let Some(tool_scene) = &inflated {
        let probe = request.drop_tool_clearance_without_path;
        if let Some(candidates) = run_pipeline(&shared(tool_scene), threads, probe, on_candidate) {
            return Ok(PlanOutcome {
                candidates,
                seed: request.seed,
                tool_clearance_m: request.tool_clearance_m,
                start_offset,
            });
        }
    }
    // No clearance asked, the endpoints cannot keep it, or it closed every way.
    let candidates =
        run_pipeline(&shared(&scene), threads, false, on_candidate).unwrap_or_default();
    Ok(PlanOutcome {
        candidates,
        seed: request.seed,
        tool_clearance_m: 0.0,
        start_offset,
    })
}

#[cfg(test)]
mod tests;
