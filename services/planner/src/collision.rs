//! Whole-arm collision checking: the model's collision bodies (link capsules, gripper cuboid) at
//! a configuration against a [`PreparedScene`] (obstacles inflated by the margin, protection
//! zones not inflated) and against each other (the model's self-collision pairs), and along
//! joint paths with a guarantee that nothing slips between two checked configurations.
//!
//! Contract:
//! - [`ArmChecker::check`] reports the first contact at one configuration, in a fixed order
//!   (bodies in model order, each against objects in scene order, then self pairs in model order).
//! - [`ArmChecker::check_path`] treats the path as linear interpolation in joint space between
//!   consecutive configurations and checks it by conservative advancement: at a checked
//!   configuration each body keeps a clearance `c` beyond what it must keep (the obstacle's margin,
//!   0 for zones and other bodies), and no point of a body can move farther than
//!   `sum_j R[b][j] |dq_j|` for a joint change `dq`, where `R[b][j]` bounds the distance of any
//!   point of body `b` from joint `j`'s axis (the chain's link lengths from that joint to the body
//!   plus the body's own extent; valid at every configuration). Along a segment the checker
//!   uses the smaller `sum_j min(R[b][j], D[b][j] + sum_{k>j} R[b][k] |dq_k|) |dq_j|`, where
//!   `D[b][j]` is the body's farthest distance from joint `j`'s axis at the segment's first
//!   configuration (the distance can grow only through the joints after `j`). The next configuration checked
//!   is the farthest one at which every body's motion bound stays below its own clearance (for a
//!   self pair, the two bodies' bounds together below theirs, since both move). So the whole
//!   continuous path is clear whenever it is reported clear. A clearance below
//!   [`MIN_ADVANCE_CLEARANCE_M`] counts as contact (the advancement would otherwise crawl).
//! - [`ArmChecker::check_strict`] is the point check at that floor, and
//!   [`ArmChecker::check_path_to_checked_end`] the path check of a path whose end passed it:
//!   the same verdict as [`ArmChecker::check_path`] without placing the end again (a search
//!   that rejects most pieces at their end checks the end first).
//! - [`ArmChecker::tool_contact`] checks the tool's bodies alone, placed by a tool pose (they
//!   move with it, so no joints are needed): a search refuses a pose at which they touch
//!   something before solving its IK.
//! - Bodies no joint moves (the base link's) are not checked against the scene: a scene
//!   usually holds the surface the robot stands on, and nothing a plan does can change them.
//! - [`ArmChecker::clearance`] is the objects' minimum raw distance (self pairs cannot change
//!   it and are not measured); [`ArmChecker::arm_clearance`] lowers it to the nearest self
//!   pair plus an offset (the scale on which posture compares both); and
//!   [`ArmChecker::near_clearance`] is [`ArmChecker::is_within`] and, when that holds,
//!   `arm_clearance` capped, from one placement and with the same bits.
//! - No allocation per check: frames, body poses and clearances live in the checker.
//! - Distances are closed-form ([`crate::distance`]) for capsules against boxes, balls and
//!   capsules, and for the gripper's box against balls, capsules and the other bodies; box
//!   against box is settled by a face-normal lower bound when that is enough for the verdict
//!   (without a clearance report), is skipped when that bound shows the exact distance could
//!   change neither the verdict nor the reported minimum (with one), and otherwise, like the
//!   rest, comes from parry (GJK, accurate to about 1e-8 m). Clearances above [`CLEARANCE_REPORT_CAP_M`] are not computed
//!   exactly (far objects are skipped by their bounding boxes), so reported minimum clearances
//!   are exact below that cap and "at least the cap" otherwise.

use crate::distance;
use crate::math::{Point, Pose, Real, Vec3};
use crate::model::{BodyShape, RobotModel};
use crate::scene::{PreparedScene, PreparedShape};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::query;
use parry3d_f64::shape::{Capsule, Cuboid, Shape};

/// A clearance below this (m) is treated as contact by the path check.
pub const MIN_ADVANCE_CLEARANCE_M: Real = 1e-4;
/// Clearances above this (m) are reported as this value.
pub const CLEARANCE_REPORT_CAP_M: Real = 0.25;

/// What a body touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactWith {
    /// An object of the scene (index into [`PreparedScene::objects`]).
    Object(usize),
    /// Another collision body of the robot (index into [`RobotModel::collision_bodies`]).
    Body(usize),
}

/// A contact at one configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Contact {
    /// The body (index into [`RobotModel::collision_bodies`]).
    pub body: usize,
    /// What it touched.
    pub with: ContactWith,
}

/// A contact along a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathContact {
    /// The segment between configurations `sample` and `sample + 1` (or the single
    /// configuration `sample` of a one-configuration path).
    pub sample: usize,
    /// Where along that segment, in [0, 1].
    pub t: Real,
    /// The contact.
    pub contact: Contact,
}

/// The result of [`ArmChecker::check_path`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathCheck {
    /// The first contact, if any.
    pub first_contact: Option<PathContact>,
    /// Minimum distance of any body to any raw object (m; capped, see the module doc) over the
    /// configurations checked.
    pub min_clearance_m: Real,
    /// Configurations checked.
    pub configurations_checked: usize,
}

#[derive(Debug, Clone, Copy)]
enum BodyGeom {
    /// In the link frame.
    Capsule(Capsule),
    /// With its pose in the link frame.
    Cuboid(Cuboid, Pose),
}

impl BodyGeom {
    fn shape(&self) -> &dyn Shape {
        match self {
            BodyGeom::Capsule(c) => c,
            BodyGeom::Cuboid(c, _) => c,
        }
    }
}

/// The cap of the point verdicts: above their floor of 0, so that a pair is skipped on its
/// boxes only when they prove it clear (at a cap equal to the floor, touching boxes of a
/// zone, which keeps no margin, would count as proof), and tiny, so that no other pair is
/// measured.
const POINT_CAP: Real = 1e-12;

/// What one pass of [`ArmChecker::clearances`] measures.
#[derive(Debug, Clone, Copy)]
struct Pass {
    /// Slack (in motion units) beyond which pairs are skipped on their boxes.
    cap: Real,
    /// A clearance at or below this is a contact.
    floor: Real,
    /// Clearance kept beyond what each pair requires.
    keep_m: Real,
    /// Whether the raw minimum is measured (see [`ArmChecker::set_report_clearance`]).
    report: bool,
    /// Whether self pairs are checked (they count for verdicts and slack, never for the
    /// raw minimum, which is the objects').
    self_pairs: bool,
    /// Where the raw minimum starts: objects whose boxes are at least this far are skipped
    /// when the pass has no other use for them.
    raw_cap_m: Real,
    /// Whether only the tool's bodies are checked ([`ArmChecker::tool_contact`]).
    tool_only: bool,
}

