//! Post-processing of a planned polyline into a timed tool path, as in the seed paper:
//! shortcut pruning, uniform cubic-spline resampling, cosine time scaling and SLERP.
//!
//! Contract:
//! - [`shortcut`] never lengthens the path and never moves the start, the vias or the goal (each
//!   leg is shortened on its own). Greedy vertex pruning is deterministic; the random shortcuts
//!   between points on the polyline use the stream the caller passes (`SHORTCUT_BASE + i`).
//!   Shortcuts must clear the obstacles by a further `slack_m`, so the shortened path does not
//!   graze the margin and its spline can pass the exact check.
//! - [`time_path`] fits a natural cubic spline (chord-length parameter) through the pruned
//!   polyline, densified to knots every `knot_spacing_m` (so corners are rounded locally), and
//!   places `samples` waypoints uniformly in time, at arc-length progress
//!   `s = 0.5 - 0.5 cos(pi u)` ([`crate::timing::cosine_progress`]): velocity is zero at both
//!   ends. The polyline through the output waypoints is checked exactly against the scene; if it
//!   clips anything the pruned polyline is used instead, and then its interior corners are added
//!   as extra waypoints (at their own times) so that no chord cuts a corner. The vias are always
//!   waypoints, so the path passes through them exactly: a path has `samples` plus the number of
//!   vias (plus, for the polyline fallback, its corners) waypoints.
//! - Orientation goes from the start to the goal through the vias, SLERP on the shortest arc
//!   within each leg, by arc-length fraction of that leg.
//! - The duration is the requested one, or the shortest one that keeps the cosine law within the
//!   tool's linear speed, linear acceleration and angular speed limits.

use crate::math::{Point, Real, Vec3};
use crate::scene::PreparedScene;
use crate::seeds::unit_f64;
use crate::timing::cosine_progress;
use nalgebra::UnitQuaternion;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Smoothing parameters; see [`SmoothingConfig::default`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothingConfig {
    /// Random shortcut attempts per path (shared out over the legs).
    pub shortcut_tries: u32,
    /// Extra clearance a shortcut must keep beyond the scene's inflation (m).
    pub slack_m: Real,
    /// Fit a cubic spline (false: resample the pruned polyline).
    pub spline: bool,
    /// Spacing of the dense spline evaluation used for arc length (m).
    pub spline_resolution_m: Real,
    /// Spacing of the spline's knots along the pruned polyline (m).
    pub knot_spacing_m: Real,
    /// String-tightening sweeps after the random shortcuts.
    pub tighten_sweeps: u32,
}

impl Default for SmoothingConfig {
    /// 100 shortcut tries (enough to pull a 20-node RRT* path taut in the benchmark scenes),
    /// 5 mm slack, spline on, 5 mm spline resolution, knots every 5 cm (corners are rounded
    /// over about one knot spacing), up to 40 tightening sweeps.
    fn default() -> Self {
        SmoothingConfig {
            shortcut_tries: 100,
            slack_m: 0.005,
            spline: true,
            spline_resolution_m: 0.005,
            knot_spacing_m: 0.05,
            tighten_sweeps: 40,
        }
    }
}

/// Tool limits that set the duration when none is requested.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolLimits {
    /// Peak linear speed of the tool point (m/s).
    pub max_speed_m_s: Real,
    /// Peak linear acceleration (m/s^2).
    pub max_accel_m_s2: Real,
    /// Peak angular speed of the tool (rad/s).
    pub max_angular_speed_rad_s: Real,
}

impl Default for ToolLimits {
    /// Half of the Gen3's 0.5 m/s Cartesian speed limit, 0.5 m/s^2, and 0.8 rad/s (about half of
    /// its 100 deg/s orientation limit): a conservative default for a human-supervised arm.
    fn default() -> Self {
        ToolLimits {
            max_speed_m_s: 0.25,
            max_accel_m_s2: 0.5,
            max_angular_speed_rad_s: 0.8,
        }
    }
}

