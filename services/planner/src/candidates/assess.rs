//! Arm assessment: whether the arm can follow a candidate's timed tool path from the
//! configuration it starts from, and whether it can stand at the request's endpoints at all.
//! The [`Reachability`] trait keeps the pipeline independent of the robot ([`NoReachability`]
//! skips it); [`ArmReachability`] is the model-backed assessment.
//!
//! Contract (what an executable path is; a candidate is OK only if its path is):
//! - Joints: IK along the path from `start_rad`, each sample warm-started from the previous
//!   solution, in the scene, so near an obstacle the elbow moves along the arm's self-motion
//!   ([`crate::path_ik::solve_path_in`], as SolveIK does). A sample the warm solve cannot
//!   reach, or that needed a random restart, fails the path at that sample: a restart lands on
//!   another branch (a jump the executor cannot follow), and without restarts the joint path
//!   depends on the poses, the scene, the start and the options only, not on the seed, so
//!   SolveIK from the same start in the same scene reproduces it bit for bit.
//! - Turns: no continuous joint strays more than pi beyond the start-to-goal difference
//!   (`max |q_j(s) - q_j(0)| <= |q_j(end) - q_j(0)| + pi`).
//! - Limits: velocities and accelerations (second-order finite differences, as SolveIK)
//!   within `options.velocity_scale` / `acceleration_scale` of the model's limits. When
//!   they are exceeded and the request fixed no duration, the path's times are stretched
//!   uniformly by the factor that fixes them ([`ReachabilityReport::time_scale`], a little over
//!   path IK's `time_scale_factor`); the joint positions do not depend on the times.
//! - Clearance along the motion the executor follows: the simulated arm interpolates each
//!   segment as a cubic Hermite in joint space with the samples' velocities. Each segment is
//!   cut into pieces short enough that the curve stays within [`HERMITE_CHORD_TOLERANCE_M`]
//!   of the pieces' chords (a bound from the cubic's second derivative and the checker's
//!   motion bound), and the chords are checked by conservative advancement keeping that
//!   tolerance as extra clearance ([`ArmChecker::check_path_keeping`]): obstacles by the
//!   scene's margin, protection zones and self pairs by 0. The same configurations must stay
//!   within the joint position limits (a cubic between two samples at a limit can overshoot).
//! - Dense re-solve: the tool path cut into [`DENSE_STEP_M`] pieces (positions linear,
//!   orientations SLERP between waypoints) and solved by path IK from `start_rad` must reach
//!   every pose without a restart and leave every configuration clear: SolveIK given those
//!   poses finds them, whatever its seed.
//! - Endpoints ([`Reachability::endpoint`]): the start is reachable if the warm solve from
//!   `start_rad` reaches it collision-free; otherwise, and for vias and the goal,
//!   [`ENDPOINT_IK_RESTARTS`] solves from configurations drawn uniformly in the limits on the
//!   endpoint's own stream (`seeds::ENDPOINT_IK_BASE + waypoint index`) must find one that
//!   converges collision-free.

use crate::collision::{ArmChecker, ContactWith};
use crate::ik::{IkMethod, IkOptions, IkSolver};
use crate::math::{Point, Pose, Real, pose_from_parts};
use crate::model::RobotModel;
use crate::path_ik::{PathIkOptions, PathIkResult, TimedPose, solve_path_in};
use crate::reach::ReachBound;
use crate::scene::PreparedScene;
use crate::seeds;
use crate::seeds::unit_f64;
use crate::smoothing::TimedPath;

/// Samples of the path-IK prefix probe in [`ArmReachability`].
pub const REACH_PROBE_SAMPLES: usize = 8;
/// Random IK solves that must all fail before an endpoint is unreachable.
pub const ENDPOINT_IK_RESTARTS: u32 = 64;
/// Largest distance (m) between the executor's Hermite motion and the chords checked.
pub const HERMITE_CHORD_TOLERANCE_M: Real = 2e-4;
/// Spacing (m) of the dense re-solve of a path that passed the other checks: SolveIK users
/// densify tool paths to 1 mm (see the module contract).
pub const DENSE_STEP_M: Real = 1e-3;
/// Most pieces a segment is cut into for the Hermite check.
const MAX_HERMITE_PIECES: usize = 64;
/// Extra stretch over path IK's time-scale factor, so rounding cannot leave a limit broken.
const TIME_SCALE_SLACK: Real = 1.0 + 1e-6;

