//! OK means executable, checked from outside the planner, over the wire: every OK candidate of
//! every bench cell (`services/planner/data/cells.json`) has its tool path densified to 1 mm
//! and solved afresh by SolveIK from explicit poses (not by candidate id) from the plan's start
//! joints; the test point-checks every configuration SolveIK answers against the whole arm,
//! the gripper and self pairs. The candidate is then selected and solved by id, and the motion
//! the simulated arm follows between that trajectory's points (cubic Hermite with the
//! trajectory's velocities) is sampled every 1 ms and point-checked too.
//!
//! `HOLOPLAN_RECHECK_SEEDS` sets the seeds per cell (default 2; the run is 20).

mod support;

use holoplan_planner::collision::ArmChecker;
use holoplan_planner::math::{Pose, Real};
use holoplan_planner::model::RobotModel;
use holoplan_proto::pb;
use nalgebra::{Translation3, Vector3};
use support::cells_wire::{pose_from_wire, pose_to_wire, scene_to_wire};
use support::{Client, TestServer, TestSession, answer, cells};

fn seeds() -> u64 {
    std::env::var("HOLOPLAN_RECHECK_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2)
}

/// The waypoints with poses added every 1 mm of tool travel between them (position linear,
/// orientation SLERP, time linear).
fn densified(waypoints: &[pb::TimedPose]) -> Vec<pb::TimedPose> {
    let mut dense = vec![waypoints[0]];
    for w in waypoints.windows(2) {
        let (a, b) = (
            pose_from_wire(w[0].pose.as_ref().unwrap()),
            pose_from_wire(w[1].pose.as_ref().unwrap()),
        );
        let d = b.translation.vector - a.translation.vector;
        let pieces = (d.norm() / 1e-3).ceil().max(1.0) as usize;
        for k in 1..=pieces {
            let s = k as Real / pieces as Real;
            let at = Pose::from_parts(
                Translation3::from(a.translation.vector + d * s),
                a.rotation.slerp(&b.rotation, s),
            );
            dense.push(pb::TimedPose {
                time_s: w[0].time_s + (w[1].time_s - w[0].time_s) * s,
                pose: Some(pose_to_wire(&at)),
            });
        }
    }
    dense
}

/// The configurations of `trajectory`'s points, then (`between_points`) of the motion the
/// simulated arm follows between them ([`holoplan_kortex::sim_joint_state_at`], its own
/// interpolation) every 1 ms: those in contact, as "what: sample".
fn contacts(
    checker: &mut ArmChecker<'_>,
    scene: &holoplan_planner::scene::PreparedScene,
    trajectory: &pb::JointTrajectory,
    between_points: bool,
) -> Vec<String> {
    let mut found = Vec::new();
    for (k, p) in trajectory.points.iter().enumerate() {
        if checker.check(scene, &p.positions_rad).is_some() {
            found.push(format!("point {k}"));
        }
    }
    if !between_points {
        return found;
    }
    let executed = holoplan_kortex::JointTrajectory {
        points: trajectory
            .points
            .iter()
            .map(|p| holoplan_kortex::TrajectoryPoint {
                time_from_start_s: p.time_from_start_s,
                positions_rad: p.positions_rad.clone(),
                velocities_rad_s: p.velocities_rad_s.clone(),
            })
            .collect(),
    };
    let end_s = executed.duration_s();
    let mut t_ms = 0u64;
    loop {
        let t = (t_ms as Real * 1e-3).min(end_s);
        let at = holoplan_kortex::sim_joint_state_at(&executed, t);
        if checker.check(scene, &at.positions_rad).is_some() {
            found.push(format!("motion at {t:.3} s"));
        }
        if t >= end_s {
            return found;
        }
        t_ms += 1;
    }
}

/// Re-checks every OK candidate of `cell`'s plan with `seed`; the number checked, and the
/// number of ARM_BLOCKED candidates whose failure text was checked.
async fn recheck_cell(
    client: &mut Client,
    model: &RobotModel,
    cell: &cells::Cell,
    seed: u64,
) -> (usize, usize) {
    let session = TestSession::seeded(client, seed).await;
    let plan = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        scene: Some(scene_to_wire(cell)),
        candidates: 4,
        start_joints_rad: cell.start_joints_rad.clone(),
        ..session.plan(pose_to_wire(&cell.start), pose_to_wire(&cell.goal))
    }))
    .await;
    // Every candidate the arm cannot follow says why, from its first failing sample; an OK
    // one says nothing.
    let mut blocked = 0;
    for c in &plan.candidates {
        let failure = &c.reachability.as_ref().unwrap().failure;
        if c.status == pb::CandidateStatus::ArmBlocked as i32 {
            let sample = c.first_failing_sample.unwrap();
            assert!(
                failure.starts_with(&format!("sample {sample}: ")),
                "{} seed {seed} {}: {failure:?}",
                cell.name,
                c.candidate_id
            );
            blocked += 1;
        } else if c.status == pb::CandidateStatus::Ok as i32 {
            assert_eq!(failure, "", "{} seed {seed}", cell.name);
        }
    }
    let scene = cell.scene.prepare(256).unwrap();
    let mut checker = ArmChecker::new(model);
    let mut checked = 0;
    for candidate in plan
        .candidates
        .iter()
        .filter(|c| c.status == pb::CandidateStatus::Ok as i32)
    {
        let what = format!("{} seed {seed} {}", cell.name, candidate.candidate_id);
        // Afresh, from explicit poses 1 mm apart.
        let dense = answer(client.solve_ik(pb::SolveIkRequest {
            start_joints_rad: cell.start_joints_rad.clone(),
            ..session.solve(densified(&candidate.waypoints))
        }))
        .await;
        assert!(
            dense.unreachable_samples.is_empty(),
            "{what}: dense samples unreached: {:?}",
            dense.unreachable_samples
        );
        let trajectory = dense.trajectory.as_ref().unwrap();
        let found = contacts(&mut checker, &scene, trajectory, false);
        assert!(
            found.is_empty(),
            "{what}: the dense solve is in contact at {found:?}"
        );
        // By id from the configuration the plan started from, as an operator would execute it
        // (the arm stands there): the points and the arm's motion between them.
        client
            .select_path(session.select(&candidate.candidate_id))
            .await
            .unwrap();
        let by_id = answer(client.solve_ik(pb::SolveIkRequest {
            start_joints_rad: cell.start_joints_rad.clone(),
            ..session.solve(Vec::new())
        }))
        .await;
        assert!(by_id.valid, "{what}: {:?}", by_id.validation_errors);
        let found = contacts(
            &mut checker,
            &scene,
            by_id.trajectory.as_ref().unwrap(),
            true,
        );
        assert!(
            found.is_empty(),
            "{what}: the executed motion is in contact at {found:?}"
        );
        checked += 1;
    }
    client.close_session(session.close()).await.unwrap();
    (checked, blocked)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_ok_candidate_of_every_bench_cell_passes_a_dense_recheck_over_the_wire() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let model = RobotModel::gen3_robotiq_2f85();
    let (mut checked, mut blocked) = (0, 0);
    for cell in cells::cells() {
        for seed in 0..seeds() {
            let (ok, arm_blocked) = recheck_cell(&mut client, &model, &cell, seed).await;
            checked += ok;
            blocked += arm_blocked;
        }
    }
    println!("re-checked {checked} OK candidates over the wire ({blocked} ARM_BLOCKED said why)");
    assert!(checked >= 6, "too few OK candidates to re-check: {checked}");
    server.shutdown().await;
}

