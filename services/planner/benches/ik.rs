//! IK and timing benchmarks: `cargo bench -p holoplan-planner --bench ik`.
//!
//! 1. Single-pose IK on 10,000 random reachable poses (FK of uniform random configurations within
//!    the limits, continuous joints in [-pi, pi]) from home, one thread, for LM and SQP/BFGS, on
//!    both Gen3 variants: success rate, median, p99.
//! 2. Warm-started path IK: 100 random smooth tool paths of 200 samples: per-sample and
//!    per-path time.
//! 3. TIME_OPTIMAL (TOPP-RA) and cosine timing of a 100-waypoint joint path: compute time and
//!    durations, on a joint path from the path-IK bench and on a long synthetic wave. With
//!    `HOLOPLAN_TOPPRA_JSON=<prefix>` each path, its spline parameter, grid and limits are written
//!    to `<prefix>.<case>.json` for a side-by-side run of PyPI `toppra`.
//!
//! Environment: `HOLOPLAN_BENCH_N` overrides the number of single-pose targets.
// Timing is what a benchmark measures: the wall clock is fine here (it never reaches a result).
#![allow(clippy::disallowed_types, clippy::disallowed_methods)]

use std::time::Instant;

use holoplan_planner::ik::{IkMethod, IkOptions, IkSolver};
use holoplan_planner::math::Pose;
use holoplan_planner::model::RobotModel;
use holoplan_planner::path_ik::{PathIkOptions, solve_path};
use holoplan_planner::seeds;
use holoplan_planner::test_util::{random_joints_rad, tool_line};
use holoplan_planner::timing::{RetimeOptions, TimeLaw, retime};
use rand_core::Rng;

fn unit(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[k]
}

/// `zero_start`: start from q = 0 (as the TRAC-IK anchor does) instead of home;
/// `orientation_tolerance_rad`: 1e-4 by default, 1e-5 to match TRAC-IK's eps.
fn single_pose(
    model: &RobotModel,
    label: &str,
    n: usize,
    zero_start: bool,
    orientation_tolerance_rad: f64,
) {
    let mut rng = seeds::rng(1, 7);
    let targets: Vec<Pose> = (0..n)
        .map(|_| model.tool_pose(&random_joints_rad(model, &mut rng)))
        .collect();
    let start = if zero_start { "from zero" } else { "from home" };
    for method in [IkMethod::Lm, IkMethod::SqpBfgs] {
        let options = IkOptions {
            method,
            seed_rad: zero_start.then(|| vec![0.0; model.dof()]),
            orientation_tolerance_rad,
            ..IkOptions::default()
        };
        let mut solver = IkSolver::new(model, options).expect("valid options");
        let mut times_us = Vec::with_capacity(n);
        let mut ok = 0usize;
        let mut iterations = 0u64;
        let mut restarts = 0u64;
        let mut worst_p = 0.0f64;
        let mut worst_r = 0.0f64;
        for (i, target) in targets.iter().enumerate() {
            let t0 = Instant::now();
            let sol = solver.solve(target, i as u64).expect("valid target");
            times_us.push(t0.elapsed().as_secs_f64() * 1e6);
            iterations += u64::from(sol.iterations);
            restarts += u64::from(sol.restarts);
            if sol.converged {
                ok += 1;
                worst_p = worst_p.max(sol.position_error_m);
                worst_r = worst_r.max(sol.orientation_error_rad);
            }
        }
        times_us.sort_by(f64::total_cmp);
        println!(
            "single-pose {label:<18} {start} tol 1e-5 m {orientation_tolerance_rad:.0e} rad {method:<8?} success {ok}/{n} ({:.2}%)  median {:.1} us  mean {:.1} us  p99 {:.1} us  max {:.0} us  mean iters {:.1}  mean restarts {:.2}  worst err {:.1e} m {:.1e} rad",
            100.0 * ok as f64 / n as f64,
            percentile(&times_us, 0.5),
            times_us.iter().sum::<f64>() / n as f64,
            percentile(&times_us, 0.99),
            times_us.last().copied().unwrap_or(f64::NAN),
            iterations as f64 / n as f64,
            restarts as f64 / n as f64,
            worst_p,
            worst_r,
        );
    }
}

