//! IK along a timed path: `poses (time_s, base_from_tool) + start configuration + seed -> joint
//! positions, velocities and accelerations per sample`, with the samples that break a limit.
//!
//! Contract:
//! - Each sample is warm-started from the previous solution (the start configuration for sample
//!   0) with a short local solve, which lands on the solution nearest the previous configuration.
//!   Only if that fails does the sample get random restarts (up to 4 restart solves with seeds
//!   derived from `splitmix64(seed + index)`, stream `seeds::IK_RESTARTS`, keeping the converged
//!   solution nearest the previous configuration); a sample that still does not converge is reported in
//!   `unreachable` (its best configuration is kept, and the next sample warm-starts from the last
//!   converged one).
//! - In a scene ([`solve_path_in`]), a converged sample near an obstacle is then moved along
//!   the arm's self-motion away from it ([`crate::posture`]; the tool pose is kept within the
//!   tolerances, and the next sample warm-starts from the moved configuration). The first
//!   sample never moves (a trajectory starts at the arm's own configuration). Far from every
//!   obstacle, and without a scene, nothing moves.
//! - Continuous joints are unwrapped along the path: each value is the 2*pi representative
//!   nearest the previous sample's (continuity wins over wrapping; sample 0 is nearest the start).
//! - Velocities and accelerations are the second-order finite differences on the given (possibly
//!   non-uniform) times, so they are the derivatives of the path's own time law; both ends have
//!   zero velocity (the time laws start and stop at rest) and one-sided accelerations.
//! - A sample whose |velocity| or |acceleration| exceeds `scale * limit` is flagged per joint with
//!   the uniform time-scaling factor that would fix it (`|v|/v_max`, `sqrt(|a|/a_max)`);
//!   `time_scale_factor` is the largest, >= 1.
//! - Bad input (non-finite values, times not strictly increasing, wrong lengths, bad options) is a
//!   [`PathIkError`] naming the field; unreachable poses are a result.

use crate::ik::{IkError, IkMethod, IkOptions, IkSolver, validate_target};
use crate::math::{Pose, nearest_turn, pose_from_parts};
use crate::model::RobotModel;
use crate::posture::{Posture, PostureOptions};
use crate::scene::PreparedScene;
use crate::seeds::splitmix64;
use crate::smoothing::TimedWaypoint;

/// Restart solves compared for a sample whose warm start failed.
const RESTART_CANDIDATES: u64 = 4;

/// One path sample: when the tool should be where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// Time from the start of the path (s).
    pub time_s: f64,
    /// The tool pose in the base frame.
    pub base_from_tool: Pose,
}

impl From<&TimedWaypoint> for TimedPose {
    /// A planned waypoint as the pose path IK solves.
    fn from(w: &TimedWaypoint) -> Self {
        TimedPose {
            time_s: w.time_s,
            base_from_tool: pose_from_parts(w.position_m.coords, w.orientation),
        }
    }
}

/// Options of [`solve_path`].
#[derive(Debug, Clone, PartialEq)]
pub struct PathIkOptions {
    /// Tolerances, method and weights; its iteration and restart budgets apply to the fallback
    /// solve of a sample whose warm start failed. `seed_rad` is ignored (the path has a start).
    pub ik: IkOptions,
    /// Iterations of the warm-started solve of each sample (>= 1).
    pub warm_iterations: u32,
    /// Fraction of the velocity limits the path may use, in (0, 1].
    pub velocity_scale: f64,
    /// Fraction of the acceleration limits the path may use, in (0, 1].
    pub acceleration_scale: f64,
}

impl Default for PathIkOptions {
    fn default() -> Self {
        Self {
            ik: IkOptions {
                max_restarts: 20,
                ..IkOptions::default()
            },
            warm_iterations: 30,
            velocity_scale: 1.0,
            acceleration_scale: 1.0,
        }
    }
}

/// Which limit a sample breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitKind {
    /// Joint velocity.
    Velocity,
    /// Joint acceleration.
    Acceleration,
}

/// One joint of one sample over a limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitViolation {
    /// Sample index.
    pub sample: usize,
    /// Joint index.
    pub joint: usize,
    /// Velocity or acceleration.
    pub kind: LimitKind,
    /// The value (rad/s or rad/s^2), signed.
    pub value: f64,
    /// The allowed magnitude (scaled limit).
    pub limit: f64,
    /// The uniform time stretch that brings this value within its limit.
    pub time_scale_factor: f64,
}

