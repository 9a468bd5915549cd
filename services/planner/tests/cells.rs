//! The bench cells of `data/cells.json` are what they claim: every start/goal configuration
//! reaches its pose collision-free, and the straight tool line of every cell is blocked for the
//! whole arm (so no cell is solved by the direct segment), whatever the arm's IK does along it.

mod support;

use holoplan_planner::candidates::{
    ArmReachability, Candidate, CandidateStatus, Reachability, plan_candidates,
};
use holoplan_planner::collision::ArmChecker;
use holoplan_planner::ik::{IkMethod, IkOptions, IkSolver};
use holoplan_planner::math::{Pose, Real, nearest_turn};
use holoplan_planner::model::RobotModel;
use holoplan_planner::path_ik::PathIkOptions;
use holoplan_planner::posture::{Posture, PostureOptions};
use holoplan_planner::smoothing::{TimedPath, TimedWaypoint};
use std::sync::atomic::AtomicBool;
use support::cells::{cell, cells};

/// The straight tool line of a cell: positions evenly spaced, orientation by SLERP.
fn straight_line(cell: &support::cells::Cell, samples: usize) -> TimedPath {
    let (a, b) = (cell.start.translation.vector, cell.goal.translation.vector);
    let waypoints = (0..samples)
        .map(|k| {
            let s = k as Real / (samples - 1) as Real;
            TimedWaypoint {
                time_s: 4.0 * s,
                position_m: (a + (b - a) * s).into(),
                orientation: cell.start.rotation.slerp(&cell.goal.rotation, s),
            }
        })
        .collect();
    TimedPath {
        waypoints,
        length_m: (b - a).norm(),
        duration_s: 4.0,
        used_spline: false,
    }
}

#[test]
fn there_are_the_six_required_cells() {
    let names: Vec<String> = cells().into_iter().map(|c| c.name).collect();
    for required in [
        "overhead_beam_example",
        "camera_post",
        "shelf_two_boards",
        "bin_to_conveyor",
        "table_clutter",
        "wall_beside_elbow",
    ] {
        assert!(names.iter().any(|n| n == required), "missing {required}");
    }
    let clutter = cell("table_clutter");
    assert!(
        clutter.scene.obstacles.len() > 8,
        "clutter has >= 8 boxes and the table"
    );
}

/// How far (in margins) a cell's start and goal configurations keep from every object. The
/// arm anchor inflates each box into a larger box, whose edges and corners reach up to
/// sqrt(3) margins out, where this checker keeps the Euclidean margin: at sqrt(3) margins both
/// call the endpoints valid, so the anchor runs on the same cells.
const ENDPOINT_CLEARANCE_MARGINS: Real = 1.732_050_807_568_877_2;

#[test]
fn cell_joints_reach_their_poses_collision_free() {
    let model = RobotModel::gen3_robotiq_2f85();
    let mut checker = ArmChecker::new(&model);
    for cell in cells() {
        let scene = cell.scene.prepare(256).unwrap();
        for (joints, pose, what) in [
            (&cell.start_joints_rad, &cell.start, "start"),
            (&cell.goal_joints_rad, &cell.goal, "goal"),
        ] {
            assert_eq!(joints.len(), model.dof(), "{} {what}", cell.name);
            model.check_joints("joints", joints).unwrap();
            let at = model.tool_pose(joints);
            let dp = (at.translation.vector - pose.translation.vector).norm();
            let dr = at.rotation.angle_to(&pose.rotation);
            assert!(
                dp < 1e-4 && dr < 1e-3,
                "{} {what}: {dp} m, {dr} rad",
                cell.name
            );
            assert_eq!(checker.check(&scene, joints), None, "{} {what}", cell.name);
            let clearance_m = checker.clearance(&scene, joints);
            assert!(
                clearance_m >= ENDPOINT_CLEARANCE_MARGINS * cell.scene.margin_m,
                "{} {what}: {clearance_m} m from an object",
                cell.name
            );
        }
    }
}

