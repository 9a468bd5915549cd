//! Tests of the candidate pipeline: validation, endpoint statuses, diversity helpers, and results
//! independent of the thread count.

use super::diversity::discrete_frechet;
use super::*;
use crate::math::Pose;
use crate::scene::{ObjectList, ObjectShape, SceneField};
use crate::test_util::{plan_tool_point, plan_tool_point_with};

/// The wall with a window, tool margin 5 cm.
fn wall_gap() -> Scene {
    crate::test_util::wall_gap(0.0, 0.05)
}

fn request(seed: u64) -> PlanRequest {
    let mut r = PlanRequest::new(
        wall_gap(),
        Pose::translation(-0.6, -0.3, 0.4),
        Pose::translation(0.6, -0.3, 0.4),
        seed,
    );
    r.iterations = vec![1500];
    r.samples_per_path = 40;
    r
}

fn bits(o: &PlanOutcome) -> Vec<u64> {
    let mut v = Vec::new();
    for c in &o.candidates {
        v.push(c.iterations_run as u64);
        v.push(c.length_m.to_bits());
        v.push(c.min_clearance_m.to_bits());
        for w in &c.waypoints {
            v.push(w.time_s.to_bits());
            v.extend(w.position_m.iter().map(|x| x.to_bits()));
            v.extend(w.orientation.coords.iter().map(|x| x.to_bits()));
        }
    }
    v
}

#[test]
fn degenerate_requests_do_not_panic() {
    // Start == goal, a via equal to the start, and a pure rotation.
    let mut r = request(2);
    r.candidates = 2;
    r.goal = Pose::from_parts(
        r.start.translation,
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
    );
    r.vias = vec![r.start];
    let o = plan_tool_point(&r, 2);
    for c in &o.candidates {
        assert_eq!(c.status, CandidateStatus::Ok);
        assert_eq!(c.length_m, 0.0);
        assert!(c.duration_s > 0.0);
        let last = c.waypoints.last().unwrap();
        assert!(last.orientation.angle_to(&r.goal.rotation) < 1e-9);
    }
}

#[test]
fn frechet_basics() {
    let a = [Point::new(0.0, 0.0, 0.0), Point::new(1.0, 0.0, 0.0)];
    let b = [Point::new(0.0, 0.1, 0.0), Point::new(1.0, 0.3, 0.0)];
    assert!((discrete_frechet(&a, &b) - 0.3).abs() < 1e-12);
    assert_eq!(discrete_frechet(&a, &a), 0.0);
}

#[test]
fn validation_errors_name_fields() {
    let mut r = request(1);
    r.candidates = 33;
    assert_eq!(
        plan_candidates_with(
            &r,
            &PlanLimits::default(),
            1,
            &AtomicBool::new(false),
            &NoReachability,
            &mut |_| {}
        )
        .unwrap_err()
        .to_string(),
        "candidates: at most 32 allowed, got 33"
    );
    let mut r = request(1);
    r.iterations = vec![1, 2];
    assert!(matches!(
        validate(&r, &PlanLimits::default()),
        Err(PlanError::ListLength {
            field: PerCandidate::Iterations,
            len: 2,
            ..
        })
    ));
    r.iterations = vec![100_001];
    assert!(matches!(
        validate(&r, &PlanLimits::default()),
        Err(PlanError::Iterations { index: 0, .. })
    ));
    assert_eq!(
        validate(&r, &PlanLimits::default()).unwrap_err().field(),
        PlanField::Iterations(Some(0))
    );
    r.iterations = vec![100_000];
    assert!(validate(&r, &PlanLimits::default()).is_ok());
    r.scene.obstacles[2].shape = ObjectShape::Sphere { radius_m: 0.0 };
    assert_eq!(
        validate(&r, &PlanLimits::default())
            .unwrap_err()
            .to_string(),
        "scene.obstacles[2].sphere.radius: must be > 0"
    );
    assert_eq!(
        validate(&r, &PlanLimits::default()).unwrap_err().field(),
        PlanField::Scene(SceneField::Object {
            list: ObjectList::Obstacles,
            index: 2,
            field: "sphere.radius",
        })
    );
    let mut r = request(1);
    r.vias = vec![Pose::identity(); 17];
    let e = validate(&r, &PlanLimits::default()).unwrap_err();
    assert!(matches!(
        e,
        PlanError::TooManyVias {
            count: 17,
            limit: 16
        }
    ));
    assert_eq!(e.to_string(), "vias: at most 16 allowed, got 17");
    r.vias = vec![Pose::identity()];
    r.vias[0].translation.vector.x = Real::NAN;
    assert_eq!(
        validate(&r, &PlanLimits::default())
            .unwrap_err()
            .to_string(),
        "vias[0]: must be finite"
    );
}

