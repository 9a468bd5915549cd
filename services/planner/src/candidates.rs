//! N independent candidate tool paths for one request: seeded RRT* runs in parallel, made into
//! real alternatives, smoothed, timed and assessed.
//!
//! Contract:
//! - Candidate `i` runs RRT* on `seeds::rng(seed, RRT_CANDIDATE_BASE + i)` with its own iteration
//!   budget, then shortcuts on `seeds::rng(seed, SHORTCUT_BASE + i)`. Work is handed out to a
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
//!   replacement streams (same try counter), before any diversity tries.
//! - Budgets: the stop flag ends primary runs early (the candidate reports the iterations it ran)
//!   and prevents further replacement tries (each reports how many ran). Replacement runs use the
//!   iteration count their primary actually ran. Replaying with the reported `iterations` and
//!   `replacement_tries` reproduces the outcome exactly.
//! - Start, via or goal in collision or out of bounds, and no path within the budget, are
//!   statuses of the candidates, not errors. Errors are for malformed requests.

use crate::collision::ArmReachability;
use crate::math::{Point, Pose, Real};
use crate::model::RobotModel;
use crate::path_ik::PathIkOptions;
use crate::rrt::{LegsPlanner, RrtConfig};
use crate::scene::{
    DEFAULT_MAX_OBJECTS, ObjectShape, PreparedScene, Scene, SceneError, SceneObject,
};
use crate::seeds;
use crate::smoothing::{self, PathTiming, SmoothingConfig, TimedPath, TimedWaypoint, ToolLimits};
use nalgebra::UnitQuaternion;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

mod speculate;
use speculate::{Board, Rank};

/// Default number of candidates.
pub const DEFAULT_CANDIDATES: u32 = 4;
/// Default RRT* iterations per candidate.
pub const DEFAULT_ITERATIONS: u32 = 4_000;
/// Default uniform-time waypoints per path.
pub const DEFAULT_SAMPLES_PER_PATH: u32 = 100;

/// Request limits (DESIGN.md's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanLimits {
    /// Candidates per plan (32).
    pub max_candidates: u32,
    /// RRT* iterations per candidate (100,000).
    pub max_iterations: u32,
    /// Via poses (16).
    pub max_vias: usize,
    /// Samples per path (5,000).
    pub max_samples: u32,
    /// Obstacles plus zones (256).
    pub max_objects: usize,
    /// Replacement tries per candidate (8).
    pub max_replacement_tries: u32,
}

impl Default for PlanLimits {
    fn default() -> Self {
        PlanLimits {
            max_candidates: 32,
            max_iterations: 100_000,
            max_vias: 16,
            max_samples: 5_000,
            max_objects: DEFAULT_MAX_OBJECTS,
            max_replacement_tries: 8,
        }
    }
}

/// How candidates are kept apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiversityConfig {
    /// Discrete Frechet distance below which two paths count as the same route (m).
    pub threshold_m: Real,
    /// Points each path is resampled to for the comparison.
    pub resample_points: usize,
    /// Radius of the keep-out sphere put on an earlier path's apex for a rerun (m).
    pub keep_out_radius_m: Real,
}

impl Default for DiversityConfig {
    /// 5 cm Frechet threshold (a route the operator can tell apart in the headset), 32 points,
    /// 7.5 cm keep-out (1.5 times the threshold, so a rerun that avoids it is distinct).
    fn default() -> Self {
        DiversityConfig {
            threshold_m: 0.05,
            resample_points: 32,
            keep_out_radius_m: 0.075,
        }
    }
}

/// Tuning beyond the request's main fields; [`Default`] holds the documented defaults.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanTuning {
    /// RRT* parameters other than `step_m` and `goal_bias` (those come from the request).
    pub rrt: RrtConfig,
    /// Smoothing.
    pub smoothing: SmoothingConfig,
    /// Tool limits that set the duration when none is requested.
    pub tool_limits: ToolLimits,
    /// Diversity.
    pub diversity: DiversityConfig,
}

/// A planning request in domain types (the server converts the proto to this).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    /// The scene.
    pub scene: Scene,
    /// Tool start pose (base frame).
    pub start: Pose,
    /// Via poses, in order.
    pub vias: Vec<Pose>,
    /// Tool goal pose.
    pub goal: Pose,
    /// Number of candidates (1..=32).
    pub candidates: u32,
    /// Iterations per candidate: empty = [`DEFAULT_ITERATIONS`] for all, one value = that for
    /// all, `candidates` values = one each (replay passes the counts that actually ran).
    pub iterations: Vec<u32>,
    /// Replacement tries allowed per candidate, same shape rules as `iterations` (empty =
    /// [`DEFAULT_REPLACEMENT_TRIES`]).
    pub replacement_tries: Vec<u32>,
    /// RRT* step (m).
    pub step_m: Real,
    /// RRT* goal bias in [0, 1].
    pub goal_bias: Real,
    /// Uniform-time waypoints per path (>= 2).
    pub samples_per_path: u32,
    /// Requested duration (s, > 0), or the shortest within the tool limits.
    pub duration_s: Option<Real>,
    /// The request's seed.
    pub seed: u64,
    /// Joint positions the arm starts from (for reachability), or `None` for the model's home.
    pub start_joints_rad: Option<Vec<Real>>,
    /// Distance the tool point keeps from obstacles beyond the scene's margin (m, >= 0), so that
    /// the tool's own body (a gripper around the tool point,
    /// [`crate::model::RobotModel::tool_body_reach_m`]) clears them too: a path that hugs the
    /// margin with the bare tool point would put the gripper inside it. Applied only when the
    /// start, vias and goal are clear with it (a pick next to an obstacle still plans, with the
    /// margin alone); the whole-arm reachability check always uses the plain margin.
    pub tool_clearance_m: Real,
    /// Drop the tool clearance when no candidate's primary run finds a path with it (and none
    /// was stopped): the clearance then closes every way, as a passage narrower than the
    /// gripper does for the sphere it stands for, and the plan runs with the margin alone (the
    /// whole-arm check still judges the real gripper). Candidates are decided only once a
    /// primary has shown the way is open, so nothing is emitted twice. Off, the clearance is
    /// kept whatever the primaries find (a replay of a plan that kept it).
    pub drop_tool_clearance_without_path: bool,
    /// Everything else.
    pub tuning: PlanTuning,
}