/// One timed tool pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedWaypoint {
    /// Time from the start of the path (s).
    pub time_s: Real,
    /// Tool point in the base frame (m).
    pub position_m: Point,
    /// Tool orientation in the base frame.
    pub orientation: UnitQuaternion<Real>,
}

/// A timed path.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedPath {
    /// Waypoints in time order, first at 0, last at `duration_s`.
    pub waypoints: Vec<TimedWaypoint>,
    /// Length of the polyline through the waypoints (m).
    pub length_m: Real,
    /// Duration (s).
    pub duration_s: Real,
    /// Whether the spline was kept (false: the pruned polyline was used).
    pub used_spline: bool,
}

fn polyline_length(p: &[Point]) -> Real {
    p.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Greedy pruning of one leg: from each kept vertex jump to the farthest vertex visible.
fn prune_leg(scene: &PreparedScene, leg: &[Point], slack_m: Real, out: &mut Vec<Point>) {
    out.clear();
    let Some(first) = leg.first() else { return };
    out.push(*first);
    let n = leg.len();
    let mut i = 0;
    while i + 1 < n {
        let mut j = n - 1;
        while j > i + 1 && !scene.segment_free_with_slack(&leg[i], &leg[j], slack_m) {
            j -= 1;
        }
        out.push(leg[j]);
        i = j;
    }
}

fn point_at(leg: &[Point], cum: &[Real], s: Real) -> (usize, Point) {
    // Segment k spans cum[k]..cum[k+1].
    let k = match cum.binary_search_by(|c| c.total_cmp(&s)) {
        Ok(k) => k.min(leg.len().saturating_sub(2)),
        Err(k) => k.saturating_sub(1).min(leg.len().saturating_sub(2)),
    };
    let h = cum[k + 1] - cum[k];
    let t = if h > 0.0 {
        ((s - cum[k]) / h).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (k, leg[k] + (leg[k + 1] - leg[k]) * t)
}

fn cumulative(leg: &[Point], cum: &mut Vec<Real>) {
    cum.clear();
    let mut acc = 0.0;
    cum.push(0.0);
    for w in leg.windows(2) {
        acc += (w[1] - w[0]).norm();
        cum.push(acc);
    }
}

/// String tightening: each interior vertex moves toward the midpoint of its neighbours as far
/// as both of its segments stay free (bisection, `TIGHTEN_BISECTIONS` halvings), for
/// `cfg.tighten_sweeps` sweeps. Moving a vertex toward that midpoint never lengthens the path
/// (the triangle inequality), and it lets vertices slide along obstacles, which random shortcuts
/// between fixed polyline points cannot do in a narrow window.
fn tighten(scene: &PreparedScene, leg: &mut [Point], cfg: &SmoothingConfig) {
    const TIGHTEN_BISECTIONS: u32 = 6;
    if leg.len() < 3 {
        return;
    }
    for _ in 0..cfg.tighten_sweeps {
        let mut moved = false;
        for k in 1..leg.len() - 1 {
            let (prev, cur, next) = (leg[k - 1], leg[k], leg[k + 1]);
            let target = Point::from((prev.coords + next.coords) * 0.5);
            let mut t = 1.0;
            for _ in 0..TIGHTEN_BISECTIONS {
                let cand = cur + (target - cur) * t;
                if scene.segment_free_with_slack(&prev, &cand, cfg.slack_m)
                    && scene.segment_free_with_slack(&cand, &next, cfg.slack_m)
                {
                    let old = (cur - prev).norm() + (next - cur).norm();
                    let new = (cand - prev).norm() + (next - cand).norm();
                    if new < old - 1e-9 {
                        leg[k] = cand;
                        moved = true;
                    }
                    break;
                }
                t *= 0.5;
            }
        }
        if !moved {
            break;
        }
    }
}

/// Shortens `path` in place, leg by leg (`leg_ends[l]` is the index of the end of leg `l`;
/// updated). Never lengthens a leg; keeps the start, vias and goal.
pub fn shortcut(
    scene: &PreparedScene,
    path: &mut Vec<Point>,
    leg_ends: &mut Vec<usize>,
    cfg: &SmoothingConfig,
    rng: &mut ChaCha8Rng,
) {
    if path.len() < 2 || leg_ends.is_empty() {
        return;
    }
    let legs = leg_ends.len();
    let tries_per_leg = cfg.shortcut_tries / legs as u32;
    let mut out: Vec<Point> = Vec::with_capacity(path.len());
    let mut new_ends = Vec::with_capacity(legs);
    let mut leg: Vec<Point> = Vec::new();
    let mut tmp: Vec<Point> = Vec::new();
    let mut cum: Vec<Real> = Vec::new();
    let mut begin = 0;
    for &end in leg_ends.iter() {
        let Some(src) = path.get(begin..=end) else {
            return;
        };
        prune_leg(scene, src, cfg.slack_m, &mut leg);
        for _ in 0..tries_per_leg {
            if leg.len() < 3 {
                break;
            }
            cumulative(&leg, &mut cum);
            let total = cum[cum.len() - 1];
            let mut s1 = unit_f64(rng) * total;
            let mut s2 = unit_f64(rng) * total;
            if s1 > s2 {
                std::mem::swap(&mut s1, &mut s2);
            }
            let (i, a) = point_at(&leg, &cum, s1);
            let (j, b) = point_at(&leg, &cum, s2);
            if i == j {
                continue;
            }
            let old = (leg[i + 1] - a).norm() + (cum[j] - cum[i + 1]) + (b - leg[j]).norm();
            if (b - a).norm() >= old || !scene.segment_free_with_slack(&a, &b, cfg.slack_m) {
                continue;
            }
            tmp.clear();
            tmp.extend_from_slice(&leg[..=i]);
            if a != leg[i] {
                tmp.push(a);
            }
            if b != leg[j + 1] {
                tmp.push(b);
            }
            tmp.extend_from_slice(&leg[j + 1..]);
            std::mem::swap(&mut leg, &mut tmp);
        }
        tighten(scene, &mut leg, cfg);
        prune_leg(scene, &leg.clone(), cfg.slack_m, &mut tmp);
        let skip = usize::from(!out.is_empty());
        out.extend(tmp.iter().skip(skip));
        new_ends.push(out.len() - 1);
        begin = end;
    }
    *path = out;
    *leg_ends = new_ends;
}

/// Natural cubic spline through `knots` (chord-length parameter), evaluated densely: `out`
/// passes through every knot; `knot_at[k]` is the index in `out` of knot `k`.
fn spline_dense(
    knots: &[Point],
    resolution_m: Real,
    out: &mut Vec<Point>,
    knot_at: &mut Vec<usize>,
) {
    out.clear();
    knot_at.clear();
    let n = knots.len();
    if n < 3 {
        out.extend_from_slice(knots);
        knot_at.extend(0..n);
        return;
    }
    let h: Vec<Real> = knots
        .windows(2)
        .map(|w| (w[1] - w[0]).norm().max(1e-12))
        .collect();
    // Second derivatives m[k]; natural ends m[0] = m[n-1] = 0. Thomas algorithm.
    let mut m = vec![Vec3::zeros(); n];
    let mut c_prime = vec![0.0; n];
    let mut d_prime = vec![Vec3::zeros(); n];
    for k in 1..n - 1 {
        let a = h[k - 1];
        let b = 2.0 * (h[k - 1] + h[k]);
        let c = h[k];
        let d = 6.0 * ((knots[k + 1] - knots[k]) / h[k] - (knots[k] - knots[k - 1]) / h[k - 1]);
        let denom = b - a * c_prime[k - 1];
        c_prime[k] = c / denom;
        d_prime[k] = (d - d_prime[k - 1] * a) / denom;
    }
    for k in (1..n - 1).rev() {
        m[k] = d_prime[k] - m[k + 1] * c_prime[k];
    }
    for k in 0..n - 1 {
        knot_at.push(out.len());
        let steps = ((h[k] / resolution_m).ceil() as usize).max(1);
        for s in 0..steps {
            let b = s as Real / steps as Real;
            let a = 1.0 - b;
            let p = knots[k].coords * a
                + knots[k + 1].coords * b
                + (m[k] * (a * a * a - a) + m[k + 1] * (b * b * b - b)) * (h[k] * h[k] / 6.0);
            out.push(Point::from(p));
        }
    }
    knot_at.push(out.len());
    out.push(knots[n - 1]);
}

pub(crate) fn slerp_shortest(
    a: &UnitQuaternion<Real>,
    b: &UnitQuaternion<Real>,
    t: Real,
) -> UnitQuaternion<Real> {
    // a * (a^-1 b)^t: the scaled axis has an angle in [0, pi], so this is the shortest arc
    // (q versus -q handled), and well defined even at exactly pi.
    let rel = a.inverse() * b;
    a * UnitQuaternion::from_scaled_axis(rel.scaled_axis() * t)
}

/// The duration (s) that keeps the cosine law within `limits` for a path of `length_m` whose
/// steepest leg turns `max_rad_per_m` radians per metre (or `total_rotation_rad` if the path has
/// no length).
pub fn duration_for(
    length_m: Real,
    max_rad_per_m: Real,
    total_rotation_rad: Real,
    limits: &ToolLimits,
) -> Real {
    let by_speed = PI * length_m / (2.0 * limits.max_speed_m_s);
    let by_accel = PI * (length_m / (2.0 * limits.max_accel_m_s2)).sqrt();
    let by_turn = if length_m > 0.0 {
        PI * length_m * max_rad_per_m / (2.0 * limits.max_angular_speed_rad_s)
    } else {
        PI * total_rotation_rad / (2.0 * limits.max_angular_speed_rad_s)
    };
    by_speed.max(by_accel).max(by_turn)
}

/// Samples the curve `dense` (through the knots; `pins` = indices in `dense` that must be
/// waypoints) into timed waypoints.
fn sample_timed(
    dense: &[Point],
    pins: &[usize],
    via_at: &[usize],
    orientations: &[UnitQuaternion<Real>],
    samples: usize,
    duration_s: Option<Real>,
    limits: &ToolLimits,
) -> (Vec<TimedWaypoint>, Real) {
    let mut cum = Vec::with_capacity(dense.len());
    cumulative(dense, &mut cum);
    let total = cum.last().copied().unwrap_or(0.0);
    // Arc length at each leg end (via_at holds the dense index of start, vias, goal).
    let leg_arc: Vec<Real> = via_at
        .iter()
        .map(|&k| cum.get(k).copied().unwrap_or(total))
        .collect();
    let mut max_rad_per_m: Real = 0.0;
    let mut total_rot = 0.0;
    for l in 0..orientations.len().saturating_sub(1) {
        let ang = orientations[l].angle_to(&orientations[l + 1]);
        total_rot += ang;
        let len =
            leg_arc.get(l + 1).copied().unwrap_or(total) - leg_arc.get(l).copied().unwrap_or(0.0);
        if len > 1e-9 {
            max_rad_per_m = max_rad_per_m.max(ang / len);
        } else if ang > 0.0 {
            // A rotation in place at a via: spread over the whole path (rare; conservative).
            max_rad_per_m = max_rad_per_m.max(ang / total.max(1e-9));
        }
    }
    let duration =
        duration_s.unwrap_or_else(|| duration_for(total, max_rad_per_m, total_rot, limits));
    // (arc, u) pairs: uniform in time, plus the pins at their own times.
    let samples = samples.max(2);
    let mut arcs: Vec<(Real, Real)> = (0..samples)
        .map(|j| {
            let u = j as Real / (samples - 1) as Real;
            (cosine_progress(u) * total, u)
        })
        .collect();
    for &k in pins {
        let a = cum.get(k).copied().unwrap_or(total);
        if a <= 0.0 || a >= total {
            continue;
        }
        let s = a / total;
        let u = (1.0 - 2.0 * s).clamp(-1.0, 1.0).acos() / PI;
        arcs.push((a, u));
    }
    arcs.sort_by(|x, y| x.1.total_cmp(&y.1));
    arcs.dedup_by(|x, y| x.1 == y.1);
    let orientation_at = |a: Real, u: Real| -> UnitQuaternion<Real> {
        let n = orientations.len();
        if n == 0 {
            return UnitQuaternion::identity();
        }
        if n == 1 || total <= 0.0 {
            // No length: turn over time.
            let s = cosine_progress(u);
            let legs = (n - 1) as Real;
            let x = (s * legs).min(legs - 1e-12);
            let l = x.floor() as usize;
            return slerp_shortest(
                &orientations[l],
                &orientations[(l + 1).min(n - 1)],
                x - l as Real,
            );
        }
        let mut l = 0;
        while l + 2 < n && a > leg_arc.get(l + 1).copied().unwrap_or(total) {
            l += 1;
        }
        let a0 = leg_arc.get(l).copied().unwrap_or(0.0);
        let a1 = leg_arc.get(l + 1).copied().unwrap_or(total);
        let f = if a1 > a0 {
            ((a - a0) / (a1 - a0)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        slerp_shortest(&orientations[l], &orientations[l + 1], f)
    };
    let waypoints = arcs
        .iter()
        .map(|&(a, u)| {
            let position_m = if dense.len() >= 2 {
                point_at(dense, &cum, a).1
            } else {
                dense.first().copied().unwrap_or_else(Point::origin)
            };
            TimedWaypoint {
                time_s: u * duration,
                position_m,
                orientation: orientation_at(a, u),
            }
        })
        .collect();
    (waypoints, duration)
}

/// How a path is timed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathTiming {
    /// Uniform-time waypoints (at least 2).
    pub samples: usize,
    /// Requested duration (s), or `None` for the shortest within `limits`.
    pub duration_s: Option<Real>,
    /// Tool limits used when no duration is requested.
    pub limits: ToolLimits,
}

/// Turns a pruned polyline (start, ..., goal; `leg_ends` the indices of vias and goal) into a
/// timed path with `samples` uniform-time waypoints (plus pinned ones, see the module doc).
/// `orientations` holds the start, via and goal orientations (one more than `leg_ends`).
pub fn time_path(
    scene: &PreparedScene,
    polyline: &[Point],
    leg_ends: &[usize],
    orientations: &[UnitQuaternion<Real>],
    timing: &PathTiming,
    cfg: &SmoothingConfig,
) -> TimedPath {
    let PathTiming {
        samples,
        duration_s,
        limits,
    } = *timing;
    let limits = &limits;
    let mut via_knots: Vec<usize> = Vec::with_capacity(leg_ends.len() + 1);
    via_knots.push(0);
    via_knots.extend_from_slice(leg_ends);
    let valid = |w: &[TimedWaypoint]| {
        w.windows(2)
            .all(|p| scene.segment_free(&p[0].position_m, &p[1].position_m))
    };
    if cfg.spline && polyline.len() >= 3 {
        let mut dense = Vec::new();
        let mut knot_at = Vec::new();
        // Densify: knots every `knot_spacing_m` along the polyline, so the spline rounds each
        // corner locally instead of swinging wide between far-apart vertices.
        let mut knots = Vec::with_capacity(polyline.len() * 4);
        let mut vertex_knot = Vec::with_capacity(polyline.len());
        for w in polyline.windows(2) {
            vertex_knot.push(knots.len());
            let pieces = ((w[1] - w[0]).norm() / cfg.knot_spacing_m.max(1e-3))
                .ceil()
                .max(1.0) as usize;
            for k in 0..pieces {
                knots.push(w[0] + (w[1] - w[0]) * (k as Real / pieces as Real));
            }
        }
        vertex_knot.push(knots.len());
        knots.push(polyline[polyline.len() - 1]);
        spline_dense(&knots, cfg.spline_resolution_m, &mut dense, &mut knot_at);
        let via_at: Vec<usize> = via_knots
            .iter()
            .map(|&k| {
                vertex_knot
                    .get(k)
                    .and_then(|&kk| knot_at.get(kk))
                    .copied()
                    .unwrap_or(0)
            })
            .collect();
        let pins: Vec<usize> = via_at[1..via_at.len().saturating_sub(1).max(1)].to_vec();
        let (w, d) = sample_timed(
            &dense,
            &pins,
            &via_at,
            orientations,
            samples,
            duration_s,
            limits,
        );
        if valid(&w) {
            let length_m = polyline_length(&w.iter().map(|p| p.position_m).collect::<Vec<_>>());
            return TimedPath {
                waypoints: w,
                length_m,
                duration_s: d,
                used_spline: true,
            };
        }
    }
    // Polyline fallback: every interior corner is a waypoint, so no chord cuts one.
    let pins: Vec<usize> = (1..polyline.len().saturating_sub(1)).collect();
    let (w, d) = sample_timed(
        polyline,
        &pins,
        &via_knots,
        orientations,
        samples,
        duration_s,
        limits,
    );
    let length_m = w
        .windows(2)
        .map(|p| (p[1].position_m - p[0].position_m).norm())
        .sum();
    TimedPath {
        waypoints: w,
        length_m,
        duration_s: d,
        used_spline: false,
    }
}

/// Resamples a polyline to `m` points evenly spaced in arc length (for path comparisons).
pub fn resample_uniform(polyline: &[Point], m: usize, out: &mut Vec<Point>) {
    out.clear();
    if polyline.is_empty() || m == 0 {
        return;
    }
    if polyline.len() == 1 || m == 1 {
        out.resize(m, polyline[0]);
        return;
    }
    let mut cum = Vec::with_capacity(polyline.len());
    cumulative(polyline, &mut cum);
    let total = cum[cum.len() - 1];
    for j in 0..m {
        let s = total * j as Real / (m - 1) as Real;
        out.push(point_at(polyline, &cum, s).1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Pose;
    use crate::scene::{Bounds, ObjectShape, Scene, SceneObject};
    use crate::seeds;

    fn scene() -> PreparedScene {
        Scene {
            obstacles: vec![SceneObject {
                id: "b".into(),
                base_from_object: Pose::translation(0.0, 0.0, 0.5),
                shape: ObjectShape::Box {
                    half_extents_m: Vec3::new(0.1, 0.3, 0.3),
                },
            }],
            protection_zones: vec![],
            bounds: Bounds {
                low_m: Point::new(-1.0, -1.0, 0.0),
                high_m: Point::new(1.0, 1.0, 1.2),
            },
            margin_m: 0.05,
        }
        .prepare(8)
        .unwrap()
    }

    fn detour() -> Vec<Point> {
        // A zig-zag around the box over its top.
        vec![
            Point::new(-0.6, 0.0, 0.5),
            Point::new(-0.5, 0.2, 0.7),
            Point::new(-0.3, -0.1, 0.95),
            Point::new(0.0, 0.1, 1.0),
            Point::new(0.3, -0.2, 0.95),
            Point::new(0.5, 0.1, 0.7),
            Point::new(0.6, 0.0, 0.5),
        ]
    }

    #[test]
    fn shortcut_shortens_keeps_ends_and_stays_valid() {
        let s = scene();
        let mut p = detour();
        for w in p.windows(2) {
            assert!(s.segment_free(&w[0], &w[1]));
        }
        let before = polyline_length(&p);
        let mut ends = vec![p.len() - 1];
        let mut rng = seeds::rng(1, seeds::SHORTCUT_BASE);
        shortcut(&s, &mut p, &mut ends, &SmoothingConfig::default(), &mut rng);
        let after = polyline_length(&p);
        assert!(after < before, "{after} >= {before}");
        assert_eq!(p[0], detour()[0]);
        assert_eq!(*p.last().unwrap(), *detour().last().unwrap());
        assert_eq!(ends, vec![p.len() - 1]);
        for w in p.windows(2) {
            assert!(s.segment_free(&w[0], &w[1]));
        }
    }

    #[test]
    fn timed_path_starts_and_ends_at_rest_and_is_valid() {
        let s = scene();
        let mut p = detour();
        let mut ends = vec![p.len() - 1];
        let mut rng = seeds::rng(2, seeds::SHORTCUT_BASE);
        shortcut(&s, &mut p, &mut ends, &SmoothingConfig::default(), &mut rng);
        let q0 = UnitQuaternion::identity();
        let q1 = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0);
        let t = time_path(
            &s,
            &p,
            &ends,
            &[q0, q1],
            &PathTiming {
                samples: 50,
                duration_s: None,
                limits: ToolLimits::default(),
            },
            &SmoothingConfig::default(),
        );
        let w = &t.waypoints;
        assert!(w.len() >= 50);
        assert_eq!(w[0].time_s, 0.0);
        assert!((w[w.len() - 1].time_s - t.duration_s).abs() < 1e-12);
        assert_eq!(w[0].position_m, p[0]);
        assert!((w[w.len() - 1].position_m - p[p.len() - 1]).norm() < 1e-12);
        for pair in w.windows(2) {
            assert!(pair[1].time_s > pair[0].time_s);
            assert!(s.segment_free(&pair[0].position_m, &pair[1].position_m));
        }
        // Rest at both ends: the first and last steps are much shorter than the middle ones.
        let step = |k: usize| (w[k + 1].position_m - w[k].position_m).norm();
        assert!(step(0) < 0.1 * step(w.len() / 2));
        assert!(step(w.len() - 2) < 0.1 * step(w.len() / 2));
        // Orientation ends exactly at the goal's.
        assert!(w[w.len() - 1].orientation.angle_to(&q1) < 1e-9);
        assert!(w[0].orientation.angle_to(&q0) < 1e-12);
        // Limits respected by the derived duration.
        let v_peak = t.length_m * PI / (2.0 * t.duration_s);
        assert!(v_peak <= ToolLimits::default().max_speed_m_s + 1e-9);
    }

    #[test]
    fn slerp_takes_the_short_way_for_negated_quaternions() {
        let a = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2);
        let b = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.6);
        let minus_b = UnitQuaternion::new_unchecked(-b.into_inner());
        let m1 = slerp_shortest(&a, &b, 0.5);
        let m2 = slerp_shortest(&a, &minus_b, 0.5);
        assert!(m1.angle_to(&m2) < 1e-12);
        assert!((m1.angle_to(&a) - 0.2).abs() < 1e-12);
        // Exactly pi apart: still defined.
        let c = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2 + PI);
        assert!((slerp_shortest(&a, &c, 0.5).angle_to(&a) - PI / 2.0).abs() < 1e-9);
    }

    #[test]
    fn vias_are_waypoints_and_orientation_passes_them() {
        let s = scene();
        let p = vec![
            Point::new(-0.6, 0.0, 0.5),
            Point::new(-0.6, 0.5, 0.9),
            Point::new(0.6, 0.5, 0.9),
            Point::new(0.6, 0.0, 0.5),
        ];
        let ends = vec![1, 3];
        let qs = [
            UnitQuaternion::identity(),
            UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
        ];
        let t = time_path(
            &s,
            &p,
            &ends,
            &qs,
            &PathTiming {
                samples: 40,
                duration_s: Some(4.0),
                limits: ToolLimits::default(),
            },
            &SmoothingConfig::default(),
        );
        assert_eq!(t.duration_s, 4.0);
        let via = t
            .waypoints
            .iter()
            .find(|w| (w.position_m - p[1]).norm() < 1e-9)
            .expect("via is a waypoint");
        assert!(via.orientation.angle_to(&qs[1]) < 1e-6);
    }

    #[test]
    fn resample_is_uniform() {
        let p = vec![
            Point::new(0.0, 0.0, 0.0),
            Point::new(1.0, 0.0, 0.0),
            Point::new(1.0, 1.0, 0.0),
        ];
        let mut out = Vec::new();
        resample_uniform(&p, 5, &mut out);
        assert_eq!(out.len(), 5);
        assert!((out[2] - Point::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((out[1] - Point::new(0.5, 0.0, 0.0)).norm() < 1e-12);
    }
}
