//! The tool clearance of tool-point plans (no arm in the search, [`NoReachability`]): a tool
//! path planned around a camera-sized box keeps the clearance from it; a window narrower than
//! the clearance closes every way for it, and the plan then drops the clearance (when allowed
//! to) rather than answer NO_PATH for a way the tool point can take; a clearance the endpoints
//! cannot keep falls back to the margin. With the arm steering the search (a model-backed
//! plan) the clearance decides nothing: the gripper is in the search itself.

use holoplan_planner::candidates::{CandidateStatus, PlanOutcome, PlanRequest, plan_candidates};
use holoplan_planner::math::{Point, Pose, Vec3};
use holoplan_planner::model::RobotModel;
use holoplan_planner::scene::{Bounds, ObjectShape, Scene, SceneObject};
use std::sync::atomic::AtomicBool;

/// From the Gen3's home tool pose to a point 0.5 m to its left, a camera in the way.
fn request(model: &RobotModel, tool_clearance_m: f64) -> PlanRequest {
    let start = model.tool_pose(model.home_rad());
    let goal = Pose::from_parts(nalgebra::Translation3::new(0.6, 0.5, 0.3), start.rotation);
    let scene = Scene {
        obstacles: vec![SceneObject {
            id: "camera".into(),
            base_from_object: Pose::translation(0.62, 0.25, 0.3),
            shape: ObjectShape::Box {
                half_extents_m: Vec3::new(0.05, 0.05, 0.075),
            },
        }],
        protection_zones: Vec::new(),
        bounds: Bounds {
            low_m: Point::new(0.5, -0.55, 0.1),
            high_m: Point::new(0.9, 0.7, 0.65),
        },
        margin_m: 0.05,
    };
    let mut r = PlanRequest::new(scene, start, goal, 7);
    r.candidates = 4;
    r.iterations = vec![1500];
    r.tool_clearance_m = tool_clearance_m;
    r
}

/// A tool-point plan: no arm in the search or the assessment.
fn tool_only(request: &PlanRequest) -> PlanOutcome {
    holoplan_planner::test_util::plan_tool_point(request, 2)
}

fn plan(model: &RobotModel, tool_clearance_m: f64) -> PlanOutcome {
    tool_only(&request(model, tool_clearance_m))
}

/// From y = -0.3 to y = 0.3 through a wall in the plane y = 0 with a 0.2 m window (0.14 m
/// once the 0.03 m margin is taken off each side): the tool point fits, a gripper-sized
/// clearance does not.
fn window_request(tool_clearance_m: f64, drop: bool) -> PlanRequest {
    let pane = |id: &str, x: [f64; 2], z: [f64; 2]| SceneObject {
        id: id.into(),
        base_from_object: Pose::translation((x[0] + x[1]) / 2.0, 0.0, (z[0] + z[1]) / 2.0),
        shape: ObjectShape::Box {
            half_extents_m: Vec3::new((x[1] - x[0]) / 2.0, 0.02, (z[1] - z[0]) / 2.0),
        },
    };
    let scene = Scene {
        obstacles: vec![
            pane("left", [0.2, 0.45], [0.0, 0.8]),
            pane("right", [0.65, 0.9], [0.0, 0.8]),
            pane("below", [0.45, 0.65], [0.0, 0.35]),
            pane("above", [0.45, 0.65], [0.55, 0.8]),
        ],
        protection_zones: Vec::new(),
        bounds: Bounds {
            low_m: Point::new(0.3, -0.5, 0.1),
            high_m: Point::new(0.8, 0.5, 0.7),
        },
        margin_m: 0.03,
    };
    let mut r = PlanRequest::new(
        scene,
        Pose::translation(0.55, -0.3, 0.45),
        Pose::translation(0.55, 0.3, 0.45),
        5,
    );
    r.candidates = 4;
    r.iterations = vec![1500];
    r.tool_clearance_m = tool_clearance_m;
    r.drop_tool_clearance_without_path = drop;
    r
}

fn plan_window(tool_clearance_m: f64, drop: bool) -> PlanOutcome {
    tool_only(&window_request(tool_clearance_m, drop))
}