/// Default replacement tries per candidate (shared by no-path reruns and diversity reruns).
/// Six: with 500 iterations a wall_gap primary fails about one time in five, and six reruns made
/// all 160 candidates of the benchmark's 20 seeds succeed where three left 3 without a path.
pub const DEFAULT_REPLACEMENT_TRIES: u32 = 6;

impl PlanRequest {
    /// A request with the documented defaults for everything but the geometry and the seed.
    pub fn new(scene: Scene, start: Pose, goal: Pose, seed: u64) -> Self {
        let rrt = RrtConfig::default();
        PlanRequest {
            scene,
            start,
            vias: Vec::new(),
            goal,
            candidates: DEFAULT_CANDIDATES,
            iterations: Vec::new(),
            replacement_tries: Vec::new(),
            step_m: rrt.step_m,
            goal_bias: rrt.goal_bias,
            samples_per_path: DEFAULT_SAMPLES_PER_PATH,
            duration_s: None,
            seed,
            start_joints_rad: None,
            tool_clearance_m: 0.0,
            drop_tool_clearance_without_path: false,
            tuning: PlanTuning::default(),
        }
    }
}

/// Why a request was refused (field names are the request's).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The scene is invalid.
    #[error("scene.{0}")]
    Scene(#[from] SceneError),
    /// `candidates` outside 1..=limit.
    #[error("candidates: {value} must be in 1..={limit}")]
    Candidates {
        /// What arrived.
        value: u32,
        /// The limit.
        limit: u32,
    },
    /// A per-candidate list has the wrong length.
    #[error("{field}: has {len} entries, must have 0, 1 or {candidates}")]
    ListLength {
        /// `iterations` or `replacement_tries`.
        field: &'static str,
        /// Its length.
        len: usize,
        /// The number of candidates.
        candidates: u32,
    },
    /// An iteration budget is over the limit.
    #[error("iterations[{index}]: {value} must be in 0..={limit}")]
    Iterations {
        /// Entry index.
        index: usize,
        /// Value.
        value: u32,
        /// Limit.
        limit: u32,
    },
    /// A replacement-tries entry is over the limit.
    #[error("replacement_tries[{index}]: {value} must be <= {limit}")]
    ReplacementTries {
        /// Entry index.
        index: usize,
        /// Value.
        value: u32,
        /// Limit.
        limit: u32,
    },
    /// Too many vias.
    #[error("vias: {count} exceeds the limit of {limit}")]
    TooManyVias {
        /// How many arrived.
        count: usize,
        /// The limit.
        limit: usize,
    },
    /// `samples_per_path` outside 2..=limit.
    #[error("samples_per_path: {value} must be in 2..={limit}")]
    Samples {
        /// Value.
        value: u32,
        /// Limit.
        limit: u32,
    },
    /// A scalar parameter is out of range or not finite.
    #[error("{field}: {value} {rule}")]
    Parameter {
        /// The field (`step_m`, `goal_bias`, `duration_s`).
        field: &'static str,
        /// Value.
        value: Real,
        /// The rule (`must be > 0`, `must be in [0, 1]`).
        rule: &'static str,
    },
    /// A pose has a non-finite component (`start`, `goal`, `vias[2]` in `index` order).
    #[error("{field}: must be finite")]
    Pose {
        /// `start`, `goal` or `vias`.
        field: &'static str,
        /// Via index when `field` is `vias`.
        index: Option<usize>,
    },
    /// `start_joints_rad` has the wrong length or a non-finite value.
    #[error("start_joints_rad: {reason}")]
    StartJoints {
        /// What is wrong.
        reason: String,
    },
}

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
}

/// Reachability of a path by the arm (filled by a [`Reachability`] implementation).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReachabilityReport {
    /// Whether reachability was assessed at all.
    pub checked: bool,
    /// Index of the first waypoint IK could not reach, if any.
    pub first_unreachable_sample: Option<u32>,
    /// Whether the whole arm stays clear of obstacles, zones and itself along the joint path
    /// (false if unreachable, since there is no joint path).
    pub arm_clear: bool,
    /// The first contact found: (waypoint index, body name, object id or other body).
    pub first_contact: Option<(u32, String, String)>,
    /// Minimum whole-arm clearance along the joint path (m), when computed.
    pub arm_min_clearance_m: Option<Real>,
}