/// The joint-space path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathIkResult {
    /// Per sample, one angle per joint (rad; continuous joints unwrapped).
    pub joints_rad: Vec<Vec<f64>>,
    /// Per sample joint velocities (rad/s); zero at both ends.
    pub velocities_rad_s: Vec<Vec<f64>>,
    /// Per sample joint accelerations (rad/s^2).
    pub accelerations_rad_s2: Vec<Vec<f64>>,
    /// Per sample position error (m) of the FK of `joints_rad`.
    pub position_error_m: Vec<f64>,
    /// Per sample orientation error (rad).
    pub orientation_error_rad: Vec<f64>,
    /// The largest position error (m).
    pub worst_position_error_m: f64,
    /// The largest orientation error (rad).
    pub worst_orientation_error_rad: f64,
    /// Indices of the samples IK could not reach within tolerance.
    pub unreachable: Vec<usize>,
    /// Indices of the samples whose warm start failed and that needed the restart solve (their
    /// solution may be far from the previous sample's: expect a limit flag there).
    pub restarted: Vec<usize>,
    /// Samples over a velocity or acceleration limit, by sample then joint.
    pub limit_violations: Vec<LimitViolation>,
    /// The uniform time stretch (>= 1) that fixes every violation.
    pub time_scale_factor: f64,
    /// IK iterations over the whole path.
    pub iterations: u64,
}

impl PathIkResult {
    /// True when every sample was reached and no limit is broken.
    pub fn is_feasible(&self) -> bool {
        self.unreachable.is_empty() && self.limit_violations.is_empty()
    }
}

/// Why a path was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathIkError {
    /// No poses.
    #[error("poses: must not be empty")]
    Empty,
    /// A time is not finite.
    #[error("poses[{index}].{field}: must be finite")]
    NonFinite {
        /// Sample index.
        index: usize,
        /// `time_s`.
        field: &'static str,
    },
    /// A pose is not finite or its rotation is zero (the error names the field under
    /// `poses[index]`).
    #[error("poses[{index}].{error}")]
    InvalidPose {
        /// Sample index.
        index: usize,
        /// What is wrong with it.
        error: IkError,
    },
    /// Times must increase strictly.
    #[error("poses[{index}].time_s = {time_s}: must be greater than the previous ({previous_s})")]
    TimeNotIncreasing {
        /// Sample index.
        index: usize,
        /// Its time.
        time_s: f64,
        /// The previous sample's time.
        previous_s: f64,
    },
    /// The start configuration is invalid.
    #[error("start_rad: {0}")]
    Start(crate::model::ModelError),
    /// A path option is out of range.
    #[error("{field} = {value}: {reason}")]
    InvalidOption {
        /// Which option.
        field: &'static str,
        /// The value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
    /// The IK options are invalid.
    #[error("ik: {0}")]
    Ik(IkError),
}

fn fraction(field: &'static str, value: f64) -> Result<(), PathIkError> {
    if value > 0.0 && value <= 1.0 {
        Ok(())
    } else {
        Err(PathIkError::InvalidOption {
            field,
            value,
            reason: "must be in (0, 1]",
        })
    }
}

/// Solves IK along `poses` from `start_rad` (see the module contract), with no scene: the
/// redundancy is resolved by the smallest joint change alone.
pub fn solve_path(
    model: &RobotModel,
    poses: &[TimedPose],
    start_rad: &[f64],
    options: &PathIkOptions,
    seed: u64,
) -> Result<PathIkResult, PathIkError> {
    solve_path_in(model, None, poses, start_rad, options, seed)
}

