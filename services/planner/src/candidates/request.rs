//! The planning request in domain types, its limits and tuning, and its validation: every
//! refusal is a [`PlanError`] naming the request's field, and a valid request has its
//! per-candidate budgets resolved ([`Resolved`]).

use crate::math::{Pose, Real};
use crate::rrt::RrtConfig;
use crate::scene::{DEFAULT_MAX_OBJECTS, Scene, SceneError, SceneField};
use crate::smoothing::{SmoothingConfig, ToolLimits};

/// Default number of candidates.
pub const DEFAULT_CANDIDATES: u32 = 4;
/// Default RRT* iterations per candidate, the server's too (its `limits.default_iterations`).
/// The arm steers the search (every tree edge is followed by the arm, IK and whole-arm checks
/// included), so an iteration costs about a hundred times a tool-point one: 300 is where the
/// Gen3 bench cells that have routes reach an OK candidate in nearly every plan (the planner's
/// `cells` bench), at tens to hundreds of milliseconds a plan on 2 cores.
pub const DEFAULT_ITERATIONS: u32 = 300;
/// Default uniform-time waypoints per path.
pub const DEFAULT_SAMPLES_PER_PATH: u32 = 100;

/// Request limits (ARCHITECTURE.md, "Limits").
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
    /// Fraction of the joint velocity and acceleration limits the executed motion may use, in
    /// (0, 1] (the server's execution speed fraction): candidates are timed to meet the limits
    /// scaled by it.
    pub joint_limit_fraction: Real,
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
            joint_limit_fraction: 1.0,
            tuning: PlanTuning::default(),
        }
    }
}

/// The request field a [`PlanError`] is about, in the request's own terms: the server maps it
/// to its wire path, no string parsing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanField {
    /// A field of the scene.
    Scene(SceneField),
    /// `candidates`.
    Candidates,
    /// The per-candidate iteration budgets, or entry `i` of them.
    Iterations(Option<usize>),
    /// The per-candidate replacement tries, or entry `i` of them.
    ReplacementTries(Option<usize>),
    /// The vias, or via `i`.
    Vias(Option<usize>),
    /// `samples_per_path`.
    SamplesPerPath,
    /// A scalar parameter, by its request field name (`step_m`, `goal_bias`, `duration_s`,
    /// `tool_clearance_m`, `joint_limit_fraction`).
    Parameter(&'static str),
    /// The start pose.
    Start,
    /// The goal pose.
    Goal,
    /// `start_joints_rad`.
    StartJoints,
}

impl std::fmt::Display for PlanField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |f: &mut std::fmt::Formatter<'_>, name: &str, index: &Option<usize>| match index
        {
            Some(i) => write!(f, "{name}[{i}]"),
            None => f.write_str(name),
        };
        match self {
            PlanField::Scene(field) => write!(f, "scene.{field}"),
            PlanField::Candidates => f.write_str("candidates"),
            PlanField::Iterations(i) => list(f, "iterations", i),
            PlanField::ReplacementTries(i) => list(f, "replacement_tries", i),
            PlanField::Vias(i) => list(f, "vias", i),
            PlanField::SamplesPerPath => f.write_str("samples_per_path"),
            PlanField::Parameter(name) => f.write_str(name),
            PlanField::Start => f.write_str("start"),
            PlanField::Goal => f.write_str("goal"),
            PlanField::StartJoints => f.write_str("start_joints_rad"),
        }
    }
}

/// Why a request was refused: a [`PlanField`] and the rule it broke ([`PlanError::field`],
/// [`PlanError::rule`]); `Display` is the two, `field: rule`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {}", self.field(), self.rule())]
pub enum PlanError {
    /// The scene is invalid.
    Scene(#[from] SceneError),
    /// `candidates` outside 1..=limit.
    Candidates {
        /// What arrived.
        value: u32,
        /// The limit.
        limit: u32,
    },
    /// A per-candidate list has the wrong length.
    ListLength {
        /// Which list.
        field: PerCandidate,
        /// Its length.
        len: usize,
        /// The number of candidates.
        candidates: u32,
    },
    /// An iteration budget is over the limit.
    Iterations {
        /// Entry index.
        index: usize,
        /// Value.
        value: u32,
        /// Limit.
        limit: u32,
    },
    /// A replacement-tries entry is over the limit.
    ReplacementTries {
        /// Entry index.
        index: usize,
        /// Value.
        value: u32,
        /// Limit.
        limit: u32,
    },
    /// Too many vias.
    TooManyVias {
        /// How many arrived.
        count: usize,
        /// The limit.
        limit: usize,
    },
    /// `samples_per_path` outside 2..=limit.
    Samples {
        /// Value.
        value: u32,
        /// Limit.
        limit: u32,
    },
    /// A scalar parameter is out of range or not finite.
    Parameter {
        /// The field (`step_m`, `goal_bias`, `duration_s`).
        field: &'static str,
        /// Value.
        value: Real,
        /// The rule (`must be > 0`, `must be in [0, 1]`).
        rule: &'static str,
    },
    /// A pose has a non-finite component.
    Pose {
        /// `start`, `goal` or `vias[i]`.
        field: PlanField,
    },
    /// `start_joints_rad` has the wrong length or a non-finite value.
    StartJoints {
        /// What is wrong.
        reason: String,
    },
}

/// The per-candidate lists of a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PerCandidate {
    /// `iterations`.
    Iterations,
    /// `replacement_tries`.
    ReplacementTries,
}

