//! Shortcutting a steered route with the arm inside it: the tool-point shortcut
//! ([`crate::smoothing::shortcut`]) knows nothing of the arm and, near the obstacles that made
//! the arm steer the tree, its straight cuts put the forearm or the gripper through them. This
//! shortens the tree's path only by cuts the arm can follow.
//!
//! Contract ([`shortcut_steered`]):
//! - The result's vertices are a subsequence of the input's; the start, the vias and the goal
//!   are kept, so no leg gets longer (triangle inequality).
//! - Leg 0 starts from its steering root ([`LegsArmSpec::leg`]: the start pose solved warm from
//!   the start joints); leg `k > 0` from the joints leg `k - 1` arrived with, as the final path
//!   IK continues through a via.
//! - A cut from kept vertex `a` to vertex `b` is accepted when the tool segment is free in the
//!   plan scene by the smoothing slack and the arm steering ([`ArmSteer::edge`], the tree's own
//!   edge check: warm IK per piece, posture, joint step, whole-arm clearance along each chord)
//!   follows it from `a`'s joints; `b` then takes the arrival's joints. The orientation given to
//!   `b` is the final path's law, SLERP by the arc-length fraction of the leg, with the length
//!   still to go estimated by the input's remainder from `b`.
//! - Greedy, farthest vertex first, with at most [`MAX_CUT_TRIES_PER_VERTEX`] tries of a cut per
//!   vertex in the input (so the cost is linear in the path's size); when they run out the
//!   leg continues vertex by vertex.
//! - While no cut has been made in a leg (and the leg starts from the tree's own root joints),
//!   the step to the next vertex is the tree's edge, already checked: it takes the tree's
//!   joints (`tree_joints`) without steering it again. After a cut the joints differ from the
//!   tree's and every step is steered.
//! - `None` when the arm cannot follow even the input's own next segment from the joints the
//!   cuts led to: the caller keeps the tree's path. The final timed path is assessed again in
//!   any case; this only proposes a shorter one the arm is likely to pass.
//! - Deterministic: no randomness, no clock.

use crate::math::{Point, Real};
use crate::rrt::arm::{ArmSteer, ArmSteerSpec, LegsArmSpec};
use crate::scene::PreparedScene;
use crate::smoothing::slerp_shortest;

/// Cut tries per input vertex, on average over a leg (the greedy's budget).
pub const MAX_CUT_TRIES_PER_VERTEX: usize = 3;

/// A route's path after [`shortcut_steered`].
#[derive(Debug, Clone, PartialEq)]
pub struct SteeredShortcut {
    /// The kept tool points.
    pub polyline: Vec<Point>,
    /// The index in `polyline` of each leg's end.
    pub leg_ends: Vec<usize>,
    /// Cuts tried (arm edges steered), for the benches.
    pub cuts_tried: u32,
}

/// Shortens `polyline` (legs ending at `leg_ends`, as the steered planner returned it) by cuts
/// the arm can follow; see the module contract. `plan_scene` is where the tool point planned
/// (keep-outs included), `slack_m` the smoothing's extra clearance for the tool segment, and
/// `tree_joints[leg]` the tree's joints at each vertex of that leg (`dof` values each), when
/// the tree has them ([`crate::rrt::LegsPlanner::path_joints`]).
pub fn shortcut_steered(
    arm: &LegsArmSpec<'_>,
    plan_scene: &PreparedScene,
    polyline: &[Point],
    leg_ends: &[usize],
    tree_joints: &[Option<Vec<Real>>],
    slack_m: Real,
) -> Option<SteeredShortcut> {
    let mut out = SteeredShortcut {
        polyline: Vec::with_capacity(polyline.len()),
        leg_ends: Vec::with_capacity(leg_ends.len()),
        cuts_tried: 0,
    };
    let mut begin = 0;
    let mut arrival: Option<Vec<Real>> = None;
    for (leg, &end) in leg_ends.iter().enumerate() {
        let points = polyline.get(begin..=end)?;
        let dof = arm.model.dof();
        let tree = tree_joints
            .get(leg)
            .and_then(Option::as_deref)
            .filter(|q| q.len() == points.len() * dof);
        let spec = match &arrival {
            None => arm.leg(leg, &points[0])?,
            Some(q) => ArmSteerSpec::new(
                arm.model,
                arm.scene,
                arm.options.clone(),
                q.clone(),
                *arm.orientations.get(leg)?,
                *arm.orientations.get(leg + 1)?,
            ),
        };
        // The tree's joints hold only while the leg starts where the tree's root does.
        let tree = tree.filter(|q| q[..dof] == spec.start_rad[..]);
        let kept = shortcut_leg(spec, plan_scene, points, tree, slack_m, &mut out.cuts_tried)?;
        let skip = usize::from(!out.polyline.is_empty());
        out.polyline
            .extend(kept.vertices.iter().skip(skip).map(|&i| points[i]));
        out.leg_ends.push(out.polyline.len() - 1);
        arrival = Some(kept.arrival_rad);
        begin = end;
    }
    Some(out)
}

