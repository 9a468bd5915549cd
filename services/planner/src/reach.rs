//! A necessary condition for a tool pose to be reachable, cheap enough to run before an IK
//! solve: a pose it excludes no configuration reaches within the IK's tolerances.
//!
//! Contract:
//! - [`ReachBound::excludes`] is `true` only when no configuration (joint limits ignored, so
//!   the bound holds for every configuration) puts the tool within `position_tolerance_m` and
//!   `orientation_tolerance_rad` of the target. `false` says nothing: the pose may still be out
//!   of reach, or blocked by a limit.
//! - The reasoning, for a chain of revolute joints (a joint's rotation does not move its own
//!   frame's origin):
//!   - the last joint's origin is fixed in the tool frame, so a target gives it exactly:
//!     `o_last = (base_from_tool * tip_from_last).translation`;
//!   - the second joint's origin turns with the first joint only, on a circle about the first
//!     axis (its offset from that axis: the circle's radius; along it: the circle's height);
//!   - from the second joint's origin to the last one's, each joint adds at most its fixed
//!     offset, so the distance is at most the sum of their lengths (the triangle inequality);
//!   - a configuration within the tolerances has its last origin within the position
//!     tolerance plus the orientation tolerance times the tip offset of the target's (a
//!     rotation by `theta` moves a point at distance `r` by at most `theta * r`);
//!   - so a target whose last origin is farther than that sum plus that slack from the circle
//!     cannot be reached.
//! - The same one joint further in, with three joints or more: the second-to-last joint's
//!   origin turns with the last joint only, on a circle about the last axis that the target
//!   fixes (for the Gen3 the offset is along that axis, so the circle is all but a point: the
//!   wrist centre). The target is excluded when that circle is farther from the second joint's
//!   circle than the offsets between them add up to, the slack now counting the rotation over
//!   the last offset too. Either test excluding is enough.
//! - A model with fewer than two joints has no bound (nothing is excluded).
//! - Why: an arm-steered search asks a warm IK for many tool poses beyond the arm's reach (the
//!   cells' far corners, a horizontal tool far from the base); a solve that cannot converge
//!   spends its whole iteration budget to say so. The verdict is the same either way, so a
//!   search that asks this first returns the same plans.

use crate::math::{Point, Pose, Real, Vec3};
use crate::model::RobotModel;
use nalgebra::Unit;

/// Rounding allowance (m) on top of the tolerances' slack.
const ROUNDING_M: Real = 1e-9;

/// The reach bound of one model (see the module contract).
#[derive(Debug, Clone, PartialEq)]
pub struct ReachBound {
    /// Centre of the circle the second joint's origin moves on (base frame).
    centre_m: Point,
    /// The first joint's axis (base frame), normal to the circle.
    axis: Unit<Vec3>,
    /// The circle's radius (m).
    radius_m: Real,
    /// Most the last joint's origin can be from the second one's (m).
    span_m: Real,
    /// The last joint's frame (after its rotation) seen from the tool frame.
    tip_from_last: Pose,
    /// Distance (m) of the last joint's origin from the tool point.
    tip_offset_m: Real,
    /// The second-to-last joint's circle, with three joints or more.
    wrist: Option<WristCircle>,
}

/// The circle on which the second-to-last joint's origin turns about the last axis, in the
/// last joint's frame (after its rotation), and the most it can be from the second joint's.
#[derive(Debug, Clone, PartialEq)]
struct WristCircle {
    /// The circle's centre in the last joint's frame (on the last axis).
    centre_m: Vec3,
    /// The circle's radius (m).
    radius_m: Real,
    /// Most the second-to-last joint's origin can be from the second one's (m).
    span_m: Real,
    /// Farthest (m) a point of the circle is from the tool point.
    tool_offset_m: Real,
}

