//! Execute's checks before anything is sent to the robot, and the approach move. Pure functions
//! of the robot model, the scene and the trajectory.
//!
//! - Limits ([`check_limits`]): times start at >= 0 and increase; every position stays within
//!   its joint's usable bounds (the limits moved [`holoplan_planner::model::POSITION_MARGIN_RAD`]
//!   inwards, as the planner's IK keeps them); every given velocity and acceleration, and every
//!   segment's average velocity (what the robot's own validation looks at), is within the
//!   joint's limit (up to a relative [`LIMIT_TOLERANCE`] for rounding). Accelerations are
//!   the trajectory's own when it carries them, otherwise estimated from the velocities.
//! - Collision ([`check_collision`]): the whole arm along the joint path, linearly interpolated
//!   between points, against the scene's obstacles (with their margin) and protection zones,
//!   and against itself (`ArmChecker::check_path`, which misses nothing between points).
//! - Start ([`start_offset`]): the largest per-joint distance between two configurations,
//!   continuous joints compared modulo 2π (the robot measures them in (-π, π], trajectories
//!   unwrap them).
//! - Approach ([`approach`]): a straight joint-space move from the measured joints to a
//!   trajectory's first point, on the cosine time law, as slow as [`APPROACH_LIMIT_FRACTION`]
//!   of the velocity and acceleration limits requires; it ends exactly at the first point. Its
//!   limits ([`check_approach_limits`]) let a joint start from where the arm stands when that
//!   is inside the margin (never past the bare limit): the move only leaves it.

use std::f64::consts::PI;

use holoplan_math::wrap_pi;
use holoplan_planner::{
    collision::{ArmChecker, ContactWith},
    model::RobotModel,
    scene::PreparedScene,
    timing,
};
use holoplan_proto::pb;

/// Relative slack on velocity and acceleration limits, for rounding only.
pub(crate) const LIMIT_TOLERANCE: f64 = 1e-9;
/// The stale-plan guard: how far (per joint) the robot may be from a trajectory's first point.
pub(crate) const START_TOLERANCE_RAD: f64 = 0.01;
/// The longest approach move on any joint, rad: beyond it the operator must plan from where
/// the robot is (the approach is not previewed). The planner's, so that a plan's start offset
/// (`approach_rad`) is judged by the same bound.
pub(crate) use holoplan_planner::candidates::MAX_APPROACH_RAD;
/// Fraction of the velocity and acceleration limits an approach move uses.
pub(crate) const APPROACH_LIMIT_FRACTION: f64 = 0.5;
/// The shortest approach move, s.
pub(crate) const MIN_APPROACH_DURATION_S: f64 = 0.2;
/// Time between the points of an approach move, at most, s.
pub(crate) const APPROACH_SAMPLE_PERIOD_S: f64 = 0.02;
/// How many limit violations a refusal lists (the message names the first).
pub(crate) const MAX_REPORTED_VIOLATIONS: usize = 32;

/// Which limit a sample breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LimitKind {
    /// Joint position (with the margin).
    Position,
    /// Joint velocity.
    Velocity,
    /// Joint acceleration.
    Acceleration,
}

impl LimitKind {
    fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Velocity => "velocity",
            Self::Acceleration => "acceleration",
        }
    }

    fn unit(self) -> &'static str {
        match self {
            Self::Position => "rad",
            Self::Velocity => "rad/s",
            Self::Acceleration => "rad/s^2",
        }
    }

    fn wire(self) -> pb::LimitKind {
        match self {
            Self::Position => pb::LimitKind::Position,
            Self::Velocity => pb::LimitKind::Velocity,
            Self::Acceleration => pb::LimitKind::Acceleration,
        }
    }
}

/// One joint of one sample over a limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Violation {
    /// Sample (point) index.
    pub(crate) sample: usize,
    /// Joint index.
    pub(crate) joint: usize,
    /// Which limit.
    pub(crate) kind: LimitKind,
    /// The value (signed).
    pub(crate) value: f64,
    /// The limit it broke (the bound nearest the value for positions, the magnitude otherwise).
    pub(crate) limit: f64,
}