#[test]
fn straight_tool_line_is_blocked_for_the_whole_arm() {
    let model = RobotModel::gen3_robotiq_2f85();
    for cell in cells() {
        let scene = cell.scene.prepare(256).unwrap();
        let reach = ArmReachability {
            model: &model,
            start_rad: cell.start_joints_rad.clone(),
            options: PathIkOptions::default(),
        };
        let line = straight_line(&cell, 200);
        let report = reach.assess(&scene, &line, 1, false);
        assert!(report.checked);
        assert!(
            !report.executable(),
            "{}: the straight tool line is executable: {report:?}",
            cell.name
        );
    }
}

/// The arm along a cell's straight tool line (400 poses), each solved by a warm local solve
/// from the previous configuration, with or without the posture resolver: the samples whose
/// configuration touches something and the largest joint step (rad).
fn warm_line(cell: &support::cells::Cell, with_posture: bool) -> (usize, Real) {
    let model = RobotModel::gen3_robotiq_2f85();
    let scene = cell.scene.prepare(256).unwrap();
    let path_options = PathIkOptions::default();
    let mut posture = Posture::new(
        &model,
        &path_options.ik,
        path_options.warm_iterations,
        PostureOptions::default(),
    )
    .unwrap();
    let mut solver = IkSolver::new(
        &model,
        IkOptions {
            max_iterations: path_options.warm_iterations,
            max_restarts: 0,
            method: IkMethod::Lm,
            ..path_options.ik.clone()
        },
    )
    .unwrap();
    let mut checker = ArmChecker::new(&model);
    let line = straight_line(cell, 400);
    let mut q = cell.start_joints_rad.clone();
    let (mut touching, mut worst_step) = (0, 0.0 as Real);
    for w in &line.waypoints {
        let target = Pose::from_parts(w.position_m.coords.into(), w.orientation);
        let solved = solver.solve_from(&target, &q, 0).unwrap();
        assert!(
            solved.converged,
            "{}: a pose of the line is not reached",
            cell.name
        );
        let mut next: Vec<Real> = solved
            .joints_rad
            .iter()
            .zip(&q)
            .map(|(&v, &prev)| nearest_turn(v, prev))
            .collect();
        if with_posture {
            posture.clear(&scene, &target, &mut next);
        }
        let step = next
            .iter()
            .zip(&q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, Real::max);
        worst_step = worst_step.max(step);
        if checker.check(&scene, &next).is_some() {
            touching += 1;
        }
        q = next;
    }
    (touching, worst_step)
}

/// Beside the elbow, the smallest-joint-change rule puts the upper arm through the wall along
/// the straight tool line; moving the elbow in the self-motion as the wall comes near keeps
/// the whole line clear, without a joint jump. (The cell's box, which blocks the line for the
/// gripper, is left out: this is about the wall.)
#[test]
fn posture_keeps_the_elbow_off_the_wall_beside_it() {
    let mut cell = cell("wall_beside_elbow");
    let before = cell.scene.obstacles.len();
    cell.scene.obstacles.retain(|o| o.id != "box");
    assert_eq!(cell.scene.obstacles.len(), before - 1, "the cell has a box");
    let (plain, _) = warm_line(&cell, false);
    assert!(plain > 0, "the wall no longer stands beside the elbow");
    let (with_posture, worst_step) = warm_line(&cell, true);
    assert_eq!(with_posture, 0, "the elbow still touches the wall");
    assert!(worst_step < 0.35, "a joint jumped by {worst_step} rad");
}