impl ReachBound {
    /// The bound of `model`; `None` for a chain of fewer than two joints.
    pub fn new(model: &RobotModel) -> Option<Self> {
        let steps = &model.actuated;
        let (first, second) = (steps.first()?, steps.get(1)?);
        let base_from_first = first.prev_from_joint;
        let axis_in_first = first.axis;
        let offset = second.prev_from_joint.translation.vector;
        let height_m = offset.dot(axis_in_first.as_ref());
        let radius_m = (offset - axis_in_first.as_ref() * height_m).norm();
        let axis = Unit::new_normalize(base_from_first.rotation * axis_in_first.as_ref());
        let centre_m = Point::from(base_from_first.translation.vector) + axis.as_ref() * height_m;
        let span_m = steps[2..]
            .iter()
            .map(|s| s.prev_from_joint.translation.vector.norm())
            .sum();
        let tip_from_last = model.last_from_tip.inverse();
        let tip_offset_m = tip_from_last.translation.vector.norm();
        let wrist = match steps.len() {
            0..=2 => None,
            n => {
                let last = &steps[n - 1];
                // The last offset seen from the last joint's frame: the second-to-last origin
                // is at `-Rot(axis, -q) * w` from the last one's.
                let w = last.prev_from_joint.rotation.inverse()
                    * last.prev_from_joint.translation.vector;
                let along = w.dot(last.axis.as_ref());
                Some(WristCircle {
                    centre_m: -(last.axis.as_ref() * along),
                    radius_m: (w - last.axis.as_ref() * along).norm(),
                    span_m: steps[2..n - 1]
                        .iter()
                        .map(|s| s.prev_from_joint.translation.vector.norm())
                        .sum(),
                    tool_offset_m: tip_offset_m + w.norm(),
                })
            }
        };
        Some(ReachBound {
            centre_m,
            axis,
            radius_m,
            span_m,
            tip_offset_m,
            tip_from_last,
            wrist,
        })
    }

    /// Whether no configuration reaches `base_from_tool` within the tolerances.
    pub fn excludes(
        &self,
        base_from_tool: &Pose,
        position_tolerance_m: Real,
        orientation_tolerance_rad: Real,
    ) -> bool {
        let base_from_last = base_from_tool * self.tip_from_last;
        let slack = |offset_m: Real| {
            position_tolerance_m + orientation_tolerance_rad * offset_m + ROUNDING_M
        };
        if self.last_margin_m(&base_from_last) > slack(self.tip_offset_m) {
            return true;
        }
        self.wrist.as_ref().is_some_and(|wrist| {
            self.wrist_margin_m(wrist, &base_from_last) > slack(wrist.tool_offset_m)
        })
    }

    /// How far (m) the target's last-joint origin is beyond the farthest the arm can put it
    /// (negative: within).
    fn last_margin_m(&self, base_from_last: &Pose) -> Real {
        let last = Point::from(base_from_last.translation.vector);
        self.distance_to_shoulder_circle_m(&last) - self.span_m
    }

    /// How far (m) the target's second-to-last joint circle is beyond the farthest the arm can
    /// put that joint's origin (negative: within).
    fn wrist_margin_m(&self, wrist: &WristCircle, base_from_last: &Pose) -> Real {
        let centre = base_from_last * Point::from(wrist.centre_m);
        self.distance_to_shoulder_circle_m(&centre) - wrist.radius_m - wrist.span_m
    }

    /// Distance (m) of `p` from the circle of the second joint's origin.
    fn distance_to_shoulder_circle_m(&self, p: &Point) -> Real {
        let d = p - self.centre_m;
        let along = d.dot(self.axis.as_ref());
        let across = (d - self.axis.as_ref() * along).norm();
        ((across - self.radius_m).powi(2) + along * along).sqrt()
    }