impl Violation {
    /// The wire form (Status details).
    pub(crate) fn to_wire(self) -> pb::LimitViolation {
        pb::LimitViolation {
            sample: u32::try_from(self.sample).unwrap_or(u32::MAX),
            joint: u32::try_from(self.joint).unwrap_or(u32::MAX),
            kind: self.kind.wire() as i32,
            value: self.value,
            limit: self.limit,
        }
    }
}

/// Why a trajectory may not be sent.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Problem {
    /// No points.
    Empty,
    /// A point has the wrong number of values in a field.
    Shape {
        /// Sample index.
        sample: usize,
        /// The field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The model's joint count.
        expected: usize,
    },
    /// A value is NaN or infinite.
    NotFinite {
        /// Sample index.
        sample: usize,
        /// The field.
        field: &'static str,
    },
    /// Times must start at >= 0 and increase strictly.
    Time {
        /// Sample index.
        sample: usize,
        /// Its time.
        time_s: f64,
        /// The previous time (0 for the first sample).
        previous_s: f64,
    },
    /// Limits broken, in sample then joint order (at most [`MAX_REPORTED_VIOLATIONS`]).
    Limits(Vec<Violation>),
    /// The arm touches something along the path.
    Collision {
        /// The segment from this sample to the next.
        sample: usize,
        /// Where along it, in [0, 1].
        t: f64,
        /// The arm's body.
        body: String,
        /// What it touched.
        with: String,
    },
}

impl Problem {
    /// A sentence naming the sample and joint, for FAILED_PRECONDITION messages.
    pub(crate) fn describe(&self, model: &RobotModel) -> String {
        let joint_name = |j: usize| {
            model
                .joints()
                .get(j)
                .map_or_else(|| format!("joint index {j}"), |joint| joint.name.clone())
        };
        match self {
            Self::Empty => "the trajectory has no points".to_owned(),
            Self::Shape {
                sample,
                field,
                got,
                expected,
            } => format!("sample {sample}: {field} has {got} values, expected {expected}"),
            Self::NotFinite { sample, field } => format!("sample {sample}: {field} is not finite"),
            Self::Time {
                sample,
                time_s,
                previous_s,
            } => format!(
                "sample {sample}: time_from_start_s {time_s} must be >= 0 and after {previous_s}"
            ),
            Self::Limits(violations) => {
                let Some(v) = violations.first() else {
                    return "limits broken".to_owned();
                };
                let more = if violations.len() > 1 {
                    format!(
                        " ({} violations in all, listed in the details)",
                        violations.len()
                    )
                } else {
                    String::new()
                };
                format!(
                    "sample {} joint {} ({}): {} {:.6} {} is over the limit {:.6}{}",
                    v.sample,
                    v.joint,
                    joint_name(v.joint),
                    v.kind.name(),
                    v.value,
                    v.kind.unit(),
                    v.limit,
                    more
                )
            }
            Self::Collision {
                sample,
                t,
                body,
                with,
            } => format!(
                "the arm's {body} touches {with} between samples {sample} and {} (at {:.3} of the way)",
                sample + 1,
                t
            ),
        }
    }
}

fn check_shape(
    sample: usize,
    field: &'static str,
    values: &[f64],
    dof: usize,
    optional: bool,
) -> Result<(), Problem> {
    if values.len() != dof && !(optional && values.is_empty()) {
        return Err(Problem::Shape {
            sample,
            field,
            got: values.len(),
            expected: dof,
        });
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(Problem::NotFinite { sample, field });
    }
    Ok(())
}

fn over(value: f64, limit: f64) -> bool {
    value.abs() > limit * (1.0 + LIMIT_TOLERANCE)
}

/// Checks shapes, times and the joint limits (see the module doc).
pub(crate) fn check_limits(
    model: &RobotModel,
    trajectory: &pb::JointTrajectory,
) -> Result<(), Problem> {
    let bounds: Vec<(f64, f64)> = model
        .joints()
        .iter()
        .map(|j| j.usable_bounds_rad())
        .collect();
    check_limits_within(model, trajectory, &bounds)
}