/// One leg's kept vertices (indices into the leg's points) and the joints at its end.
struct KeptLeg {
    vertices: Vec<usize>,
    arrival_rad: Vec<Real>,
}

fn shortcut_leg(
    spec: ArmSteerSpec<'_>,
    plan_scene: &PreparedScene,
    points: &[Point],
    mut tree: Option<&[Real]>,
    slack_m: Real,
    cuts_tried: &mut u32,
) -> Option<KeptLeg> {
    let n = points.len();
    let last = n - 1;
    // The input's length still to go from each vertex, for the orientation law's fraction.
    let mut remaining_m = vec![0.0; n];
    for i in (0..last).rev() {
        remaining_m[i] = remaining_m[i + 1] + (points[i + 1] - points[i]).norm();
    }
    let (start_o, goal_o) = (spec.start_orientation, spec.goal_orientation);
    let dof = spec.model.dof();
    let mut steer = ArmSteer::new(spec, n)?;
    let mut vertices = Vec::with_capacity(n);
    vertices.push(0);
    if last == 0 {
        return Some(KeptLeg {
            vertices,
            arrival_rad: steer.joints(0).to_vec(),
        });
    }
    let mut budget = MAX_CUT_TRIES_PER_VERTEX * n;
    let (mut at, mut at_vertex, mut done_m) = (0usize, 0u32, 0.0);
    while at < last {
        let mut next = None;
        // Farthest first; the adjacent vertex is the tree's own segment and always tried.
        for b in (at + 1..=last).rev() {
            let adjacent = b == at + 1;
            if !adjacent && budget == 0 {
                continue;
            }
            let step_m = (points[b] - points[at]).norm();
            if !adjacent {
                budget -= 1;
                if !plan_scene.segment_free_with_slack(&points[at], &points[b], slack_m) {
                    continue;
                }
            }
            let total_m = done_m + step_m + remaining_m[b];
            let fraction = if total_m > 0.0 {
                (done_m + step_m) / total_m
            } else {
                1.0
            };
            let orientation = if b == last {
                goal_o
            } else {
                slerp_shortest(&start_o, &goal_o, fraction)
            };
            if adjacent && let Some(q) = tree {
                steer.push_joints(&q[b * dof..(b + 1) * dof], orientation);
                next = Some((b, step_m));
                break;
            }
            *cuts_tried += 1;
            if steer.edge(at_vertex, &points[at], &points[b], &orientation) {
                if !adjacent {
                    tree = None;
                }
                steer.push(orientation);
                next = Some((b, step_m));
                break;
            }
            if adjacent {
                return None;
            }
        }
        let (b, step_m) = next?;
        at_vertex += 1;
        at = b;
        done_m += step_m;
        vertices.push(b);
    }
    Some(KeptLeg {
        vertices,
        arrival_rad: steer.arrival().to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Pose, Vec3};
    use crate::model::RobotModel;
    use crate::path_ik::PathIkOptions;
    use crate::scene::{Bounds, ObjectShape, Scene, SceneObject};
    use crate::smoothing::{SmoothingConfig, shortcut};
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    fn scene_with(obstacles: Vec<SceneObject>) -> PreparedScene {
        PreparedScene::new_unchecked(&Scene {
            obstacles,
            protection_zones: vec![],
            bounds: Bounds {
                low_m: Point::new(-1.5, -1.5, -0.5),
                high_m: Point::new(1.5, 1.5, 1.5),
            },
            margin_m: 0.02,
        })
    }

    /// The arm spec of one leg from the home configuration, the tool's home orientation kept.
    fn spec<'s>(model: &'s RobotModel, scene: &'s PreparedScene) -> (LegsArmSpec<'s>, Point) {
        let home = model.home_rad().to_vec();
        let tool = model.tool_pose(&home);
        let spec = LegsArmSpec {
            model,
            scene,
            options: PathIkOptions::default(),
            start_rad: home,
            orientations: vec![tool.rotation, tool.rotation],
        };
        (spec, Point::from(tool.translation.vector))
    }

    #[test]
    fn a_zigzag_in_free_space_is_cut_to_the_straight_move() {
        let model = RobotModel::gen3_robotiq_2f85();
        let open = scene_with(vec![]);
        let (arm, start) = spec(&model, &open);
        let path: Vec<Point> = [
            (0.0, 0.0, 0.0),
            (0.03, 0.03, 0.0),
            (-0.03, 0.06, 0.02),
            (0.03, 0.09, 0.0),
            (0.0, 0.12, -0.03),
        ]
        .iter()
        .map(|&(x, y, z)| start + Vec3::new(x, y, z))
        .collect();
        let cut = shortcut_steered(&arm, &open, &path, &[4], &[None], 0.005).expect("followable");
        assert_eq!(cut.polyline, vec![path[0], path[4]]);
        assert_eq!(cut.leg_ends, vec![1]);
        assert_eq!(
            cut.cuts_tried, 1,
            "the straight move is tried first and holds"
        );
    }

    #[test]
    fn a_cut_the_tool_point_clears_but_the_arm_does_not_is_refused() {
        let model = RobotModel::gen3_robotiq_2f85();
        let open = scene_with(vec![]);
        let (_, start) = spec(&model, &open);
        // A small box on the straight move, in the arm's scene only: the tool point's plan
        // scene is open, so only the arm (its gripper) can refuse the cut.
        let blocked = scene_with(vec![SceneObject {
            id: "cube".into(),
            base_from_object: Pose::translation(start.x, start.y + 0.15, start.z),
            shape: ObjectShape::Box {
                half_extents_m: Vec3::new(0.02, 0.02, 0.02),
            },
        }]);
        let (arm, _) = spec(&model, &blocked);
        let path = vec![
            start,
            start + Vec3::new(0.0, 0.15, 0.3),
            start + Vec3::new(0.0, 0.3, 0.0),
        ];
        let mut tool_cut = path.clone();
        let mut ends = vec![2];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        shortcut(
            &open,
            &mut tool_cut,
            &mut ends,
            &SmoothingConfig::default(),
            &mut rng,
        );
        assert_eq!(tool_cut.len(), 2, "the tool-point shortcut makes the cut");

        let cut = shortcut_steered(&arm, &open, &path, &[2], &[None], 0.005).expect("the detour");
        assert_eq!(cut.polyline, path, "the arm keeps the detour");
        assert_eq!(
            cut.cuts_tried, 3,
            "one refused cut, then both segments steered"
        );

        // With the tree's joints along the detour, its segments are not steered again.
        let mut steer = ArmSteer::new(arm.leg(0, &start).expect("root"), 3).expect("steer");
        let mut joints = steer.joints(0).to_vec();
        for (v, w) in path.windows(2).enumerate() {
            let r = arm.orientations[1];
            assert!(
                steer.edge(v as u32, &w[0], &w[1], &r),
                "the detour is followable"
            );
            steer.push(r);
            joints.extend_from_slice(steer.arrival());
        }
        let with_tree =
            shortcut_steered(&arm, &open, &path, &[2], &[Some(joints)], 0.005).expect("the detour");
        assert_eq!(with_tree.polyline, path);
        assert_eq!(with_tree.cuts_tried, 1, "only the refused cut is steered");
    }

    #[test]
    fn legs_keep_their_ends_and_a_via_continues_from_the_arrival() {
        let model = RobotModel::gen3_robotiq_2f85();
        let open = scene_with(vec![]);
        let (mut arm, start) = spec(&model, &open);
        arm.orientations.push(arm.orientations[0]);
        let path: Vec<Point> = [
            (0.0, 0.0, 0.0),
            (0.02, 0.04, 0.0),
            (0.0, 0.08, 0.0),
            (-0.02, 0.04, 0.04),
            (0.0, 0.0, 0.08),
        ]
        .iter()
        .map(|&(x, y, z)| start + Vec3::new(x, y, z))
        .collect();
        let cut = shortcut_steered(&arm, &open, &path, &[2, 4], &[None, None], 0.005)
            .expect("followable");
        assert_eq!(cut.polyline, vec![path[0], path[2], path[4]]);
        assert_eq!(cut.leg_ends, vec![1, 2]);
    }
}
