//! Tries and diversity: one candidate's primary RRT* run, its replacement tries (reruns after no
//! path, diversity reruns around keep-outs) and the decision of which path the candidate keeps.
//!
//! Contract: every run is a pure function of the request and its key (candidate, try number,
//! iterations, keep-out centres); [`Shared::finalize`] decides a candidate from its primary and
//! the routes accepted before it, obtaining tries from the speculation board. See the parent
//! module for the streams and the diversity rule.

use super::assess::ArmFailureKind;
use super::diversity::{apex, discrete_frechet};
use super::request::Resolved;
use super::speculate::{Board, Rank};
use super::{Candidate, CandidateStatus, PlanRequest, Reachability, ReachabilityReport};
use crate::math::{Point, Pose, Real};
use crate::rrt::arm::LegsArmSpec;
use crate::rrt::arm_shortcut::shortcut_steered;
use crate::rrt::{LegsPlanner, RrtConfig};
use crate::scene::{ObjectShape, PreparedScene, SceneObject};
use crate::seeds;
use crate::smoothing::{self, PathTiming, TimedPath};
use nalgebra::UnitQuaternion;
use std::sync::atomic::{AtomicBool, Ordering};

/// Radius (m) of the keep-out an arm repair puts on the tool position where the arm failed: a
/// little more than the gripper's half length, so the rerun's tool passes the spot at a
/// distance where the hand (and the wrist behind it) take another pose.
pub(super) const ARM_KEEP_OUT_RADIUS_M: Real = 0.1;
/// Smallest useful arm keep-out (m): below it the failure is at an endpoint.
pub(super) const MIN_ARM_KEEP_OUT_RADIUS_M: Real = 0.01;
/// A try that follows `n` runs of its candidate in a row that found no path runs
/// `clamp(n, 1, NO_PATH_GROWTH_MAX)` times its primary's iterations. The first rerun keeps the
/// primary's budget (a fresh stream is often enough: on `wall_beside_elbow` it is, and doubling
/// it there cost 60% more plan time for no better plan); two runs without a path say the budget
/// is short for the scene (an arm-steered tree in a tight cell grows slowly), and reruns as
/// short mostly fail again. On `overhead_beam_example` (10 seeds) this took the NO_PATH
/// candidates from 51 of 80 to 2 and the median of distinct OK candidates from 2 to 7.
pub(super) const NO_PATH_GROWTH_MAX: u32 = 3;

/// A planned (not yet timed) route.
#[derive(Debug, Clone)]
pub(super) struct Route {
    polyline: Vec<Point>,
    leg_ends: Vec<usize>,
    pub(super) iterations_run: u32,
    pub(super) stopped: bool,
    tree_size: u32,
    first_solution_iteration: Option<u32>,
    /// With the arm steering: the tree's path before shortcutting (its edges are the ones the
    /// arm was checked along), for when post-processing makes the path unexecutable.
    raw: Option<(Vec<Point>, Vec<usize>)>,
}

/// A route timed into waypoints, with its tool clearance against the real scene.
pub(super) struct TimedRoute {
    /// The timed path.
    pub(super) path: TimedPath,
    /// Minimum distance of the tool path to any raw object (m).
    pub(super) clearance_m: Real,
}

/// A candidate accepted as OK, resampled for the diversity comparison.
pub(super) struct AcceptedRoute {
    /// The candidate's index.
    pub(super) index: u32,
    /// Its path resampled evenly in arc length.
    pub(super) resampled: Vec<Point>,
}

/// An accepted route that a path resembles (closer than the diversity threshold).
#[derive(Debug, Clone, Copy)]
struct Resemblance {
    index: u32,
    frechet_m: Real,
}

/// The path a candidate keeps while its tries run.
struct Kept {
    route: Option<Route>,
    timed: Option<TimedRoute>,
    resampled: Vec<Point>,
    /// The arm's assessment of `timed`.
    reach: Option<ReachabilityReport>,
    /// The try that produced it, `None` for the primary.
    replaced_by_try: Option<u32>,
}

impl Kept {
    fn from_try(t: TryResult, k: u32) -> Kept {
        Kept {
            route: Some(t.route),
            timed: t.timed,
            resampled: t.resampled,
            reach: t.reach,
            replaced_by_try: Some(k),
        }
    }