/// Reusable whole-arm checker for one model.
#[derive(Debug, Clone)]
pub struct ArmChecker<'m> {
    model: &'m RobotModel,
    geoms: Vec<BodyGeom>,
    /// `reach[b * dof + j]`: bound on the distance of body `b`'s points from joint `j`'s axis.
    reach: Vec<Real>,
    /// Whether some joint moves body `b` (bodies fixed to the base are not checked against the
    /// scene, which is expected to hold the robot's mounting surface).
    moving: Vec<bool>,
    frames: Vec<Pose>,
    body_pose: Vec<Pose>,
    body_aabb: Vec<Aabb>,
    /// A capsule body's core segment and radius in the base frame (closed-form distances).
    body_segment: Vec<Option<(Point, Point, Real)>>,
    q: Vec<Real>,
    /// Per joint: the link whose origin its axis passes through, and the axis in that link's
    /// frame (`None` for a joint that moves no link).
    joint_axis: Vec<Option<(usize, Vec3)>>,
    /// Per joint: `|dq_j|` over the path segment being checked.
    dq_abs: Vec<Real>,
    /// `after[b * dof + j]`: how fast body `b` can move relative to joint `j`'s axis over the
    /// segment (m per unit of the segment's parameter): `sum_{k > j} reach[b][k] |dq_k|`.
    after: Vec<Real>,
    /// Per body: the bound on its motion over the path segment being checked (m).
    motion: Vec<Real>,
    /// A motion of 1 for every body: clearances in metres.
    unit_motion: Vec<Real>,
    /// Whether checks compute the raw clearance report (objects within
    /// [`CLEARANCE_REPORT_CAP_M`] are then measured even when they cannot decide the check).
    report_clearance: bool,
    /// Per body: its link's pose in the tool frame for a body of the tool (on a link fixed
    /// past the last actuated joint's, as [`RobotModel::tool_body_reach_m`] counts them).
    tool_from_link: Vec<Option<Pose>>,
    /// How far the tool's bodies reach from the tool point (m).
    tool_reach_m: Real,
}

/// The box of the capsule of core `a`-`b` and radius `r`: per axis, the smaller and the larger
/// end widened by `r`. Comparisons instead of nalgebra's `inf`/`sup` for the reason
/// [`aabb_distance`] gives; the same bits for numbers and a positive `r`.
fn segment_aabb(a: &Point, b: &Point, r: Real) -> Aabb {
    let mut lo = Point::origin();
    let mut hi = Point::origin();
    for i in 0..3 {
        let (x, y) = (a[i], b[i]);
        let (small, large) = if x < y { (x, y) } else { (y, x) };
        lo[i] = small - r;
        hi[i] = large + r;
    }
    Aabb::new(lo, hi)
}

/// Distance between two boxes (0 when they overlap), the lower bound that settles most pairs.
/// Hot: comparisons instead of `f64::max`, whose NaN rules cost several instructions a call.
/// For numbers the result is the same bits; with a NaN coordinate it is never larger than the
/// `f64::max` form's (that axis counts a gap of 0, or the other side's), so no pair that form
/// would measure is skipped.
fn aabb_distance(a: &Aabb, b: &Aabb) -> Real {
    let mut s = 0.0;
    for i in 0..3 {
        let (below, above) = (b.mins[i] - a.maxs[i], a.mins[i] - b.maxs[i]);
        let gap = if below > above { below } else { above };
        let gap = if gap > 0.0 { gap } else { 0.0 };
        s += gap * gap;
    }
    s.sqrt()
}

/// Per collision body of `model`: its link's pose in the tool frame when the link is one of
/// the tool's ([`RobotModel::first_tool_link`]), `None` otherwise. From the home
/// configuration; the pose is the same at every one, up to rounding.
fn tool_links(model: &RobotModel) -> Vec<Option<Pose>> {
    let frames = model.link_frames(model.home_rad());
    let tool_from_base = model.tool_pose(model.home_rad()).inverse();
    let first_tool_link = model.first_tool_link().unwrap_or(usize::MAX);
    model
        .collision_bodies()
        .iter()
        .map(|body| {
            let base_from_link = frames.get(body.link)?;
            (body.link >= first_tool_link).then(|| tool_from_base * base_from_link)
        })
        .collect()
}

impl<'m> ArmChecker<'m> {
    /// A checker for `model`.
    pub fn new(model: &'m RobotModel) -> Self {
        let dof = model.dof();
        let bodies = model.collision_bodies();
        let geoms: Vec<BodyGeom> = bodies
            .iter()
            .map(|b| match &b.shape {
                BodyShape::Capsule { a_m, b_m, radius_m } => {
                    BodyGeom::Capsule(Capsule::new(*a_m, *b_m, *radius_m))
                }
                BodyShape::Cuboid {
                    link_from_box,
                    half_extents_m,
                } => BodyGeom::Cuboid(Cuboid::new(*half_extents_m), *link_from_box),
            })
            .collect();
        // Chain geometry: link i+1 hangs off link i by steps[i]; joint j turns link (its step)+1.
        let steps = &model.steps;
        let mut joint_link = vec![usize::MAX; dof];
        for (i, s) in steps.iter().enumerate() {
            if let Some((j, _)) = s.actuated
                && j < dof
            {
                joint_link[j] = i + 1;
            }
        }
        let step_len: Vec<Real> = steps
            .iter()
            .map(|s| s.parent_from_joint.translation.vector.norm())
            .collect();
        let mut reach = vec![0.0; bodies.len() * dof];
        for (b, body) in bodies.iter().enumerate() {
            let extent = match &body.shape {
                BodyShape::Capsule { a_m, b_m, radius_m } => {
                    a_m.coords.norm().max(b_m.coords.norm()) + radius_m
                }
                BodyShape::Cuboid {
                    link_from_box,
                    half_extents_m,
                } => link_from_box.translation.vector.norm() + half_extents_m.norm(),
            };
            for j in 0..dof {
                let jl = joint_link[j];
                if jl == usize::MAX || jl > body.link {
                    continue;
                }
                // Joint j's axis passes through link jl's origin; the body's link origin is at
                // most the sum of the steps between them away.
                let chain: Real = step_len.get(jl..body.link).map_or(0.0, |s| s.iter().sum());
                reach[b * dof + j] = chain + extent;
            }
        }
        let moving = (0..bodies.len())
            .map(|b| reach[b * dof..(b + 1) * dof].iter().any(|&r| r > 0.0))
            .collect();
        let joint_axis = (0..dof)
            .map(|j| {
                let jl = joint_link[j];
                let (_, axis) = steps.get(jl.checked_sub(1)?)?.actuated?;
                Some((jl, axis.into_inner()))
            })
            .collect();
        let tool_from_link = tool_links(model);
        ArmChecker {
            tool_reach_m: model.tool_body_reach_m(),
            tool_from_link,
            model,
            geoms,
            moving,
            reach,
            frames: vec![Pose::identity(); model.link_names().len()],
            body_pose: vec![Pose::identity(); bodies.len()],
            body_aabb: vec![Aabb::new_invalid(); bodies.len()],
            body_segment: vec![None; bodies.len()],
            q: vec![0.0; dof],
            joint_axis,
            dq_abs: vec![0.0; dof],
            after: vec![0.0; bodies.len() * dof],
            motion: vec![0.0; bodies.len()],
            unit_motion: vec![1.0; bodies.len()],
            report_clearance: true,
        }
    }

    fn place(&mut self, q: &[Real]) {
        self.model.link_frames_into(q, &mut self.frames);
        for (b, body) in self.model.collision_bodies().iter().enumerate() {
            let link = self
                .frames
                .get(body.link)
                .copied()
                .unwrap_or_else(Pose::identity);
            self.place_body(b, link);
        }
    }

    /// Places body `b` with its link at `link` (base frame).
    fn place_body(&mut self, b: usize, link: Pose) {
        let pose = match &self.geoms[b] {
            BodyGeom::Capsule(_) => link,
            BodyGeom::Cuboid(_, link_from_box) => link * link_from_box,
        };
        self.body_pose[b] = pose;
        // A capsule's box is its placed segment's, widened by the radius (what parry's
        // `compute_aabb` does, without the dynamic dispatch).
        let (aabb, segment) = match &self.geoms[b] {
            BodyGeom::Capsule(c) => {
                let (a, e) = (pose * c.segment.a, pose * c.segment.b);
                (segment_aabb(&a, &e, c.radius), Some((a, e, c.radius)))
            }
            BodyGeom::Cuboid(..) => (self.geoms[b].shape().compute_aabb(&pose), None),
        };
        self.body_aabb[b] = aabb;
        self.body_segment[b] = segment;
    }