/// [`solve_path`] in `scene`: each converged sample is also moved along the arm's self-motion
/// while it is near an obstacle ([`crate::posture`]), so the elbow keeps clear where the
/// smallest joint change would take it into something. Samples clear of everything by the
/// posture's activation distance are solved exactly as by [`solve_path`].
pub fn solve_path_in(
    model: &RobotModel,
    scene: Option<&PreparedScene>,
    poses: &[TimedPose],
    start_rad: &[f64],
    options: &PathIkOptions,
    seed: u64,
) -> Result<PathIkResult, PathIkError> {
    if poses.is_empty() {
        return Err(PathIkError::Empty);
    }
    model
        .check_joints("start_rad", start_rad)
        .map_err(PathIkError::Start)?;
    fraction("velocity_scale", options.velocity_scale)?;
    fraction("acceleration_scale", options.acceleration_scale)?;
    if options.warm_iterations == 0 {
        return Err(PathIkError::InvalidOption {
            field: "warm_iterations",
            value: 0.0,
            reason: "must be >= 1",
        });
    }
    let mut targets = Vec::with_capacity(poses.len());
    for (index, p) in poses.iter().enumerate() {
        if !p.time_s.is_finite() {
            return Err(PathIkError::NonFinite {
                index,
                field: "time_s",
            });
        }
        if let Some(prev) = index.checked_sub(1).and_then(|i| poses.get(i))
            && p.time_s <= prev.time_s
        {
            return Err(PathIkError::TimeNotIncreasing {
                index,
                time_s: p.time_s,
                previous_s: prev.time_s,
            });
        }
        let target = validate_target(&p.base_from_tool)
            .map_err(|error| PathIkError::InvalidPose { index, error })?;
        targets.push(target);
    }

    let ik_options = IkOptions {
        seed_rad: None,
        ..options.ik.clone()
    };
    let mut cold = IkSolver::new(model, ik_options.clone()).map_err(PathIkError::Ik)?;
    let mut warm = IkSolver::new(
        model,
        IkOptions {
            max_iterations: options.warm_iterations,
            max_restarts: 0,
            method: IkMethod::Lm,
            ..ik_options
        },
    )
    .map_err(PathIkError::Ik)?;
    let mut posture = match scene {
        Some(scene) => Some((
            scene,
            Posture::new(
                model,
                &options.ik,
                options.warm_iterations,
                PostureOptions::default(),
            )
            .map_err(PathIkError::Ik)?,
        )),
        None => None,
    };

    let n = model.dof();
    let mut joints_rad = Vec::with_capacity(poses.len());
    let mut position_error_m = Vec::with_capacity(poses.len());
    let mut orientation_error_rad = Vec::with_capacity(poses.len());
    let mut unreachable = Vec::new();
    let mut restarted = Vec::new();
    let mut iterations = 0u64;
    let mut anchor = start_rad.to_vec();
    let mut previous = start_rad.to_vec();
    for (index, target) in targets.iter().enumerate() {
        let sample_seed = splitmix64(seed.wrapping_add(index as u64));
        let unwrap = |solved: &[f64], previous: &[f64]| -> Vec<f64> {
            let mut q = solved.to_vec();
            for ((v, j), prev) in q.iter_mut().zip(model.joints()).zip(previous) {
                if j.is_continuous() {
                    *v = nearest_turn(*v, *prev);
                }
            }
            q
        };
        let mut outcome = warm.solve_raw(target, &anchor, sample_seed, 0);
        iterations += u64::from(outcome.iterations);
        let mut q = unwrap(warm.last_rad(), &previous);
        if !outcome.converged {
            restarted.push(index);
            // Several restart solves (independent seeds); keep the converged one nearest the
            // previous configuration. An attempt that converges without a restart is the local
            // solution itself, and one that fails with the full budget will not do better.
            let mut nearest = f64::INFINITY;
            for k in 0..RESTART_CANDIDATES {
                let candidate_seed = splitmix64(sample_seed ^ k);
                let o = cold.solve_raw(target, &anchor, candidate_seed, options.ik.max_restarts);
                iterations += u64::from(o.iterations);
                let candidate = unwrap(cold.last_rad(), &previous);
                if !o.converged {
                    if k == 0 {
                        outcome = o;
                        q = candidate;
                    }
                    break;
                }
                let distance: f64 = candidate
                    .iter()
                    .zip(&previous)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum();
                if distance < nearest {
                    nearest = distance;
                    outcome = o;
                    q = candidate;
                }
                if o.restarts == 0 {
                    break;
                }
            }
        }
        // Sample 0 stays where the warm solve from the start puts it: the trajectory begins at
        // the arm's own configuration, which Execute compares with the measured joints.
        if outcome.converged
            && index > 0
            && let Some((scene, posture)) = posture.as_mut()
            && posture.clear(scene, target, &mut q).steps > 0
        {
            let reached = model.tool_pose(&q);
            outcome.position_error_m =
                (reached.translation.vector - target.translation.vector).norm();
            outcome.orientation_error_rad = reached.rotation.angle_to(&target.rotation);
        }
        if outcome.converged {
            anchor.copy_from_slice(&q);
        } else {
            unreachable.push(index);
        }
        previous.copy_from_slice(&q);
        position_error_m.push(outcome.position_error_m);
        orientation_error_rad.push(outcome.orientation_error_rad);
        joints_rad.push(q);
    }

    let times: Vec<f64> = poses.iter().map(|p| p.time_s).collect();
    let (velocities_rad_s, accelerations_rad_s2) = differentiate(&times, &joints_rad, n);
    let mut limit_violations = Vec::new();
    let mut time_scale_factor = 1.0f64;
    for (sample, (v, a)) in velocities_rad_s
        .iter()
        .zip(&accelerations_rad_s2)
        .enumerate()
    {
        for (joint, j) in model.joints().iter().enumerate() {
            let v_max = options.velocity_scale * j.velocity_limit_rad_s;
            let a_max = options.acceleration_scale * j.acceleration_limit_rad_s2;
            if v[joint].abs() > v_max {
                let factor = v[joint].abs() / v_max;
                time_scale_factor = time_scale_factor.max(factor);
                limit_violations.push(LimitViolation {
                    sample,
                    joint,
                    kind: LimitKind::Velocity,
                    value: v[joint],
                    limit: v_max,
                    time_scale_factor: factor,
                });
            }
            if a[joint].abs() > a_max {
                let factor = (a[joint].abs() / a_max).sqrt();
                time_scale_factor = time_scale_factor.max(factor);
                limit_violations.push(LimitViolation {
                    sample,
                    joint,
                    kind: LimitKind::Acceleration,
                    value: a[joint],
                    limit: a_max,
                    time_scale_factor: factor,
                });
            }
        }
    }
    Ok(PathIkResult {
        worst_position_error_m: position_error_m.iter().copied().fold(0.0, f64::max),
        worst_orientation_error_rad: orientation_error_rad.iter().copied().fold(0.0, f64::max),
        joints_rad,
        velocities_rad_s,
        accelerations_rad_s2,
        position_error_m,
        orientation_error_rad,
        unreachable,
        restarted,
        limit_violations,
        time_scale_factor,
        iterations,
    })
}