/// Assesses a timed tool path for the arm (IK along the path, whole-arm collision). The
/// candidates module knows nothing of the robot; the model-backed implementation lives with the
/// collision checker.
pub trait Reachability: Sync {
    /// Assesses `path` in `scene`; `seed` is the request's seed.
    fn assess(&self, scene: &PreparedScene, path: &TimedPath, seed: u64) -> ReachabilityReport;
}

/// Skips reachability (`checked` is false).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoReachability;

impl Reachability for NoReachability {
    fn assess(&self, _: &PreparedScene, _: &TimedPath, _: u64) -> ReachabilityReport {
        ReachabilityReport::default()
    }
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
}

fn per_candidate(
    list: &[u32],
    n: u32,
    default: u32,
    field: &'static str,
) -> Result<Vec<u32>, PlanError> {
    match list.len() {
        0 => Ok(vec![default; n as usize]),
        1 => Ok(vec![list[0]; n as usize]),
        l if l == n as usize => Ok(list.to_vec()),
        len => Err(PlanError::ListLength {
            field,
            len,
            candidates: n,
        }),
    }
}

fn pose_finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|c| c.is_finite())
        && p.rotation.coords.iter().all(|c| c.is_finite())
}

/// A validated request with its per-candidate budgets resolved.
#[derive(Debug, Clone)]
struct Resolved {
    iterations: Vec<u32>,
    tries: Vec<u32>,
}

fn validate(request: &PlanRequest, limits: &PlanLimits) -> Result<Resolved, PlanError> {
    request.scene.validate(limits.max_objects)?;
    let n = request.candidates;
    if n == 0 || n > limits.max_candidates {
        return Err(PlanError::Candidates {
            value: n,
            limit: limits.max_candidates,
        });
    }
    let iterations = per_candidate(&request.iterations, n, DEFAULT_ITERATIONS, "iterations")?;
    // 0 is a budget too: only the straight segment is tried. A candidate whose straight
    // segment was free ran 0 iterations, and its replay passes that count back.
    for (index, &value) in iterations.iter().enumerate() {
        if value > limits.max_iterations {
            return Err(PlanError::Iterations {
                index,
                value,
                limit: limits.max_iterations,
            });
        }
    }
    let tries = per_candidate(
        &request.replacement_tries,
        n,
        DEFAULT_REPLACEMENT_TRIES,
        "replacement_tries",
    )?;
    for (index, &value) in tries.iter().enumerate() {
        if value > limits.max_replacement_tries {
            return Err(PlanError::ReplacementTries {
                index,
                value,
                limit: limits.max_replacement_tries,
            });
        }
    }
    if request.vias.len() > limits.max_vias {
        return Err(PlanError::TooManyVias {
            count: request.vias.len(),
            limit: limits.max_vias,
        });
    }
    if request.samples_per_path < 2 || request.samples_per_path > limits.max_samples {
        return Err(PlanError::Samples {
            value: request.samples_per_path,
            limit: limits.max_samples,
        });
    }
    if !(request.tool_clearance_m.is_finite() && request.tool_clearance_m >= 0.0) {
        return Err(PlanError::Parameter {
            field: "tool_clearance_m",
            value: request.tool_clearance_m,
            rule: "must be finite and >= 0",
        });
    }
    if !(request.step_m.is_finite() && request.step_m > 0.0) {
        return Err(PlanError::Parameter {
            field: "step_m",
            value: request.step_m,
            rule: "must be finite and > 0",
        });
    }
    if !(0.0..=1.0).contains(&request.goal_bias) {
        return Err(PlanError::Parameter {
            field: "goal_bias",
            value: request.goal_bias,
            rule: "must be in [0, 1]",
        });
    }
    if let Some(d) = request.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        return Err(PlanError::Parameter {
            field: "duration_s",
            value: d,
            rule: "must be finite and > 0",
        });
    }
    if !pose_finite(&request.start) {
        return Err(PlanError::Pose {
            field: "start",
            index: None,
        });
    }
    if !pose_finite(&request.goal) {
        return Err(PlanError::Pose {
            field: "goal",
            index: None,
        });
    }
    if let Some(i) = request.vias.iter().position(|p| !pose_finite(p)) {
        return Err(PlanError::Pose {
            field: "vias",
            index: Some(i),
        });
    }
    if let Some(q) = &request.start_joints_rad
        && q.iter().any(|v| !v.is_finite())
    {
        return Err(PlanError::StartJoints {
            reason: "must be finite".into(),
        });
    }
    Ok(Resolved { iterations, tries })
}

/// A planned (not yet timed) route.
#[derive(Debug, Clone)]
struct Route {
    polyline: Vec<Point>,
    leg_ends: Vec<usize>,
    iterations_run: u32,
    stopped: bool,
    tree_size: u32,
    first_solution_iteration: Option<u32>,
}

