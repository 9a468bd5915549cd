//! The planning scene: obstacles and protection zones in the robot base frame, the workspace
//! bounds and the safety margin, validated on entry and then compiled into a [`PreparedScene`]
//! that answers point, segment and clearance queries without allocating.
//!
//! Contract:
//! - Every shape is given in its own frame (`base_from_object`); cylinders and capsules have
//!   their axis along the local z axis and a `half_height_m` (the capsule's half height excludes
//!   its caps, as in parry).
//! - Obstacles are inflated by `margin_m` (a point is free iff its distance to every obstacle is
//!   at least the margin); protection zones are not inflated, the arm must stay out of them
//!   entirely. Boxes are inflated with rounded corners (a Minkowski sum with a ball), which is
//!   what "distance >= margin" means; a caller wanting L-infinity inflation inflates the half
//!   extents itself and passes margin 0.
//! - Segment tests are exact (no point sampling): a conservative slab test against the object's
//!   local bounding box grown by the inflation rejects most pairs, and the rest go to parry's
//!   segment-versus-shape distance (GJK, accurate to about 1e-8 m) or, for an uninflated box, to
//!   the slab test itself, which is exact there.
//! - Clearance is the distance to the raw (uninflated) geometry of the nearest obstacle or zone.

use crate::math::{Point, Pose, Real, Vec3};
use nalgebra::{UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Segment, Shape};
use std::fmt;

/// Default cap on obstacles plus protection zones in one scene.
pub const DEFAULT_MAX_OBJECTS: usize = 256;

/// The geometry of an obstacle or zone, in its own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObjectShape {
    /// An axis-aligned box in the object frame, centred on its origin.
    Box {
        /// Half the edge lengths along x, y, z (m).
        half_extents_m: Vec3,
    },
    /// A ball centred on the object origin.
    Sphere {
        /// Radius (m).
        radius_m: Real,
    },
    /// A cylinder along the local z axis, centred on the origin.
    Cylinder {
        /// Radius (m).
        radius_m: Real,
        /// Half the length of the axis (m).
        half_height_m: Real,
    },
    /// A capsule along the local z axis: the segment z in [-h, h] swept by a ball.
    Capsule {
        /// Radius (m).
        radius_m: Real,
        /// Half the length of the core segment, caps excluded (m).
        half_height_m: Real,
    },
}

/// An obstacle or a protection zone.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneObject {
    /// The client's id, reported back in collisions; unique within the scene.
    pub id: String,
    /// Pose of the object frame in the robot base frame.
    pub base_from_object: Pose,
    /// Geometry in the object frame.
    pub shape: ObjectShape,
}

/// Axis-aligned workspace bounds in the base frame (inclusive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lowest corner (m).
    pub low_m: Point,
    /// Highest corner (m).
    pub high_m: Point,
}

impl Bounds {
    /// Whether `p` lies inside the bounds (inclusive).
    pub fn contains(&self, p: &Point) -> bool {
        (0..3).all(|i| p[i] >= self.low_m[i] && p[i] <= self.high_m[i])
    }
}

/// A planning scene in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Obstacles, inflated by `margin_m`.
    pub obstacles: Vec<SceneObject>,
    /// Protection zones, which nothing may enter (not inflated).
    pub protection_zones: Vec<SceneObject>,
    /// Workspace bounds for the tool point.
    pub bounds: Bounds,
    /// Safety margin kept from every obstacle (m, >= 0).
    pub margin_m: Real,
}

/// Which list of the scene an object sits in (for error paths and collision reports).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum ObjectList {
    /// `obstacles[i]`.
    Obstacles,
    /// `protection_zones[i]`.
    ProtectionZones,
}

impl fmt::Display for ObjectList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ObjectList::Obstacles => "obstacles",
            ObjectList::ProtectionZones => "protection_zones",
        })
    }
}

/// The rule a field broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    /// `must be > 0`.
    Positive,
    /// `must be >= 0`.
    NonNegative,
    /// `must be finite`.
    Finite,
    /// `must not be empty`.
    NonEmpty,
    /// `must be unique`.
    Unique,
    /// `must be < high` (bounds).
    LowBelowHigh,
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Rule::Positive => "must be > 0",
            Rule::NonNegative => "must be >= 0",
            Rule::Finite => "must be finite",
            Rule::NonEmpty => "must not be empty",
            Rule::Unique => "must be unique",
            Rule::LowBelowHigh => "must be < high",
        })
    }
}