    /// Smallest clearance beyond the required one, each divided by how far its bodies can move
    /// (`motion[b]` for body `b` against an object, `motion[i] + motion[j]` for a self pair),
    /// with the first contact if a clearance is at or below `floor` (m); pairs whose boxes are
    /// farther apart than `cap` such units are skipped. Also returns the smallest raw distance
    /// seen. With a motion of 1 for every body the result is in metres, self pairs halved.
    fn clearances(
        &self,
        scene: &PreparedScene,
        motion: &[Real],
        pass: Pass,
    ) -> (Real, Real, Option<Contact>) {
        let Pass {
            cap,
            floor,
            keep_m,
            report,
            self_pairs,
            raw_cap_m,
            tool_only,
        } = pass;
        let mut slack = cap;
        let mut raw_min = raw_cap_m;
        let objects = scene.objects();
        for (b, &motion_b) in motion.iter().enumerate().take(self.geoms.len()) {
            if !self.moving[b] || (tool_only && self.tool_from_link[b].is_none()) {
                continue;
            }
            let shape = self.geoms[b].shape();
            for (k, o) in objects.iter().enumerate() {
                // The raw object's box bounds the raw distance from below.
                let lb = aabb_distance(&self.body_aabb[b], &o.aabb_raw);
                if lb - o.inflation_m - keep_m >= slack * motion_b && (!report || lb >= raw_min) {
                    continue;
                }
                let body_box = match &self.geoms[b] {
                    BodyGeom::Cuboid(c, _) => Some((&self.body_pose[b], &c.half_extents)),
                    BodyGeom::Capsule(_) => None,
                };
                let d = match (&self.body_segment[b], body_box, &o.shape) {
                    (Some((a, e, r)), _, PreparedShape::Cuboid(c)) => {
                        let a = o.base_from_shape.inverse_transform_point(a);
                        let e = o.base_from_shape.inverse_transform_point(e);
                        (distance::segment_box(&a, &e, &c.half_extents) - r).max(0.0)
                    }
                    (Some((a, e, r)), _, PreparedShape::Ball(ball)) => {
                        let centre = Point::from(o.base_from_shape.translation.vector);
                        (distance::segment_point(a, e, &centre) - r - ball.radius).max(0.0)
                    }
                    (Some((a, e, r)), _, PreparedShape::Capsule(c)) => {
                        let (c0, c1) = (
                            o.base_from_shape * c.segment.a,
                            o.base_from_shape * c.segment.b,
                        );
                        (distance::segment_segment(a, e, &c0, &c1) - r - c.radius).max(0.0)
                    }
                    (None, Some((pose, half)), PreparedShape::Ball(ball)) => {
                        let centre = pose.inverse_transform_point(&Point::from(
                            o.base_from_shape.translation.vector,
                        ));
                        (distance::point_box(&centre, half) - ball.radius).max(0.0)
                    }
                    (None, Some((pose, half)), PreparedShape::Capsule(c)) => {
                        let body_from_shape = pose.inverse() * o.base_from_shape;
                        let (c0, c1) =
                            (body_from_shape * c.segment.a, body_from_shape * c.segment.b);
                        (distance::segment_box(&c0, &c1, half) - c.radius).max(0.0)
                    }
                    (None, Some((pose, half)), PreparedShape::Cuboid(c)) => {
                        // The face-normal bound settles most box pairs; only a pair it cannot
                        // settle (or a clearance report) needs GJK's exact distance.
                        let lb = distance::box_box_lower_bound(
                            half,
                            &(pose.inverse() * o.base_from_shape),
                            &c.half_extents,
                        );
                        let lb_s = lb - o.inflation_m - keep_m;
                        if !report && lb_s > floor {
                            lb
                        } else if lb_s > floor && lb_s >= slack * motion_b && lb >= raw_min {
                            // The exact distance is at least the bound, so it could lower
                            // neither the slack nor the reported minimum: skip the GJK.
                            continue;
                        } else {
                            query::distance(pose, shape, &o.base_from_shape, o.shape.as_shape())
                                .unwrap_or(0.0)
                        }
                    }
                    _ => query::distance(
                        &self.body_pose[b],
                        shape,
                        &o.base_from_shape,
                        o.shape.as_shape(),
                    )
                    .unwrap_or(0.0),
                };
                raw_min = raw_min.min(d);
                let s = d - o.inflation_m - keep_m;
                if s <= floor {
                    return (
                        s,
                        raw_min,
                        Some(Contact {
                            body: b,
                            with: ContactWith::Object(k),
                        }),
                    );
                }
                slack = slack.min(s / motion_b);
            }
        }
        if !self_pairs {
            return (slack, raw_min, None);
        }
        for &(i, j) in self.model.self_collision_pairs() {
            let (Some(gi), Some(gj)) = (self.geoms.get(i), self.geoms.get(j)) else {
                continue;
            };
            let pair_motion = motion[i] + motion[j];
            if aabb_distance(&self.body_aabb[i], &self.body_aabb[j]) - keep_m >= slack * pair_motion
            {
                continue;
            }
            let d = self.pair_distance(i, j, gi, gj) - keep_m;
            if d <= floor {
                return (
                    d,
                    raw_min,
                    Some(Contact {
                        body: i,
                        with: ContactWith::Body(j),
                    }),
                );
            }
            slack = slack.min(d / pair_motion);
        }
        (slack, raw_min, None)
    }

    /// Distance between the placed bodies `i` and `j` (geometries `gi`, `gj`), 0 in contact.
    fn pair_distance(&self, i: usize, j: usize, gi: &BodyGeom, gj: &BodyGeom) -> Real {
        let closed = match (&self.body_segment[i], &self.body_segment[j]) {
            (Some((a, b, r)), Some((c, e, s))) => {
                Some((distance::segment_segment(a, b, c, e) - r - s).max(0.0))
            }
            // A capsule and the gripper's box: the segment in the box's frame.
            (Some((a, b, r)), None) => self.segment_to_box(j, a, b).map(|d| (d - r).max(0.0)),
            (None, Some((a, b, r))) => self.segment_to_box(i, a, b).map(|d| (d - r).max(0.0)),
            (None, None) => None,
        };
        closed.unwrap_or_else(|| {
            query::distance(
                &self.body_pose[i],
                gi.shape(),
                &self.body_pose[j],
                gj.shape(),
            )
            .unwrap_or(0.0)
        })
    }

    /// The nearest self pair's distance at the placed configuration when it is below `cap_m`
    /// (`None` otherwise): a pair is skipped when its boxes are at least the smallest distance
    /// so far apart.
    fn placed_self_clearance(&self, cap_m: Real) -> Option<Real> {
        let mut min_m = cap_m;
        for &(i, j) in self.model.self_collision_pairs() {
            let (Some(gi), Some(gj)) = (self.geoms.get(i), self.geoms.get(j)) else {
                continue;
            };
            if aabb_distance(&self.body_aabb[i], &self.body_aabb[j]) >= min_m {
                continue;
            }
            min_m = min_m.min(self.pair_distance(i, j, gi, gj));
        }
        (min_m < cap_m).then_some(min_m)
    }

    /// Distance from the base-frame segment `a`-`b` to body `k` when it is a box.
    fn segment_to_box(&self, k: usize, a: &Point, b: &Point) -> Option<Real> {
        let BodyGeom::Cuboid(c, _) = &self.geoms[k] else {
            return None;
        };
        let pose = &self.body_pose[k];
        let (a, b) = (
            pose.inverse_transform_point(a),
            pose.inverse_transform_point(b),
        );
        Some(distance::segment_box(&a, &b, &c.half_extents))
    }