/// [`check_limits`] for an approach move from `measured`: a joint the arm already stands on
/// within the margin of its limit may move from there (never past the bare limit), so an arm
/// that tracked to a usable bound and settled a hair beyond it can still be brought back.
pub(crate) fn check_approach_limits(
    model: &RobotModel,
    trajectory: &pb::JointTrajectory,
    measured: &[f64],
) -> Result<(), Problem> {
    let bounds: Vec<(f64, f64)> = model
        .joints()
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let (lower, upper) = joint.usable_bounds_rad();
            let (bare_lower, bare_upper) = joint.bounds_rad();
            match measured.get(j).copied().filter(|m| m.is_finite()) {
                Some(m) => (lower.min(m.max(bare_lower)), upper.max(m.min(bare_upper))),
                None => (lower, upper),
            }
        })
        .collect();
    check_limits_within(model, trajectory, &bounds)
}

/// Shapes, times, `bounds` per joint (rad) and the velocity and acceleration limits.
fn check_limits_within(
    model: &RobotModel,
    trajectory: &pb::JointTrajectory,
    bounds: &[(f64, f64)],
) -> Result<(), Problem> {
    let dof = model.dof();
    let points = &trajectory.points;
    if points.is_empty() {
        return Err(Problem::Empty);
    }
    let mut previous_s = 0.0;
    for (i, p) in points.iter().enumerate() {
        check_shape(i, "positions_rad", &p.positions_rad, dof, false)?;
        check_shape(i, "velocities_rad_s", &p.velocities_rad_s, dof, true)?;
        check_shape(
            i,
            "accelerations_rad_s2",
            &p.accelerations_rad_s2,
            dof,
            true,
        )?;
        let t = p.time_from_start_s;
        let in_order = if i == 0 { t >= 0.0 } else { t > previous_s };
        if !t.is_finite() || !in_order {
            return Err(Problem::Time {
                sample: i,
                time_s: t,
                previous_s,
            });
        }
        previous_s = t;
    }
    let has_accelerations = points.iter().any(|p| !p.accelerations_rad_s2.is_empty());
    let mut found = Vec::new();
    let mut push = |v: Violation| {
        if found.len() < MAX_REPORTED_VIOLATIONS {
            found.push(v);
        }
    };
    for (i, p) in points.iter().enumerate() {
        for (j, joint) in model.joints().iter().enumerate() {
            let (lower, upper) = bounds.get(j).copied().unwrap_or_else(|| joint.bounds_rad());
            let q = p.positions_rad.get(j).copied().unwrap_or(0.0);
            if q < lower || q > upper {
                let limit = if q < lower { lower } else { upper };
                push(Violation {
                    sample: i,
                    joint: j,
                    kind: LimitKind::Position,
                    value: q,
                    limit,
                });
            }
            let v_max = joint.velocity_limit_rad_s;
            let a_max = joint.acceleration_limit_rad_s2;
            let mut velocity = |value: f64| {
                if over(value, v_max) {
                    push(Violation {
                        sample: i,
                        joint: j,
                        kind: LimitKind::Velocity,
                        value,
                        limit: v_max,
                    });
                    true
                } else {
                    false
                }
            };
            let given = p.velocities_rad_s.get(j).copied();
            let segment = i
                .checked_sub(1)
                .and_then(|k| points.get(k))
                .map(|a| segment_velocity(a, p, j));
            // One velocity violation per sample and joint: the given value, else the segment's.
            if !given.is_some_and(&mut velocity)
                && let Some(v) = segment
            {
                velocity(v);
            }
            let acceleration = if has_accelerations {
                p.accelerations_rad_s2.get(j).copied()
            } else {
                estimated_acceleration(points, i, j)
            };
            if let Some(a) = acceleration.filter(|a| a_max.is_finite() && over(*a, a_max)) {
                push(Violation {
                    sample: i,
                    joint: j,
                    kind: LimitKind::Acceleration,
                    value: a,
                    limit: a_max,
                });
            }
        }
    }
    if found.is_empty() {
        Ok(())
    } else {
        Err(Problem::Limits(found))
    }
}