/// Prints start/goal joints for the cells (run with `--ignored --nocapture` and paste them into
/// `data/cells.json`): the start from the Gen3 home turned to the target's azimuth, the goal
/// from the start turned by the azimuth difference, each by a local solve, checked
/// collision-free and [`ENDPOINT_CLEARANCE_MARGINS`] clear (falling back to seeded restarts).
#[test]
#[ignore = "a generator for data/cells.json, not a check"]
fn print_cell_joints() {
    use holoplan_planner::ik::{IkOptions, IkSolver};
    let model = RobotModel::gen3_robotiq_2f85();
    let mut checker = ArmChecker::new(&model);
    let mut solver = IkSolver::new(&model, IkOptions::default()).unwrap();
    for cell in cells() {
        if cell.start_joints_rad.len() == model.dof() {
            continue;
        }
        let scene = cell.scene.prepare(256).unwrap();
        let azimuth =
            |p: &holoplan_planner::math::Pose| p.translation.vector.y.atan2(p.translation.vector.x);
        let mut seed_q = model.home_rad().to_vec();
        seed_q[0] = azimuth(&cell.start);
        let mut out = Vec::new();
        for (pose, k) in [(&cell.start, 0u64), (&cell.goal, 1)] {
            let mut found = None;
            let mut rng = holoplan_planner::seeds::rng(k, 99);
            for attempt in 0..200u64 {
                let from: Vec<Real> = if attempt == 0 {
                    seed_q.clone()
                } else {
                    use rand_core::Rng;
                    seed_q
                        .iter()
                        .map(|q| {
                            q + ((rng.next_u64() >> 11) as Real / (1u64 << 53) as Real - 0.5)
                                * 0.02
                                * attempt as Real
                        })
                        .collect()
                };
                let s = solver.solve_from(pose, &from, attempt * 2 + k).unwrap();
                if s.converged
                    && checker.check(&scene, &s.joints_rad).is_none()
                    && checker.clearance(&scene, &s.joints_rad)
                        >= ENDPOINT_CLEARANCE_MARGINS * cell.scene.margin_m
                {
                    found = Some(s.joints_rad);
                    break;
                }
            }
            let q = found.unwrap_or_else(|| panic!("{}: no configuration", cell.name));
            seed_q = q.clone();
            seed_q[0] += azimuth(&cell.goal) - azimuth(&cell.start);
            out.push(q);
        }
        println!("JOINTS {} {:?} {:?}", cell.name, out[0], out[1]);
    }
}

/// `waypoints` with poses added every 1 mm of tool travel between them (positions linear,
/// orientations SLERP, times linear), as a SolveIK user densifies a tool path.
fn densified_1mm(waypoints: &[TimedWaypoint]) -> Vec<holoplan_planner::path_ik::TimedPose> {
    use holoplan_planner::math::pose_from_parts;
    use holoplan_planner::path_ik::TimedPose;
    let mut dense = vec![TimedPose::from(&waypoints[0])];
    for w in waypoints.windows(2) {
        let pieces = ((w[1].position_m - w[0].position_m).norm() / 1e-3)
            .ceil()
            .max(1.0) as usize;
        for k in 1..=pieces {
            let s = k as Real / pieces as Real;
            dense.push(TimedPose {
                time_s: w[0].time_s + (w[1].time_s - w[0].time_s) * s,
                base_from_tool: pose_from_parts(
                    w[0].position_m.coords + (w[1].position_m - w[0].position_m) * s,
                    w[0].orientation.slerp(&w[1].orientation, s),
                ),
            });
        }
    }
    dense
}