/// Second-order finite differences on non-uniform times; zero velocity at both ends and
/// one-sided accelerations there (from rest: `q1 - q0 = a h^2 / 2`).
fn differentiate(times: &[f64], q: &[Vec<f64>], n: usize) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let m = q.len();
    let mut vel = vec![vec![0.0; n]; m];
    let mut acc = vec![vec![0.0; n]; m];
    if m < 2 {
        return (vel, acc);
    }
    for i in 1..m - 1 {
        let (hm, hp) = (times[i] - times[i - 1], times[i + 1] - times[i]);
        for j in 0..n {
            let (dm, dp) = (q[i][j] - q[i - 1][j], q[i + 1][j] - q[i][j]);
            vel[i][j] = (hm * hm * dp + hp * hp * dm) / (hm * hp * (hm + hp));
            acc[i][j] = 2.0 * (dp / hp - dm / hm) / (hm + hp);
        }
    }
    let h0 = times[1] - times[0];
    let hl = times[m - 1] - times[m - 2];
    for j in 0..n {
        acc[0][j] = 2.0 * (q[1][j] - q[0][j]) / (h0 * h0);
        acc[m - 1][j] = 2.0 * (q[m - 2][j] - q[m - 1][j]) / (hl * hl);
    }
    (vel, acc)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    use crate::test_util::tool_line as path;

    const QA: [f64; 7] = [0.0, 0.26, 3.1, -2.27, 0.0, 0.96, 1.5];
    const QB: [f64; 7] = [0.6, 0.5, 3.0, -1.8, 0.3, 1.2, 1.2];

    /// Near an obstacle the elbow moves, except at sample 0: the trajectory begins at the start
    /// configuration, as Execute demands of the measured joints.
    #[test]
    fn in_a_scene_the_elbow_moves_but_the_first_sample_stays_at_the_start() {
        use crate::math::{Point, Vec3};
        let model = RobotModel::gen3_robotiq_2f85();
        let home = model.home_rad().to_vec();
        let frames = model.link_frames(&home);
        let e = frames[model.link_index("forearm_link").unwrap()]
            .translation
            .vector;
        // Near (not touching) the elbow at home, so posture acts from the first sample on.
        let scene = crate::test_util::box_scene(
            Point::new(e.x, e.y + 0.13, e.z),
            Vec3::new(0.03, 0.03, 0.03),
        );
        let mut goal = home.clone();
        goal[0] += 0.05;
        let poses = path(&model, &home, &goal, 2.0, 20);
        let options = PathIkOptions::default();
        let plain = solve_path(&model, &poses, &home, &options, 3).unwrap();
        let moved = solve_path_in(&model, Some(&scene), &poses, &home, &options, 3).unwrap();
        assert!(moved.unreachable.is_empty());
        let bits = |q: &[f64]| q.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&moved.joints_rad[0]), bits(&plain.joints_rad[0]));
        assert!(
            moved.joints_rad[0]
                .iter()
                .zip(&home)
                .all(|(a, b)| (a - b).abs() < 1e-6),
            "sample 0 is not at the start"
        );
        assert_ne!(bits(&moved.joints_rad[1]), bits(&plain.joints_rad[1]));
        assert!(moved.worst_position_error_m <= options.ik.position_tolerance_m);
        // Without a scene, exactly solve_path.
        let none = solve_path_in(&model, None, &poses, &home, &options, 3).unwrap();
        assert_eq!(
            none.joints_rad.iter().map(|q| bits(q)).collect::<Vec<_>>(),
            plain.joints_rad.iter().map(|q| bits(q)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn smooth_path_is_continuous_and_starts_and_ends_at_rest() {
        let model = RobotModel::gen3_robotiq_2f85();
        let poses = path(&model, &QA, &QB, 6.0, 200);
        let r = solve_path(&model, &poses, &QA, &PathIkOptions::default(), 3).unwrap();
        assert!(r.unreachable.is_empty());
        assert!(r.worst_position_error_m <= 1e-5);
        assert!(r.worst_orientation_error_rad <= 1e-4);
        // No neighbour jumps beyond what the motion needs: the tool moves < 0.02 rad-equivalent
        // per sample, and so do the joints.
        let max_step = r
            .joints_rad
            .windows(2)
            .flat_map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (a - b).abs()))
            .fold(0.0, f64::max);
        assert!(max_step < 0.02, "joint jump {max_step}");
        assert!(r.velocities_rad_s[0].iter().all(|v| *v == 0.0));
        assert!(r.velocities_rad_s[199].iter().all(|v| *v == 0.0));
        assert!(r.is_feasible(), "{:?}", r.limit_violations.first());
        assert_eq!(r.time_scale_factor, 1.0);
    }

    #[test]
    fn continuous_joints_are_unwrapped() {
        // Joint 7 turns from 2.8 to 3.6 rad: crossing pi, the path must not flip by 2 pi.
        let model = RobotModel::gen3_robotiq_2f85();
        let qa = [0.0, 0.26, 3.1, -2.27, 0.0, 0.96, 2.8];
        let mut qb = qa;
        qb[6] = 3.6;
        let poses = path(&model, &qa, &qb, 4.0, 100);
        let r = solve_path(&model, &poses, &qa, &PathIkOptions::default(), 0).unwrap();
        assert!(r.unreachable.is_empty());
        let last = r.joints_rad.last().unwrap();
        // Past pi, not wrapped to -2.7 (the redundant arm may share the turn with other joints).
        assert!(
            last[6] > std::f64::consts::PI && (last[6] - 3.6).abs() < 0.2,
            "joint 7 ends at {}",
            last[6]
        );
        for w in r.joints_rad.windows(2) {
            assert!((w[1][6] - w[0][6]).abs() < 0.05);
        }
    }

    #[test]
    fn too_fast_path_is_flagged_with_the_fixing_factor() {
        let model = RobotModel::gen3_robotiq_2f85();
        let poses = path(&model, &QA, &QB, 0.5, 100);
        let r = solve_path(&model, &poses, &QA, &PathIkOptions::default(), 0).unwrap();
        assert!(r.unreachable.is_empty());
        assert!(!r.limit_violations.is_empty());
        assert!(r.time_scale_factor > 1.0);
        // Stretching time by the reported factor (a little more for the discretisation) fixes it.
        let slower: Vec<TimedPose> = poses
            .iter()
            .map(|p| TimedPose {
                time_s: p.time_s * r.time_scale_factor * 1.001,
                ..*p
            })
            .collect();
        let r2 = solve_path(&model, &slower, &QA, &PathIkOptions::default(), 0).unwrap();
        assert!(
            r2.limit_violations.is_empty(),
            "{:?}",
            r2.limit_violations.first()
        );
        let v = r.limit_violations[0];
        assert!(v.value.abs() > v.limit);
    }

    #[test]
    fn unreachable_samples_are_reported_by_index() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut poses = path(&model, &QA, &QB, 6.0, 20);
        poses[7].base_from_tool = Pose::translation(2.5, 0.0, 0.3);
        let options = PathIkOptions {
            ik: IkOptions {
                max_restarts: 2,
                ..IkOptions::default()
            },
            ..PathIkOptions::default()
        };
        let r = solve_path(&model, &poses, &QA, &options, 0).unwrap();
        assert_eq!(r.unreachable, vec![7]);
        assert!(r.worst_position_error_m > 1.0);
        assert!(!r.is_feasible());
    }

    #[test]
    fn bad_input_names_the_field() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut poses = path(&model, &QA, &QB, 6.0, 5);
        let o = PathIkOptions::default();
        assert_eq!(solve_path(&model, &[], &QA, &o, 0), Err(PathIkError::Empty));
        poses[2].time_s = f64::NAN;
        assert_eq!(
            solve_path(&model, &poses, &QA, &o, 0),
            Err(PathIkError::NonFinite {
                index: 2,
                field: "time_s"
            })
        );
        poses[2].time_s = poses[1].time_s;
        assert!(matches!(
            solve_path(&model, &poses, &QA, &o, 0),
            Err(PathIkError::TimeNotIncreasing { index: 2, .. })
        ));
        poses[2].time_s = 3.0;
        poses[3].base_from_tool.translation.vector.z = f64::NEG_INFINITY;
        assert!(matches!(
            solve_path(&model, &poses, &QA, &o, 0),
            Err(PathIkError::InvalidPose {
                index: 3,
                error: IkError::NonFinite {
                    field: "base_from_tool.translation",
                    index: 2,
                    ..
                }
            })
        ));
        poses[3].base_from_tool.rotation =
            UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0));
        poses[3].base_from_tool.translation.vector.z = 0.3;
        assert!(matches!(
            solve_path(&model, &poses, &QA, &o, 0),
            Err(PathIkError::InvalidPose {
                index: 3,
                error: IkError::ZeroRotation {
                    field: "base_from_tool.rotation",
                }
            })
        ));
        assert!(matches!(
            solve_path(&model, &poses[..2], &QA[..6], &o, 0),
            Err(PathIkError::Start(_))
        ));
        let bad = PathIkOptions {
            velocity_scale: 1.5,
            ..PathIkOptions::default()
        };
        assert!(matches!(
            solve_path(&model, &poses[..2], &QA, &bad, 0),
            Err(PathIkError::InvalidOption {
                field: "velocity_scale",
                ..
            })
        ));
    }

    #[test]
    fn finite_differences_are_exact_on_quadratics() {
        // q(t) = 3 t^2 on non-uniform times: v = 6 t, a = 6 in the interior.
        let times = [0.0, 0.1, 0.25, 0.3, 0.6];
        let q: Vec<Vec<f64>> = times.iter().map(|t| vec![3.0 * t * t]).collect();
        let (v, a) = differentiate(&times, &q, 1);
        for i in 1..4 {
            assert!((v[i][0] - 6.0 * times[i]).abs() < 1e-12);
            assert!((a[i][0] - 6.0).abs() < 1e-12);
        }
        assert!((a[0][0] - 6.0).abs() < 1e-12);
        assert_eq!(v[0][0], 0.0);
    }
}