    /// Whether path checks also measure the minimum clearance they report (on by default).
    /// Off, an object that cannot decide the check is skipped on its bounding box, a box pair
    /// may be measured by a lower bound, and the reported `min_clearance_m` is no measurement
    /// at all: for searches that need the verdict alone. The point checks ([`Self::check`],
    /// [`Self::check_strict`], [`Self::is_within`]) report nothing and always run so.
    pub fn set_report_clearance(&mut self, on: bool) {
        self.report_clearance = on;
    }

    /// The first contact at configuration `q` (obstacles within their margin, zones, self).
    pub fn check(&mut self, scene: &PreparedScene, q: &[Real]) -> Option<Contact> {
        self.point_contact(scene, q, 0.0)
    }

    /// Whether, at `q`, some body comes within the required clearance plus `keep_m` of an
    /// object or of another body: a contact check with a wider margin, as cheap as one.
    pub fn is_within(&mut self, scene: &PreparedScene, q: &[Real], keep_m: Real) -> bool {
        self.point_contact(scene, q, keep_m).is_some()
    }

    /// Places `q` and returns the first pair within its required clearance plus `keep_m`: the
    /// one verdict behind the point checks.
    fn point_contact(
        &mut self,
        scene: &PreparedScene,
        q: &[Real],
        keep_m: Real,
    ) -> Option<Contact> {
        self.place(q);
        self.clearances(
            scene,
            &self.unit_motion,
            Self::verdict(POINT_CAP, 0.0, keep_m),
        )
        .2
    }

    /// Minimum distance of any body to any raw object at `q` (capped at
    /// [`CLEARANCE_REPORT_CAP_M`]). Self pairs are not measured: they cannot change it.
    pub fn clearance(&mut self, scene: &PreparedScene, q: &[Real]) -> Real {
        self.place(q);
        self.placed_clearance(scene, CLEARANCE_REPORT_CAP_M)
    }

    /// The arm's clearance counting its own links: `min(clearance(q), nearest self pair +
    /// self_offset_m)`, capped at [`CLEARANCE_REPORT_CAP_M`]. Self pairs keep no margin, so a
    /// caller that compares the result with the scene's margin plus a distance passes that
    /// margin as `self_offset_m`: then a self pair within that distance counts as near as an
    /// obstacle within it.
    pub fn arm_clearance(
        &mut self,
        scene: &PreparedScene,
        q: &[Real],
        self_offset_m: Real,
    ) -> Real {
        self.place(q);
        self.placed_arm_clearance(scene, CLEARANCE_REPORT_CAP_M, self_offset_m)
    }

    /// [`Self::is_within`] and, when it holds, [`Self::arm_clearance`] capped at `cap_m`, from
    /// one placement of `q`: `None` when every body is farther than its required clearance plus
    /// `keep_m` from every object and from every body it pairs with, otherwise
    /// `Some(min(arm_clearance, cap_m))`, the same bits as
    /// `arm_clearance(q, self_offset_m).min(cap_m)`.
    pub fn near_clearance(
        &mut self,
        scene: &PreparedScene,
        q: &[Real],
        keep_m: Real,
        cap_m: Real,
        self_offset_m: Real,
    ) -> Option<Real> {
        self.point_contact(scene, q, keep_m)?;
        Some(self.placed_arm_clearance(scene, cap_m, self_offset_m))
    }

    /// [`Self::placed_clearance`], lowered to the nearest self pair plus `self_offset_m`.
    fn placed_arm_clearance(
        &self,
        scene: &PreparedScene,
        cap_m: Real,
        self_offset_m: Real,
    ) -> Real {
        let objects_m = self.placed_clearance(scene, cap_m);
        // Only a self pair nearer than `objects_m - self_offset_m` can lower the result.
        match self.placed_self_clearance(objects_m - self_offset_m) {
            Some(self_m) => objects_m.min(self_m + self_offset_m),
            None => objects_m,
        }
    }

    /// The objects' minimum raw distance at the placed configuration, capped at
    /// `min(cap_m, CLEARANCE_REPORT_CAP_M)`. Exact below the cap: an object is skipped only
    /// when its box is at least as far as the minimum already measured (or the cap).
    fn placed_clearance(&self, scene: &PreparedScene, cap_m: Real) -> Real {
        let cap = cap_m.min(CLEARANCE_REPORT_CAP_M);
        let pass = Pass {
            cap,
            floor: Real::NEG_INFINITY,
            keep_m: 0.0,
            report: true,
            self_pairs: false,
            raw_cap_m: cap,
            tool_only: false,
        };
        self.clearances(scene, &self.unit_motion, pass).1
    }

    /// A pass over objects and self pairs for a verdict alone (no raw minimum measured, as
    /// with the report off): what the point checks return.
    fn verdict(cap: Real, floor: Real, keep_m: Real) -> Pass {
        Pass {
            cap,
            floor,
            keep_m,
            report: false,
            self_pairs: true,
            raw_cap_m: CLEARANCE_REPORT_CAP_M,
            tool_only: false,
        }
    }

    /// A pass over objects and self pairs with this checker's report setting.
    fn pass(&self, cap: Real, floor: Real, keep_m: Real) -> Pass {
        Pass {
            cap,
            floor,
            keep_m,
            report: self.report_clearance,
            self_pairs: true,
            raw_cap_m: CLEARANCE_REPORT_CAP_M,
            tool_only: false,
        }
    }

    /// Sets the configuration-free motion bounds of the segment `a`-`b` (and what
    /// [`Self::tighten_motion`] needs); whether anything moves.
    fn start_segment(&mut self, a: &[Real], b: &[Real]) -> bool {
        let dof = self.model.dof();
        for (j, d) in self.dq_abs.iter_mut().enumerate() {
            *d = (b.get(j).copied().unwrap_or(0.0) - a.get(j).copied().unwrap_or(0.0)).abs();
        }
        let mut moves = false;
        for (body, m) in self.motion.iter_mut().enumerate() {
            let r = &self.reach[body * dof..(body + 1) * dof];
            *m = (0..dof).map(|j| r[j] * self.dq_abs[j]).sum();
            moves |= *m > 0.0;
            let after = &mut self.after[body * dof..(body + 1) * dof];
            let mut later = 0.0;
            for j in (0..dof).rev() {
                after[j] = later;
                later += r[j] * self.dq_abs[j];
            }
        }
        moves
    }

    /// Tightens each body's motion bound over the segment from its placed first
    /// configuration: a point `p` of body `b` moves at most `sum_j |dq_j| dist(p, axis_j)` per
    /// unit of the segment's parameter, and along the segment `dist(p, axis_j)` grows by at
    /// most what the joints after `j` can move `p` (joints before `j` move `p` and the axis
    /// alike, and `j` itself turns `p` about that very axis): at most `D_bj + after[b][j]`,
    /// and never more than the configuration-free `reach[b][j]`. `D_bj`, the farthest point of
    /// the body from the axis at the start, is exact for a capsule (its core's farther end
    /// plus the radius; distance to a line is convex) and bounded for the box (its centre
    /// plus its half diagonal).
    fn tighten_motion(&mut self) {
        // Rounding in the placed frames is far below this.
        const SLACK_M: Real = 1e-9;
        let dof = self.model.dof();
        for b in 0..self.geoms.len() {
            if !self.moving[b] {
                continue;
            }
            let r = &self.reach[b * dof..(b + 1) * dof];
            let after = &self.after[b * dof..(b + 1) * dof];
            let mut m = 0.0;
            for j in 0..dof {
                if r[j] <= 0.0 || self.dq_abs[j] == 0.0 {
                    continue;
                }
                let Some((link, axis_local)) = self.joint_axis[j] else {
                    m += r[j] * self.dq_abs[j];
                    continue;
                };
                let frame = &self.frames[link];
                let (origin, axis) = (frame.translation.vector, frame.rotation * axis_local);
                let from_axis2 = |p: &Point| (p.coords - origin).cross(&axis).norm_squared();
                let farthest = match (&self.body_segment[b], &self.geoms[b]) {
                    (Some((pa, pe, radius)), _) => {
                        from_axis2(pa).max(from_axis2(pe)).sqrt() + radius
                    }
                    (None, BodyGeom::Cuboid(c, _)) => {
                        from_axis2(&Point::from(self.body_pose[b].translation.vector)).sqrt()
                            + c.half_extents.norm()
                    }
                    (None, BodyGeom::Capsule(_)) => r[j],
                };
                let bound = (farthest + SLACK_M + after[j]).min(r[j]);
                m += bound * self.dq_abs[j];
            }
            self.motion[b] = m;
        }
    }

