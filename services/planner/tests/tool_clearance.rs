//! The tool clearance: a tool path planned around a camera-sized box with the bare margin hugs
//! it, so the gripper around the tool point enters the margin (the whole-arm check says so);
//! with the gripper's reach added for the tool point, every candidate keeps the whole arm clear.

use holoplan_planner::candidates::{PlanOutcome, PlanRequest, plan_candidates};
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