fn segment_velocity(a: &pb::JointTrajectoryPoint, b: &pb::JointTrajectoryPoint, j: usize) -> f64 {
    let dt = b.time_from_start_s - a.time_from_start_s;
    let dq = b.positions_rad.get(j).copied().unwrap_or(0.0)
        - a.positions_rad.get(j).copied().unwrap_or(0.0);
    dq / dt
}

/// Acceleration at interior point `i` from the velocities around it: the points' own when
/// both neighbours carry them, the segments' averages otherwise.
fn estimated_acceleration(points: &[pb::JointTrajectoryPoint], i: usize, j: usize) -> Option<f64> {
    let a = points.get(i.checked_sub(1)?)?;
    let p = points.get(i)?;
    let b = points.get(i + 1)?;
    let given = |x: &pb::JointTrajectoryPoint| x.velocities_rad_s.get(j).copied();
    if let (Some(va), Some(vb)) = (given(a), given(b)) {
        return Some((vb - va) / (b.time_from_start_s - a.time_from_start_s));
    }
    let before = segment_velocity(a, p, j);
    let after = segment_velocity(p, b, j);
    Some((after - before) / (0.5 * (b.time_from_start_s - a.time_from_start_s)))
}

/// Checks the whole arm along `path` (linear in joint space between configurations).
pub(crate) fn check_collision(
    model: &RobotModel,
    scene: &PreparedScene,
    path: &[Vec<f64>],
) -> Result<(), Problem> {
    let check = ArmChecker::new(model).check_path(scene, path);
    let Some(contact) = check.first_contact else {
        return Ok(());
    };
    let body_name = |b: usize| {
        model
            .collision_bodies()
            .get(b)
            .map_or_else(|| format!("body {b}"), |body| body.name.clone())
    };
    let with = match contact.contact.with {
        ContactWith::Object(k) => match scene.object_id(k) {
            Some(id) if !id.is_empty() => format!("scene object {id:?}"),
            _ => format!("scene object {k}"),
        },
        ContactWith::Body(b) => format!("its own {}", body_name(b)),
    };
    Err(Problem::Collision {
        sample: contact.sample,
        t: contact.t,
        body: body_name(contact.contact.body),
        with,
    })
}

/// The joint path of a trajectory (its points' positions).
pub(crate) fn joint_path(trajectory: &pb::JointTrajectory) -> Vec<Vec<f64>> {
    trajectory
        .points
        .iter()
        .map(|p| p.positions_rad.clone())
        .collect()
}

/// The joint farthest between `a` and `b`, and its distance (continuous joints modulo 2π);
/// `None` for zero joints.
pub(crate) fn start_offset(model: &RobotModel, a: &[f64], b: &[f64]) -> Option<(usize, f64)> {
    let mut worst: Option<(usize, f64)> = None;
    for (j, joint) in model.joints().iter().enumerate() {
        let (Some(x), Some(y)) = (a.get(j), b.get(j)) else {
            // A missing value is as far as it gets.
            return Some((j, f64::INFINITY));
        };
        let d = if joint.is_continuous() {
            wrap_pi(y - x).abs()
        } else {
            (y - x).abs()
        };
        let d = if d.is_nan() { f64::INFINITY } else { d };
        if worst.is_none_or(|(_, w)| d > w) {
            worst = Some((j, d));
        }
    }
    worst
}