    /// Bound on how far any body point moves for the joint change `dq`.
    fn motion_bound(&self, dq: impl Fn(usize) -> Real) -> Real {
        let dof = self.model.dof();
        let mut worst: Real = 0.0;
        for b in 0..self.geoms.len() {
            let r = &self.reach[b * dof..(b + 1) * dof];
            let m: Real = (0..dof).map(|j| r[j] * dq(j).abs()).sum();
            worst = worst.max(m);
        }
        worst
    }

    /// Bound (m) on how far any point of any body moves for the joint change `dq_rad`, valid
    /// at every configuration (see the module contract).
    pub fn motion_bound_m(&self, dq_rad: &[Real]) -> Real {
        self.motion_bound(|j| dq_rad.get(j).copied().unwrap_or(0.0))
    }

    /// Checks the joint path `path` (configurations of `dof` values each, linearly interpolated)
    /// by conservative advancement (see the module contract).
    pub fn check_path(&mut self, scene: &PreparedScene, path: &[Vec<Real>]) -> PathCheck {
        self.check_path_keeping(scene, path, 0.0)
    }

    /// [`Self::check_path`] keeping `keep_m` (>= 0) beyond what each body must keep, along the
    /// whole linear path: a motion that stays within `keep_m` of these chords is clear too.
    /// (A self pair keeps it once, not once per body.)
    pub fn check_path_keeping(
        &mut self,
        scene: &PreparedScene,
        path: &[Vec<Real>],
        keep_m: Real,
    ) -> PathCheck {
        self.advance(scene, path, keep_m, false)
    }

    /// [`Self::check`] held to the path check's floor: the first configuration at which some
    /// body comes within [`MIN_ADVANCE_CLEARANCE_M`] of what it must keep. A configuration it
    /// passes, [`Self::check_path`] passes too, which lets
    /// [`Self::check_path_to_checked_end`] leave it out.
    pub fn check_strict(&mut self, scene: &PreparedScene, q: &[Real]) -> Option<Contact> {
        self.place(q);
        // A cap above the floor: no pair that could be within the floor is skipped on its box.
        self.clearances(
            scene,
            &self.unit_motion,
            Self::verdict(2.0 * MIN_ADVANCE_CLEARANCE_M, MIN_ADVANCE_CLEARANCE_M, 0.0),
        )
        .2
    }

    /// Whether the tool's bodies, placed with the tool at `base_from_tool` (no joints: they
    /// move with the tool), come within `floor_m` of what they must keep from an object: the
    /// first such contact. Self pairs are not checked (they need the arm). A tool pose within
    /// `d` of `base_from_tool` (position error plus orientation error times
    /// [`Self::tool_reach_m`]) moves no point of them farther than `d`, so a contact at a floor
    /// of `MIN_ADVANCE_CLEARANCE_M - d` means that every configuration reaching that pose
    /// fails [`Self::check_strict`]: a search can refuse a pose before solving it.
    pub fn tool_contact(
        &mut self,
        scene: &PreparedScene,
        base_from_tool: &Pose,
        floor_m: Real,
    ) -> Option<Contact> {
        for b in 0..self.tool_from_link.len() {
            if let Some(tool_from_link) = self.tool_from_link[b] {
                self.place_body(b, base_from_tool * tool_from_link);
            }
        }
        let pass = Pass {
            tool_only: true,
            self_pairs: false,
            ..Self::verdict(2.0 * MIN_ADVANCE_CLEARANCE_M.max(floor_m), floor_m, 0.0)
        };
        self.clearances(scene, &self.unit_motion, pass).2
    }

    /// How far the tool's collision bodies reach from the tool point (m; 0 without any).
    pub fn tool_reach_m(&self) -> Real {
        self.tool_reach_m
    }

    /// [`Self::check_path`] for a path whose last configuration already passed
    /// [`Self::check_strict`]: the advancement stops when its next step would reach that
    /// configuration instead of placing it again. The verdict is the same as `check_path`'s;
    /// one placement fewer per call, which matters to callers that check many short paths.
    pub fn check_path_to_checked_end(
        &mut self,
        scene: &PreparedScene,
        path: &[Vec<Real>],
    ) -> PathCheck {
        self.advance(scene, path, 0.0, true)
    }

