//! Arm assessment of a candidate's timed tool path: IK along the path from the configuration
//! the arm starts from, then the whole-arm collision check of the joint path. The
//! [`Reachability`] trait keeps the pipeline independent of the robot ([`NoReachability`] skips
//! it); [`ArmReachability`] is the model-backed assessment.

use crate::collision::{ArmChecker, ContactWith};
use crate::math::{Real, pose_from_parts};
use crate::model::RobotModel;
use crate::path_ik::{PathIkOptions, TimedPose, solve_path};
use crate::scene::PreparedScene;
use crate::smoothing::TimedPath;

/// Samples of the path-IK prefix probe in [`ArmReachability`].
pub const REACH_PROBE_SAMPLES: usize = 8;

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

/// The model-backed [`Reachability`]: IK along the timed path
/// ([`crate::path_ik::solve_path`]) from `start_rad`, then [`ArmChecker::check_path`] on the
/// joint path.
#[derive(Debug, Clone)]
pub struct ArmReachability<'m> {
    /// The robot.
    pub model: &'m RobotModel,
    /// Joint positions the arm starts from.
    pub start_rad: Vec<Real>,
    /// Path IK options.
    pub options: PathIkOptions,
}

impl Reachability for ArmReachability<'_> {
    fn assess(&self, scene: &PreparedScene, path: &TimedPath, seed: u64) -> ReachabilityReport {
        let poses: Vec<TimedPose> = path
            .waypoints
            .iter()
            .map(|w| TimedPose {
                time_s: w.time_s,
                base_from_tool: pose_from_parts(w.position_m.coords, w.orientation),
            })
            .collect();
        let mut report = ReachabilityReport {
            checked: true,
            ..ReachabilityReport::default()
        };
        // Path IK warm-starts sample by sample, so a prefix solves exactly as in the full run:
        // probe the first sample, then a short prefix, which settles paths that start out of
        // reach cheaply.
        for probe in [1, REACH_PROBE_SAMPLES] {
            if probe < poses.len()
                && let Ok(r) = solve_path(
                    self.model,
                    &poses[..probe],
                    &self.start_rad,
                    &self.options,
                    seed,
                )
                && let Some(&first) = r.unreachable.iter().min()
            {
                report.first_unreachable_sample = Some(first as u32);
                return report;
            }
        }
        let solved = match solve_path(self.model, &poses, &self.start_rad, &self.options, seed) {
            Ok(r) => r,
            Err(_) => {
                // Our own waypoints are finite and strictly timed; an error here means the
                // start configuration is unusable, so nothing is reachable from it.
                report.first_unreachable_sample = Some(0);
                return report;
            }
        };
        if let Some(&first) = solved.unreachable.iter().min() {
            report.first_unreachable_sample = Some(first as u32);
            return report;
        }
        let mut checker = ArmChecker::new(self.model);
        let check = checker.check_path(scene, &solved.joints_rad);
        report.arm_min_clearance_m = Some(check.min_clearance_m);
        report.arm_clear = check.first_contact.is_none();
        if let Some(c) = check.first_contact {
            let bodies = self.model.collision_bodies();
            let body = bodies
                .get(c.contact.body)
                .map_or_else(String::new, |b| b.name.clone());
            let other = match c.contact.with {
                ContactWith::Object(k) => scene.object_id(k).unwrap_or_default().to_owned(),
                ContactWith::Body(j) => bodies.get(j).map_or_else(String::new, |b| b.name.clone()),
            };
            report.first_contact = Some((c.sample as u32, body, other));
        }
        report
    }
}