    /// Whether the arm can follow the kept path (always, when reachability is not checked).
    fn executable(&self) -> bool {
        self.reach
            .as_ref()
            .is_none_or(|r| !r.checked || r.executable())
    }
}

/// A decided candidate and its resampled path (empty unless OK).
pub(super) struct Decided {
    pub(super) candidate: Candidate,
    pub(super) resampled: Vec<Point>,
}

pub(super) struct Shared<'a> {
    pub(super) request: &'a PlanRequest,
    /// Where the tool point plans: obstacles inflated by the margin and the tool clearance.
    pub(super) scene: &'a PreparedScene,
    /// The scene with its plain margin, for the whole-arm reachability check.
    pub(super) arm_scene: &'a PreparedScene,
    pub(super) waypoints: Vec<Point>,
    pub(super) orientations: Vec<UnitQuaternion<Real>>,
    pub(super) resolved: Resolved,
    pub(super) cfg: RrtConfig,
    pub(super) reach: &'a dyn Reachability,
    pub(super) stop: &'a AtomicBool,
}

pub(super) struct Primary {
    pub(super) route: Option<Route>,
    pub(super) timed: Option<TimedRoute>,
    resampled: Vec<Point>,
    /// The primary path's reachability, assessed on the worker (it is a pure function of
    /// the path, so finalizing uses it when the primary is kept and discards it otherwise).
    pub(super) reach: Option<ReachabilityReport>,
}

/// One replacement try of a candidate: its try number (which picks its stream), its primary's
/// iterations and how many runs of the candidate in a row before it found no path (together
/// they fix the iterations it runs, [`TryKey::run_iterations`]), for a diversity try the
/// keep-out centres it avoids (`None`: a rerun after the primary found no path, or an arm
/// repair), and the arm keep-outs: the tool positions where earlier paths of this candidate
/// failed for the arm.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct TryKey {
    pub(super) candidate: u32,
    pub(super) k: u32,
    pub(super) iterations: u32,
    pub(super) after_no_path: u32,
    pub(super) keep_out: Option<Vec<Point>>,
    pub(super) arm_keep_out: Vec<Point>,
}

impl TryKey {
    fn stream(&self) -> u64 {
        seeds::CANDIDATE_REPLACEMENT_BASE + self.candidate as u64 * 1024 + self.k as u64
    }

    pub(super) fn rank(&self) -> Rank {
        (self.candidate, self.k)
    }

    /// The iterations this try runs: its primary's, grown after runs that found no path (see
    /// [`NO_PATH_GROWTH_MAX`]) up to `max_iterations` (the request limit on a candidate's),
    /// never fewer than the primary's.
    pub(super) fn run_iterations(&self, max_iterations: u32) -> u32 {
        let factor = self.after_no_path.clamp(1, NO_PATH_GROWTH_MAX);
        self.iterations
            .saturating_mul(factor)
            .min(max_iterations)
            .max(self.iterations)
    }

    /// This try and the `lookahead` after it (below `tries`), as they run if none of them
    /// changes the candidate: a diversity try's keep-outs gain `repeat` once per try, and a
    /// rerun follows one more run that found no path.
    pub(super) fn guesses(
        &self,
        repeat: Option<Point>,
        lookahead: u32,
        tries: u32,
    ) -> Vec<(TryKey, Rank)> {
        (0..=lookahead)
            .take_while(|m| self.k + m < tries)
            .map(|m| {
                let mut g = self.clone();
                g.k += m;
                match &mut g.keep_out {
                    Some(c) => c.extend((0..m).filter_map(|_| repeat)),
                    None => g.after_no_path += m,
                }
                let rank = g.rank();
                (g, rank)
            })
            .collect()
    }
}

/// What a replacement try produced: its route, timed (`None`: no path) and resampled.
pub(super) struct TryResult {
    route: Route,
    timed: Option<TimedRoute>,
    resampled: Vec<Point>,
    /// The arm's assessment of the timed path.
    reach: Option<ReachabilityReport>,
}