/// Re-checks a tool path as the executor will follow it, independently of the planner's own
/// assessment: the path densified to 1 mm (positions linear, orientations SLERP, times linear
/// between waypoints) and solved afresh by path IK from `start_rad` with default options in the
/// scene (as SolveIK solves it), every
/// configuration point-checked; then the waypoints' own joint path sampled every 1 ms along the
/// simulated arm's interpolation (cubic Hermite with the finite-difference velocities path IK
/// gives SolveIK), every sample point-checked; the joint path's samples within the usable
/// bounds, the interpolation within the limits. Returns the failures (unreached, in contact or
/// past a bound).
fn recheck(
    model: &RobotModel,
    scene: &holoplan_planner::scene::PreparedScene,
    start_rad: &[Real],
    waypoints: &[TimedWaypoint],
) -> usize {
    use holoplan_planner::path_ik::{TimedPose, solve_path_in};
    let mut checker = ArmChecker::new(model);
    let mut failures = 0;
    let dense = densified_1mm(waypoints);
    let options = PathIkOptions::default();
    let solved = solve_path_in(model, Some(scene), &dense, start_rad, &options, 7).unwrap();
    failures += solved.unreachable.len();
    for q in &solved.joints_rad {
        failures += usize::from(checker.check(scene, q).is_some());
    }
    let dense_failures = failures;
    let own: Vec<TimedPose> = waypoints.iter().map(TimedPose::from).collect();
    let path = solve_path_in(model, Some(scene), &own, start_rad, &options, 7).unwrap();
    failures += path.unreachable.len();
    // Every sample within the usable bounds (Execute's margin), every interpolated
    // configuration within the bare limits (what the arm enforces).
    let outside = |q: &[Real], usable: bool| {
        q.iter().zip(model.joints()).any(|(v, j)| {
            let (lo, hi) = if usable {
                j.usable_bounds_rad()
            } else {
                j.bounds_rad()
            };
            !(lo..=hi).contains(v)
        })
    };
    let limit_failures = path.joints_rad.iter().filter(|q| outside(q, true)).count();
    failures += limit_failures;
    let (q, v) = (&path.joints_rad, &path.velocities_rad_s);
    let end_s = waypoints.last().unwrap().time_s;
    let mut i = 0;
    let mut t_ms = 0u64;
    loop {
        let t = (t_ms as Real * 1e-3).min(end_s);
        while i + 2 < waypoints.len() && waypoints[i + 1].time_s <= t {
            i += 1;
        }
        let (t0, t1) = (waypoints[i].time_s, waypoints[i + 1].time_s);
        let h = t1 - t0;
        let s = ((t - t0) / h).clamp(0.0, 1.0);
        let (s2, s3) = (s * s, s * s * s);
        let c = [
            2.0 * s3 - 3.0 * s2 + 1.0,
            s3 - 2.0 * s2 + s,
            -2.0 * s3 + 3.0 * s2,
            s3 - s2,
        ];
        let at: Vec<Real> = (0..model.dof())
            .map(|j| {
                c[0] * q[i][j] + c[1] * h * v[i][j] + c[2] * q[i + 1][j] + c[3] * h * v[i + 1][j]
            })
            .collect();
        failures += usize::from(checker.check(scene, &at).is_some() || outside(&at, false));
        if t >= end_s {
            break;
        }
        t_ms += 1;
    }
    if failures > 0 {
        eprintln!(
            "recheck: dense unreachable {} dense contacts {} samples past the usable bounds {} \
             executor {}",
            solved.unreachable.len(),
            dense_failures - solved.unreachable.len(),
            limit_failures,
            failures - dense_failures - limit_failures
        );
    }
    failures
}

/// The OK candidates of `candidates` plans of `seed` on the cell, at the server's default
/// budget (300 iterations), on 2 threads.
fn ok_candidates(
    model: &RobotModel,
    cell: &support::cells::Cell,
    seed: u64,
    candidates: u32,
) -> Vec<Candidate> {
    let mut r = cell.request(seed, candidates);
    r.iterations = vec![300];
    let out = plan_candidates(model, &r, 2, &AtomicBool::new(false)).unwrap();
    out.candidates
        .into_iter()
        .filter(|c| c.status == CandidateStatus::Ok)
        .collect()
}