impl PlanError {
    /// The field at fault.
    pub fn field(&self) -> PlanField {
        match self {
            PlanError::Scene(e) => PlanField::Scene(e.field()),
            PlanError::Candidates { .. } => PlanField::Candidates,
            PlanError::ListLength {
                field: PerCandidate::Iterations,
                ..
            } => PlanField::Iterations(None),
            PlanError::ListLength {
                field: PerCandidate::ReplacementTries,
                ..
            } => PlanField::ReplacementTries(None),
            PlanError::Iterations { index, .. } => PlanField::Iterations(Some(*index)),
            PlanError::ReplacementTries { index, .. } => PlanField::ReplacementTries(Some(*index)),
            PlanError::TooManyVias { .. } => PlanField::Vias(None),
            PlanError::Samples { .. } => PlanField::SamplesPerPath,
            PlanError::Parameter { field, .. } => PlanField::Parameter(field),
            PlanError::Pose { field } => *field,
            PlanError::StartJoints { .. } => PlanField::StartJoints,
        }
    }

    /// The rule it broke, as the client reads it.
    pub fn rule(&self) -> String {
        use crate::limit::{at_least, at_most};
        match self {
            PlanError::Scene(e) => e.rule(),
            PlanError::Candidates { value: 0, .. } => at_least(1, 0),
            PlanError::Candidates { value, limit } => at_most(limit, value),
            PlanError::ListLength {
                len, candidates, ..
            } => format!("must have 0, 1 or {candidates} entries (one per candidate), got {len}"),
            PlanError::Iterations { value, limit, .. }
            | PlanError::ReplacementTries { value, limit, .. } => at_most(limit, value),
            PlanError::TooManyVias { count, limit } => at_most(limit, count),
            PlanError::Samples { value, .. } if *value < 2 => at_least(2, value),
            PlanError::Samples { value, limit } => at_most(limit, value),
            PlanError::Parameter { value, rule, .. } => format!("{value} {rule}"),
            PlanError::Pose { .. } => "must be finite".to_owned(),
            PlanError::StartJoints { reason } => reason.clone(),
        }
    }
}

fn per_candidate(
    list: &[u32],
    n: u32,
    default: u32,
    field: PerCandidate,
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
pub(super) struct Resolved {
    pub(super) iterations: Vec<u32>,
    pub(super) tries: Vec<u32>,
    /// The limit on a candidate's iterations, which a grown rerun does not pass either.
    pub(super) max_iterations: u32,
}

pub(super) fn validate(request: &PlanRequest, limits: &PlanLimits) -> Result<Resolved, PlanError> {
    request.scene.validate(limits.max_objects)?;
    let n = request.candidates;
    if n == 0 || n > limits.max_candidates {
        return Err(PlanError::Candidates {
            value: n,
            limit: limits.max_candidates,
        });
    }
    let iterations = per_candidate(
        &request.iterations,
        n,
        DEFAULT_ITERATIONS,
        PerCandidate::Iterations,
    )?;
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
        PerCandidate::ReplacementTries,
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
    if !(request.joint_limit_fraction > 0.0 && request.joint_limit_fraction <= 1.0) {
        return Err(PlanError::Parameter {
            field: "joint_limit_fraction",
            value: request.joint_limit_fraction,
            rule: "must be in (0, 1]",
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
            field: PlanField::Start,
        });
    }
    if !pose_finite(&request.goal) {
        return Err(PlanError::Pose {
            field: PlanField::Goal,
        });
    }
    if let Some(i) = request.vias.iter().position(|p| !pose_finite(p)) {
        return Err(PlanError::Pose {
            field: PlanField::Vias(Some(i)),
        });
    }
    if let Some(q) = &request.start_joints_rad
        && q.iter().any(|v| !v.is_finite())
    {
        return Err(PlanError::StartJoints {
            reason: "must be finite".into(),
        });
    }
    Ok(Resolved {
        iterations,
        tries,
        max_iterations: limits.max_iterations,
    })
}