/// Why the arm cannot follow a path (the first failure along it).
#[derive(Debug, Clone, PartialEq)]
pub enum ArmFailureKind {
    /// IK did not reach the sample by a continuous motion from the previous one.
    Unreachable,
    /// A body of the arm touched an object or another body.
    Contact {
        /// The arm's body.
        body: String,
        /// The object id, or the other body's name.
        with: String,
        /// Whether `with` is an object of the scene (not one of the arm's bodies).
        object: bool,
    },
    /// A continuous joint turned more than pi beyond the start-to-goal difference.
    JointTurn {
        /// The joint index.
        joint: usize,
    },
    /// The executor's interpolation between two samples leaves a joint's position limits
    /// (the samples are within them; the cubic between them overshoots).
    PositionLimit {
        /// The joint index.
        joint: usize,
    },
    /// A velocity or acceleration limit is broken and the request fixed the duration.
    Limits {
        /// The stretch of the times that would fix it.
        time_scale_factor: Real,
    },
}

/// The first failure of the arm along a path.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmFailure {
    /// The sample where it happens (for a contact between samples: the segment's first).
    pub sample: u32,
    /// The tool position there (where the search puts a keep-out).
    pub tool_position_m: Point,
    /// What failed.
    pub kind: ArmFailureKind,
}

impl std::fmt::Display for ArmFailure {
    /// One line for an operator: the sample, then what failed there (joints 0-based). For a
    /// contact between two samples, the sample is the first of the two.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self.sample;
        match &self.kind {
            ArmFailureKind::Unreachable => write!(
                f,
                "sample {s}: IK does not reach the pose by a continuous motion from the previous \
                 sample"
            ),
            ArmFailureKind::Contact {
                body,
                with,
                object: true,
            } => write!(
                f,
                "sample {s}: {body} touches object {with} (its margin included)"
            ),
            ArmFailureKind::Contact {
                body,
                with,
                object: false,
            } => write!(f, "sample {s}: {body} touches the arm's own {with}"),
            ArmFailureKind::JointTurn { joint } => write!(
                f,
                "sample {s}: joint {joint} turns more than pi beyond the start-to-goal difference"
            ),
            ArmFailureKind::PositionLimit { joint } => write!(
                f,
                "sample {s}: the executor's motion to the next sample leaves joint {joint}'s \
                 position limits"
            ),
            ArmFailureKind::Limits { time_scale_factor } => write!(
                f,
                "sample {s}: a joint velocity or acceleration limit is broken and the duration is \
                 fixed (stretching it {time_scale_factor:.3}x would meet them)"
            ),
        }
    }
}

/// The first contact along a joint path.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmContact {
    /// The sample (segment start) where it happens.
    pub sample: u32,
    /// The arm's body.
    pub body: String,
    /// The object id, or the other body's name.
    pub with: String,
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
    /// The first contact found.
    pub first_contact: Option<ArmContact>,
    /// Minimum whole-arm clearance along the joint path (m), when computed.
    pub arm_min_clearance_m: Option<Real>,
    /// The first failure of any kind, `None` when the path is executable (or not checked).
    pub failure: Option<ArmFailure>,
    /// The uniform stretch applied to the path's times to meet the limits (1 when none was
    /// needed; 0 when not checked).
    pub time_scale: Real,
    /// The joint path, one configuration per waypoint (rad), when every sample was reached.
    pub joints_rad: Vec<Vec<Real>>,
}

impl ReachabilityReport {
    /// Whether the arm can execute the path: assessed, and no failure.
    pub fn executable(&self) -> bool {
        self.checked && self.failure.is_none()
    }
}

/// The longest approach move on any joint (rad): how far Execute moves the arm from where it
/// stands to a trajectory's first point before running it. A plan whose first configuration is
/// farther than this from the start joints cannot be executed from there.
pub const MAX_APPROACH_RAD: Real = 0.5;