    /// The conservative advancement of the path checks (see the module contract); with
    /// `end_checked`, the path's last configuration is taken as checked.
    fn advance(
        &mut self,
        scene: &PreparedScene,
        path: &[Vec<Real>],
        keep_m: Real,
        end_checked: bool,
    ) -> PathCheck {
        let dof = self.model.dof();
        let mut out = PathCheck {
            first_contact: None,
            min_clearance_m: CLEARANCE_REPORT_CAP_M,
            configurations_checked: 0,
        };
        let Some(first) = path.first() else {
            return out;
        };
        if path.len() == 1 {
            if end_checked {
                return out;
            }
            self.place(first);
            let (_, raw, c) = self.clearances(
                scene,
                &self.unit_motion,
                self.pass(CLEARANCE_REPORT_CAP_M, MIN_ADVANCE_CLEARANCE_M, keep_m),
            );
            out.configurations_checked = 1;
            out.min_clearance_m = raw;
            out.first_contact = c.map(|contact| PathContact {
                sample: 0,
                t: 0.0,
                contact,
            });
            return out;
        }
        let last_segment = path.len() - 2;
        for (k, w) in path.windows(2).enumerate() {
            let (a, b) = (&w[0], &w[1]);
            let moves = self.start_segment(a, b);
            let mut t: Real = 0.0;
            loop {
                for j in 0..dof {
                    let (x, y) = (
                        a.get(j).copied().unwrap_or(0.0),
                        b.get(j).copied().unwrap_or(0.0),
                    );
                    self.q[j] = x + (y - x) * t;
                }
                let q = std::mem::take(&mut self.q);
                self.place(&q);
                self.q = q;
                // Once a segment: again at each step would save a quarter of the placements
                // but cost more than they do.
                if moves && t == 0.0 {
                    self.tighten_motion();
                }
                // Clearances in units of this segment's parameter: each body may move on until
                // its own motion bound reaches its clearance. Enough to finish the segment in
                // one step is all we need to know.
                let pass = self.pass((1.0 - t).max(1e-12), MIN_ADVANCE_CLEARANCE_M, keep_m);
                let (slack, raw, c) = self.clearances(scene, &self.motion, pass);
                out.configurations_checked += 1;
                out.min_clearance_m = out.min_clearance_m.min(raw);
                if let Some(contact) = c {
                    out.first_contact = Some(PathContact {
                        sample: k,
                        t,
                        contact,
                    });
                    return out;
                }
                if t >= 1.0 || !moves {
                    break;
                }
                // The motion bounds are linear in t: advance while each stays below its slack.
                t = (t + slack).min(1.0);
                if end_checked && k == last_segment && t >= 1.0 {
                    break;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Point, Vec3};
    use crate::scene::{Bounds, ObjectShape, Scene, SceneObject};

    fn scene_with(obstacles: Vec<SceneObject>, margin_m: Real) -> PreparedScene {
        Scene {
            obstacles,
            protection_zones: vec![],
            bounds: Bounds {
                low_m: Point::new(-2.0, -2.0, -1.0),
                high_m: Point::new(2.0, 2.0, 2.0),
            },
            margin_m,
        }
        .prepare(64)
        .unwrap()
    }

    fn ball(id: &str, p: Point, r: Real) -> SceneObject {
        SceneObject {
            id: id.into(),
            base_from_object: Pose::translation(p.x, p.y, p.z),
            shape: ObjectShape::Sphere { radius_m: r },
        }
    }

    #[test]
    fn home_is_clear_and_a_ball_at_the_tool_is_not() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut ck = ArmChecker::new(&model);
        let home = model.home_rad().to_vec();
        let empty = scene_with(vec![], 0.05);
        assert_eq!(ck.check(&empty, &home), None);
        let tool = model.tool_pose(&home).translation.vector;
        let s = scene_with(vec![ball("x", Point::from(tool), 0.02)], 0.0);
        let c = ck.check(&s, &home).expect("contact");
        assert_eq!(c.with, ContactWith::Object(0));
        // The body hit is on the gripper or the last links.
        assert!(model.collision_bodies()[c.body].link >= model.link_names().len() / 2);
    }

    /// An object that keeps no margin (a zone, or an obstacle at margin 0) and overlaps a body
    /// is a contact for every point check, with the clearance report on or off: overlapping
    /// boxes, 0 apart, prove nothing.
    #[test]
    fn an_overlap_without_margin_is_a_contact_for_every_point_check() {
        let model = RobotModel::gen3_robotiq_2f85();
        let home = model.home_rad().to_vec();
        let tool = model.tool_pose(&home).translation.vector;
        let zone = Scene {
            obstacles: vec![],
            protection_zones: vec![ball("zone", Point::from(tool), 0.02)],
            bounds: Bounds {
                low_m: Point::new(-2.0, -2.0, -1.0),
                high_m: Point::new(2.0, 2.0, 2.0),
            },
            margin_m: 0.05,
        }
        .prepare(64)
        .unwrap();
        let obstacle = scene_with(vec![ball("x", Point::from(tool), 0.02)], 0.0);
        for scene in [&zone, &obstacle] {
            for report in [true, false] {
                let mut ck = ArmChecker::new(&model);
                ck.set_report_clearance(report);
                assert!(ck.check(scene, &home).is_some(), "report {report}");
                assert!(ck.check_strict(scene, &home).is_some(), "report {report}");
                assert!(ck.is_within(scene, &home, 0.0), "report {report}");
                assert!(ck.near_clearance(scene, &home, 0.0, 0.1, 0.0).is_some());
            }
        }
    }

    #[test]
    fn margin_is_kept_from_obstacles() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut ck = ArmChecker::new(&model);
        let home = model.home_rad().to_vec();
        // A ball just outside the arm: clear without margin, in contact with a large margin.
        let tool = model.tool_pose(&home).translation.vector;
        let p = Point::from(tool + Vec3::new(0.0, 0.0, -0.3));
        let s0 = scene_with(vec![ball("x", p, 0.01)], 0.0);
        let d = ck.clearance(&s0, &home);
        assert!(d > 0.0);
        assert_eq!(ck.check(&s0, &home), None);
        let s1 = scene_with(vec![ball("x", p, 0.01)], d + 0.01);
        assert!(ck.check(&s1, &home).is_some());
        assert!((ck.clearance(&s1, &home) - d).abs() < 1e-9);
    }

    #[test]
    fn path_check_catches_a_thin_obstacle_between_far_samples() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut ck = ArmChecker::new(&model);
        let home = model.home_rad().to_vec();
        let mut swung = home.clone();
        swung[0] += 1.5;
        let mut mid = home.clone();
        mid[0] += 0.75;
        // A small ball where the tool passes at mid-swing, not touched at either end.
        let at_mid = model.tool_pose(&mid).translation.vector;
        let s = scene_with(vec![ball("thin", Point::from(at_mid), 0.01)], 0.0);
        assert_eq!(ck.check(&s, &home), None);
        assert_eq!(ck.check(&s, &swung), None);
        let r = ck.check_path(&s, &[home.clone(), swung.clone()]);
        let c = r.first_contact.expect("caught between samples");
        assert_eq!(c.sample, 0);
        assert!(c.t > 0.0 && c.t < 1.0);
        assert!(r.configurations_checked > 2);
        // Without the ball the same sweep is clear.
        let clear = ck.check_path(&scene_with(vec![], 0.0), &[home, swung]);
        assert!(clear.first_contact.is_none());
    }

    fn placed(p: Point) -> Pose {
        Pose::translation(p.x, p.y, p.z)
    }

    /// The comparison forms of the hot box helpers give the bits of the `f64::max` and
    /// nalgebra forms they replaced, ties and signed zeros included.
    #[test]
    fn the_box_helpers_match_their_plain_forms_bit_for_bit() {
        let reference_distance = |a: &Aabb, b: &Aabb| {
            let mut s: Real = 0.0;
            for i in 0..3 {
                let gap = (b.mins[i] - a.maxs[i]).max(a.mins[i] - b.maxs[i]).max(0.0);
                s += gap * gap;
            }
            s.sqrt()
        };
        let mut rng = crate::seeds::rng(5, 1);
        let mut u = |lo: Real, hi: Real| lo + (hi - lo) * crate::seeds::unit_f64(&mut rng);
        let point = |u: &mut dyn FnMut(Real, Real) -> Real| {
            // Coarse values make ties and zero gaps common.
            let mut c = || (u(-4.0, 4.0) * 4.0).round() / 4.0;
            Point::new(c(), c(), c())
        };
        for _ in 0..5_000 {
            let (a, e) = (point(&mut u), point(&mut u));
            // A capsule's radius is positive (at 0 the two forms may differ in the sign of a
            // zero).
            let r = ((u(0.0, 0.1) * 20.0).round() + 1.0) / 20.0;
            let box_a = segment_aabb(&a, &e, r);
            let rv = Vec3::repeat(r);
            let plain = Aabb::new(a.inf(&e) - rv, a.sup(&e) + rv);
            for i in 0..3 {
                assert_eq!(box_a.mins[i].to_bits(), plain.mins[i].to_bits());
                assert_eq!(box_a.maxs[i].to_bits(), plain.maxs[i].to_bits());
            }
            let (c, f) = (point(&mut u), point(&mut u));
            let box_b = Aabb::new(c.inf(&f), c.sup(&f));
            assert_eq!(
                aabb_distance(&box_a, &box_b).to_bits(),
                reference_distance(&box_a, &box_b).to_bits()
            );
        }
    }