fn recheck_cells(seeds: u64, candidates: u32) -> (usize, usize) {
    let model = RobotModel::gen3_robotiq_2f85();
    let (mut checked, mut failures) = (0, 0);
    // Each cell as it is, and opened (only the table left), so that the re-check also sees
    // candidates on cells whose real version the planner reports ARM_BLOCKED.
    let opened = cells().into_iter().map(|mut c| {
        c.scene.obstacles.retain(|o| o.id == "table");
        c.name.push_str(" (opened)");
        c
    });
    for cell in cells().into_iter().chain(opened) {
        let scene = cell.scene.prepare(256).unwrap();
        for seed in 0..seeds {
            for c in ok_candidates(&model, &cell, seed, candidates) {
                let f = recheck(&model, &scene, &cell.start_joints_rad, &c.waypoints);
                assert_eq!(
                    f, 0,
                    "{} seed {seed} candidate {}: {f} failures",
                    cell.name, c.index
                );
                checked += 1;
                failures += f;
            }
        }
    }
    (checked, failures)
}

#[test]
fn ok_candidates_pass_an_independent_dense_recheck() {
    let (checked, failures) = recheck_cells(2, 4);
    assert_eq!(failures, 0);
    assert!(checked >= 6, "too few OK candidates to re-check: {checked}");
}

#[test]
#[ignore = "the 20-seed re-check of every OK candidate (minutes)"]
fn ok_candidates_pass_an_independent_dense_recheck_20_seeds() {
    let (checked, failures) = recheck_cells(20, 8);
    println!("re-checked {checked} OK candidates: {failures} failures");
    assert_eq!(failures, 0);
}

#[test]
fn the_recheck_fails_a_known_bad_candidate() {
    // The straight tool line of every cell is blocked for the arm (see above): let through as
    // if it were a candidate, the re-check must find failures.
    let model = RobotModel::gen3_robotiq_2f85();
    for cell in cells() {
        let scene = cell.scene.prepare(256).unwrap();
        let line = straight_line(&cell, 100);
        let f = recheck(&model, &scene, &cell.start_joints_rad, &line.waypoints);
        assert!(f > 0, "{}: the re-check passed a blocked path", cell.name);
    }
}

/// Diagnostic: one arm-steered RRT* leg per cell, its edge counters and time.
#[test]
#[ignore = "diagnostic print, run by hand"]
#[allow(clippy::disallowed_types, clippy::disallowed_methods)]
fn print_steered_tree_stats() {
    use holoplan_planner::rrt::arm::ArmSteerSpec;
    use holoplan_planner::rrt::{RrtConfig, RrtStar};
    use holoplan_planner::scene::PreparedScene;
    let model = RobotModel::gen3_robotiq_2f85();
    for cell in cells() {
        let scene = PreparedScene::new_unchecked(&cell.scene);
        let spec = ArmSteerSpec::new(
            &model,
            &scene,
            PathIkOptions::default(),
            cell.start_joints_rad.clone(),
            cell.start.rotation,
            cell.goal.rotation,
        );
        let t0 = std::time::Instant::now();
        let mut tree = RrtStar::new_steered(
            &scene,
            cell.start.translation.vector.into(),
            cell.goal.translation.vector.into(),
            RrtConfig::default(),
            500,
            Some(spec),
        );
        let mut rng = holoplan_planner::seeds::rng(1, 7);
        tree.grow(&mut rng, 500, &AtomicBool::new(false));
        println!(
            "{:24} {:?} size {} best {:?} first {:?} in {:?}",
            cell.name,
            tree.arm_stats(),
            tree.tree_size(),
            tree.best_cost(),
            tree.first_solution_iteration(),
            t0.elapsed()
        );
    }
}