#[test]
fn endpoint_statuses_are_results() {
    let mut r = request(1);
    r.goal = Pose::translation(0.0, -0.3, 0.4);
    let o = plan_tool_point(&r, 1);
    assert!(
        o.candidates
            .iter()
            .all(|c| c.status == CandidateStatus::GoalInCollision)
    );
    assert_eq!(o.candidates[0].blocked_by.as_deref(), Some("a"));
    r.goal = Pose::translation(0.6, -0.3, 1.4);
    let o = plan_tool_point(&r, 1);
    assert_eq!(o.candidates[0].status, CandidateStatus::OutOfBounds);
    let mut r = request(1);
    r.start = Pose::translation(0.01, -0.3, 0.4);
    let o = plan_tool_point(&r, 1);
    assert_eq!(o.candidates[0].status, CandidateStatus::StartInCollision);
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let mut r = request(11);
    r.candidates = 5;
    r.iterations = vec![4000];
    let mut order1 = Vec::new();
    let o1 = plan_tool_point_with(&r, 1, &mut |c| order1.push(c.index));
    let mut order3 = Vec::new();
    let o3 = plan_tool_point_with(&r, 3, &mut |c| order3.push(c.index));
    assert_eq!(order1, vec![0, 1, 2, 3, 4]);
    assert_eq!(order1, order3);
    assert_eq!(bits(&o1), bits(&o3));
    assert!(
        o1.candidates
            .iter()
            .all(|c| c.status == CandidateStatus::Ok)
    );
}

#[test]
fn replacement_tries_run_ahead_without_changing_results() {
    // 300 iterations on the wall gap: primaries often find nothing (no-path reruns) and
    // routes through the one gap resemble each other (diversity tries), so spare threads
    // run tries ahead, guess wrong and get cancelled. None of it may reach a result.
    let (mut tries, mut replaced, mut flagged) = (0, 0, 0);
    for seed in 0..4 {
        let mut r = request(seed);
        r.candidates = 8;
        r.iterations = vec![300];
        let plan = |threads| {
            let mut order = Vec::new();
            let o = plan_tool_point_with(&r, threads, &mut |c| order.push(c.index));
            assert_eq!(order, (0..8).collect::<Vec<_>>(), "{threads} threads");
            o
        };
        let one = plan(1);
        for threads in [2, 3, 8] {
            let o = plan(threads);
            assert_eq!(bits(&o), bits(&one), "seed {seed}, {threads} threads");
            assert_eq!(o, one, "seed {seed}, {threads} threads");
        }
        for c in &one.candidates {
            tries += c.replacement_tries_run;
            replaced += u32::from(c.replaced_by_try.is_some());
            flagged += u32::from(c.similar_to.is_some());
        }
    }
    assert!(
        tries >= 16 && replaced >= 4 && flagged >= 1,
        "the scene no longer exercises the tries: {tries} tries, {replaced} replaced, \
         {flagged} flagged"
    );
}

#[test]
fn stopped_run_replays_from_reported_counts() {
    let stop = AtomicBool::new(true);
    let mut r = request(4);
    r.candidates = 2;
    let o = plan_candidates_with(
        &r,
        &PlanLimits::default(),
        2,
        &stop,
        &NoReachability,
        &mut |_| {},
    )
    .unwrap();
    assert!(
        o.candidates
            .iter()
            .all(|c| c.stopped && c.iterations_run == 0)
    );
    // A partial stop: replay with the reported counts equals the original.
    let mut r = request(4);
    r.candidates = 2;
    r.iterations = vec![700, 900];
    let o = plan_tool_point(&r, 2);
    let mut replay = r.clone();
    replay.iterations = o.candidates.iter().map(|c| c.iterations_run).collect();
    replay.replacement_tries = o
        .candidates
        .iter()
        .map(|c| c.replacement_tries_run)
        .collect();
    let o2 = plan_tool_point(&replay, 1);
    assert_eq!(bits(&o), bits(&o2));
}

fn try_key(iterations: u32, after_no_path: u32, keep_out: Option<Vec<Point>>) -> tries::TryKey {
    tries::TryKey {
        candidate: 0,
        k: 0,
        iterations,
        after_no_path,
        keep_out,
        arm_keep_out: Vec::new(),
    }
}

#[test]
fn a_try_after_runs_that_found_no_path_runs_a_grown_budget() {
    let limit = PlanLimits::default().max_iterations;
    let runs = |iterations, after| try_key(iterations, after, None).run_iterations(limit);
    assert_eq!(
        runs(300, 0),
        300,
        "after a run that found a path: the primary's budget"
    );
    assert_eq!(
        runs(300, 1),
        300,
        "the first rerun: a fresh stream, the same budget"
    );
    assert_eq!(runs(300, 2), 600);
    assert_eq!(runs(300, 3), 900);
    assert_eq!(
        runs(300, 7),
        900,
        "grown at most {}x",
        tries::NO_PATH_GROWTH_MAX
    );
    assert_eq!(runs(60_000, 3), 100_000, "never past the request limit");
    assert_eq!(runs(0, 3), 0);
}

#[test]
fn guessed_reruns_follow_one_more_run_without_a_path_and_diversity_tries_do_not() {
    let rerun = try_key(300, 1, None);
    let grown: Vec<u32> = rerun
        .guesses(None, 3, 8)
        .iter()
        .map(|(g, _)| g.after_no_path)
        .collect();
    assert_eq!(grown, [1, 2, 3, 4]);
    let diversity = try_key(300, 0, Some(vec![Point::origin()]));
    let kept: Vec<u32> = diversity
        .guesses(Some(Point::origin()), 3, 8)
        .iter()
        .map(|(g, _)| g.after_no_path)
        .collect();
    assert_eq!(kept, [0, 0, 0, 0]);
}