/// Discrete Frechet distance between two point sequences (Eiter and Mannila), O(n m) with one
/// scratch row pair.
pub fn discrete_frechet(a: &[Point], b: &[Point]) -> Real {
    if a.is_empty() || b.is_empty() {
        return Real::INFINITY;
    }
    let m = b.len();
    let mut prev: Vec<Real> = vec![0.0; m];
    let mut cur: Vec<Real> = vec![0.0; m];
    for (i, pa) in a.iter().enumerate() {
        for (j, pb) in b.iter().enumerate() {
            let d = (pa - pb).norm();
            cur[j] = if i == 0 && j == 0 {
                d
            } else if i == 0 {
                cur[j - 1].max(d)
            } else if j == 0 {
                prev[0].max(d)
            } else {
                prev[j].min(prev[j - 1]).min(cur[j - 1]).max(d)
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1]
}

/// The point of `path` farthest from the chord between its ends: where its route is decided.
fn apex(path: &[Point]) -> Option<Point> {
    let (a, b) = (path.first()?, path.last()?);
    let ab = b - a;
    let len2 = ab.norm_squared();
    let mut best = (Real::NEG_INFINITY, *path.get(path.len() / 2)?);
    for p in path {
        let t = if len2 > 0.0 {
            ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (p - (a + ab * t)).norm();
        if d > best.0 + 1e-12 {
            best = (d, *p);
        }
    }
    Some(best.1)
}

struct Shared<'a> {
    request: &'a PlanRequest,
    /// Where the tool point plans: obstacles inflated by the margin and the tool clearance.
    scene: &'a PreparedScene,
    /// The scene with its plain margin, for the whole-arm reachability check.
    arm_scene: &'a PreparedScene,
    waypoints: Vec<Point>,
    orientations: Vec<UnitQuaternion<Real>>,
    resolved: Resolved,
    cfg: RrtConfig,
    reach: &'a dyn Reachability,
    stop: &'a AtomicBool,
}

struct Primary {
    route: Option<Route>,
    timed: Option<(TimedPath, Real)>,
    resampled: Vec<Point>,
    /// The primary path's reachability, assessed on the worker (it is a pure function of
    /// the path, so finalizing uses it when the primary is kept and discards it otherwise).
    reach: Option<ReachabilityReport>,
}

/// One replacement try of a candidate: its try number (which picks its stream), the iterations
/// it runs (its primary's) and, for a diversity try, the keep-out centres it avoids (`None`:
/// a rerun after the primary found no path, on the tool scene as it is).
#[derive(Debug, Clone, PartialEq)]
struct TryKey {
    candidate: u32,
    k: u32,
    iterations: u32,
    keep_out: Option<Vec<Point>>,
}

impl TryKey {
    fn stream(&self) -> u64 {
        seeds::CANDIDATE_REPLACEMENT_BASE + self.candidate as u64 * 1024 + self.k as u64
    }

    fn rank(&self) -> Rank {
        (self.candidate, self.k)
    }

    /// This try and the `lookahead` after it (below `tries`), as they run if none of them
    /// changes the candidate: a diversity try's keep-outs gain `repeat` once per try.
    fn guesses(&self, repeat: Option<Point>, lookahead: u32, tries: u32) -> Vec<(TryKey, Rank)> {
        (0..=lookahead)
            .take_while(|m| self.k + m < tries)
            .map(|m| {
                let mut g = self.clone();
                g.k += m;
                if let Some(c) = &mut g.keep_out {
                    c.extend((0..m).filter_map(|_| repeat));
                }
                let rank = g.rank();
                (g, rank)
            })
            .collect()
    }
}

/// What a replacement try produced: its route, timed (`None`: no path) and resampled.
struct TryResult {
    route: Route,
    timed: Option<(TimedPath, Real)>,
    resampled: Vec<Point>,
}

type TryBoard = Board<TryKey, TryResult>;

impl Shared<'_> {
    /// One RRT* run and its shortcut; `polyline` is empty when no path was found.
    fn run_route(
        &self,
        scene: &PreparedScene,
        iterations: u32,
        stream: u64,
        shortcut_stream: u64,
        stop: &AtomicBool,
    ) -> Route {
        let mut planner = LegsPlanner::new(scene, &self.waypoints, self.cfg, iterations);
        let mut rng = seeds::rng(self.request.seed, stream);
        let rep = planner.grow(&mut rng, iterations, stop);
        let mut polyline = Vec::new();
        let mut leg_ends = Vec::new();
        let mut scratch = Vec::new();
        let found = planner.path_into(&mut polyline, &mut leg_ends, &mut scratch);
        let first_solution_iteration = planner
            .legs()
            .iter()
            .map(|l| l.first_solution_iteration())
            .try_fold(0u32, |acc, f| f.map(|f| acc.max(f)));
        let mut route = Route {
            polyline,
            leg_ends,
            iterations_run: planner.iterations(),
            stopped: rep.stopped,
            tree_size: planner.tree_size() as u32,
            first_solution_iteration,
        };
        if found {
            let mut srng = seeds::rng(self.request.seed, shortcut_stream);
            smoothing::shortcut(
                scene,
                &mut route.polyline,
                &mut route.leg_ends,
                &self.request.tuning.smoothing,
                &mut srng,
            );
        }
        route
    }

    fn time(&self, route: &Route) -> Option<(TimedPath, Real)> {
        if route.polyline.is_empty() {
            return None;
        }
        let timing = PathTiming {
            samples: self.request.samples_per_path as usize,
            duration_s: self.request.duration_s,
            limits: self.request.tuning.tool_limits,
        };
        let t = smoothing::time_path(
            self.scene,
            &route.polyline,
            &route.leg_ends,
            &self.orientations,
            &timing,
            &self.request.tuning.smoothing,
        );
        let clearance = t
            .waypoints
            .windows(2)
            .map(|w| {
                self.scene
                    .segment_clearance(&w[0].position_m, &w[1].position_m)
                    .0
            })
            .fold(Real::INFINITY, Real::min);
        Some((t, clearance))
    }

    fn resample(&self, timed: &Option<(TimedPath, Real)>) -> Vec<Point> {
        let mut out = Vec::new();
        if let Some((t, _)) = timed {
            let pts: Vec<Point> = t.waypoints.iter().map(|w| w.position_m).collect();
            smoothing::resample_uniform(
                &pts,
                self.request.tuning.diversity.resample_points.max(2),
                &mut out,
            );
        }
        out
    }

    fn primary(&self, i: u32) -> Primary {
        let route = self.run_route(
            self.scene,
            self.resolved.iterations[i as usize],
            seeds::RRT_CANDIDATE_BASE + i as u64,
            seeds::SHORTCUT_BASE + i as u64,
            self.stop,
        );
        let timed = self.time(&route);
        let route = Some(route);
        let resampled = self.resample(&timed);
        let reach = timed
            .as_ref()
            .map(|(t, _)| self.reach.assess(self.arm_scene, t, self.request.seed));
        Primary {
            route,
            timed,
            resampled,
            reach,
        }
    }

    /// The keep-out spheres of candidate `i`'s diversity try around `centres`.
    fn keep_out_objects(&self, i: u32, centres: &[Point]) -> Vec<SceneObject> {
        centres
            .iter()
            .enumerate()
            .map(|(n, c)| SceneObject {
                id: format!("__keep_out_{i}_{n}"),
                base_from_object: Pose::translation(c.x, c.y, c.z),
                shape: ObjectShape::Sphere {
                    radius_m: self.request.tuning.diversity.keep_out_radius_m,
                },
            })
            .collect()
    }

    /// One replacement try, a pure function of its key: RRT* on the try's own stream (in the
    /// tool scene, plus the keep-outs for a diversity try), then timing and resampling against
    /// the real scene. `cancel` cuts the run short (only speculative runs are ever cancelled,
    /// and their results are discarded). A failed no-path rerun queues the next rerun of its
    /// candidate on `board` as certain work.
    fn run_try(&self, board: &TryBoard, key: &TryKey, cancel: &AtomicBool) -> TryResult {
        let stream = key.stream();
        let route = match &key.keep_out {
            None => self.run_route(self.scene, key.iterations, stream, stream, cancel),
            Some(centres) => {
                let biased = self
                    .scene
                    .with_extra_zones(&self.keep_out_objects(key.candidate, centres));
                self.run_route(&biased, key.iterations, stream, stream, cancel)
            }
        };
        let timed = self.time(&route);
        let resampled = self.resample(&timed);
        if key.keep_out.is_none()
            && timed.is_none()
            && key.k + 1 < self.resolved.tries[key.candidate as usize]
            && !cancel.load(Ordering::Relaxed)
        {
            let next = TryKey {
                k: key.k + 1,
                ..key.clone()
            };
            let rank = next.rank();
            board.push_certain(next, rank);
        }
        TryResult {
            route,
            timed,
            resampled,
        }
    }

    /// Decides candidate `i` given the accepted paths before it (resampled), running
    /// replacement tries when it found no path or is too close to one of them. Tries are
    /// obtained from `board`, where spare threads may have run them already; while this thread
    /// waits for a try, up to `lookahead` further tries are guessed (the ones that follow if this
    /// one changes nothing), so spare threads can run them meanwhile.
    fn finalize(
        &self,
        i: u32,
        primary: Primary,
        accepted: &[(u32, Vec<Point>)],
        board: &TryBoard,
        lookahead: u32,
    ) -> (Candidate, Vec<Point>) {
        let div = self.request.tuning.diversity;
        let closest = |res: &[Point]| -> Option<(u32, Real)> {
            accepted
                .iter()
                .filter(|(_, r)| !r.is_empty())
                .map(|(j, r)| (*j, discrete_frechet(res, r)))
                .filter(|&(_, d)| d < div.threshold_m)
                .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
        };
        let min_sep = |res: &[Point]| -> Real {
            accepted
                .iter()
                .filter(|(_, r)| !r.is_empty())
                .map(|(_, r)| discrete_frechet(res, r))
                .fold(Real::INFINITY, Real::min)
        };
        let run = |key: &TryKey, cancel: &AtomicBool| self.run_try(board, key, cancel);
        let Primary {
            route,
            timed,
            resampled,
            reach: primary_reach,
        } = primary;
        let primary_iters = route.as_ref().map_or(0, |r| r.iterations_run);
        let primary_stopped = route.as_ref().is_some_and(|r| r.stopped);
        let tries = self.resolved.tries[i as usize];
        let mut kept = (route, timed, resampled, None::<u32>);
        let mut tries_run = 0;
        let mut k = 0;
        // A primary that found nothing within a full budget is rerun on its replacement
        // streams (one stream per try, shared with the diversity tries below).
        if kept.1.is_none() && !primary_stopped {
            while k < tries && !self.stop.load(Ordering::Relaxed) {
                tries_run += 1;
                let key = TryKey {
                    candidate: i,
                    k,
                    iterations: primary_iters.max(1),
                    keep_out: None,
                };
                k += 1;
                board.guess(&key.guesses(None, lookahead, tries));
                let t = board.obtain(&key, &run);
                if t.timed.is_some() {
                    kept = (Some(t.route), t.timed, t.resampled, Some(k - 1));
                    break;
                }
            }
        }
        if kept.1.is_some() {
            let mut similar = closest(&kept.2);
            let mut centres: Vec<Point> = Vec::new();
            let mut best_sep = min_sep(&kept.2);
            while let Some((j, _)) = similar {
                if k >= tries || self.stop.load(Ordering::Relaxed) {
                    break;
                }
                // Keep the rerun away from the earlier route it resembles.
                let apex_j = accepted
                    .iter()
                    .find(|(a, _)| *a == j)
                    .and_then(|(_, r)| apex(r));
                centres.extend(apex_j);
                let biased = self
                    .scene
                    .with_extra_zones(&self.keep_out_objects(i, &centres));
                let endpoints_clear = self.waypoints.iter().all(|p| biased.point_free(p));
                tries_run += 1;
                let key = TryKey {
                    candidate: i,
                    k,
                    iterations: primary_iters.max(1),
                    keep_out: Some(centres.clone()),
                };
                k += 1;
                if !endpoints_clear {
                    break;
                }
                // If this try changes nothing, the next ones resemble `j` again and add its
                // apex once more.
                board.guess(&key.guesses(apex_j, lookahead, tries));
                let t = board.obtain(&key, &run);
                // Timed and checked against the real scene.
                if t.timed.is_none() {
                    continue;
                }
                let sep = min_sep(&t.resampled);
                if sep > best_sep {
                    best_sep = sep;
                    kept = (Some(t.route), t.timed, t.resampled, Some(k - 1));
                    similar = closest(&kept.2);
                }
            }
        }
        board.drop_where(|key| key.candidate == i);
        let (route, timed, res, replaced_by_try) = kept;
        let similar_to = if timed.is_some() {
            closest(&res).map(|(j, _)| j)
        } else {
            None
        };
        let mut c = Candidate {
            index: i,
            status: CandidateStatus::NoPath,
            blocked_by: None,
            waypoints: Vec::new(),
            length_m: 0.0,
            min_clearance_m: Real::INFINITY,
            duration_s: 0.0,
            used_spline: false,
            iterations_run: primary_iters,
            stopped: primary_stopped,
            tree_size: route.as_ref().map_or(0, |r| r.tree_size),
            first_solution_iteration: route.as_ref().and_then(|r| r.first_solution_iteration),
            replacement_tries_run: tries_run,
            replaced_by_try,
            similar_to,
            reachability: ReachabilityReport::default(),
        };
        if let Some((t, clearance)) = timed {
            c.reachability = match (replaced_by_try, primary_reach) {
                (None, Some(r)) => r,
                _ => self.reach.assess(self.arm_scene, &t, self.request.seed),
            };
            c.status = CandidateStatus::Ok;
            c.length_m = t.length_m;
            c.min_clearance_m = clearance;
            c.duration_s = t.duration_s;
            c.used_spline = t.used_spline;
            c.waypoints = t.waypoints;
        }
        (c, res)
    }
}

/// Status shared by every candidate when an endpoint is unusable.
fn endpoint_status(
    scene: &PreparedScene,
    waypoints: &[Point],
) -> Option<(CandidateStatus, Option<String>)> {
    let last = waypoints.len().saturating_sub(1);
    for (k, p) in waypoints.iter().enumerate() {
        if !scene.bounds().contains(p) {
            return Some((CandidateStatus::OutOfBounds, None));
        }
        if let Some(o) = scene.point_hit(p) {
            let status = if k == 0 {
                CandidateStatus::StartInCollision
            } else if k == last {
                CandidateStatus::GoalInCollision
            } else {
                CandidateStatus::ViaInCollision
            };
            return Some((status, scene.object_id(o).map(str::to_owned)));
        }
    }
    None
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
        options: PathIkOptions::default(),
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
    if let Some((status, blocked_by)) = endpoint_status(&scene, &waypoints) {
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
        });
    }
    // The tool point plans with the tool clearance when its endpoints allow it.
    let inflated = (request.tool_clearance_m > 0.0)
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
    })
}