/// The scene field a [`SceneError`] is about, in the scene's own terms (the server maps it to
/// its wire path).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneField {
    /// A field of one obstacle or zone, relative to the object (`box.half_extents.x`,
    /// `pose.position.y`, `id`).
    Object {
        /// The list holding the object.
        list: ObjectList,
        /// Its index in that list.
        index: usize,
        /// The field, relative to the object.
        field: &'static str,
    },
    /// A scene-level field (`bounds.low.x`, `margin`).
    Scene(&'static str),
    /// The obstacles and protection zones together (their count).
    Objects,
}

impl fmt::Display for SceneField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneField::Object { list, index, field } => write!(f, "{list}[{index}].{field}"),
            SceneField::Scene(field) => f.write_str(field),
            SceneField::Objects => f.write_str("obstacles + protection_zones"),
        }
    }
}

/// Why a scene was refused: a [`SceneField`] and the rule it broke. The `Display` form is
/// the two, e.g. `obstacles[3].box.half_extents.x: must be > 0`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {}", self.field(), self.rule())]
pub enum SceneError {
    /// A field of one obstacle or zone is invalid.
    Object {
        /// The list holding the object.
        list: ObjectList,
        /// Its index in that list.
        index: usize,
        /// The field, relative to the object (`box.half_extents.x`, `pose.position.y`, `id`).
        field: &'static str,
        /// The rule broken.
        rule: Rule,
    },
    /// A scene-level field is invalid (`bounds.low.x`, `margin`).
    Field {
        /// The field path.
        field: &'static str,
        /// The rule broken.
        rule: Rule,
    },
    /// More obstacles plus zones than allowed.
    TooManyObjects {
        /// How many arrived.
        count: usize,
        /// The limit.
        limit: usize,
    },
}

impl SceneError {
    /// The field at fault.
    pub fn field(&self) -> SceneField {
        match *self {
            SceneError::Object {
                list, index, field, ..
            } => SceneField::Object { list, index, field },
            SceneError::Field { field, .. } => SceneField::Scene(field),
            SceneError::TooManyObjects { .. } => SceneField::Objects,
        }
    }

    /// The rule it broke, as the client reads it.
    pub fn rule(&self) -> String {
        match self {
            SceneError::Object { rule, .. } | SceneError::Field { rule, .. } => rule.to_string(),
            SceneError::TooManyObjects { count, limit } => crate::limit::at_most(*limit, *count),
        }
    }
}

fn check_positive(
    v: Real,
    list: ObjectList,
    index: usize,
    field: &'static str,
) -> Result<(), SceneError> {
    let rule = if !v.is_finite() {
        Rule::Finite
    } else if v <= 0.0 {
        Rule::Positive
    } else {
        return Ok(());
    };
    Err(SceneError::Object {
        list,
        index,
        field,
        rule,
    })
}

fn validate_object(o: &SceneObject, list: ObjectList, index: usize) -> Result<(), SceneError> {
    let err = |field, rule| SceneError::Object {
        list,
        index,
        field,
        rule,
    };
    if o.id.is_empty() {
        return Err(err("id", Rule::NonEmpty));
    }
    const POS: [&str; 3] = ["pose.position.x", "pose.position.y", "pose.position.z"];
    for (i, name) in POS.iter().enumerate() {
        if !o.base_from_object.translation.vector[i].is_finite() {
            return Err(err(name, Rule::Finite));
        }
    }
    if !o
        .base_from_object
        .rotation
        .coords
        .iter()
        .all(|c| c.is_finite())
    {
        return Err(err("pose.orientation", Rule::Finite));
    }
    match o.shape {
        ObjectShape::Box { half_extents_m } => {
            const F: [&str; 3] = [
                "box.half_extents.x",
                "box.half_extents.y",
                "box.half_extents.z",
            ];
            for (i, f) in F.iter().enumerate() {
                check_positive(half_extents_m[i], list, index, f)?;
            }
        }
        ObjectShape::Sphere { radius_m } => check_positive(radius_m, list, index, "sphere.radius")?,
        ObjectShape::Cylinder {
            radius_m,
            half_height_m,
        } => {
            check_positive(radius_m, list, index, "cylinder.radius")?;
            check_positive(half_height_m, list, index, "cylinder.half_height")?;
        }
        ObjectShape::Capsule {
            radius_m,
            half_height_m,
        } => {
            check_positive(radius_m, list, index, "capsule.radius")?;
            check_positive(half_height_m, list, index, "capsule.half_height")?;
        }
    }
    Ok(())
}