/// The approach move from `measured` to `first` (see the module doc). Continuous joints start
/// from the measured angle's 2π representative nearest `first`, so the move is the short way
/// round and ends exactly at `first`.
pub(crate) fn approach(model: &RobotModel, measured: &[f64], first: &[f64]) -> pb::JointTrajectory {
    let joints = model.joints();
    let start: Vec<f64> = joints
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let m = measured.get(j).copied().unwrap_or(0.0);
            let f = first.get(j).copied().unwrap_or(m);
            if joint.is_continuous() {
                f - wrap_pi(f - m)
            } else {
                m
            }
        })
        .collect();
    let delta: Vec<f64> = start
        .iter()
        .zip(first)
        .map(|(s, f)| f - s)
        .collect::<Vec<_>>();
    // Cosine law over T: peak velocity pi d / (2 T), peak acceleration pi^2 d / (2 T^2).
    let mut duration_s = MIN_APPROACH_DURATION_S;
    for (joint, d) in joints.iter().zip(&delta) {
        let v_max = APPROACH_LIMIT_FRACTION * joint.velocity_limit_rad_s;
        let a_max = APPROACH_LIMIT_FRACTION * joint.acceleration_limit_rad_s2;
        duration_s = duration_s.max(PI * d.abs() / (2.0 * v_max));
        if a_max.is_finite() {
            duration_s = duration_s.max(PI * (d.abs() / (2.0 * a_max)).sqrt());
        }
    }
    let segments = (duration_s / APPROACH_SAMPLE_PERIOD_S).ceil().max(1.0);
    // A small positive whole number: approaches last seconds.
    let n = segments as usize;
    let points = (0..=n)
        .map(|k| {
            let u = k as f64 / segments;
            let s = timing::cosine_progress(u);
            let ds = timing::cosine_progress_rate(u) / duration_s;
            let dds = timing::cosine_progress_accel(u) / (duration_s * duration_s);
            let positions_rad = if k == n {
                first.to_vec()
            } else {
                start.iter().zip(&delta).map(|(q, d)| q + s * d).collect()
            };
            pb::JointTrajectoryPoint {
                time_from_start_s: u * duration_s,
                positions_rad,
                velocities_rad_s: delta.iter().map(|d| d * ds).collect(),
                accelerations_rad_s2: delta.iter().map(|d| d * dds).collect(),
            }
        })
        .collect();
    pb::JointTrajectory {
        joint_names: joints.iter().map(|j| j.name.clone()).collect(),
        points,
    }
}

/// The gateway's form of a wire trajectory (accelerations are the robot's business).
pub(crate) fn to_kortex(trajectory: &pb::JointTrajectory) -> holoplan_kortex::JointTrajectory {
    holoplan_kortex::JointTrajectory {
        points: trajectory
            .points
            .iter()
            .map(|p| holoplan_kortex::TrajectoryPoint {
                time_from_start_s: p.time_from_start_s,
                positions_rad: p.positions_rad.clone(),
                velocities_rad_s: p.velocities_rad_s.clone(),
            })
            .collect(),
    }
}