    /// `near_clearance` is `is_within` and then `arm_clearance` capped, from one placement,
    /// with the same bits.
    #[test]
    fn near_clearance_is_the_verdict_then_the_capped_clearance() {
        let model = RobotModel::gen3_robotiq_2f85();
        let home = model.home_rad().to_vec();
        let frames = model.link_frames(&home);
        let tool = frames[frames.len() - 1].translation.vector;
        let mut rng = crate::seeds::rng(6, 2);
        let mut u = |lo: Real, hi: Real| lo + (hi - lo) * crate::seeds::unit_f64(&mut rng);
        let (mut near, mut far) = (0, 0);
        for _ in 0..200 {
            let q: Vec<Real> = home.iter().map(|v| v + u(-0.6, 0.6)).collect();
            let scene = scene_with(
                vec![
                    ball("a", jitter(&mut u, &tool, 0.25), u(0.01, 0.05)),
                    SceneObject {
                        id: "b".into(),
                        base_from_object: placed(jitter(&mut u, &tool, 0.3)),
                        shape: ObjectShape::Box {
                            half_extents_m: Vec3::new(u(0.01, 0.1), u(0.01, 0.1), u(0.01, 0.1)),
                        },
                    },
                ],
                0.01,
            );
            let (keep_m, cap_m, self_offset_m) = (u(0.0, 0.08), u(0.0, 0.3), u(0.0, 0.05));
            let mut one = ArmChecker::new(&model);
            let mut other = ArmChecker::new(&model);
            other.set_report_clearance(false);
            let expected = other
                .is_within(&scene, &q, keep_m)
                .then(|| one.arm_clearance(&scene, &q, self_offset_m).min(cap_m));
            let got =
                ArmChecker::new(&model).near_clearance(&scene, &q, keep_m, cap_m, self_offset_m);
            assert_eq!(got.map(Real::to_bits), expected.map(Real::to_bits));
            if got.is_some() { near += 1 } else { far += 1 }
        }
        assert!(near > 20 && far > 20, "near {near}, far {far}");
    }

    /// `arm_clearance` is the objects' clearance lowered to the nearest self pair (measured
    /// here pair by pair with parry's GJK) plus the offset, and some random configurations bring a
    /// self pair nearer than the objects.
    #[test]
    fn arm_clearance_counts_the_nearest_self_pair() {
        let model = RobotModel::gen3_robotiq_2f85();
        let home = model.home_rad().to_vec();
        let scene = scene_with(vec![ball("far", Point::new(0.0, 0.0, 1.5), 0.05)], 0.02);
        let mut rng = crate::seeds::rng(6, 3);
        let mut u = |lo: Real, hi: Real| lo + (hi - lo) * crate::seeds::unit_f64(&mut rng);
        let mut self_nearer = 0;
        for _ in 0..300 {
            let q: Vec<Real> = home.iter().map(|v| v + u(-2.0, 2.0)).collect();
            let self_offset_m = u(0.0, 0.05);
            let mut ck = ArmChecker::new(&model);
            let objects_m = ck.clearance(&scene, &q);
            let got = ck.arm_clearance(&scene, &q, self_offset_m);
            let nearest_self_m = model
                .self_collision_pairs()
                .iter()
                .map(|&(i, j)| {
                    query::distance(
                        &ck.body_pose[i],
                        ck.geoms[i].shape(),
                        &ck.body_pose[j],
                        ck.geoms[j].shape(),
                    )
                    .unwrap()
                })
                .fold(Real::INFINITY, Real::min);
            let expected = objects_m.min(nearest_self_m + self_offset_m);
            // The closed forms are exact; parry's GJK stops up to a few micrometres above.
            assert!((got - expected).abs() < 1e-5, "{got} vs {expected}");
            if nearest_self_m + self_offset_m < objects_m {
                self_nearer += 1;
            }
        }
        assert!(self_nearer > 10, "{self_nearer}");
    }

    /// A point within `r` (per axis) of `p`, drawn with `u`.
    fn jitter(u: &mut impl FnMut(Real, Real) -> Real, p: &Vec3, r: Real) -> Point {
        Point::new(p.x + u(-r, r), p.y + u(-r, r), p.z + u(-r, r))
    }