fn path_bench(model: &RobotModel) -> Vec<Vec<f64>> {
    let mut rng = seeds::rng(2, 7);
    let options = PathIkOptions::default();
    let mut per_path_us = Vec::new();
    let mut per_sample_us = Vec::new();
    let mut unreachable = 0usize;
    let mut flagged = 0usize;
    let mut restarted = 0usize;
    let mut keep = Vec::new();
    for p in 0..100 {
        let qa = random_joints_rad(model, &mut rng);
        let qb: Vec<f64> = qa
            .iter()
            .zip(model.joints())
            .map(|(q, j)| {
                let (lo, hi) = j.bounds_rad();
                (q + 0.6 * (unit(&mut rng) - 0.5)).clamp(lo, hi)
            })
            .collect();
        let poses = tool_line(model, &qa, &qb, 8.0, 200);
        let t0 = Instant::now();
        let r = solve_path(model, &poses, &qa, &options, p).expect("valid path");
        let us = t0.elapsed().as_secs_f64() * 1e6;
        per_path_us.push(us);
        per_sample_us.push(us / 200.0);
        unreachable += r.unreachable.len();
        restarted += r.restarted.len();
        flagged += usize::from(!r.limit_violations.is_empty());
        if keep.is_empty() && r.is_feasible() {
            // Every other sample: a 100-waypoint joint path for the timing bench.
            keep = r.joints_rad.iter().step_by(2).cloned().collect();
        }
    }
    per_path_us.sort_by(f64::total_cmp);
    per_sample_us.sort_by(f64::total_cmp);
    println!(
        "path IK (100 paths x 200 samples, warm-started)  per sample median {:.2} us  p99 {:.2} us  per path median {:.0} us  p99 {:.0} us  unreachable samples {unreachable}  restarted samples {restarted}  paths with limit flags {flagged}",
        percentile(&per_sample_us, 0.5),
        percentile(&per_sample_us, 0.99),
        percentile(&per_path_us, 0.5),
        percentile(&per_path_us, 0.99),
    );
    keep
}

fn timing_bench(model: &RobotModel, label: &str, case: usize, waypoints: &[Vec<f64>]) {
    let v: Vec<f64> = model
        .joints()
        .iter()
        .map(|j| j.velocity_limit_rad_s)
        .collect();
    let a: Vec<f64> = model
        .joints()
        .iter()
        .map(|j| j.acceleration_limit_rad_s2)
        .collect();
    let optimal = RetimeOptions {
        law: TimeLaw::TimeOptimal,
        ..RetimeOptions::default()
    };
    let mut times_us = Vec::new();
    let mut duration = 0.0;
    for _ in 0..200 {
        let t0 = Instant::now();
        let r = retime(waypoints, &v, &a, &optimal).expect("valid path");
        times_us.push(t0.elapsed().as_secs_f64() * 1e6);
        duration = r.duration_s;
    }
    times_us.sort_by(f64::total_cmp);
    let t0 = Instant::now();
    let cosine = retime(waypoints, &v, &a, &RetimeOptions::default()).expect("valid path");
    let cosine_us = t0.elapsed().as_secs_f64() * 1e6;
    println!(
        "TIME_OPTIMAL {label}, {} waypoints: compute median {:.0} us  p99 {:.0} us; duration {:.4} s vs cosine {:.4} s ({:.0} us) = {:.1}% of cosine",
        waypoints.len(),
        percentile(&times_us, 0.5),
        percentile(&times_us, 0.99),
        duration,
        cosine.duration_s,
        cosine_us,
        100.0 * duration / cosine.duration_s,
    );
    if let Ok(prefix) = std::env::var("HOLOPLAN_TOPPRA_JSON") {
        let path = format!("{prefix}.{case}.json");
        // The same spline parameter as `JointSpline`: cumulative joint-space chord length.
        let mut ss = vec![0.0];
        for w in waypoints.windows(2) {
            let d: f64 = w[0].iter().zip(&w[1]).map(|(x, y)| (x - y) * (x - y)).sum();
            ss.push(ss.last().copied().unwrap_or(0.0) + d.sqrt());
        }
        let per = optimal.grid_per_segment as usize;
        let mut grid = Vec::new();
        for w in ss.windows(2) {
            for k in 0..per {
                grid.push(w[0] + (w[1] - w[0]) * k as f64 / per as f64);
            }
        }
        grid.push(*ss.last().unwrap_or(&0.0));
        let doc = serde_json::json!({
            "ss": ss, "waypoints": waypoints, "vlim": v, "alim": a, "gridpoints": grid,
            "duration_time_optimal_s": duration, "duration_cosine_s": cosine.duration_s,
        });
        std::fs::write(&path, doc.to_string()).expect("writable dump path");
        println!("wrote {path}");
    }
}

fn main() {
    let n = std::env::var("HOLOPLAN_BENCH_N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000);
    let with_gripper = RobotModel::gen3_robotiq_2f85();
    let no_gripper = RobotModel::gen3_no_gripper();
    single_pose(&no_gripper, "gen3 (no gripper)", n, false, 1e-4);
    single_pose(&with_gripper, "gen3 + 2F-85", n, false, 1e-4);
    single_pose(&no_gripper, "gen3 (no gripper)", n, true, 1e-4);
    single_pose(&no_gripper, "gen3 (no gripper)", n, true, 1e-5);
    let waypoints = path_bench(&with_gripper);
    timing_bench(&with_gripper, "path-IK joint path", 0, &waypoints);
    // A long synthetic motion: every joint swings through a sine of 1-2.2 rad amplitude.
    let wave: Vec<Vec<f64>> = (0..100)
        .map(|i| {
            let t = i as f64 / 99.0;
            (0..7)
                .map(|j| (1.0 + 0.2 * j as f64) * (3.0 * t + j as f64).sin())
                .collect()
        })
        .collect();
    timing_bench(&with_gripper, "synthetic wave", 1, &wave);
}