impl Scene {
    /// Checks every field and the object limit (`max_objects` counts obstacles plus zones).
    /// Ids must be unique across both lists, so that a collision report names one object.
    pub fn validate(&self, max_objects: usize) -> Result<(), SceneError> {
        let count = self.obstacles.len() + self.protection_zones.len();
        if count > max_objects {
            return Err(SceneError::TooManyObjects {
                count,
                limit: max_objects,
            });
        }
        if !self.margin_m.is_finite() {
            return Err(SceneError::Field {
                field: "margin",
                rule: Rule::Finite,
            });
        }
        if self.margin_m < 0.0 {
            return Err(SceneError::Field {
                field: "margin",
                rule: Rule::NonNegative,
            });
        }
        const LOW: [&str; 3] = ["bounds.low.x", "bounds.low.y", "bounds.low.z"];
        const HIGH: [&str; 3] = ["bounds.high.x", "bounds.high.y", "bounds.high.z"];
        for i in 0..3 {
            if !self.bounds.low_m[i].is_finite() {
                return Err(SceneError::Field {
                    field: LOW[i],
                    rule: Rule::Finite,
                });
            }
            if !self.bounds.high_m[i].is_finite() {
                return Err(SceneError::Field {
                    field: HIGH[i],
                    rule: Rule::Finite,
                });
            }
            if self.bounds.low_m[i] >= self.bounds.high_m[i] {
                return Err(SceneError::Field {
                    field: LOW[i],
                    rule: Rule::LowBelowHigh,
                });
            }
        }
        let lists = [
            (ObjectList::Obstacles, &self.obstacles),
            (ObjectList::ProtectionZones, &self.protection_zones),
        ];
        for (list, objects) in lists {
            for (index, o) in objects.iter().enumerate() {
                validate_object(o, list, index)?;
            }
        }
        // Ids unique across both lists: sort references (deterministic, no hashing).
        let mut ids: Vec<(&str, ObjectList, usize)> = lists
            .iter()
            .flat_map(|(list, objects)| {
                objects
                    .iter()
                    .enumerate()
                    .map(move |(i, o)| (o.id.as_str(), *list, i))
            })
            .collect();
        ids.sort_unstable();
        for w in ids.windows(2) {
            if let [a, b] = w
                && a.0 == b.0
            {
                return Err(SceneError::Object {
                    list: b.1,
                    index: b.2,
                    field: "id",
                    rule: Rule::Unique,
                });
            }
        }
        Ok(())
    }

    /// Validates and compiles the scene for queries.
    pub fn prepare(&self, max_objects: usize) -> Result<PreparedScene, SceneError> {
        self.validate(max_objects)?;
        Ok(PreparedScene::new_unchecked(self))
    }
}

/// A concrete parry shape (no `dyn` in the hot path's dispatch table).
#[derive(Debug, Clone, Copy)]
pub enum PreparedShape {
    /// A box.
    Cuboid(Cuboid),
    /// A sphere.
    Ball(Ball),
    /// A cylinder (parry's axis is y; the pose accounts for it).
    Cylinder(Cylinder),
    /// A capsule along z.
    Capsule(Capsule),
}

impl PreparedShape {
    /// The shape as a parry trait object for queries.
    pub fn as_shape(&self) -> &dyn Shape {
        match self {
            PreparedShape::Cuboid(s) => s,
            PreparedShape::Ball(s) => s,
            PreparedShape::Cylinder(s) => s,
            PreparedShape::Capsule(s) => s,
        }
    }
}