    /// Soundness of the advancement with per-body motion bounds and the closed-form and
    /// bounded distances: over random sweeps of the arm among random boxes, balls and capsules,
    /// a path reported clear has no contact at any of 2,000 evenly spaced configurations, with
    /// and without the clearance report; and where the end passes the strict check, the path
    /// check that leaves the end out gives the same verdict.
    #[test]
    fn a_path_reported_clear_is_clear_when_sampled_densely() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut rng = crate::seeds::rng(21, 0);
        let mut u = |lo: Real, hi: Real| lo + (hi - lo) * crate::seeds::unit_f64(&mut rng);
        let (mut clear, mut blocked, mut strict_ends) = (0, 0, 0);
        for case in 0..150 {
            let home = model.home_rad().to_vec();
            let from: Vec<Real> = home.iter().map(|q| q + u(-0.4, 0.4)).collect();
            let to: Vec<Real> = from.iter().map(|q| q + u(-0.5, 0.5)).collect();
            let mid: Vec<Real> = from.iter().zip(&to).map(|(a, b)| 0.5 * (a + b)).collect();
            let frames = model.link_frames(&mid);
            let near = |k: usize| frames[k].translation.vector;
            let tool = near(frames.len() - 1);
            let elbow = near(frames.len() / 2);
            let obstacles = vec![
                SceneObject {
                    id: "box".into(),
                    base_from_object: placed(jitter(&mut u, &tool, 0.3))
                        * Pose::rotation(Vec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0))),
                    shape: ObjectShape::Box {
                        half_extents_m: Vec3::new(u(0.01, 0.08), u(0.01, 0.08), u(0.01, 0.08)),
                    },
                },
                // A thin ball beside where the tool passes mid-sweep: touched, if at all,
                // only between the ends, where a step too long skips it.
                {
                    let t = u(0.2, 0.8);
                    let q: Vec<Real> = from.iter().zip(&to).map(|(a, b)| a + (b - a) * t).collect();
                    let at = model.tool_pose(&q).translation.vector;
                    ball("thin", jitter(&mut u, &at, 0.12), u(0.002, 0.01))
                },
                ball("ball", jitter(&mut u, &elbow, 0.3), u(0.01, 0.05)),
                SceneObject {
                    id: "rod".into(),
                    base_from_object: placed(jitter(&mut u, &tool, 0.3))
                        * Pose::rotation(Vec3::new(u(-1.5, 1.5), u(-1.5, 1.5), 0.0)),
                    shape: ObjectShape::Capsule {
                        radius_m: u(0.005, 0.03),
                        half_height_m: u(0.02, 0.15),
                    },
                },
            ];
            let scene = scene_with(obstacles, 0.01);
            for report in [true, false] {
                let mut ck = ArmChecker::new(&model);
                ck.set_report_clearance(report);
                let verdict = ck.check_path(&scene, &[from.clone(), to.clone()]);
                let mut dense = ArmChecker::new(&model);
                let n = 2000;
                let hit = (0..=n).find(|&i| {
                    let t = i as Real / n as Real;
                    let q: Vec<Real> = from.iter().zip(&to).map(|(a, b)| a + (b - a) * t).collect();
                    dense.check(&scene, &q).is_some()
                });
                match (verdict.first_contact, hit) {
                    (None, Some(i)) => panic!("case {case}: reported clear, contact at {i}/{n}"),
                    (None, None) => clear += 1,
                    (Some(_), _) => blocked += 1,
                }
                // An end that passed the strict check: leaving it out changes no verdict and
                // saves at most its one placement.
                if ck.check_strict(&scene, &to).is_none() {
                    strict_ends += 1;
                    let rest = ck.check_path_to_checked_end(&scene, &[from.clone(), to.clone()]);
                    assert_eq!(rest.first_contact, verdict.first_contact, "case {case}");
                    let saved = verdict.configurations_checked - rest.configurations_checked;
                    assert!(saved <= 1, "case {case}: {saved} configurations left out");
                } else {
                    // It refuses only what comes within its floor.
                    assert!(ck.is_within(&scene, &to, 2.0 * MIN_ADVANCE_CLEARANCE_M));
                }
            }
        }
        assert!(
            strict_ends > 10,
            "{strict_ends} ends passed the strict check"
        );
        // Both verdicts occur, so the property is exercised.
        assert!(
            clear > 10 && blocked > 10,
            "{clear} clear, {blocked} blocked"
        );
    }

    #[test]
    fn the_segment_motion_bound_dominates_actual_motion() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut ck = ArmChecker::new(&model);
        let home = model.home_rad().to_vec();
        let mut rng = crate::seeds::rng(8, 3);
        let mut u = |lo: Real, hi: Real| lo + (hi - lo) * crate::seeds::unit_f64(&mut rng);
        let mut frames = vec![Pose::identity(); model.link_names().len()];
        let mut before = frames.clone();
        let (mut tighter, mut bodies) = (0, 0);
        for case in 0..200 {
            let a: Vec<Real> = home.iter().map(|q| q + u(-1.5, 1.5)).collect();
            // Long segments too, where a body's distance from an axis grows along the way.
            let reach = if case % 2 == 0 { 0.8 } else { 3.0 };
            let b: Vec<Real> = a.iter().map(|q| q + u(-reach, reach)).collect();
            assert!(ck.start_segment(&a, &b));
            let loose = ck.motion.clone();
            ck.place(&a);
            ck.tighten_motion();
            // Points on each body's surface, in its link's frame: a capsule's core ends pushed
            // out by the radius along the axes, a box's corners.
            for (k, body) in model.collision_bodies().iter().enumerate() {
                if !ck.moving[k] {
                    continue;
                }
                bodies += 1;
                tighter += usize::from(ck.motion[k] < loose[k]);
                assert!(ck.motion[k] <= loose[k]);
                let points: Vec<Point> = match &body.shape {
                    BodyShape::Capsule { a_m, b_m, radius_m } => [a_m, b_m]
                        .into_iter()
                        .flat_map(|p| {
                            [
                                Vec3::x(),
                                -Vec3::x(),
                                Vec3::y(),
                                -Vec3::y(),
                                Vec3::z(),
                                -Vec3::z(),
                            ]
                            .map(|n| p + n * *radius_m)
                        })
                        .collect(),
                    BodyShape::Cuboid {
                        link_from_box,
                        half_extents_m: h,
                    } => (0..8)
                        .map(|c| {
                            let s = |bit: usize| if c & bit == 0 { -1.0 } else { 1.0 };
                            link_from_box * Point::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)
                        })
                        .collect(),
                };
                // The path length of each point, over 400 steps, stays within the bound.
                let n = 400;
                let mut travelled = vec![0.0; points.len()];
                model.link_frames_into(&a, &mut before);
                for i in 1..=n {
                    let t = i as Real / n as Real;
                    let q: Vec<Real> = a.iter().zip(&b).map(|(x, y)| x + (y - x) * t).collect();
                    model.link_frames_into(&q, &mut frames);
                    for (d, p) in travelled.iter_mut().zip(&points) {
                        *d += (frames[body.link] * p - before[body.link] * p).norm();
                    }
                    std::mem::swap(&mut frames, &mut before);
                }
                for d in travelled {
                    assert!(d <= ck.motion[k] + 1e-9, "{d} > {}", ck.motion[k]);
                }
            }
        }
        // It is tighter for most bodies, or it would not be worth its cost.
        assert!(tighter * 2 > bodies, "tighter for {tighter} of {bodies}");
    }

    #[test]
    fn motion_bound_dominates_actual_motion() {
        let model = RobotModel::gen3_robotiq_2f85();
        let ck = ArmChecker::new(&model);
        let home = model.home_rad().to_vec();
        let mut frames0 = vec![Pose::identity(); model.link_names().len()];
        let mut frames1 = frames0.clone();
        for k in 0..20 {
            let dq: Vec<Real> = (0..model.dof())
                .map(|j| 0.05 * ((k * 7 + j * 3) % 11) as Real - 0.25)
                .collect();
            let q1: Vec<Real> = home.iter().zip(&dq).map(|(a, d)| a + d).collect();
            model.link_frames_into(&home, &mut frames0);
            model.link_frames_into(&q1, &mut frames1);
            let bound = ck.motion_bound(|j| dq[j]);
            for body in model.collision_bodies() {
                if let BodyShape::Capsule { a_m, b_m, .. } = &body.shape {
                    for p in [a_m, b_m] {
                        let m = (frames1[body.link] * p - frames0[body.link] * p).norm();
                        assert!(m <= bound + 1e-12, "{m} > {bound}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_tool_contact_near_the_tool_pose_is_an_end_check_contact_there() {
        // The steering's claim: a tool pose within the IK tolerances of a target at which the
        // tool's bodies touch something (at the floor less what the tolerances can move them)
        // fails the end check, whatever joints reach it.
        let model = RobotModel::gen3_robotiq_2f85();
        let mut checker = ArmChecker::new(&model);
        let (tol_p, tol_r) = (1e-5, 1e-4);
        let floor = MIN_ADVANCE_CLEARANCE_M - (tol_p + tol_r * checker.tool_reach_m() + 1e-7);
        assert!(
            checker.tool_reach_m() > 0.1,
            "the 2F-85 box reaches past the tool point"
        );
        let mut rng = crate::seeds::rng(21, 0);
        let mut u = |lo: Real, hi: Real| lo + (hi - lo) * crate::seeds::unit_f64(&mut rng);
        let (mut by_tool, mut by_arm_only, mut clear) = (0, 0, 0);
        for _ in 0..1500 {
            let q: Vec<Real> = model
                .joints()
                .iter()
                .map(|j| {
                    let (lo, hi) = j.usable_bounds_rad();
                    u(lo.max(-3.0), hi.min(3.0))
                })
                .collect();
            let tool = model.tool_pose(&q);
            let at = tool.translation.vector;
            let near = |u: &mut dyn FnMut(Real, Real) -> Real, r: Real| {
                Point::new(at.x + u(-r, r), at.y + u(-r, r), at.z + u(-r, r))
            };
            let scene = scene_with(
                vec![
                    SceneObject {
                        id: "box".into(),
                        base_from_object: Pose::from_parts(
                            nalgebra::Translation3::from(near(&mut u, 0.25).coords),
                            nalgebra::UnitQuaternion::from_scaled_axis(Vec3::new(
                                u(-1.0, 1.0),
                                u(-1.0, 1.0),
                                u(-1.0, 1.0),
                            )),
                        ),
                        shape: ObjectShape::Box {
                            half_extents_m: Vec3::new(u(0.01, 0.06), u(0.01, 0.06), u(0.01, 0.06)),
                        },
                    },
                    ball("ball", near(&mut u, 0.25), u(0.01, 0.04)),
                ],
                0.01,
            );
            // The target: the reached pose moved by up to the tolerances.
            let dir = Vec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)).normalize();
            let target = Pose::from_parts(
                nalgebra::Translation3::from(at + dir * tol_p),
                nalgebra::UnitQuaternion::from_scaled_axis(
                    dir.cross(&Vec3::z()).normalize() * tol_r,
                ) * tool.rotation,
            );
            let strict = checker.check_strict(&scene, &q).is_some();
            if checker.tool_contact(&scene, &target, floor).is_some() {
                by_tool += 1;
                assert!(strict, "q {q:?}: the tool touches at the target, not at q");
            } else if strict {
                by_arm_only += 1;
            } else {
                clear += 1;
            }
        }
        assert!(by_tool > 100, "tool contacts {by_tool}");
        assert!(by_arm_only > 10, "arm-only contacts {by_arm_only}");
        assert!(clear > 100, "clear {clear}");
    }
}