/// Where the plan starts relative to where the arm stands: the start pose against the tool at
/// the start joints, and the plan's first configuration (the start pose solved warm from the
/// start joints, as every candidate's first sample is) against the start joints.
#[derive(Debug, Clone, PartialEq)]
pub struct StartOffset {
    /// Distance (m) between the start pose's position and the tool's at the start joints.
    pub tool_position_m: Real,
    /// Angle (rad) between the start pose's orientation and the tool's at the start joints.
    pub tool_rotation_rad: Real,
    /// Whether the warm solve from the start joints reached the start pose at all (without a
    /// restart); when not, there is no first configuration and the approach fields are 0.
    pub reached: bool,
    /// The largest joint move (rad) from the start joints to the first configuration.
    pub approach_rad: Real,
    /// The joint of `approach_rad`.
    pub approach_joint: usize,
    /// What the arm touches first on the straight joint-space move there (the approach
    /// Execute makes), if anything.
    pub approach_contact: Option<String>,
}

impl StartOffset {
    /// Whether Execute can move the arm from the start joints to the plan's first
    /// configuration: it exists, within [`MAX_APPROACH_RAD`] on every joint and clear on the
    /// way.
    pub fn approachable(&self) -> bool {
        self.reached && self.approach_rad <= MAX_APPROACH_RAD && self.approach_contact.is_none()
    }
}

/// Why an endpoint (start, via or goal) has no configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct EndpointFailure {
    /// The object the best converged configuration touched, if any converged.
    pub blocked_by: Option<String>,
}

/// Assesses timed tool paths and endpoints for the arm. The pipeline knows nothing of the
/// robot; [`ArmReachability`] is the model-backed implementation.
pub trait Reachability: Sync {
    /// Assesses `path` in `scene`; `seed` is the request's seed; `fixed_duration` forbids
    /// stretching the times.
    fn assess(
        &self,
        scene: &PreparedScene,
        path: &TimedPath,
        seed: u64,
        fixed_duration: bool,
    ) -> ReachabilityReport;

    /// What the arm steering of the search needs ([`crate::rrt::arm`]), when this
    /// implementation models an arm; `None`: the tool point plans alone.
    fn steer(&self) -> Option<SteerSource<'_>> {
        None
    }

    /// Whether the arm can stand at `pose`, waypoint `index` of the request (0 = the start),
    /// collision-free in `scene`; `None` when it can (or this implementation does not tell).
    fn endpoint(
        &self,
        _scene: &PreparedScene,
        _index: usize,
        _pose: &Pose,
        _seed: u64,
    ) -> Option<EndpointFailure> {
        None
    }

    /// Where the plan starts relative to the start joints (see [`StartOffset`]); `None` when
    /// this implementation has no arm.
    fn start_offset(&self, _scene: &PreparedScene, _start: &Pose) -> Option<StartOffset> {
        None
    }
}

/// The robot, start joints and IK options the search steers the arm with.
#[derive(Debug, Clone, Copy)]
pub struct SteerSource<'a> {
    /// The robot.
    pub model: &'a RobotModel,
    /// The joints the plan starts from (rad).
    pub start_rad: &'a [Real],
    /// Path IK's options (the same tolerances the assessment uses).
    pub options: &'a PathIkOptions,
}

/// Skips reachability (`checked` is false).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoReachability;

impl Reachability for NoReachability {
    fn assess(&self, _: &PreparedScene, _: &TimedPath, _: u64, _: bool) -> ReachabilityReport {
        ReachabilityReport::default()
    }
}

/// The model-backed [`Reachability`] (see the module contract).
#[derive(Debug, Clone)]
pub struct ArmReachability<'m> {
    /// The robot.
    pub model: &'m RobotModel,
    /// Joint positions the arm starts from.
    pub start_rad: Vec<Real>,
    /// Path IK options (their velocity and acceleration scales are the execution fraction).
    pub options: PathIkOptions,
}

fn body_name(model: &RobotModel, b: usize) -> String {
    model
        .collision_bodies()
        .get(b)
        .map_or_else(String::new, |b| b.name.clone())
}

/// What a body touched, by name (the object's id or the other body's name), and whether it is
/// an object of the scene.
fn contact_with(model: &RobotModel, scene: &PreparedScene, with: ContactWith) -> (String, bool) {
    match with {
        ContactWith::Object(k) => (scene.object_id(k).unwrap_or_default().to_owned(), true),
        ContactWith::Body(j) => (body_name(model, j), false),
    }
}