/// A straight joint-space move from `from` to `to` on the cosine law over `duration_s`, in
/// `segments` equal steps, with velocities and accelerations (for tests).
#[cfg(test)]
pub(crate) fn cosine_trajectory(
    model: &RobotModel,
    from: &[f64],
    to: &[f64],
    duration_s: f64,
    segments: usize,
) -> pb::JointTrajectory {
    let delta: Vec<f64> = from.iter().zip(to).map(|(a, b)| b - a).collect();
    let points = (0..=segments)
        .map(|k| {
            let u = k as f64 / segments as f64;
            let s = timing::cosine_progress(u);
            let ds = timing::cosine_progress_rate(u) / duration_s;
            let dds = timing::cosine_progress_accel(u) / (duration_s * duration_s);
            pb::JointTrajectoryPoint {
                time_from_start_s: u * duration_s,
                positions_rad: if k == segments {
                    to.to_vec()
                } else {
                    from.iter().zip(&delta).map(|(q, d)| q + s * d).collect()
                },
                velocities_rad_s: delta.iter().map(|d| d * ds).collect(),
                accelerations_rad_s2: delta.iter().map(|d| d * dds).collect(),
            }
        })
        .collect();
    pb::JointTrajectory {
        joint_names: model.joints().iter().map(|j| j.name.clone()).collect(),
        points,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_planner::{
        math::{Point, Pose, Vec3},
        model::POSITION_MARGIN_RAD,
        scene::{Bounds, ObjectShape, Scene, SceneObject},
    };
    use std::f64::consts::TAU;

    fn model() -> RobotModel {
        RobotModel::gen3_robotiq_2f85()
    }

    /// A cosine move of `joint` by `delta_rad` from home over `duration_s`, `n` segments.
    fn cosine_move(
        model: &RobotModel,
        joint: usize,
        delta_rad: f64,
        duration_s: f64,
        n: usize,
    ) -> pb::JointTrajectory {
        let home = model.home_rad().to_vec();
        let mut target = home.clone();
        target[joint] += delta_rad;
        cosine_trajectory(model, &home, &target, duration_s, n)
    }

    #[test]
    fn a_slow_move_passes() {
        let m = model();
        assert_eq!(check_limits(&m, &cosine_move(&m, 0, 0.2, 1.0, 25)), Ok(()));
    }

    #[test]
    fn velocity_over_the_limit_names_sample_and_joint() {
        let m = model();
        // Peak velocity pi/2 * 1.0 / 0.5 = 3.1 rad/s on joint 5 (limit 1.2218).
        let t = cosine_move(&m, 4, 1.0, 0.5, 20);
        let Err(Problem::Limits(v)) = check_limits(&m, &t) else {
            panic!("expected limits");
        };
        let first = v
            .iter()
            .find(|v| v.kind == LimitKind::Velocity)
            .expect("a velocity violation");
        assert_eq!(first.joint, 4);
        assert_eq!(first.limit, 1.2218);
        assert!(first.sample > 0 && first.sample < 20);
        let text = Problem::Limits(v.clone()).describe(&m);
        assert!(text.contains("joint 4 (joint_5)"), "{text}");
    }

    #[test]
    fn acceleration_over_the_limit_is_found_given_or_estimated() {
        let m = model();
        // Joint 1: a_max 1.0; peak acceleration pi^2/2 * 0.3 / 0.6^2 = 4.1 rad/s^2, peak
        // velocity pi/2 * 0.3 / 0.6 = 0.79 (under 1.3963).
        let mut t = cosine_move(&m, 0, 0.3, 0.6, 30);
        let kinds = |t: &pb::JointTrajectory| match check_limits(&m, t) {
            Err(Problem::Limits(v)) => v.iter().map(|v| v.kind).collect::<Vec<_>>(),
            other => panic!("expected limits, got {other:?}"),
        };
        assert!(kinds(&t).iter().all(|k| *k == LimitKind::Acceleration));
        for p in &mut t.points {
            p.accelerations_rad_s2.clear();
        }
        assert!(kinds(&t).contains(&LimitKind::Acceleration));
        for p in &mut t.points {
            p.velocities_rad_s.clear();
        }
        assert!(kinds(&t).contains(&LimitKind::Acceleration));
    }

    #[test]
    fn positions_keep_the_margin_inside_the_limits() {
        let m = model();
        let mut t = cosine_move(&m, 0, 0.1, 1.0, 10);
        // Joint 2 (index 1) is limited to +-2.24.
        t.points[3].positions_rad[1] = 2.24 - POSITION_MARGIN_RAD / 2.0;
        let Err(Problem::Limits(v)) = check_limits(&m, &t) else {
            panic!("expected limits");
        };
        assert!(v.iter().any(|v| v.sample == 3
            && v.joint == 1
            && v.kind == LimitKind::Position
            && v.limit == 2.24 - POSITION_MARGIN_RAD));
        // Continuous joints have no position limit.
        let mut t = cosine_move(&m, 0, 0.1, 1.0, 10);
        for p in &mut t.points {
            p.positions_rad[2] += 20.0;
        }
        assert_eq!(check_limits(&m, &t), Ok(()));
    }

    #[test]
    fn the_segment_average_counts_when_no_velocities_are_given() {
        let m = model();
        let mut t = cosine_move(&m, 0, 0.1, 1.0, 10);
        for p in &mut t.points {
            p.velocities_rad_s.clear();
            p.accelerations_rad_s2.clear();
        }
        assert_eq!(check_limits(&m, &t), Ok(()));
        // A 0.3 rad jump in 0.1 s: 3 rad/s, over 1.2218.
        t.points[5].positions_rad[6] += 0.3;
        let Err(Problem::Limits(v)) = check_limits(&m, &t) else {
            panic!("expected limits");
        };
        assert!(
            v.iter()
                .any(|v| v.sample == 5 && v.joint == 6 && v.kind == LimitKind::Velocity)
        );
    }

    #[test]
    fn shapes_and_times_are_refused_by_sample() {
        let m = model();
        assert_eq!(
            check_limits(&m, &pb::JointTrajectory::default()),
            Err(Problem::Empty)
        );
        let mut t = cosine_move(&m, 0, 0.1, 1.0, 10);
        t.points[4].positions_rad.pop();
        assert!(matches!(
            check_limits(&m, &t),
            Err(Problem::Shape {
                sample: 4,
                field: "positions_rad",
                got: 6,
                expected: 7
            })
        ));
        let mut t = cosine_move(&m, 0, 0.1, 1.0, 10);
        t.points[6].time_from_start_s = t.points[5].time_from_start_s;
        assert!(matches!(
            check_limits(&m, &t),
            Err(Problem::Time { sample: 6, .. })
        ));
        let mut t = cosine_move(&m, 0, 0.1, 1.0, 10);
        t.points[2].velocities_rad_s[0] = f64::NAN;
        assert!(matches!(
            check_limits(&m, &t),
            Err(Problem::NotFinite {
                sample: 2,
                field: "velocities_rad_s"
            })
        ));
    }

    fn scene_with_box_at(center: Point, half_m: f64) -> PreparedScene {
        let scene = Scene {
            obstacles: vec![SceneObject {
                id: "crate".to_owned(),
                base_from_object: Pose::translation(center.x, center.y, center.z),
                shape: ObjectShape::Box {
                    half_extents_m: Vec3::new(half_m, half_m, half_m),
                },
            }],
            protection_zones: Vec::new(),
            bounds: Bounds {
                low_m: Point::new(-1.0, -1.0, 0.0),
                high_m: Point::new(1.0, 1.0, 1.2),
            },
            margin_m: 0.02,
        };
        scene.prepare(256).unwrap()
    }

    #[test]
    fn collision_names_the_segment_body_and_object() {
        let m = model();
        let t = cosine_move(&m, 0, 0.3, 1.0, 10);
        let path = joint_path(&t);
        let far = scene_with_box_at(Point::new(-0.8, -0.8, 1.0), 0.05);
        assert_eq!(check_collision(&m, &far, &path), Ok(()));
        // A box around the tool halfway along the move.
        let mid = m.tool_pose(&path[5]).translation.vector;
        let near = scene_with_box_at(Point::from(mid), 0.05);
        match check_collision(&m, &near, &path) {
            Err(Problem::Collision { sample, with, .. }) => {
                assert!(sample <= 5, "touches before the sample it surrounds");
                assert_eq!(with, "scene object \"crate\"");
            }
            other => panic!("expected a collision, got {other:?}"),
        }
    }

    #[test]
    fn start_offset_compares_continuous_joints_modulo_two_pi() {
        let m = model();
        let home = m.home_rad().to_vec();
        assert_eq!(start_offset(&m, &home, &home), Some((0, 0.0)));
        let mut wrapped = home.clone();
        wrapped[2] -= TAU; // joint 3 is continuous
        let (_, d) = start_offset(&m, &home, &wrapped).unwrap();
        assert!(d < 1e-12);
        let mut off = home.clone();
        off[3] += 0.02; // joint 4 is limited
        off[5] -= 0.005;
        assert_eq!(start_offset(&m, &home, &off).map(|(j, _)| j), Some(3));
        let (_, d) = start_offset(&m, &home, &off).unwrap();
        assert!((d - 0.02).abs() < 1e-12);
        let mut bad = home.clone();
        bad[1] = f64::NAN;
        assert_eq!(start_offset(&m, &home, &bad), Some((1, f64::INFINITY)));
    }

    #[test]
    fn an_approach_may_start_where_the_arm_stands_inside_the_margin() {
        // Joint 2 (limits +-2.24) measured 0.4 mrad from its upper limit, the first point
        // 0.05 rad inside: the approach from there is taken, one from past the bare limit or
        // one that goes out farther than the arm stands is not.
        let m = model();
        let (_, upper) = m.joints()[1].bounds_rad();
        let mut measured = m.home_rad().to_vec();
        measured[1] = upper - 4e-4;
        let mut first = measured.clone();
        first[1] = upper - 0.05;
        let a = approach(&m, &measured, &first);
        assert!(matches!(check_limits(&m, &a), Err(Problem::Limits(_))));
        assert_eq!(check_approach_limits(&m, &a, &measured), Ok(()));
        let mut past = measured.clone();
        past[1] = upper + 1e-3;
        let from_past = approach(&m, &past, &first);
        let Err(Problem::Limits(v)) = check_approach_limits(&m, &from_past, &past) else {
            panic!("an approach from past the limit passed");
        };
        assert_eq!((v[0].sample, v[0].joint, v[0].limit), (0, 1, upper));
        // The trajectory itself still keeps the margin.
        let mut outward = a.clone();
        outward.points[3].positions_rad[1] = upper - 1e-4;
        let Err(Problem::Limits(v)) = check_approach_limits(&m, &outward, &measured) else {
            panic!("a point beyond where the arm stands passed");
        };
        assert_eq!((v[0].sample, v[0].limit), (3, measured[1]));
    }

    #[test]
    fn approach_ends_at_the_first_point_within_its_limits() {
        let m = model();
        let home = m.home_rad().to_vec();
        let mut first = home.clone();
        first[0] += 0.3;
        first[4] -= 0.2;
        // Joint 3 measured at -pi, trajectory unwrapped at +pi + 0.1: the short way is 0.1.
        let mut measured = home.clone();
        measured[2] = -PI;
        first[2] = PI + 0.1;
        let a = approach(&m, &measured, &first);
        let last = a.points.last().unwrap();
        assert_eq!(last.positions_rad, first);
        assert_eq!(
            start_offset(&m, &a.points[0].positions_rad, &measured).map(|(_, d)| d < 1e-12),
            Some(true)
        );
        assert!((a.points[0].positions_rad[2] - PI).abs() < 1e-12);
        assert_eq!(check_limits(&m, &a), Ok(()));
        // Half the limits: the peak velocity of joint 1 is at most 0.5 * 1.3963.
        let peak = a
            .points
            .iter()
            .map(|p| p.velocities_rad_s[0].abs())
            .fold(0.0, f64::max);
        assert!(peak <= APPROACH_LIMIT_FRACTION * 1.3963 + 1e-12);
        assert!(
            a.points
                .windows(2)
                .all(|w| w[1].time_from_start_s - w[0].time_from_start_s
                    <= APPROACH_SAMPLE_PERIOD_S + 1e-12)
        );
        // Already there: the shortest approach, not moving.
        let still = approach(&m, &home, &home);
        assert_eq!(
            still.points.last().unwrap().time_from_start_s,
            MIN_APPROACH_DURATION_S
        );
        assert_eq!(check_limits(&m, &still), Ok(()));
    }

    #[test]
    fn to_kortex_keeps_times_positions_and_velocities() {
        let m = model();
        let t = cosine_move(&m, 0, 0.1, 1.0, 4);
        let k = to_kortex(&t);
        assert_eq!(k.points.len(), 5);
        for (a, b) in t.points.iter().zip(&k.points) {
            assert_eq!(a.time_from_start_s.to_bits(), b.time_from_start_s.to_bits());
            assert_eq!(a.positions_rad, b.positions_rad);
            assert_eq!(a.velocities_rad_s, b.velocities_rad_s);
        }
    }
}