/// The point check can fail: a box put where the tool stands at a cell's start is found at
/// every point and along the motion between them.
#[test]
fn the_recheck_finds_a_box_at_the_tool() {
    use holoplan_planner::scene::{ObjectShape, SceneObject};
    let model = RobotModel::gen3_robotiq_2f85();
    let mut cell = cells::cells().remove(1);
    cell.scene.obstacles.push(SceneObject {
        id: "in_the_way".into(),
        base_from_object: cell.start,
        shape: ObjectShape::Box {
            half_extents_m: Vector3::new(0.01, 0.01, 0.01),
        },
    });
    let scene = cell.scene.prepare(256).unwrap();
    let still = |t: f64| pb::JointTrajectoryPoint {
        time_from_start_s: t,
        positions_rad: cell.start_joints_rad.clone(),
        velocities_rad_s: vec![0.0; model.dof()],
        accelerations_rad_s2: vec![0.0; model.dof()],
    };
    let trajectory = pb::JointTrajectory {
        points: vec![still(0.0), still(0.01)],
        ..Default::default()
    };
    let mut checker = ArmChecker::new(&model);
    let found = contacts(&mut checker, &scene, &trajectory, true);
    // 2 points, and the motion at 0, 1, ..., 10 ms.
    assert_eq!(found.len(), 2 + 11, "{found:?}");
}