fn positions_bits(o: &PlanOutcome) -> Vec<u64> {
    o.candidates
        .iter()
        .flat_map(|c| c.waypoints.iter())
        .flat_map(|w| w.position_m.iter().map(|x| x.to_bits()))
        .collect()
}

#[test]
fn a_window_narrower_than_the_clearance_drops_it_when_allowed() {
    let reach = RobotModel::gen3_robotiq_2f85().tool_body_reach_m();
    // Kept as asked (a replay of a plan that kept it): no candidate finds a way.
    let kept = plan_window(reach, false);
    assert_eq!(kept.tool_clearance_m, reach);
    for c in &kept.candidates {
        assert_eq!(c.status, CandidateStatus::NoPath, "candidate {}", c.index);
    }
    // Allowed to drop it: every candidate's tool point goes through the window, and the plan
    // is the one without a clearance, bit for bit, saying so.
    let dropped = plan_window(reach, true);
    let bare = plan_window(0.0, false);
    assert_eq!(dropped.tool_clearance_m, 0.0);
    for c in &dropped.candidates {
        assert_eq!(c.status, CandidateStatus::Ok, "candidate {}", c.index);
        assert!(!c.waypoints.is_empty(), "candidate {}", c.index);
    }
    assert_eq!(dropped, bare);
    assert_eq!(positions_bits(&dropped), positions_bits(&bare));
}

#[test]
fn a_clearance_with_a_way_is_kept_when_dropping_is_allowed() {
    let model = RobotModel::gen3_robotiq_2f85();
    let reach = model.tool_body_reach_m();
    let kept = tool_only(&request(&model, reach));
    let mut r = request(&model, reach);
    r.drop_tool_clearance_without_path = true;
    let allowed = tool_only(&r);
    assert_eq!(allowed.tool_clearance_m, reach);
    assert_eq!(allowed, kept);
    assert_eq!(positions_bits(&allowed), positions_bits(&kept));
}

#[test]
fn the_tool_point_keeps_the_clearance_from_the_camera() {
    let model = RobotModel::gen3_robotiq_2f85();
    let clear = plan(&model, model.tool_body_reach_m());
    assert_eq!(clear.tool_clearance_m, model.tool_body_reach_m());
    for c in &clear.candidates {
        assert!(c.waypoints.len() >= 2, "candidate {} has a path", c.index);
        // The tool point keeps the margin and the clearance from the raw box.
        assert!(c.min_clearance_m >= 0.05 + model.tool_body_reach_m() - 1e-9);
    }
}

#[test]
fn with_the_arm_in_the_search_the_clearance_decides_nothing() {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let mut asked = request(&model, model.tool_body_reach_m());
    asked.iterations = vec![300];
    let mut bare = request(&model, 0.0);
    bare.iterations = vec![300];
    let with = plan_candidates(&model, &asked, 2, &stop).unwrap();
    let without = plan_candidates(&model, &bare, 2, &stop).unwrap();
    assert_eq!(with.tool_clearance_m, 0.0);
    assert_eq!(with, without);
    assert_eq!(positions_bits(&with), positions_bits(&without));
    // And the gripper is kept clear by the search itself.
    assert!(
        with.candidates
            .iter()
            .any(|c| c.status == CandidateStatus::Ok)
    );
    for c in with
        .candidates
        .iter()
        .filter(|c| c.status == CandidateStatus::Ok)
    {
        assert!(c.reachability.executable(), "candidate {}", c.index);
        assert!(c.reachability.arm_clear, "candidate {}", c.index);
    }
}

#[test]
fn a_tool_clearance_the_endpoints_cannot_keep_falls_back_to_the_margin() {
    let model = RobotModel::gen3_robotiq_2f85();
    // 0.3 m of clearance: the goal is within it of the camera, so the plain margin is used and
    // the plan is the bare one, bit for bit.
    let bare = plan(&model, 0.0);
    let fallback = plan(&model, 0.3);
    assert_eq!(fallback.tool_clearance_m, 0.0);
    assert_eq!(bare.candidates.len(), fallback.candidates.len());
    for (a, b) in bare.candidates.iter().zip(&fallback.candidates) {
        assert_eq!(a.waypoints.len(), b.waypoints.len());
        for (p, q) in a.waypoints.iter().zip(&b.waypoints) {
            for (x, y) in p.position_m.iter().zip(q.position_m.iter()) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
    }
}