/// Diagnostic for the cross-check with the anchor's FCL model: prints, as the anchor's
/// `--check` reads them (one JSON line per configuration after `CHECK `, with this checker's
/// verdict as `ours`), every 4th configuration of the joint paths of the OK candidates of
/// every cell (seeds 0 to 4, 4 candidates, 300 iterations), and every 4th configuration of
/// the cell's straight tool line solved by the smallest joint change alone (no scene), which
/// runs the arm into the cell's obstacles: so the sample holds both verdicts.
#[test]
#[ignore = "diagnostic print, run by hand"]
fn print_configurations_for_the_anchor_check() {
    use holoplan_planner::path_ik::{TimedPose, solve_path};
    let model = RobotModel::gen3_robotiq_2f85();
    let mut checker = ArmChecker::new(&model);
    for cell in cells() {
        let scene = cell.scene.prepare(256).unwrap();
        let mut print = |q: &[Real]| {
            let ours = checker.check(&scene, q).is_none();
            println!(
                "CHECK {{\"cell\":\"{}\",\"q\":{q:?},\"ours\":{ours}}}",
                cell.name
            );
        };
        for seed in 0..5 {
            for c in ok_candidates(&model, &cell, seed, 4) {
                c.reachability
                    .joints_rad
                    .iter()
                    .step_by(4)
                    .for_each(|q| print(q));
            }
        }
        let line: Vec<TimedPose> = straight_line(&cell, 400)
            .waypoints
            .iter()
            .map(TimedPose::from)
            .collect();
        let solved = solve_path(
            &model,
            &line,
            &cell.start_joints_rad,
            &PathIkOptions::default(),
            1,
        )
        .unwrap();
        solved.joints_rad.iter().step_by(4).for_each(|q| print(q));
    }
}

/// A candidate path of `wall_beside_elbow` (a plan over the wire at its time) whose 1 mm
/// re-solve needs a restart at sample 1008: where the restart lands depends on the seed, clear
/// with the plan's and in contact with others. One line per waypoint: time, position, wxyz.
const WALL_DENSE_RESTART_PATH: &str = include_str!("data/wall_dense_restart_path.txt");

#[test]
fn a_path_whose_dense_resolve_jumps_branch_is_not_executable() {
    use holoplan_planner::math::Point;
    use holoplan_planner::path_ik::solve_path_in;
    use nalgebra::{Quaternion, UnitQuaternion};
    let model = RobotModel::gen3_robotiq_2f85();
    let cell = cell("wall_beside_elbow");
    let scene = cell.scene.prepare(256).unwrap();
    let waypoints: Vec<TimedWaypoint> = WALL_DENSE_RESTART_PATH
        .lines()
        .map(|l| {
            let v: Vec<Real> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            TimedWaypoint {
                time_s: v[0],
                position_m: Point::new(v[1], v[2], v[3]),
                orientation: UnitQuaternion::new_unchecked(Quaternion::new(v[4], v[5], v[6], v[7])),
            }
        })
        .collect();
    let plan_seed = 16_797_720_163_059_434_065;
    // The premise: the dense solve restarts, and another seed's restart is in contact.
    let dense = densified_1mm(&waypoints);
    let options = PathIkOptions::default();
    let with_plan_seed = solve_path_in(
        &model,
        Some(&scene),
        &dense,
        &cell.start_joints_rad,
        &options,
        plan_seed,
    )
    .unwrap();
    assert!(
        !with_plan_seed.restarted.is_empty(),
        "the fixture no longer restarts: the test checks nothing"
    );
    assert!(recheck(&model, &scene, &cell.start_joints_rad, &waypoints) > 0);
    let length_m = waypoints
        .windows(2)
        .map(|w| (w[1].position_m - w[0].position_m).norm())
        .sum();
    let path = TimedPath {
        duration_s: waypoints.last().unwrap().time_s,
        waypoints,
        length_m,
        used_spline: true,
    };
    let reach = ArmReachability {
        model: &model,
        start_rad: cell.start_joints_rad.clone(),
        options,
    };
    let report = reach.assess(&scene, &path, plan_seed, false);
    assert!(!report.executable(), "a branch jump let through as OK");
    assert_eq!(
        report.failure.map(|f| f.kind),
        Some(holoplan_planner::candidates::assess::ArmFailureKind::Unreachable)
    );
}