/// One compiled obstacle or zone.
#[derive(Debug, Clone)]
pub struct PreparedObject {
    /// The client's id.
    pub id: String,
    /// The list it came from.
    pub list: ObjectList,
    /// Its index in that list.
    pub index: usize,
    /// Pose of parry's shape frame in the base frame (for cylinders, the object frame turned
    /// so that parry's y axis is the object's z axis).
    pub base_from_shape: Pose,
    /// The parry shape.
    pub shape: PreparedShape,
    /// The distance that must be kept: the margin for obstacles, 0 for zones.
    pub inflation_m: Real,
    /// Half extents of the shape's local bounding box in the shape frame, grown by
    /// `inflation_m`: a conservative superset of the inflated shape.
    local_half_m: Vec3,
    /// World AABB of the inflated shape.
    pub aabb_inflated: Aabb,
    /// `aabb_inflated` shrunk back by `inflation_m`: a box the raw shape lies in, which
    /// bounds distances to it from below (computed once, not per query).
    pub aabb_raw: Aabb,
    /// Whether `base_from_shape` has no rotation (skips the rotation in slab tests).
    axis_aligned: bool,
}

/// A validated scene compiled for fast, allocation-free queries.
#[derive(Debug, Clone)]
pub struct PreparedScene {
    objects: Vec<PreparedObject>,
    bounds: Bounds,
    margin_m: Real,
}

