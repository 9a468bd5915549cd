//! Single-pose IK on the committed 1,000 targets (`data/ik_targets_1000.json`: FK of random
//! configurations within the limits of the default model, Gen3 + 2F-85), solved from home.

use holoplan_planner::ik::{IkMethod, IkOptions, IkSolver};
use holoplan_planner::math::{Pose, Vec3, pose_from_parts, unit_quaternion_wxyz};
use holoplan_planner::model::RobotModel;

const TARGETS: &str = include_str!("../data/ik_targets_1000.json");

fn targets() -> Vec<(Vec<f64>, Pose)> {
    let json: serde_json::Value = serde_json::from_str(TARGETS).unwrap();
    let floats = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    json["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            let p = floats(&t["position_m"]);
            let w = floats(&t["quat_wxyz"]);
            let rot = unit_quaternion_wxyz(w[0], w[1], w[2], w[3]).unwrap();
            (
                floats(&t["joints_rad"]),
                pose_from_parts(Vec3::new(p[0], p[1], p[2]), rot),
            )
        })
        .collect()
}

fn solve_all(method: IkMethod) {
    let model = RobotModel::gen3_robotiq_2f85();
    let options = IkOptions {
        method,
        ..IkOptions::default()
    };
    let mut solver = IkSolver::new(&model, options.clone()).unwrap();
    let targets = targets();
    assert_eq!(targets.len(), 1000);
    let mut converged = 0;
    for (index, (_, target)) in targets.iter().enumerate() {
        let sol = solver.solve(target, index as u64).unwrap();
        for (j, (q, joint)) in sol.joints_rad.iter().zip(model.joints()).enumerate() {
            let (lo, hi) = joint.bounds_rad();
            assert!(
                *q >= lo && *q <= hi,
                "target {index} joint {j}: {q} outside limits"
            );
            if joint.is_continuous() {
                assert!(*q > -std::f64::consts::PI && *q <= std::f64::consts::PI);
            }
        }
        if sol.converged {
            converged += 1;
            let pose = model.tool_pose(&sol.joints_rad);
            let dp = (pose.translation.vector - target.translation.vector).norm();
            let dr = pose.rotation.angle_to(&target.rotation);
            assert!(dp <= options.position_tolerance_m, "target {index}: {dp} m");
            assert!(
                dr <= options.orientation_tolerance_rad,
                "target {index}: {dr} rad"
            );
            assert!((dp - sol.position_error_m).abs() < 1e-12);
        }
    }
    assert!(converged >= 999, "{method:?}: {converged}/1000 converged");
}

#[test]
fn lm_solves_999_of_1000_targets_from_home() {
    solve_all(IkMethod::Lm);
}

#[test]
fn sqp_bfgs_solves_999_of_1000_targets_from_home() {
    solve_all(IkMethod::SqpBfgs);
}

#[test]
fn targets_are_fk_of_their_joints() {
    let model = RobotModel::gen3_robotiq_2f85();
    for (q, target) in targets() {
        let pose = model.tool_pose(&q);
        assert!((pose.translation.vector - target.translation.vector).norm() < 1e-12);
        assert!(pose.rotation.angle_to(&target.rotation) < 1e-9);
    }
}

/// Writes `data/ik_targets_1000.json`: `cargo test -p holoplan-planner --test kinematics_ik --
/// --ignored generate_ik_targets`. Seed 20261213, stream 0; joints uniform in the limits,
/// continuous joints in [-pi, pi].
#[test]
#[ignore]
fn generate_ik_targets() {
    let model = RobotModel::gen3_robotiq_2f85();
    let mut rng = holoplan_planner::seeds::rng(20261213, 0);
    let mut out = Vec::new();
    for _ in 0..1000 {
        let q = holoplan_planner::test_util::random_joints_rad(&model, &mut rng);
        let pose = model.tool_pose(&q);
        let t = pose.translation.vector;
        out.push(serde_json::json!({
            "joints_rad": q,
            "position_m": [t.x, t.y, t.z],
            "quat_wxyz": holoplan_planner::math::wxyz_canonical(&pose.rotation),
        }));
    }
    let meta = serde_json::json!({
            "model": "gen3_robotiq_2f85 (holoplan's own URDF), tool_frame in base_link",
            "generator": "tests/kinematics_ik.rs generate_ik_targets, seeds::rng(20261213, 0)",
            "sampling": "uniform within the URDF limits, continuous joints in [-pi, pi]",
            "quaternion": "Hamilton w, x, y, z, w >= 0",
    });
    // One target per line: reviewable diffs without a 20-line-per-target layout.
    let lines: Vec<String> = out.iter().map(|t| t.to_string()).collect();
    let text = format!(
        "{{\"meta\": {},\n\"targets\": [\n{}\n]}}\n",
        serde_json::to_string_pretty(&meta).unwrap(),
        lines.join(",\n")
    );
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/ik_targets_1000.json");
    std::fs::write(path, text).unwrap();
}