/// Every cell's plan starts where its start joints put the tool: the offset is nil. With the
/// arm standing at the goal instead, the offset says how far the tool and the first
/// configuration are, and that Execute's approach cannot bring the arm there; the candidates
/// are planned all the same (a plan may be made ahead of moving the arm).
#[test]
fn the_start_offset_says_how_far_the_plan_starts_from_where_the_arm_stands() {
    use holoplan_planner::candidates::MAX_APPROACH_RAD;
    let model = RobotModel::gen3_robotiq_2f85();
    for cell in cells() {
        let mut r = cell.request(3, 2);
        r.iterations = vec![50];
        let at_start = plan_candidates(&model, &r, 1, &AtomicBool::new(false)).unwrap();
        let o = at_start
            .start_offset
            .clone()
            .expect("an offset with the arm");
        assert!(o.reached && o.approachable(), "{}: {o:?}", cell.name);
        assert!(
            o.tool_position_m < 1e-3 && o.approach_rad < 0.05,
            "{}: {o:?}",
            cell.name
        );

        r.start_joints_rad = Some(cell.goal_joints_rad.clone());
        let away = plan_candidates(&model, &r, 1, &AtomicBool::new(false)).unwrap();
        let o = away.start_offset.clone().expect("an offset with the arm");
        let goal_m = (cell.goal.translation.vector - cell.start.translation.vector).norm();
        assert!(
            (o.tool_position_m - goal_m).abs() < 1e-3,
            "{}: the tool stands at the goal: {o:?}",
            cell.name
        );
        assert!(!o.approachable(), "{}: {o:?}", cell.name);
        assert!(
            !o.reached || o.approach_rad > MAX_APPROACH_RAD || o.approach_contact.is_some(),
            "{}: {o:?}",
            cell.name
        );
        // The offset changes nothing else: the same candidates as without it.
        let mut without = away.clone();
        without.start_offset = None;
        let mut again = plan_candidates(&model, &r, 1, &AtomicBool::new(false)).unwrap();
        again.start_offset = None;
        assert_eq!(without, again);
    }
}

/// The overhead beam is the cell where an arm-steered tree grows slowest: at the default 300
/// iterations most primaries find no path, and reruns at that same budget mostly fail again
/// (51 of 80 candidates NO_PATH over 10 seeds, a median of 2 distinct OK candidates). A rerun
/// after two runs that found nothing runs a grown budget, so the plan gets its routes
/// (without it, 15 of these 24 candidates find no path).
#[test]
fn the_beam_gets_several_routes_because_reruns_after_no_path_grow() {
    let model = RobotModel::gen3_robotiq_2f85();
    let cell = cell("overhead_beam_example");
    let (mut no_path, mut distinct) = (0, Vec::new());
    for seed in 0..3 {
        let mut r = cell.request(seed, 8);
        r.iterations = vec![300];
        let out = plan_candidates(&model, &r, 2, &AtomicBool::new(false)).unwrap();
        if seed == 0 {
            // Grown reruns are run ahead on spare threads too: the plan must not depend on
            // how many there are (Debug prints every float exactly, so equal text is equal
            // bits).
            let alone = plan_candidates(&model, &r, 1, &AtomicBool::new(false)).unwrap();
            assert_eq!(format!("{alone:?}"), format!("{out:?}"), "1 vs 2 threads");
        }
        no_path += out
            .candidates
            .iter()
            .filter(|c| c.status == CandidateStatus::NoPath)
            .count();
        distinct.push(
            out.candidates
                .iter()
                .filter(|c| c.status == CandidateStatus::Ok && c.similar_to.is_none())
                .count(),
        );
    }
    assert!(no_path <= 3, "{no_path} of 24 candidates found no path");
    // The floor's own statistic: a median of 4 distinct OK candidates. (Routes that bring the
    // gripper beside the shoulder stay OK only because posture moves the arm away from its own
    // links: these three plans give [8, 6, 7]; with objects alone counted they gave [5, 4, 3].)
    distinct.sort_unstable();
    assert!(
        distinct[distinct.len() / 2] >= 4,
        "distinct OK candidates per plan: {distinct:?}"
    );
}