pub(super) type TryBoard = Board<TryKey, TryResult>;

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
        let arm = self.reach.steer().map(|s| LegsArmSpec {
            model: s.model,
            scene: self.arm_scene,
            options: s.options.clone(),
            start_rad: s.start_rad.to_vec(),
            orientations: self.orientations.clone(),
        });
        let mut planner =
            LegsPlanner::new_steered(scene, &self.waypoints, self.cfg, iterations, arm.as_ref());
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
        let raw = (found && arm.is_some()).then(|| (polyline.clone(), leg_ends.clone()));
        let mut route = Route {
            polyline,
            leg_ends,
            iterations_run: planner.iterations(),
            stopped: rep.stopped,
            tree_size: planner.tree_size() as u32,
            first_solution_iteration,
            raw,
        };
        match (&arm, found) {
            (_, false) => {}
            // The tool-point shortcut knows nothing of the arm and its cuts near the obstacles
            // that steered the tree break it, so with the arm only cuts it follows are made.
            (Some(arm), true) => {
                if let Some(cut) = shortcut_steered(
                    arm,
                    scene,
                    &route.polyline,
                    &route.leg_ends,
                    &planner.path_joints(),
                    self.request.tuning.smoothing.slack_m,
                ) {
                    route.polyline = cut.polyline;
                    route.leg_ends = cut.leg_ends;
                }
            }
            (None, true) => {
                let mut srng = seeds::rng(self.request.seed, shortcut_stream);
                smoothing::shortcut(
                    scene,
                    &mut route.polyline,
                    &mut route.leg_ends,
                    &self.request.tuning.smoothing,
                    &mut srng,
                );
            }
        }
        route
    }

    /// Smooths and times `route` in `plan_scene` (the scene it was planned in, keep-outs
    /// included, so the spline cannot cut through them); the clearance is the real scene's.
    fn time(&self, plan_scene: &PreparedScene, route: &Route) -> Option<TimedRoute> {
        self.time_polyline(
            plan_scene,
            &route.polyline,
            &route.leg_ends,
            &self.request.tuning.smoothing,
        )
    }

    /// Times `polyline` with `smoothing` (see [`Self::time`]).
    fn time_polyline(
        &self,
        plan_scene: &PreparedScene,
        polyline: &[Point],
        leg_ends: &[usize],
        smoothing: &smoothing::SmoothingConfig,
    ) -> Option<TimedRoute> {
        if polyline.is_empty() {
            return None;
        }
        let timing = PathTiming {
            samples: self.request.samples_per_path as usize,
            duration_s: self.request.duration_s,
            limits: self.request.tuning.tool_limits,
        };
        let t = smoothing::time_path(
            plan_scene,
            polyline,
            leg_ends,
            &self.orientations,
            &timing,
            smoothing,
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
        Some(TimedRoute {
            path: t,
            clearance_m: clearance,
        })
    }

    /// The route timed and assessed. Post-processing keeps the path executable: each cut of
    /// the arm's shortcut was followed by the arm ([`shortcut_steered`]); when the shortcut
    /// and spline path still fails the arm's assessment and the arm steered the search, the
    /// steps are undone one at a time (the shortcut path without the spline, the tree's own
    /// path with, then without it) and the first executable one is kept; if none is, the
    /// fully processed path and its failure are reported. `cancel` skips the assessment.
    fn time_assessed(
        &self,
        plan_scene: &PreparedScene,
        route: &Route,
        cancel: &AtomicBool,
    ) -> (Option<TimedRoute>, Option<ReachabilityReport>) {
        let timed = self.time(plan_scene, route);
        if cancel.load(Ordering::Relaxed) {
            return (timed, None);
        }
        let reach = timed.as_ref().map(|t| self.assess(&t.path));
        let executable = reach.as_ref().is_some_and(ReachabilityReport::executable);
        let Some((raw, raw_ends)) = route.raw.as_ref().filter(|_| !executable) else {
            return (timed, reach);
        };
        let smooth = self.request.tuning.smoothing;
        let plain = smoothing::SmoothingConfig {
            spline: false,
            ..smooth
        };
        let fallbacks = [
            (&route.polyline, &route.leg_ends, &plain),
            (raw, raw_ends, &smooth),
            (raw, raw_ends, &plain),
        ];
        for (k, (polyline, ends, cfg)) in fallbacks.into_iter().enumerate() {
            if cancel.load(Ordering::Relaxed) {
                break;
            }
            // When no cut was made the shortcut path is the tree's: skip its repeat.
            if k > 0 && polyline == &route.polyline && ends == &route.leg_ends {
                continue;
            }
            if let Some(t) = self.time_polyline(plan_scene, polyline, ends, cfg) {
                let r = self.assess(&t.path);
                if r.executable() {
                    return (Some(t), Some(r));
                }
            }
        }
        (timed, reach)
    }

    fn resample(&self, timed: &Option<TimedRoute>) -> Vec<Point> {
        let mut out = Vec::new();
        if let Some(t) = timed {
            let pts: Vec<Point> = t.path.waypoints.iter().map(|w| w.position_m).collect();
            smoothing::resample_uniform(
                &pts,
                self.request.tuning.diversity.resample_points.max(2),
                &mut out,
            );
        }
        out
    }

    pub(super) fn primary(&self, i: u32) -> Primary {
        let route = self.run_route(
            self.scene,
            self.resolved.iterations[i as usize],
            seeds::RRT_CANDIDATE_BASE + i as u64,
            seeds::SHORTCUT_BASE + i as u64,
            self.stop,
        );
        let (timed, reach) = self.time_assessed(self.scene, &route, &AtomicBool::new(false));
        let route = Some(route);
        let resampled = self.resample(&timed);
        Primary {
            route,
            timed,
            resampled,
            reach,
        }
    }

    /// The arm's assessment of a timed path in the real scene (plain margin).
    fn assess(&self, path: &TimedPath) -> ReachabilityReport {
        self.reach.assess(
            self.arm_scene,
            path,
            self.request.seed,
            self.request.duration_s.is_some(),
        )
    }

    /// The keep-out spheres of candidate `i`'s diversity try around `centres`, and its arm
    /// keep-outs around `arm_centres` (see [`Self::arm_keep_out_radius`]).
    fn keep_out_objects(
        &self,
        i: u32,
        centres: &[Point],
        arm_centres: &[Point],
    ) -> Vec<SceneObject> {
        let sphere = |name: String, c: &Point, radius_m: Real| SceneObject {
            id: name,
            base_from_object: Pose::translation(c.x, c.y, c.z),
            shape: ObjectShape::Sphere { radius_m },
        };
        let r = self.request.tuning.diversity.keep_out_radius_m;
        centres
            .iter()
            .enumerate()
            .map(|(n, c)| sphere(format!("__keep_out_{i}_{n}"), c, r))
            .chain(arm_centres.iter().enumerate().filter_map(|(n, c)| {
                let r = self.arm_keep_out_radius(c)?;
                Some(sphere(format!("__arm_keep_out_{i}_{n}"), c, r))
            }))
            .collect()
    }

    /// The radius of an arm keep-out at `centre`: [`ARM_KEEP_OUT_RADIUS_M`], shrunk to leave
    /// every waypoint (start, vias, goal) outside it; `None` when that leaves less than
    /// [`MIN_ARM_KEEP_OUT_RADIUS_M`] (a failure at an endpoint cannot be routed around).
    pub(super) fn arm_keep_out_radius(&self, centre: &Point) -> Option<Real> {
        let nearest = self
            .waypoints
            .iter()
            .map(|w| (w - centre).norm())
            .fold(Real::INFINITY, Real::min);
        let r = ARM_KEEP_OUT_RADIUS_M.min(0.8 * nearest);
        (r >= MIN_ARM_KEEP_OUT_RADIUS_M).then_some(r)
    }

    /// Where the next arm repair of a path the arm failed puts its keep-out, if anywhere.
    pub(super) fn arm_repair_centre(&self, reach: Option<&ReachabilityReport>) -> Option<Point> {
        let failure = reach?.failure.as_ref()?;
        self.arm_keep_out_radius(&failure.tool_position_m)?;
        Some(failure.tool_position_m)
    }

    /// One replacement try, a pure function of its key: RRT* on the try's own stream (in the
    /// tool scene, plus the keep-outs for a diversity try), then timing and resampling against
    /// the real scene. `cancel` cuts the run short (only speculative runs are ever cancelled,
    /// and their results are discarded). A failed no-path rerun or arm repair queues the next
    /// one of its candidate on `board` as certain work (a repair's with its last keep-out once
    /// more: the path it repairs is still the same).
    pub(super) fn run_try(&self, board: &TryBoard, key: &TryKey, cancel: &AtomicBool) -> TryResult {
        let stream = key.stream();
        let centres = key.keep_out.as_deref().unwrap_or_default();
        let (route, timed) = if centres.is_empty() && key.arm_keep_out.is_empty() {
            let iterations = key.run_iterations(self.resolved.max_iterations);
            let route = self.run_route(self.scene, iterations, stream, stream, cancel);
            let timed = self.time_assessed(self.scene, &route, cancel);
            (route, timed)
        } else {
            let biased = self.scene.with_extra_zones(&self.keep_out_objects(
                key.candidate,
                centres,
                &key.arm_keep_out,
            ));
            let iterations = key.run_iterations(self.resolved.max_iterations);
            let route = self.run_route(&biased, iterations, stream, stream, cancel);
            // Arm keep-outs bind the smoothing too; diversity keep-outs only push the search.
            let plan_scene = if key.arm_keep_out.is_empty() {
                self.scene
            } else {
                &biased
            };
            let timed = self.time_assessed(plan_scene, &route, cancel);
            (route, timed)
        };
        let (timed, reach) = timed;
        let resampled = self.resample(&timed);
        if key.keep_out.is_none()
            && timed.is_none()
            && key.k + 1 < self.resolved.tries[key.candidate as usize]
            && !cancel.load(Ordering::Relaxed)
        {
            let mut next = TryKey {
                k: key.k + 1,
                after_no_path: key.after_no_path + 1,
                ..key.clone()
            };
            // As `finalize` keys it: the next repair adds the failure centre of the unchanged
            // kept path, the one this repair added.
            if let Some(&last) = key.arm_keep_out.last() {
                next.arm_keep_out.push(last);
            }
            let rank = next.rank();
            board.push_certain(next, rank);
        }
        TryResult {
            route,
            timed,
            resampled,
            reach,
        }
    }

    /// Decides candidate `i` given the accepted paths before it (resampled), running
    /// replacement tries when it found no path or is too close to one of them. Tries are
    /// obtained from `board`, where spare threads may have run them already; while this thread
    /// waits for a try, up to `lookahead` further tries are guessed (the ones that follow if this
    /// one changes nothing), so spare threads can run them meanwhile.
    pub(super) fn finalize(
        &self,
        i: u32,
        primary: Primary,
        accepted: &[AcceptedRoute],
        board: &TryBoard,
        lookahead: u32,
    ) -> Decided {
        let div = self.request.tuning.diversity;
        let closest = |res: &[Point]| -> Option<Resemblance> {
            accepted
                .iter()
                .filter(|a| !a.resampled.is_empty())
                .map(|a| Resemblance {
                    index: a.index,
                    frechet_m: discrete_frechet(res, &a.resampled),
                })
                .filter(|r| r.frechet_m < div.threshold_m)
                .min_by(|x, y| {
                    x.frechet_m
                        .total_cmp(&y.frechet_m)
                        .then(x.index.cmp(&y.index))
                })
        };
        let min_sep = |res: &[Point]| -> Real {
            accepted
                .iter()
                .filter(|a| !a.resampled.is_empty())
                .map(|a| discrete_frechet(res, &a.resampled))
                .fold(Real::INFINITY, Real::min)
        };
        let run = |key: &TryKey, cancel: &AtomicBool| self.run_try(board, key, cancel);
        let Primary {
            route,
            timed,
            resampled,
            reach,
        } = primary;
        let primary_iters = route.as_ref().map_or(0, |r| r.iterations_run);
        let primary_stopped = route.as_ref().is_some_and(|r| r.stopped);
        let tries = self.resolved.tries[i as usize];
        let mut kept = Kept {
            route,
            timed,
            resampled,
            reach,
            replaced_by_try: None,
        };
        let mut tries_run = 0;
        let mut k = 0;
        let key_at = |k: u32,
                      after_no_path: u32,
                      keep_out: Option<Vec<Point>>,
                      arm_keep_out: &[Point]| TryKey {
            candidate: i,
            k,
            iterations: primary_iters.max(1),
            after_no_path,
            keep_out,
            arm_keep_out: arm_keep_out.to_vec(),
        };
        // A primary that found nothing within a full budget is rerun on its replacement
        // streams (one stream per try, shared with the repairs and diversity tries below).
        if kept.timed.is_none() && !primary_stopped {
            while k < tries && !self.stop.load(Ordering::Relaxed) {
                tries_run += 1;
                // The primary and the `k` reruns before this one found nothing.
                let key = key_at(k, k + 1, None, &[]);
                k += 1;
                board.guess(&key.guesses(None, lookahead, tries));
                let t = board.obtain(&key, &run);
                if t.timed.is_some() {
                    kept = Kept::from_try(t, k - 1);
                    break;
                }
            }
        }
        // Arm repairs: a path the arm cannot follow is replanned with a keep-out on the tool
        // position where the arm failed (accumulated over the repairs), so the search goes
        // elsewhere; every path found is assessed again.
        let mut arm_centres: Vec<Point> = Vec::new();
        let mut repairs_without_path = 0;
        while kept.timed.is_some() && !kept.executable() {
            if k >= tries || self.stop.load(Ordering::Relaxed) {
                break;
            }
            let Some(centre) = self.arm_repair_centre(kept.reach.as_ref()) else {
                break;
            };
            arm_centres.push(centre);
            tries_run += 1;
            let key = key_at(k, repairs_without_path, None, &arm_centres);
            k += 1;
            let t = board.obtain(&key, &run);
            if t.timed.is_some() {
                kept = Kept::from_try(t, k - 1);
                repairs_without_path = 0;
            } else {
                repairs_without_path += 1;
            }
        }
        if kept.timed.is_some() && kept.executable() {
            let mut similar = closest(&kept.resampled);
            let mut centres: Vec<Point> = Vec::new();
            let mut best_sep = min_sep(&kept.resampled);
            while let Some(Resemblance { index: j, .. }) = similar {
                if k >= tries || self.stop.load(Ordering::Relaxed) {
                    break;
                }
                // Keep the rerun away from the earlier route it resembles.
                let apex_j = accepted
                    .iter()
                    .find(|a| a.index == j)
                    .and_then(|a| apex(&a.resampled));
                centres.extend(apex_j);
                let biased =
                    self.scene
                        .with_extra_zones(&self.keep_out_objects(i, &centres, &arm_centres));
                let endpoints_clear = self.waypoints.iter().all(|p| biased.point_free(p));
                tries_run += 1;
                let key = key_at(k, 0, Some(centres.clone()), &arm_centres);
                k += 1;
                if !endpoints_clear {
                    break;
                }
                // If this try changes nothing, the next ones resemble `j` again and add its
                // apex once more.
                board.guess(&key.guesses(apex_j, lookahead, tries));
                let t = board.obtain(&key, &run);
                // Timed and checked against the real scene, and executable by the arm.
                let executable = t
                    .reach
                    .as_ref()
                    .is_none_or(|r| !r.checked || r.executable());
                if t.timed.is_none() || !executable {
                    continue;
                }
                let sep = min_sep(&t.resampled);
                if sep > best_sep {
                    best_sep = sep;
                    kept = Kept::from_try(t, k - 1);
                    similar = closest(&kept.resampled);
                }
            }
        }
        board.drop_where(|key| key.candidate == i);
        let executable = kept.executable();
        let Kept {
            route,
            timed,
            resampled: res,
            reach,
            replaced_by_try,
        } = kept;
        let similar_to = if timed.is_some() && executable {
            closest(&res).map(|r| r.index)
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
        if let Some(TimedRoute {
            path: t,
            clearance_m: clearance,
        }) = timed
        {
            let reach = reach.unwrap_or_else(|| self.assess(&t));
            c.status = if executable {
                CandidateStatus::Ok
            } else {
                c.blocked_by = reach.failure.as_ref().and_then(|f| match &f.kind {
                    ArmFailureKind::Contact { with, .. } => Some(with.clone()),
                    _ => None,
                });
                CandidateStatus::ArmBlocked
            };
            c.length_m = t.length_m;
            c.min_clearance_m = clearance;
            c.used_spline = t.used_spline;
            c.waypoints = t.waypoints;
            c.duration_s = t.duration_s;
            // The times stretched to meet the joint limits (the arm's assessment ran on them).
            if reach.time_scale > 1.0 {
                c.duration_s *= reach.time_scale;
                for w in &mut c.waypoints {
                    w.time_s *= reach.time_scale;
                }
            }
            c.reachability = reach;
        }
        Decided {
            candidate: c,
            resampled: if executable { res } else { Vec::new() },
        }
    }
}