/// Plans every candidate of `shared` on up to `threads` threads (see
/// [`plan_candidates_with`]). With `probe`, candidates are only decided once some primary has
/// found a path or was stopped; if every primary found nothing the answer is `None` and
/// `on_candidate` was never called (the tool scene closes every way).
fn run_pipeline(
    shared: &Shared<'_>,
    threads: usize,
    probe: bool,
    on_candidate: &mut dyn FnMut(&Candidate),
) -> Option<Vec<Candidate>> {
    let n = shared.request.candidates;
    let threads = threads.clamp(1, n as usize);
    let slots: Mutex<Vec<Option<Primary>>> = Mutex::new((0..n).map(|_| None).collect());
    let ready = Condvar::new();
    let next = AtomicUsize::new(0);
    // Replacement tries, run ahead by threads that have no primary left.
    let board = TryBoard::new();
    let run_try = |key: &TryKey, cancel: &AtomicBool| shared.run_try(&board, key, cancel);
    let lookahead = threads as u32 - 1;
    let claim_and_run = |shared: &Shared<'_>| -> bool {
        let i = next.fetch_add(1, Ordering::Relaxed);
        if i >= n as usize {
            return false;
        }
        let p = shared.primary(i as u32);
        // A primary that found nothing will certainly be rerun: spare threads may start now.
        if let Some(r) = &p.route
            && p.timed.is_none()
            && !r.stopped
            && shared.resolved.tries[i] > 0
        {
            let key = TryKey {
                candidate: i as u32,
                k: 0,
                iterations: r.iterations_run.max(1),
                keep_out: None,
            };
            let rank = key.rank();
            board.push_certain(key, rank);
        }
        if let Ok(mut s) = slots.lock() {
            s[i] = Some(p);
        }
        ready.notify_all();
        true
    };
    let mut out: Vec<Candidate> = Vec::with_capacity(n as usize);
    let mut accepted: Vec<(u32, Vec<Point>)> = Vec::with_capacity(n as usize);
    // Without a probe every primary is decided as soon as it is in; with one, primaries wait
    // in `held` until one shows the scene has a way.
    let mut viable = !probe;
    let mut held: Vec<Primary> = Vec::new();
    std::thread::scope(|scope| {
        for _ in 1..threads {
            scope.spawn(|| {
                while claim_and_run(shared) {}
                board.serve(&run_try);
            });
        }
        // However this thread leaves the scope (a panic included), the spare threads stop.
        let _close = board.closer();
        // This thread finalizes in order, and computes primaries while it waits.
        for i in 0..n {
            let primary = loop {
                let taken = slots.lock().ok().and_then(|mut s| s[i as usize].take());
                if let Some(p) = taken {
                    break p;
                }
                if !claim_and_run(shared) {
                    // Everything is claimed: wait for the owner of slot i.
                    let guard = slots.lock();
                    if let Ok(mut g) = guard {
                        while g[i as usize].is_none() {
                            match ready.wait(g) {
                                Ok(ng) => g = ng,
                                Err(_) => return,
                            }
                        }
                    }
                }
            };
            viable = viable
                || primary.timed.is_some()
                || primary.route.as_ref().is_some_and(|r| r.stopped);
            held.push(primary);
            if !viable {
                continue;
            }
            // Held primaries (all but the last found nothing) are decided now, in order.
            for primary in held.drain(..) {
                let i = out.len() as u32;
                let (c, res) = shared.finalize(i, primary, &accepted, &board, lookahead);
                if c.status == CandidateStatus::Ok {
                    accepted.push((i, res));
                }
                on_candidate(&c);
                out.push(c);
            }
        }
    });
    viable.then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;
    use crate::scene::Bounds;

    fn wall_gap() -> Scene {
        let b = |c: [Real; 3], h: [Real; 3], id: &str| SceneObject {
            id: id.into(),
            base_from_object: Pose::translation(c[0], c[1], c[2]),
            shape: ObjectShape::Box {
                half_extents_m: Vec3::new(h[0], h[1], h[2]),
            },
        };
        Scene {
            obstacles: vec![
                b([0.0, -0.375, 0.6], [0.02, 0.625, 0.6], "a"),
                b([0.0, 0.775, 0.6], [0.02, 0.225, 0.6], "b"),
                b([0.0, 0.4, 0.325], [0.02, 0.15, 0.325], "c"),
                b([0.0, 0.4, 1.075], [0.02, 0.15, 0.125], "d"),
            ],
            protection_zones: vec![],
            bounds: Bounds {
                low_m: Point::new(-1.0, -1.0, 0.0),
                high_m: Point::new(1.0, 1.0, 1.2),
            },
            margin_m: 0.05,
        }
    }

    fn request(seed: u64) -> PlanRequest {
        let mut r = PlanRequest::new(
            wall_gap(),
            Pose::translation(-0.6, -0.3, 0.4),
            Pose::translation(0.6, -0.3, 0.4),
            seed,
        );
        r.iterations = vec![1500];
        r.samples_per_path = 40;
        r
    }

    fn bits(o: &PlanOutcome) -> Vec<u64> {
        let mut v = Vec::new();
        for c in &o.candidates {
            v.push(c.iterations_run as u64);
            v.push(c.length_m.to_bits());
            v.push(c.min_clearance_m.to_bits());
            for w in &c.waypoints {
                v.push(w.time_s.to_bits());
                v.extend(w.position_m.iter().map(|x| x.to_bits()));
                v.extend(w.orientation.coords.iter().map(|x| x.to_bits()));
            }
        }
        v
    }

    #[test]
    fn degenerate_requests_do_not_panic() {
        let stop = AtomicBool::new(false);
        // Start == goal, a via equal to the start, and a pure rotation.
        let mut r = request(2);
        r.candidates = 2;
        r.goal = Pose::from_parts(
            r.start.translation,
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
        );
        r.vias = vec![r.start];
        let o = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            2,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        for c in &o.candidates {
            assert_eq!(c.status, CandidateStatus::Ok);
            assert_eq!(c.length_m, 0.0);
            assert!(c.duration_s > 0.0);
            let last = c.waypoints.last().unwrap();
            assert!(last.orientation.angle_to(&r.goal.rotation) < 1e-9);
        }
    }

    #[test]
    fn frechet_basics() {
        let a = [Point::new(0.0, 0.0, 0.0), Point::new(1.0, 0.0, 0.0)];
        let b = [Point::new(0.0, 0.1, 0.0), Point::new(1.0, 0.3, 0.0)];
        assert!((discrete_frechet(&a, &b) - 0.3).abs() < 1e-12);
        assert_eq!(discrete_frechet(&a, &a), 0.0);
    }

    #[test]
    fn validation_errors_name_fields() {
        let mut r = request(1);
        r.candidates = 33;
        assert_eq!(
            plan_candidates_with(
                &r,
                &PlanLimits::default(),
                1,
                &AtomicBool::new(false),
                &NoReachability,
                &mut |_| {}
            )
            .unwrap_err()
            .to_string(),
            "candidates: 33 must be in 1..=32"
        );
        let mut r = request(1);
        r.iterations = vec![1, 2];
        assert!(matches!(
            validate(&r, &PlanLimits::default()),
            Err(PlanError::ListLength {
                field: "iterations",
                len: 2,
                ..
            })
        ));
        r.iterations = vec![100_001];
        assert!(matches!(
            validate(&r, &PlanLimits::default()),
            Err(PlanError::Iterations { index: 0, .. })
        ));
        r.iterations = vec![100_000];
        assert!(validate(&r, &PlanLimits::default()).is_ok());
        r.scene.obstacles[2].shape = ObjectShape::Sphere { radius_m: 0.0 };
        assert_eq!(
            validate(&r, &PlanLimits::default())
                .unwrap_err()
                .to_string(),
            "scene.obstacles[2].sphere.radius: must be > 0"
        );
        let mut r = request(1);
        r.vias = vec![Pose::identity(); 17];
        assert!(matches!(
            validate(&r, &PlanLimits::default()),
            Err(PlanError::TooManyVias {
                count: 17,
                limit: 16
            })
        ));
    }

    #[test]
    fn endpoint_statuses_are_results() {
        let stop = AtomicBool::new(false);
        let mut r = request(1);
        r.goal = Pose::translation(0.0, -0.3, 0.4);
        let o = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            1,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        assert!(
            o.candidates
                .iter()
                .all(|c| c.status == CandidateStatus::GoalInCollision)
        );
        assert_eq!(o.candidates[0].blocked_by.as_deref(), Some("a"));
        r.goal = Pose::translation(0.6, -0.3, 1.4);
        let o = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            1,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(o.candidates[0].status, CandidateStatus::OutOfBounds);
        let mut r = request(1);
        r.start = Pose::translation(0.01, -0.3, 0.4);
        let o = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            1,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(o.candidates[0].status, CandidateStatus::StartInCollision);
    }

    #[test]
    fn results_do_not_depend_on_thread_count() {
        let stop = AtomicBool::new(false);
        let mut r = request(11);
        r.candidates = 5;
        r.iterations = vec![4000];
        let mut order1 = Vec::new();
        let o1 = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            1,
            &stop,
            &NoReachability,
            &mut |c| order1.push(c.index),
        )
        .unwrap();
        let mut order3 = Vec::new();
        let o3 = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            3,
            &stop,
            &NoReachability,
            &mut |c| order3.push(c.index),
        )
        .unwrap();
        assert_eq!(order1, vec![0, 1, 2, 3, 4]);
        assert_eq!(order1, order3);
        assert_eq!(bits(&o1), bits(&o3));
        assert!(
            o1.candidates
                .iter()
                .all(|c| c.status == CandidateStatus::Ok)
        );
    }

    #[test]
    fn replacement_tries_run_ahead_without_changing_results() {
        // 300 iterations on the wall gap: primaries often find nothing (no-path reruns) and
        // routes through the one gap resemble each other (diversity tries), so spare threads
        // run tries ahead, guess wrong and get cancelled. None of it may reach a result.
        let stop = AtomicBool::new(false);
        let (mut tries, mut replaced, mut flagged) = (0, 0, 0);
        for seed in 0..4 {
            let mut r = request(seed);
            r.candidates = 8;
            r.iterations = vec![300];
            let plan = |threads| {
                let mut order = Vec::new();
                let o = plan_candidates_with(
                    &r,
                    &PlanLimits::default(),
                    threads,
                    &stop,
                    &NoReachability,
                    &mut |c| order.push(c.index),
                )
                .unwrap();
                assert_eq!(order, (0..8).collect::<Vec<_>>(), "{threads} threads");
                o
            };
            let one = plan(1);
            for threads in [2, 3, 8] {
                let o = plan(threads);
                assert_eq!(bits(&o), bits(&one), "seed {seed}, {threads} threads");
                assert_eq!(o, one, "seed {seed}, {threads} threads");
            }
            for c in &one.candidates {
                tries += c.replacement_tries_run;
                replaced += u32::from(c.replaced_by_try.is_some());
                flagged += u32::from(c.similar_to.is_some());
            }
        }
        assert!(
            tries >= 16 && replaced >= 4 && flagged >= 1,
            "the scene no longer exercises the tries: {tries} tries, {replaced} replaced, \
             {flagged} flagged"
        );
    }

    #[test]
    fn stopped_run_replays_from_reported_counts() {
        let stop = AtomicBool::new(true);
        let mut r = request(4);
        r.candidates = 2;
        let o = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            2,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        assert!(
            o.candidates
                .iter()
                .all(|c| c.stopped && c.iterations_run == 0)
        );
        // A partial stop: replay with the reported counts equals the original.
        let stop = AtomicBool::new(false);
        let mut r = request(4);
        r.candidates = 2;
        r.iterations = vec![700, 900];
        let o = plan_candidates_with(
            &r,
            &PlanLimits::default(),
            2,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        let mut replay = r.clone();
        replay.iterations = o.candidates.iter().map(|c| c.iterations_run).collect();
        replay.replacement_tries = o
            .candidates
            .iter()
            .map(|c| c.replacement_tries_run)
            .collect();
        let o2 = plan_candidates_with(
            &replay,
            &PlanLimits::default(),
            1,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(bits(&o), bits(&o2));
    }
}