fn slab_hit(a: &Vec3, b: &Vec3, half: &Vec3) -> bool {
    let d = b - a;
    let mut t0: Real = 0.0;
    let mut t1: Real = 1.0;
    for i in 0..3 {
        if d[i].abs() < 1e-15 {
            if a[i].abs() > half[i] {
                return false;
            }
        } else {
            let inv = 1.0 / d[i];
            let mut tn = (-half[i] - a[i]) * inv;
            let mut tf = (half[i] - a[i]) * inv;
            if tn > tf {
                std::mem::swap(&mut tn, &mut tf);
            }
            t0 = t0.max(tn);
            t1 = t1.min(tf);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

fn aabb_overlap(lo: &Point, hi: &Point, aabb: &Aabb) -> bool {
    (0..3).all(|i| lo[i] <= aabb.maxs[i] && hi[i] >= aabb.mins[i])
}

impl PreparedObject {
    fn new(o: &SceneObject, list: ObjectList, index: usize, inflation_m: Real) -> Self {
        let (shape, local_half, shape_from_object_rot) = match o.shape {
            ObjectShape::Box { half_extents_m } => (
                PreparedShape::Cuboid(Cuboid::new(half_extents_m)),
                half_extents_m,
                None,
            ),
            ObjectShape::Sphere { radius_m } => (
                PreparedShape::Ball(Ball::new(radius_m)),
                Vector3::repeat(radius_m),
                None,
            ),
            ObjectShape::Cylinder {
                radius_m,
                half_height_m,
            } => (
                PreparedShape::Cylinder(Cylinder::new(half_height_m, radius_m)),
                // In parry's frame the axis is y.
                Vector3::new(radius_m, half_height_m, radius_m),
                // Turn parry's y axis onto the object's z axis: +90 deg about x.
                Some(UnitQuaternion::from_axis_angle(
                    &Vector3::x_axis(),
                    std::f64::consts::FRAC_PI_2,
                )),
            ),
            ObjectShape::Capsule {
                radius_m,
                half_height_m,
            } => (
                PreparedShape::Capsule(Capsule::new_z(half_height_m, radius_m)),
                Vector3::new(radius_m, radius_m, half_height_m + radius_m),
                None,
            ),
        };
        let base_from_shape = match shape_from_object_rot {
            Some(r) => o.base_from_object * nalgebra::Isometry3::from_parts(Default::default(), r),
            None => o.base_from_object,
        };
        let local_half_m = local_half.add_scalar(inflation_m);
        let aabb_inflated = shape
            .as_shape()
            .compute_aabb(&base_from_shape)
            .loosened(inflation_m);
        let aabb_raw = Aabb::new(
            aabb_inflated.mins + Vector3::repeat(inflation_m),
            aabb_inflated.maxs - Vector3::repeat(inflation_m),
        );
        let axis_aligned = base_from_shape.rotation.angle() == 0.0;
        PreparedObject {
            id: o.id.clone(),
            list,
            index,
            base_from_shape,
            shape,
            inflation_m,
            local_half_m,
            aabb_inflated,
            aabb_raw,
            axis_aligned,
        }
    }

    fn to_local(&self, p: &Point) -> Vec3 {
        if self.axis_aligned {
            p.coords - self.base_from_shape.translation.vector
        } else {
            self.base_from_shape.inverse_transform_point(p).coords
        }
    }

    /// Whether the point is inside the inflated object (distance < inflation, or inside).
    pub fn point_collides(&self, p: &Point) -> bool {
        let l = self.to_local(p);
        if (0..3).any(|i| l[i].abs() > self.local_half_m[i]) {
            return false;
        }
        let d = self
            .shape
            .as_shape()
            .distance_to_point(&self.base_from_shape, p, true);
        if self.inflation_m > 0.0 {
            d < self.inflation_m
        } else {
            self.shape
                .as_shape()
                .contains_point(&self.base_from_shape, p)
        }
    }

    /// Whether the segment `a -> b` touches the inflated object.
    pub fn segment_collides(&self, a: &Point, b: &Point) -> bool {
        self.segment_collides_with_slack(a, b, 0.0)
    }

    /// Whether the segment comes closer than `inflation_m + slack_m` to the object. For an
    /// uninflated box the slack is applied L-infinity (the box grown by the slack), which is
    /// conservative.
    pub fn segment_collides_with_slack(&self, a: &Point, b: &Point, slack_m: Real) -> bool {
        let la = self.to_local(a);
        let lb = self.to_local(b);
        if !slab_hit(&la, &lb, &self.local_half_m.add_scalar(slack_m)) {
            return false;
        }
        if let PreparedShape::Cuboid(_) = self.shape
            && self.inflation_m == 0.0
        {
            // The slab test against the (grown) box itself is exact, or conservative.
            return true;
        }
        let inflation_m = self.inflation_m + slack_m;
        let seg = Segment::new(Point::from(la), Point::from(lb));
        let local = Pose::identity();
        match query::distance(&local, &seg, &local, self.shape.as_shape()) {
            Ok(d) => {
                if inflation_m > 0.0 {
                    d < inflation_m
                } else {
                    d <= 0.0
                }
            }
            // Unsupported pairs cannot happen for these shapes; treat as a collision (safe).
            Err(_) => true,
        }
    }

    /// Distance from the point to the raw geometry (0 inside).
    pub fn point_distance(&self, p: &Point) -> Real {
        self.shape
            .as_shape()
            .distance_to_point(&self.base_from_shape, p, true)
    }

    /// Distance from the segment to the raw geometry (0 if they touch).
    pub fn segment_distance(&self, a: &Point, b: &Point) -> Real {
        let seg = Segment::new(*a, *b);
        query::distance(
            &Pose::identity(),
            &seg,
            &self.base_from_shape,
            self.shape.as_shape(),
        )
        .unwrap_or(0.0)
    }
}

impl PreparedScene {
    /// Compiles a scene that the caller has validated ([`Scene::prepare`] does both).
    pub fn new_unchecked(scene: &Scene) -> Self {
        let mut objects = Vec::with_capacity(scene.obstacles.len() + scene.protection_zones.len());
        for (i, o) in scene.obstacles.iter().enumerate() {
            objects.push(PreparedObject::new(
                o,
                ObjectList::Obstacles,
                i,
                scene.margin_m,
            ));
        }
        for (i, o) in scene.protection_zones.iter().enumerate() {
            objects.push(PreparedObject::new(o, ObjectList::ProtectionZones, i, 0.0));
        }
        PreparedScene {
            objects,
            bounds: scene.bounds,
            margin_m: scene.margin_m,
        }
    }

    /// A copy with extra protection zones appended (used to push replacement candidates away
    /// from earlier ones). Their `index` continues after the scene's own zones.
    pub fn with_extra_zones(&self, zones: &[SceneObject]) -> Self {
        let mut out = self.clone();
        let first = self
            .objects
            .iter()
            .filter(|o| o.list == ObjectList::ProtectionZones)
            .count();
        for (k, z) in zones.iter().enumerate() {
            out.objects.push(PreparedObject::new(
                z,
                ObjectList::ProtectionZones,
                first + k,
                0.0,
            ));
        }
        out
    }

    /// The compiled objects, obstacles first, then zones.
    pub fn objects(&self) -> &[PreparedObject] {
        &self.objects
    }

    /// The workspace bounds.
    pub fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    /// The safety margin (m).
    pub fn margin_m(&self) -> Real {
        self.margin_m
    }

    /// The first object (index into [`Self::objects`]) whose inflated shape contains `p`.
    pub fn point_hit(&self, p: &Point) -> Option<usize> {
        self.objects.iter().position(|o| {
            (0..3).all(|i| p[i] >= o.aabb_inflated.mins[i] && p[i] <= o.aabb_inflated.maxs[i])
                && o.point_collides(p)
        })
    }

    /// Whether `p` is inside the bounds and outside every inflated object.
    pub fn point_free(&self, p: &Point) -> bool {
        self.bounds.contains(p) && self.point_hit(p).is_none()
    }

    /// The first object the segment `a -> b` touches (bounds not checked).
    pub fn segment_hit(&self, a: &Point, b: &Point) -> Option<usize> {
        let lo = a.inf(b);
        let hi = a.sup(b);
        self.objects
            .iter()
            .position(|o| aabb_overlap(&lo, &hi, &o.aabb_inflated) && o.segment_collides(a, b))
    }

    /// Whether the whole segment is inside the bounds and clear of every inflated object. The
    /// bounds are convex, so checking both ends suffices.
    pub fn segment_free(&self, a: &Point, b: &Point) -> bool {
        self.bounds.contains(a) && self.bounds.contains(b) && self.segment_hit(a, b).is_none()
    }

    /// [`Self::segment_free`] with every object grown by a further `slack_m` (used by
    /// smoothing so that shortcuts do not graze the margin).
    pub fn segment_free_with_slack(&self, a: &Point, b: &Point, slack_m: Real) -> bool {
        if !(self.bounds.contains(a) && self.bounds.contains(b)) {
            return false;
        }
        let grow = Vector3::repeat(slack_m);
        let lo = a.inf(b) - grow;
        let hi = a.sup(b) + grow;
        !self.objects.iter().any(|o| {
            aabb_overlap(&lo, &hi, &o.aabb_inflated) && o.segment_collides_with_slack(a, b, slack_m)
        })
    }

    /// Distance from the segment to the nearest raw object, and that object's index; objects
    /// whose inflated AABB is farther than the best so far are skipped. `(INFINITY, None)` for
    /// an empty scene.
    pub fn segment_clearance(&self, a: &Point, b: &Point) -> (Real, Option<usize>) {
        let mut best = Real::INFINITY;
        let mut which = None;
        let lo = a.inf(b);
        let hi = a.sup(b);
        for (k, o) in self.objects.iter().enumerate() {
            if best.is_finite() {
                let grow = best - o.inflation_m;
                let lo2 = lo - Vector3::repeat(grow.max(0.0));
                let hi2 = hi + Vector3::repeat(grow.max(0.0));
                if !aabb_overlap(&lo2, &hi2, &o.aabb_inflated) {
                    continue;
                }
            }
            let d = o.segment_distance(a, b);
            if d < best {
                best = d;
                which = Some(k);
            }
        }
        (best, which)
    }

    /// Distance from the point to the nearest raw object.
    pub fn point_clearance(&self, p: &Point) -> Real {
        self.objects
            .iter()
            .map(|o| o.point_distance(p))
            .fold(Real::INFINITY, Real::min)
    }

    /// The client id of object `k` (an index into [`Self::objects`]).
    pub fn object_id(&self, k: usize) -> Option<&str> {
        self.objects.get(k).map(|o| o.id.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;
    use proptest::prelude::*;

    fn at(x: Real, y: Real, z: Real) -> Pose {
        Pose::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
    }

    fn bounds() -> Bounds {
        Bounds {
            low_m: Point::new(-1.0, -1.0, 0.0),
            high_m: Point::new(1.0, 1.0, 1.2),
        }
    }

    fn scene_with(obstacles: Vec<SceneObject>, margin_m: Real) -> Scene {
        Scene {
            obstacles,
            protection_zones: vec![],
            bounds: bounds(),
            margin_m,
        }
    }

    fn boxed(id: &str, pose: Pose, h: [Real; 3]) -> SceneObject {
        SceneObject {
            id: id.into(),
            base_from_object: pose,
            shape: ObjectShape::Box {
                half_extents_m: Vec3::new(h[0], h[1], h[2]),
            },
        }
    }

    #[test]
    fn validation_names_field_and_rule() {
        let s = scene_with(
            vec![
                boxed("a", at(0.0, 0.0, 0.5), [0.1, 0.1, 0.1]),
                boxed("b", at(0.0, 0.0, 0.5), [0.1, 0.0, 0.1]),
            ],
            0.05,
        );
        let e = s.validate(DEFAULT_MAX_OBJECTS).unwrap_err();
        assert_eq!(
            e.to_string(),
            "obstacles[1].box.half_extents.y: must be > 0"
        );
        let mut s2 = s.clone();
        s2.obstacles[1] = SceneObject {
            id: "b".into(),
            base_from_object: at(Real::NAN, 0.0, 0.0),
            shape: ObjectShape::Sphere { radius_m: 0.1 },
        };
        assert_eq!(
            s2.validate(DEFAULT_MAX_OBJECTS).unwrap_err().to_string(),
            "obstacles[1].pose.position.x: must be finite"
        );
        s2.obstacles[1].base_from_object = at(0.0, 0.0, 0.0);
        s2.obstacles[1].shape = ObjectShape::Cylinder {
            radius_m: Real::INFINITY,
            half_height_m: 0.1,
        };
        assert_eq!(
            s2.validate(DEFAULT_MAX_OBJECTS).unwrap_err().to_string(),
            "obstacles[1].cylinder.radius: must be finite"
        );
        s2.obstacles[1].shape = ObjectShape::Capsule {
            radius_m: 0.1,
            half_height_m: -1.0,
        };
        assert!(matches!(
            s2.validate(DEFAULT_MAX_OBJECTS),
            Err(SceneError::Object {
                index: 1,
                field: "capsule.half_height",
                rule: Rule::Positive,
                ..
            })
        ));
        let mut s3 = scene_with(vec![], -0.1);
        assert_eq!(
            s3.validate(DEFAULT_MAX_OBJECTS).unwrap_err().to_string(),
            "margin: must be >= 0"
        );
        s3.margin_m = 0.0;
        s3.bounds.low_m.z = 2.0;
        assert_eq!(
            s3.validate(DEFAULT_MAX_OBJECTS).unwrap_err().to_string(),
            "bounds.low.z: must be < high"
        );
    }

    #[test]
    fn duplicate_ids_across_lists_are_refused() {
        let mut s = scene_with(vec![boxed("a", at(0.0, 0.0, 0.5), [0.1; 3])], 0.0);
        s.protection_zones
            .push(boxed("a", at(0.5, 0.0, 0.5), [0.1; 3]));
        assert_eq!(
            s.validate(DEFAULT_MAX_OBJECTS).unwrap_err().to_string(),
            "protection_zones[0].id: must be unique"
        );
    }

    #[test]
    fn object_limit_at_and_past() {
        let objs: Vec<SceneObject> = (0..4)
            .map(|i| boxed(&format!("o{i}"), at(0.0, 0.0, 0.5), [0.1; 3]))
            .collect();
        let s = scene_with(objs, 0.0);
        assert!(s.validate(4).is_ok());
        assert_eq!(
            s.validate(3),
            Err(SceneError::TooManyObjects { count: 4, limit: 3 })
        );
    }

    #[test]
    fn margin_inflates_obstacles_not_zones() {
        let mut s = scene_with(vec![boxed("o", at(0.0, 0.0, 0.5), [0.1; 3])], 0.05);
        s.protection_zones
            .push(boxed("z", at(0.5, 0.0, 0.5), [0.1; 3]));
        let p = s.prepare(DEFAULT_MAX_OBJECTS).unwrap();
        // 4 cm from the obstacle face: inside the margin.
        assert_eq!(p.point_hit(&Point::new(0.14, 0.0, 0.5)), Some(0));
        assert!(p.point_free(&Point::new(0.16, 0.0, 0.5)));
        // 4 cm from the zone face: allowed.
        assert!(p.point_free(&Point::new(0.36, 0.0, 0.5)));
        assert_eq!(p.point_hit(&Point::new(0.41, 0.0, 0.5)), Some(1));
        // Rounded inflation: near the edge diagonal, farther than the margin from the box.
        assert!(p.point_free(&Point::new(0.14, 0.14, 0.5)));
        assert!(!p.point_free(&Point::new(0.0, 0.0, 1.3)));
    }

    #[test]
    fn segment_through_thin_wall_is_caught() {
        // A 2 mm wall: 1 cm point sampling could miss it; the exact test does not.
        let s = scene_with(vec![boxed("w", at(0.0, 0.0, 0.5), [0.001, 0.5, 0.5])], 0.0);
        let p = s.prepare(DEFAULT_MAX_OBJECTS).unwrap();
        let a = Point::new(-0.0051, 0.0, 0.5);
        let b = Point::new(0.0049, 0.0, 0.5);
        assert!(p.point_free(&a) && p.point_free(&b));
        assert_eq!(p.segment_hit(&a, &b), Some(0));
        // With a margin, a segment passing 3 cm above a sphere of radius 0.1 is refused at 5 cm
        // and allowed at 2 cm.
        let sphere = SceneObject {
            id: "s".into(),
            base_from_object: at(0.0, 0.0, 0.5),
            shape: ObjectShape::Sphere { radius_m: 0.1 },
        };
        let a = Point::new(-0.5, 0.0, 0.63);
        let b = Point::new(0.5, 0.0, 0.63);
        let p5 = scene_with(vec![sphere.clone()], 0.05).prepare(8).unwrap();
        let p2 = scene_with(vec![sphere], 0.02).prepare(8).unwrap();
        assert!(!p5.segment_free(&a, &b));
        assert!(p2.segment_free(&a, &b));
        let (d, k) = p2.segment_clearance(&a, &b);
        assert!((d - 0.03).abs() < 1e-6, "{d}");
        assert_eq!(k, Some(0));
    }

    #[test]
    fn cylinder_axis_is_local_z() {
        let cyl = SceneObject {
            id: "c".into(),
            base_from_object: at(0.0, 0.0, 0.5),
            shape: ObjectShape::Cylinder {
                radius_m: 0.05,
                half_height_m: 0.3,
            },
        };
        let p = scene_with(vec![cyl], 0.0).prepare(8).unwrap();
        assert!(!p.point_free(&Point::new(0.0, 0.0, 0.75)));
        assert!(p.point_free(&Point::new(0.0, 0.2, 0.5)));
        let cap = SceneObject {
            id: "k".into(),
            base_from_object: at(0.0, 0.0, 0.5),
            shape: ObjectShape::Capsule {
                radius_m: 0.05,
                half_height_m: 0.3,
            },
        };
        let p = scene_with(vec![cap], 0.0).prepare(8).unwrap();
        assert!(!p.point_free(&Point::new(0.0, 0.0, 0.84)));
        assert!(p.point_free(&Point::new(0.0, 0.0, 0.86)));
    }

    proptest! {
        /// The exact segment test agrees with dense sampling wherever sampling finds a hit, and
        /// segment_free implies every sample is free (no false "free").
        #[test]
        fn segment_test_is_conservative_against_sampling(
            ax in -0.9f64..0.9, ay in -0.9f64..0.9, az in 0.1f64..1.1,
            bx in -0.9f64..0.9, by in -0.9f64..0.9, bz in 0.1f64..1.1,
            yaw in 0.0f64..3.0, margin in 0.0f64..0.08,
        ) {
            let rot = UnitQuaternion::from_euler_angles(0.3, 0.0, yaw);
            let mut o = vec![boxed("b", Pose::from_parts(Translation3::new(0.1, 0.0, 0.6), rot), [0.2, 0.1, 0.15])];
            o.push(SceneObject { id: "s".into(), base_from_object: at(-0.4, 0.3, 0.5),
                shape: ObjectShape::Sphere { radius_m: 0.12 } });
            o.push(SceneObject { id: "c".into(), base_from_object: Pose::from_parts(Translation3::new(0.4, -0.4, 0.5), rot),
                shape: ObjectShape::Cylinder { radius_m: 0.08, half_height_m: 0.2 } });
            let p = scene_with(o, margin).prepare(8).unwrap();
            let a = Point::new(ax, ay, az);
            let b = Point::new(bx, by, bz);
            if p.segment_free(&a, &b) {
                for k in 0..=400 {
                    let t = k as f64 / 400.0;
                    let q = a + (b - a) * t;
                    prop_assert!(p.point_free(&q), "sample {k} hits");
                }
            }
        }
    }
}