impl ArmReachability<'_> {
    /// Every candidate's first configuration: `start` solved by path IK from the start joints
    /// as its first sample (path IK warm-starts sample by sample, so a one-sample path solves
    /// exactly as the first sample of any longer one). `None` if that needs a restart or fails.
    fn first_configuration(&self, scene: &PreparedScene, start: &Pose) -> Option<Vec<Real>> {
        let first = [TimedPose {
            time_s: 0.0,
            base_from_tool: *start,
        }];
        let solved = solve_path_in(
            self.model,
            Some(scene),
            &first,
            &self.start_rad,
            &self.options,
            0,
        )
        .ok()?;
        if Self::first_discontinuity(&solved).is_some() {
            return None;
        }
        solved.joints_rad.into_iter().next()
    }

    fn unreachable_at(&self, path: &TimedPath, sample: usize) -> ReachabilityReport {
        ReachabilityReport {
            checked: true,
            first_unreachable_sample: Some(sample as u32),
            failure: Some(ArmFailure {
                sample: sample as u32,
                tool_position_m: tool_at(path, sample),
                kind: ArmFailureKind::Unreachable,
            }),
            ..ReachabilityReport::default()
        }
    }

    /// The first sample that is unreachable or needed a restart.
    fn first_discontinuity(r: &PathIkResult) -> Option<usize> {
        r.unreachable.iter().chain(&r.restarted).copied().min()
    }
}

fn tool_at(path: &TimedPath, sample: usize) -> Point {
    path.waypoints
        .get(sample)
        .or(path.waypoints.last())
        .map_or_else(Point::origin, |w| w.position_m)
}

/// The executor's Hermite motion between samples as chords (see the module contract): the
/// configurations to check, for each the index of the sample whose segment it lies on, and
/// the clearance the chords must keep: [`HERMITE_CHORD_TOLERANCE_M`], or more where a
/// segment would need more than [`MAX_HERMITE_PIECES`] pieces to stay within it.
fn hermite_pieces(
    checker: &ArmChecker<'_>,
    times_s: &[Real],
    q: &[Vec<Real>],
    v: &[Vec<Real>],
) -> (Vec<Vec<Real>>, Vec<usize>, Real) {
    let n = q.first().map_or(0, Vec::len);
    let mut out = Vec::with_capacity(q.len() * 2);
    let mut segment = Vec::with_capacity(q.len() * 2);
    let Some(first) = q.first() else {
        return (out, segment, HERMITE_CHORD_TOLERANCE_M);
    };
    out.push(first.clone());
    segment.push(0);
    let mut dev = vec![0.0; n];
    let mut tolerance_m = HERMITE_CHORD_TOLERANCE_M;
    for i in 0..q.len().saturating_sub(1) {
        let h = times_s[i + 1] - times_s[i];
        let (q0, q1, v0, v1) = (&q[i], &q[i + 1], &v[i], &v[i + 1]);
        // p''(s) is linear in s: its largest magnitude is at an end. A piece of length 1/m
        // in s stays within max|p''| / (8 m^2) of its chord.
        for j in 0..n {
            let d0 = -6.0 * q0[j] - 4.0 * h * v0[j] + 6.0 * q1[j] - 2.0 * h * v1[j];
            let d1 = 6.0 * q0[j] + 2.0 * h * v0[j] - 6.0 * q1[j] + 4.0 * h * v1[j];
            dev[j] = d0.abs().max(d1.abs()) / 8.0;
        }
        let bound_m = checker.motion_bound_m(&dev);
        let mut m = 1usize;
        while m < MAX_HERMITE_PIECES && bound_m / (m * m) as Real > HERMITE_CHORD_TOLERANCE_M {
            m += 1;
        }
        // A segment that needs more pieces than the cap keeps its own bound as clearance.
        tolerance_m = tolerance_m.max(bound_m / (m * m) as Real);
        for k in 1..=m {
            if k == m {
                out.push(q1.clone());
            } else {
                let s = k as Real / m as Real;
                let (s2, s3) = (s * s, s * s * s);
                let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
                let h10 = s3 - 2.0 * s2 + s;
                let h01 = -2.0 * s3 + 3.0 * s2;
                let h11 = s3 - s2;
                out.push(
                    (0..n)
                        .map(|j| h00 * q0[j] + h10 * h * v0[j] + h01 * q1[j] + h11 * h * v1[j])
                        .collect(),
                );
            }
            segment.push(i);
        }
    }
    (out, segment, tolerance_m)
}

