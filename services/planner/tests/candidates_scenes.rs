//! Candidates on the benchmark scenes of `data/scenes.json`: real alternatives (at least three
//! mutually distinct routes by the diversity metric), thread-count independence with the arm's
//! reachability included, and valid paths.

use holoplan_planner::candidates::{
    self, CandidateStatus, DiversityConfig, PlanOutcome, PlanRequest,
};
use holoplan_planner::math::{Point, Pose, Vec3};
use holoplan_planner::model::RobotModel;
use holoplan_planner::scene::{Bounds, ObjectShape, Scene, SceneObject};
use holoplan_planner::smoothing::resample_uniform;
use holoplan_planner::test_util;
use std::sync::atomic::AtomicBool;

/// The named scene of `data/scenes.json` (boxes inflated by the file's margin, tool margin 0),
/// its start and its goal.
fn scene(name: &str) -> (Scene, Point, Point) {
    let s = test_util::bench_scene(name);
    (s.scene, s.start_m, s.goal_m)
}

fn request(name: &str, seed: u64, candidates: u32) -> PlanRequest {
    let (scene, start, goal) = scene(name);
    let mut r = PlanRequest::new(
        scene,
        Pose::translation(start.x, start.y, start.z),
        Pose::translation(goal.x, goal.y, goal.z),
        seed,
    );
    r.candidates = candidates;
    r
}

/// The largest set of candidates that are pairwise at least the threshold apart (greedy in
/// candidate order, which is what the planner's own acceptance does).
fn mutually_distinct(o: &PlanOutcome, threshold_m: f64) -> usize {
    let m = DiversityConfig::default().resample_points;
    let mut kept: Vec<Vec<Point>> = Vec::new();
    for c in o
        .candidates
        .iter()
        .filter(|c| c.status == CandidateStatus::Ok)
    {
        let pts: Vec<Point> = c.waypoints.iter().map(|w| w.position_m).collect();
        let mut res = Vec::new();
        resample_uniform(&pts, m, &mut res);
        if kept
            .iter()
            .all(|k| candidates::discrete_frechet(k, &res) >= threshold_m)
        {
            kept.push(res);
        }
    }
    kept.len()
}

fn assert_valid(o: &PlanOutcome, name: &str) {
    let (scene, start, goal) = scene(name);
    let prepared = scene.prepare(256).unwrap();
    for c in o
        .candidates
        .iter()
        .filter(|c| c.status == CandidateStatus::Ok)
    {
        let w = &c.waypoints;
        assert_eq!(w[0].position_m, start);
        assert!((w[w.len() - 1].position_m - goal).norm() < 1e-12);
        for p in w.windows(2) {
            assert!(p[1].time_s > p[0].time_s);
            assert!(
                prepared.segment_free(&p[0].position_m, &p[1].position_m),
                "candidate {} clips an obstacle",
                c.index
            );
        }
        assert!(c.min_clearance_m >= 0.0);
    }
}

#[test]
fn wall_gap_and_cluttered20_give_three_distinct_routes() {
    let threshold = DiversityConfig::default().threshold_m;
    for name in ["wall_gap", "cluttered20"] {
        let r = request(name, 7, 4);
        let o = test_util::plan_tool_point(&r, 2);
        assert_valid(&o, name);
        let n = mutually_distinct(&o, threshold);
        assert!(n >= 3, "{name}: only {n} mutually distinct candidates");
    }
}

#[test]
fn reachability_included_results_do_not_depend_on_threads() {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    // A scene in the Gen3's reach: a box in front of the robot, tool pointing down.
    let down = nalgebra::UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let scene = Scene {
        obstacles: vec![SceneObject {
            id: "crate".into(),
            base_from_object: Pose::translation(0.5, 0.0, 0.15),
            shape: ObjectShape::Box {
                half_extents_m: Vec3::new(0.08, 0.15, 0.15),
            },
        }],
        protection_zones: vec![],
        bounds: Bounds {
            low_m: Point::new(-0.9, -0.9, 0.02),
            high_m: Point::new(0.9, 0.9, 1.0),
        },
        margin_m: 0.03,
    };
    let pose =
        |x: f64, y: f64, z: f64| holoplan_planner::math::pose_from_parts(Vec3::new(x, y, z), down);
    let mut r = PlanRequest::new(scene, pose(0.45, -0.3, 0.3), pose(0.45, 0.3, 0.3), 3);
    r.candidates = 3;
    r.iterations = vec![1500];
    r.samples_per_path = 30;
    let a = candidates::plan_candidates(&model, &r, 1, &stop).unwrap();
    let b = candidates::plan_candidates(&model, &r, 3, &stop).unwrap();
    assert_eq!(a.candidates.len(), 3);
    for (x, y) in a.candidates.iter().zip(&b.candidates) {
        assert_eq!(x.status, y.status);
        assert_eq!(x.reachability, y.reachability);
        assert_eq!(x.waypoints.len(), y.waypoints.len());
        for (p, q) in x.waypoints.iter().zip(&y.waypoints) {
            assert_eq!(p.time_s.to_bits(), q.time_s.to_bits());
            for i in 0..3 {
                assert_eq!(p.position_m[i].to_bits(), q.position_m[i].to_bits());
            }
        }
    }
    // In reach, but the tool point's 3 cm margin is not enough for the gripper's box: a path
    // the arm cannot follow is repaired or reported ARM_BLOCKED, never OK.
    for c in &a.candidates {
        let r = &c.reachability;
        assert!(r.checked);
        match c.status {
            CandidateStatus::Ok => assert!(r.executable(), "{r:?}"),
            CandidateStatus::ArmBlocked => {
                assert!(!r.executable());
                if let Some(contact) = &r.first_contact {
                    assert_eq!(c.blocked_by.as_deref(), Some(contact.with.as_str()));
                }
            }
            other => panic!("candidate {}: {other:?}", c.index),
        }
    }
    // Well above the crate the same motion is reachable and the whole arm stays clear.
    let mut high = r.clone();
    high.start = pose(0.45, -0.3, 0.42);
    high.goal = pose(0.45, 0.3, 0.42);
    let h = candidates::plan_candidates(&model, &high, 2, &stop).unwrap();
    for c in &h.candidates {
        assert_eq!(c.status, CandidateStatus::Ok);
        assert_eq!(c.reachability.first_unreachable_sample, None);
        assert!(c.reachability.arm_clear, "{:?}", c.reachability);
        assert!(c.reachability.arm_min_clearance_m.unwrap() > 0.03);
    }
}