    /// The larger of the two margins (m) at zero tolerance (for tests).
    #[cfg(test)]
    fn margin_m(&self, base_from_tool: &Pose) -> Real {
        let base_from_last = base_from_tool * self.tip_from_last;
        let last = self.last_margin_m(&base_from_last);
        match &self.wrist {
            Some(w) => last.max(self.wrist_margin_m(w, &base_from_last)),
            None => last,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::{IkOptions, IkSolver};
    use crate::math::pose_from_parts;
    use crate::seeds::{self, unit_f64};
    use nalgebra::UnitQuaternion;

    fn random_pose(rng: &mut rand_chacha::ChaCha8Rng, half_m: Real) -> Pose {
        let mut u = || unit_f64(rng) * 2.0 - 1.0;
        let p = Vec3::new(u() * half_m, u() * half_m, u() * half_m);
        let r = UnitQuaternion::from_euler_angles(u() * 3.1, u() * 1.5, u() * 3.1);
        pose_from_parts(p, r)
    }

    #[test]
    fn every_configuration_is_within_the_bound() {
        // The bound holds for all configurations: the tool poses of random configurations
        // (limits ignored, far beyond them) are never excluded, even at zero tolerance.
        let model = RobotModel::gen3_robotiq_2f85();
        let bound = ReachBound::new(&model).unwrap();
        let mut rng = seeds::rng(11, 0);
        let mut closest = Real::INFINITY;
        for _ in 0..20_000 {
            let q: Vec<Real> = (0..model.dof())
                .map(|_| (unit_f64(&mut rng) * 2.0 - 1.0) * 6.0)
                .collect();
            let pose = model.tool_pose(&q);
            assert!(!bound.excludes(&pose, 0.0, 0.0), "q {q:?}");
            closest = closest.min(-bound.margin_m(&pose));
        }
        // And it is tight: some configuration comes within 5 cm of it.
        assert!(closest < 0.05, "closest {closest}");
    }

    #[test]
    fn an_excluded_pose_is_one_ik_cannot_reach_and_many_are_excluded() {
        let model = RobotModel::gen3_robotiq_2f85();
        let bound = ReachBound::new(&model).unwrap();
        let options = IkOptions {
            max_restarts: 8,
            ..IkOptions::default()
        };
        let (tp, tr) = (
            options.position_tolerance_m,
            options.orientation_tolerance_rad,
        );
        let mut solver = IkSolver::new(&model, options).unwrap();
        let mut rng = seeds::rng(12, 0);
        let (mut excluded, mut reached) = (0, 0);
        for seed in 0..400 {
            let target = random_pose(&mut rng, 1.3);
            let out = solver.solve_raw(&target, model.home_rad(), seed, 8);
            if out.converged {
                reached += 1;
            }
            if bound.excludes(&target, tp, tr) {
                excluded += 1;
                assert!(!out.converged, "seed {seed}: an excluded pose was reached");
            }
        }
        assert!(excluded > 100, "excluded {excluded} of 400");
        assert!(reached > 20, "reached {reached} of 400");
    }

    #[test]
    fn a_pose_just_beyond_full_stretch_is_excluded_and_one_just_within_is_not() {
        // Straight up, every joint at 0: the Gen3's full stretch (the last joint's origin on
        // the first axis, all offsets in line up to the small shoulder offsets).
        let model = RobotModel::gen3_robotiq_2f85();
        let bound = ReachBound::new(&model).unwrap();
        let zero = vec![0.0; model.dof()];
        let up = model.tool_pose(&zero);
        let slack = bound.margin_m(&up);
        assert!(slack <= 0.0 && slack > -0.02, "slack {slack}");
        let lift = |dz: Real| {
            let mut p = up;
            p.translation.vector.z += dz;
            p
        };
        assert!(bound.excludes(&lift(-slack + 1e-3), 0.0, 0.0));
        assert!(!bound.excludes(&lift(-slack - 1e-3), 0.0, 0.0));
    }

    #[test]
    fn a_chain_of_one_joint_has_no_bound() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut one = model.clone();
        one.actuated.truncate(1);
        assert!(ReachBound::new(&one).is_none());
    }
}
