//! The tool clearance: a tool path planned around a camera-sized box with the bare margin hugs
//! it, so the gripper around the tool point enters the margin (the whole-arm check says so);
//! with the gripper's reach added for the tool point, every candidate keeps the whole arm clear.
//! A window narrower than the clearance closes every way for it: the plan then drops the
//! clearance (when allowed to) rather than answer NO_PATH for a way the tool point can take.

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

fn plan(model: &RobotModel, tool_clearance_m: f64) -> PlanOutcome {
    plan_candidates(
        model,
        &request(model, tool_clearance_m),
        2,
        &AtomicBool::new(false),
    )
    .unwrap()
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
    let model = RobotModel::gen3_robotiq_2f85();
    plan_candidates(
        &model,
        &window_request(tool_clearance_m, drop),
        2,
        &AtomicBool::new(false),
    )
    .unwrap()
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
    // is the one without a clearance, bit for bit, saying so. (The whole-arm assessment then
    // judges the real gripper: a window narrower than it leaves the path ARM_BLOCKED.)
    let dropped = plan_window(reach, true);
    let bare = plan_window(0.0, false);
    assert_eq!(dropped.tool_clearance_m, 0.0);
    for c in &dropped.candidates {
        assert!(
            matches!(c.status, CandidateStatus::Ok | CandidateStatus::ArmBlocked),
            "candidate {}: {:?}",
            c.index,
            c.status
        );
        assert!(!c.waypoints.is_empty(), "candidate {}", c.index);
    }
    assert_eq!(dropped, bare);
    assert_eq!(positions_bits(&dropped), positions_bits(&bare));
}

#[test]
fn a_clearance_with_a_way_is_kept_when_dropping_is_allowed() {
    let model = RobotModel::gen3_robotiq_2f85();
    let reach = model.tool_body_reach_m();
    let stop = AtomicBool::new(false);
    let kept = plan_candidates(&model, &request(&model, reach), 2, &stop).unwrap();
    let mut r = request(&model, reach);
    r.drop_tool_clearance_without_path = true;
    let allowed = plan_candidates(&model, &r, 2, &stop).unwrap();
    assert_eq!(allowed.tool_clearance_m, reach);
    assert_eq!(allowed, kept);
    assert_eq!(positions_bits(&allowed), positions_bits(&kept));
}

#[test]
fn the_gripper_clears_the_camera_only_with_the_tool_clearance() {
    let model = RobotModel::gen3_robotiq_2f85();
    let bare = plan(&model, 0.0);
    assert!(
        bare.candidates
            .iter()
            .any(|c| c.reachability.checked && !c.reachability.arm_clear),
        "with the bare margin some tool path hugs the camera and the gripper touches it"
    );
    let clear = plan(&model, model.tool_body_reach_m());
    for c in &clear.candidates {
        assert!(c.waypoints.len() >= 2, "candidate {} has a path", c.index);
        let r = &c.reachability;
        assert!(r.checked && r.first_unreachable_sample.is_none(), "{r:?}");
        assert!(r.arm_clear, "candidate {}: {:?}", c.index, r.first_contact);
        // The tool point keeps the margin and the clearance from the raw box.
        assert!(c.min_clearance_m >= 0.05 + model.tool_body_reach_m() - 1e-9);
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