/// The first configuration (and its joint) outside a joint's position limits, the bare URDF
/// limits the arm enforces.
fn first_past_limits(model: &RobotModel, configs: &[Vec<Real>]) -> Option<(usize, usize)> {
    configs.iter().enumerate().find_map(|(k, q)| {
        q.iter()
            .zip(model.joints())
            .position(|(&v, j)| {
                let (lo, hi) = j.bounds_rad();
                !(lo..=hi).contains(&v)
            })
            .map(|joint| (k, joint))
    })
}

impl ArmReachability<'_> {
    /// The dense re-solve of the module contract: the tool path between waypoints cut into
    /// [`DENSE_STEP_M`] pieces (positions linear, orientations SLERP), solved by path IK from
    /// the start joints as SolveIK would solve those poses, every configuration point-checked.
    /// A 7-joint arm warm-started at another spacing drifts along its redundancy, so the
    /// waypoints' joint path being clear does not make this one clear. A sample that needed a
    /// restart fails as unreachable, as in the module contract. Returns the waypoint segment of
    /// the first failure and what failed.
    fn dense_failure(
        &self,
        scene: &PreparedScene,
        path: &TimedPath,
        seed: u64,
        checker: &mut ArmChecker<'_>,
    ) -> Option<(u32, ArmFailureKind)> {
        let w = &path.waypoints;
        let first = w.first()?;
        let mut dense = vec![TimedPose::from(first)];
        let mut segment = vec![0u32];
        for (i, pair) in w.windows(2).enumerate() {
            let (a, b) = (&pair[0], &pair[1]);
            let pieces = ((b.position_m - a.position_m).norm() / DENSE_STEP_M)
                .ceil()
                .max(1.0) as usize;
            for k in 1..=pieces {
                let s = k as Real / pieces as Real;
                dense.push(TimedPose {
                    time_s: a.time_s + (b.time_s - a.time_s) * s,
                    base_from_tool: pose_from_parts(
                        a.position_m.coords + (b.position_m - a.position_m) * s,
                        a.orientation.slerp(&b.orientation, s),
                    ),
                });
                segment.push(i as u32);
            }
        }
        let solved = solve_path_in(
            self.model,
            Some(scene),
            &dense,
            &self.start_rad,
            &self.options,
            seed,
        )
        .ok()?;
        // A restart is a jump to another branch, as in the waypoints' own solve: SolveIK from
        // another seed lands elsewhere, so the path fails there too.
        if let Some(k) = Self::first_discontinuity(&solved) {
            return Some((segment[k], ArmFailureKind::Unreachable));
        }
        for (k, q) in solved.joints_rad.iter().enumerate() {
            if let Some(c) = checker.check(scene, q) {
                let body = body_name(self.model, c.body);
                let (with, object) = contact_with(self.model, scene, c.with);
                return Some((segment[k], ArmFailureKind::Contact { body, with, object }));
            }
        }
        None
    }
}

impl Reachability for ArmReachability<'_> {
    fn steer(&self) -> Option<SteerSource<'_>> {
        Some(SteerSource {
            model: self.model,
            start_rad: &self.start_rad,
            options: &self.options,
        })
    }

    fn assess(
        &self,
        scene: &PreparedScene,
        path: &TimedPath,
        seed: u64,
        fixed_duration: bool,
    ) -> ReachabilityReport {
        let mut poses: Vec<TimedPose> = path.waypoints.iter().map(TimedPose::from).collect();
        // Path IK warm-starts sample by sample, so a prefix solves exactly as in the full run:
        // probe the first sample, then a short prefix, which settles paths that start out of
        // reach cheaply.
        for probe in [1, REACH_PROBE_SAMPLES] {
            if probe < poses.len()
                && let Ok(r) = solve_path_in(
                    self.model,
                    Some(scene),
                    &poses[..probe],
                    &self.start_rad,
                    &self.options,
                    seed,
                )
                && let Some(first) = Self::first_discontinuity(&r)
            {
                return self.unreachable_at(path, first);
            }
        }
        let solved = solve_path_in(
            self.model,
            Some(scene),
            &poses,
            &self.start_rad,
            &self.options,
            seed,
        );
        let mut solved = match solved {
            Ok(r) => r,
            // Our own waypoints are finite and strictly timed; an error here means the start
            // configuration is unusable, so nothing is reachable from it.
            Err(_) => return self.unreachable_at(path, 0),
        };
        if let Some(first) = Self::first_discontinuity(&solved) {
            return self.unreachable_at(path, first);
        }
        let mut report = ReachabilityReport {
            checked: true,
            time_scale: 1.0,
            ..ReachabilityReport::default()
        };
        // Continuous joints: no detour of more than pi beyond what the move needs.
        if let (Some(q0), Some(qn)) = (solved.joints_rad.first(), solved.joints_rad.last()) {
            for (j, joint) in self.model.joints().iter().enumerate() {
                if !joint.is_continuous() {
                    continue;
                }
                let allowed = (qn[j] - q0[j]).abs() + std::f64::consts::PI;
                if let Some(s) = solved
                    .joints_rad
                    .iter()
                    .position(|q| (q[j] - q0[j]).abs() > allowed)
                {
                    report.failure = Some(ArmFailure {
                        sample: s as u32,
                        tool_position_m: tool_at(path, s),
                        kind: ArmFailureKind::JointTurn { joint: j },
                    });
                    report.joints_rad = solved.joints_rad;
                    return report;
                }
            }
        }
        if solved.time_scale_factor > 1.0 {
            if fixed_duration {
                let first = solved.limit_violations.first().map_or(0, |v| v.sample);
                report.failure = Some(ArmFailure {
                    sample: first as u32,
                    tool_position_m: tool_at(path, first),
                    kind: ArmFailureKind::Limits {
                        time_scale_factor: solved.time_scale_factor,
                    },
                });
                report.joints_rad = solved.joints_rad;
                return report;
            }
            // Stretch the times; positions stay, velocities scale by 1/f, accelerations 1/f^2.
            let f = solved.time_scale_factor * TIME_SCALE_SLACK;
            for p in &mut poses {
                p.time_s *= f;
            }
            report.time_scale = f;
            for v in solved.velocities_rad_s.iter_mut().flatten() {
                *v /= f;
            }
        }
        let times: Vec<Real> = poses.iter().map(|p| p.time_s).collect();
        let mut checker = ArmChecker::new(self.model);
        let (configs, segment, tolerance_m) = hermite_pieces(
            &checker,
            &times,
            &solved.joints_rad,
            &solved.velocities_rad_s,
        );
        let check = checker.check_path_keeping(scene, &configs, tolerance_m);
        report.arm_min_clearance_m = Some(check.min_clearance_m);
        report.arm_clear = check.first_contact.is_none();
        if let Some(c) = check.first_contact {
            let sample = segment.get(c.sample).copied().unwrap_or(0);
            let body = body_name(self.model, c.contact.body);
            let (with, object) = contact_with(self.model, scene, c.contact.with);
            report.first_contact = Some(ArmContact {
                sample: sample as u32,
                body: body.clone(),
                with: with.clone(),
            });
            report.failure = Some(ArmFailure {
                sample: sample as u32,
                tool_position_m: tool_at(path, sample),
                kind: ArmFailureKind::Contact { body, with, object },
            });
        }
        if report.failure.is_none()
            && let Some((k, joint)) = first_past_limits(self.model, &configs)
        {
            let sample = segment.get(k).copied().unwrap_or(0);
            report.failure = Some(ArmFailure {
                sample: sample as u32,
                tool_position_m: tool_at(path, sample),
                kind: ArmFailureKind::PositionLimit { joint },
            });
        }
        if report.failure.is_none()
            && let Some((sample, failure)) = self.dense_failure(scene, path, seed, &mut checker)
        {
            report.arm_clear = !matches!(failure, ArmFailureKind::Contact { .. });
            if let ArmFailureKind::Contact { body, with, .. } = &failure {
                report.first_contact = Some(ArmContact {
                    sample,
                    body: body.clone(),
                    with: with.clone(),
                });
            } else {
                report.first_unreachable_sample = Some(sample);
            }
            report.failure = Some(ArmFailure {
                sample,
                tool_position_m: tool_at(path, sample as usize),
                kind: failure,
            });
        }
        report.joints_rad = solved.joints_rad;
        report
    }

    fn start_offset(&self, scene: &PreparedScene, start: &Pose) -> Option<StartOffset> {
        let at_start = self.model.tool_pose(&self.start_rad);
        let tool_position_m = (start.translation.vector - at_start.translation.vector).norm();
        let tool_rotation_rad = start.rotation.angle_to(&at_start.rotation);
        let Some(first) = self.first_configuration(scene, start) else {
            return Some(StartOffset {
                tool_position_m,
                tool_rotation_rad,
                reached: false,
                approach_rad: 0.0,
                approach_joint: 0,
                approach_contact: None,
            });
        };
        let (approach_joint, approach_rad) = first
            .iter()
            .zip(&self.start_rad)
            .map(|(a, b)| (a - b).abs())
            .enumerate()
            .fold(
                (0, 0.0),
                |best, (j, d)| if d > best.1 { (j, d) } else { best },
            );
        let mut checker = ArmChecker::new(self.model);
        let path = [self.start_rad.clone(), first];
        let approach_contact = checker
            .check_path(scene, &path)
            .first_contact
            .map(|c| contact_with(self.model, scene, c.contact.with).0);
        Some(StartOffset {
            tool_position_m,
            tool_rotation_rad,
            reached: true,
            approach_rad,
            approach_joint,
            approach_contact,
        })
    }

    fn endpoint(
        &self,
        scene: &PreparedScene,
        index: usize,
        pose: &Pose,
        seed: u64,
    ) -> Option<EndpointFailure> {
        // A pose beyond the arm's reach is refused by every restart, at their whole budget.
        let (tp, tr) = (
            self.options.ik.position_tolerance_m,
            self.options.ik.orientation_tolerance_rad,
        );
        if ReachBound::new(self.model).is_some_and(|reach| reach.excludes(pose, tp, tr)) {
            return Some(EndpointFailure { blocked_by: None });
        }
        let mut checker = ArmChecker::new(self.model);
        let mut blocked_by = None;
        let mut clear = |q: &[Real], blocked_by: &mut Option<String>| -> bool {
            match checker.check(scene, q) {
                None => true,
                Some(c) => {
                    if blocked_by.is_none() {
                        *blocked_by = Some(contact_with(self.model, scene, c.with).0);
                    }
                    false
                }
            }
        };
        if index == 0 {
            let warm = IkOptions {
                max_iterations: self.options.warm_iterations,
                max_restarts: 0,
                method: IkMethod::Lm,
                seed_rad: None,
                ..self.options.ik.clone()
            };
            if let Ok(mut solver) = IkSolver::new(self.model, warm)
                && let Ok(s) = solver.solve_from(pose, &self.start_rad, seed)
                && s.converged
                && clear(&s.joints_rad, &mut blocked_by)
            {
                return None;
            }
        }
        let options = IkOptions {
            max_restarts: 0,
            seed_rad: None,
            ..self.options.ik.clone()
        };
        let Ok(mut solver) = IkSolver::new(self.model, options) else {
            return Some(EndpointFailure { blocked_by });
        };
        let mut rng = seeds::rng(seed, seeds::ENDPOINT_IK_BASE + index as u64);
        let mut q = vec![0.0; self.model.dof()];
        for _ in 0..ENDPOINT_IK_RESTARTS {
            for (qi, j) in q.iter_mut().zip(self.model.joints()) {
                let (lo, hi) = j.usable_bounds_rad();
                let (lo, hi) = (lo.max(-std::f64::consts::PI), hi.min(std::f64::consts::PI));
                *qi = lo + (hi - lo) * unit_f64(&mut rng);
            }
            if let Ok(s) = solver.solve_from(pose, &q, seed)
                && s.converged
                && clear(&s.joints_rad, &mut blocked_by)
            {
                return None;
            }
        }
        Some(EndpointFailure { blocked_by })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each failure reads as the sample and what failed there, naming the body and what it
    /// touched, or the joint.
    #[test]
    fn a_failure_says_where_and_what() {
        let at = |kind| ArmFailure {
            sample: 12,
            tool_position_m: Point::origin(),
            kind,
        };
        let texts: Vec<String> = [
            ArmFailureKind::Unreachable,
            ArmFailureKind::Contact {
                body: "forearm_link".into(),
                with: "post".into(),
                object: true,
            },
            ArmFailureKind::Contact {
                body: "robotiq_2f_85_box".into(),
                with: "half_arm_1_link".into(),
                object: false,
            },
            ArmFailureKind::JointTurn { joint: 0 },
            ArmFailureKind::PositionLimit { joint: 3 },
            ArmFailureKind::Limits {
                time_scale_factor: 1.25,
            },
        ]
        .into_iter()
        .map(|k| at(k).to_string())
        .collect();
        assert!(
            texts.iter().all(|t| t.starts_with("sample 12: ")),
            "{texts:?}"
        );
        assert!(texts[0].contains("does not reach"));
        assert_eq!(
            texts[1],
            "sample 12: forearm_link touches object post (its margin included)"
        );
        assert_eq!(
            texts[2],
            "sample 12: robotiq_2f_85_box touches the arm's own half_arm_1_link"
        );
        assert!(texts[3].contains("joint 0 turns"));
        assert!(texts[4].contains("joint 3's position limits"));
        assert!(texts[5].contains("1.250x"));
    }

    #[test]
    fn a_cubic_overshooting_a_limit_is_found_between_samples_within_it() {
        let model = RobotModel::gen3_robotiq_2f85();
        let checker = ArmChecker::new(&model);
        // Joint 2 (index 1, limited) held at its upper limit at both samples, with velocity
        // into the limit at the first: the cubic between them passes beyond it.
        let (_, hi) = model.joints()[1].bounds_rad();
        let mut q0 = model.home_rad().to_vec();
        q0[1] = hi;
        let q1 = q0.clone();
        let mut v0 = vec![0.0; 7];
        v0[1] = 0.5;
        let v1 = vec![0.0; 7];
        let (configs, segment, _) =
            hermite_pieces(&checker, &[0.0, 1.0], &[q0.clone(), q1], &[v0, v1]);
        assert!(first_past_limits(&model, &[q0.clone()]).is_none());
        let (k, joint) = first_past_limits(&model, &configs).expect("the overshoot");
        assert_eq!(joint, 1);
        assert_eq!(segment[k], 0);
    }

    #[test]
    fn a_segment_past_the_piece_cap_keeps_its_own_bound_as_clearance() {
        let model = RobotModel::gen3_robotiq_2f85();
        let checker = ArmChecker::new(&model);
        let q0 = model.home_rad().to_vec();
        let q1 = q0.clone();
        // A small loop: within the cap, the chords stay within the default tolerance.
        let small = vec![0.01; 7];
        let (_, _, tolerance_m) = hermite_pieces(
            &checker,
            &[0.0, 1.0],
            &[q0.clone(), q1.clone()],
            &[small.clone(), small],
        );
        assert_eq!(tolerance_m, HERMITE_CHORD_TOLERANCE_M);
        // A wild one: 64 pieces are not enough, so the clearance kept grows to the bound.
        let wild = vec![50.0; 7];
        let (configs, _, tolerance_m) =
            hermite_pieces(&checker, &[0.0, 1.0], &[q0, q1], &[wild.clone(), wild]);
        assert_eq!(configs.len(), MAX_HERMITE_PIECES + 1);
        assert!(tolerance_m > HERMITE_CHORD_TOLERANCE_M);
    }

    #[test]
    fn an_endpoint_beyond_reach_fails_without_naming_a_blocker_and_one_within_passes() {
        let model = RobotModel::gen3_robotiq_2f85();
        // A box far from everything the arm can reach: the scene cannot block it.
        let scene = crate::test_util::box_scene(
            Point::new(-1.4, -1.4, 1.4),
            crate::math::Vec3::repeat(0.05),
        );
        let reach = ArmReachability {
            model: &model,
            start_rad: model.home_rad().to_vec(),
            options: PathIkOptions::default(),
        };
        let home_tool = model.tool_pose(model.home_rad());
        assert!(reach.endpoint(&scene, 2, &home_tool, 5).is_none());
        let mut far = home_tool;
        far.translation.vector.x += 1.2;
        let failure = reach
            .endpoint(&scene, 2, &far, 5)
            .expect("1.2 m beyond home");
        assert_eq!(failure.blocked_by, None);
    }
}
