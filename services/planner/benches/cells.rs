//! Executable-candidate benchmarks on the Gen3 bench cells of `data/cells.json`: per cell, over
//! seeds, how many plans have an OK (executable) candidate, how many distinct OK candidates a
//! plan has, the best OK tool path against the cell's reference length, the statuses of the
//! rest, and wall times (first candidate decided, all candidates). Also what one arm assessment
//! (path IK, limits, the whole-arm check along the executor's interpolation) costs, and the
//! blind alternative: tool-point plans filtered by the arm afterwards, rerun with new seeds at
//! equal CPU time.
//!
//! Run: `cargo bench -p holoplan-planner --bench cells [-- [--seeds N] [--candidates N]
//! [--iters N] [--threads N] [--cell NAME] [--only floors|blind|reference|assess]]`.
//! `--only reference` makes the long run whose best tool path is each cell's committed
//! reference (`--ref-candidates 32 --ref-iters 100000` by default).
// Benchmarks measure wall time: Instant is the point here (the results are figures, not outputs).
#![allow(clippy::disallowed_types, clippy::disallowed_methods)]
#![allow(missing_docs)]

#[path = "../tests/support/cells.rs"]
mod cells;

use cells::Cell;
use clap::Parser;
use holoplan_planner::candidates::{
    self, ArmReachability, CandidateStatus, NoReachability, PlanLimits, PlanRequest, Reachability,
};
use holoplan_planner::model::RobotModel;
use holoplan_planner::path_ik::PathIkOptions;
use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = ((v.len() - 1) as f64 * p).round() as usize;
    v[k]
}

/// The arm the cell's plans are assessed on: from the cell's start, at 0.8 of the velocity and
/// acceleration limits.
fn arm_from_start<'m>(cell: &Cell, model: &'m RobotModel) -> ArmReachability<'m> {
    ArmReachability {
        model,
        start_rad: cell.start_joints_rad.clone(),
        options: PathIkOptions {
            velocity_scale: 0.8,
            acceleration_scale: 0.8,
            ..PathIkOptions::default()
        },
    }
}

fn request(cell: &Cell, seed: u64, candidates: u32, iters: Option<u32>) -> PlanRequest {
    let mut r = cell.request(seed, candidates);
    if let Some(i) = iters {
        r.iterations = vec![i];
    }
    // What the server asks by default.
    let model = RobotModel::gen3_robotiq_2f85();
    r.tool_clearance_m = model.tool_body_reach_m();
    r.drop_tool_clearance_without_path = true;
    r.joint_limit_fraction = 0.8;
    r
}

/// The bench's options (`-- --help` lists them).
#[derive(Parser, Debug)]
struct Args {
    /// Plans per cell.
    #[arg(long, default_value_t = 100)]
    seeds: u64,
    /// Candidates per plan.
    #[arg(long, default_value_t = 8)]
    candidates: u32,
    /// RRT* iterations per candidate; without it the planner's default budget.
    #[arg(long)]
    iters: Option<u32>,
    /// Planner threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Only this cell (empty: all).
    #[arg(long, default_value = "")]
    cell: String,
    /// Only this part: floors, blind, reference or assess (empty: all but reference).
    #[arg(long, default_value = "")]
    only: String,
    /// Candidates of the reference run.
    #[arg(long, default_value_t = 32)]
    ref_candidates: u32,
    /// Iterations per candidate of the reference run.
    #[arg(long, default_value_t = 100_000)]
    ref_iters: u32,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn floors(cell: &Cell, a: &Args) {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let (mut with_ok, mut distinct, mut best, mut first_ms, mut all_ms) =
        (0u64, Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut statuses: BTreeMap<String, u32> = BTreeMap::new();
    let mut blocked_by: BTreeMap<String, u32> = BTreeMap::new();
    let mut tried = 0u64;
    // The seeds of the plans whose best OK path is longest, for a look at them.
    let mut worst_seeds: Vec<(f64, u64)> = Vec::new();
    for seed in 0..a.seeds {
        let r = request(cell, seed, a.candidates, a.iters);
        let t0 = Instant::now();
        let mut first = None;
        let out = candidates::plan_candidates_streaming(
            &model,
            &r,
            &PlanLimits::default(),
            a.threads,
            &stop,
            &mut |c| {
                if first.is_none() && c.status == CandidateStatus::Ok {
                    first = Some(t0.elapsed().as_secs_f64() * 1e3);
                }
            },
        )
        .expect("plan");
        all_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        first_ms.extend(first);
        tried += u64::from(out.tried());
        let ok: Vec<_> = out
            .candidates
            .iter()
            .filter(|c| c.status == CandidateStatus::Ok)
            .collect();
        if !ok.is_empty() {
            with_ok += 1;
        }
        distinct.push(ok.iter().filter(|c| c.similar_to.is_none()).count() as f64);
        if let Some(b) = ok.iter().map(|c| c.length_m).min_by(f64::total_cmp) {
            best.push(b);
            worst_seeds.push((b, seed));
        }
        for c in &out.candidates {
            *statuses.entry(format!("{:?}", c.status)).or_default() += 1;
            if let Some(b) = &c.blocked_by {
                *blocked_by.entry(b.clone()).or_default() += 1;
            }
        }
    }
    let reference = cell.reference_tool_path_m.unwrap_or(f64::NAN);
    let mut ratios: Vec<f64> = best.iter().map(|b| b / reference).collect();
    println!(
        "cells {:22} {} seeds x {} cand ({} it, {} threads): plans with an OK {:.1}%, \
         distinct OK median {:.1}, best/ref p50 {:.3} max {:.3} (ref {:.3} m, best p50 {:.3} m), \
         first OK p50 {:.1} ms p99 {:.1} ms, all p50 {:.1} ms p99 {:.1} ms, runs/plan {:.1}",
        cell.name,
        a.seeds,
        a.candidates,
        a.iters.unwrap_or(candidates::DEFAULT_ITERATIONS),
        a.threads,
        100.0 * with_ok as f64 / a.seeds as f64,
        percentile(&mut distinct, 0.5),
        percentile(&mut ratios.clone(), 0.5),
        percentile(&mut ratios, 1.0),
        reference,
        percentile(&mut best, 0.5),
        percentile(&mut first_ms.clone(), 0.5),
        percentile(&mut first_ms, 0.99),
        percentile(&mut all_ms.clone(), 0.5),
        percentile(&mut all_ms, 0.99),
        tried as f64 / a.seeds as f64,
    );
    println!("  statuses {statuses:?} blocked_by {blocked_by:?}");
    worst_seeds.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
    let worst: Vec<String> = worst_seeds
        .iter()
        .take(3)
        .map(|(b, seed)| format!("seed {seed} {:.3}", b / reference))
        .collect();
    println!("  worst plans (best/ref): {}", worst.join(", "));
}

/// Tool-point plans (no arm in the search), filtered by the arm afterwards, rerun on new seeds
/// until the CPU time of the arm-steered plan of the same seed is spent.
fn blind(cell: &Cell, a: &Args) {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let reach = arm_from_start(cell, &model);
    let scene = cell.scene.prepare(256).expect("scene");
    let (mut steered_ok, mut blind_ok) = (0u64, 0u64);
    for seed in 0..a.seeds {
        let r = request(cell, seed, a.candidates, a.iters);
        let t0 = Instant::now();
        let out = candidates::plan_candidates_streaming(
            &model,
            &r,
            &PlanLimits::default(),
            1,
            &stop,
            &mut |_| {},
        )
        .expect("plan");
        let budget = t0.elapsed();
        steered_ok += u64::from(out.found() > 0);
        let t1 = Instant::now();
        let mut rerun = 0u64;
        let mut found = false;
        while !found && t1.elapsed() < budget {
            let mut b = request(cell, seed ^ (rerun << 32), a.candidates, a.iters);
            b.replacement_tries = vec![0];
            let o = candidates::plan_candidates_with(
                &b,
                &PlanLimits::default(),
                1,
                &stop,
                &NoReachability,
                &mut |_| {},
            )
            .expect("plan");
            for c in o
                .candidates
                .iter()
                .filter(|c| c.status == CandidateStatus::Ok)
            {
                let path = holoplan_planner::smoothing::TimedPath {
                    waypoints: c.waypoints.clone(),
                    length_m: c.length_m,
                    duration_s: c.duration_s,
                    used_spline: c.used_spline,
                };
                if reach.assess(&scene, &path, seed, false).executable() {
                    found = true;
                    break;
                }
            }
            rerun += 1;
        }
        blind_ok += u64::from(found);
    }
    println!(
        "blind {:22} {} seeds: arm-steered plans with an OK {}/{}, blind plan-then-filter \
         with reruns at equal CPU time {}/{}",
        cell.name, a.seeds, steered_ok, a.seeds, blind_ok, a.seeds
    );
}

fn reference(cell: &Cell, a: &Args) {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let r = request(cell, 0, a.ref_candidates, Some(a.ref_iters));
    let t0 = Instant::now();
    let out = candidates::plan_candidates_streaming(
        &model,
        &r,
        &PlanLimits::default(),
        a.threads,
        &stop,
        &mut |_| {},
    )
    .expect("plan");
    let best = out
        .candidates
        .iter()
        .filter(|c| c.status == CandidateStatus::Ok)
        .map(|c| c.length_m)
        .min_by(f64::total_cmp);
    println!(
        "reference {:22} seed 0, {} candidates x {} it: best OK tool path {:?} m ({} OK, {:.1} s)",
        cell.name,
        a.ref_candidates,
        a.ref_iters,
        best,
        out.found(),
        t0.elapsed().as_secs_f64()
    );
}

/// What one arm assessment costs on the cell's OK paths, per path and per segment.
fn assess_cost(cell: &Cell, a: &Args) {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let reach = arm_from_start(cell, &model);
    let scene = cell.scene.prepare(256).expect("scene");
    let (mut per_path_us, mut per_segment_us) = (Vec::new(), Vec::new());
    for seed in 0..a.seeds.min(10) {
        let r = request(cell, seed, a.candidates, a.iters);
        let out = candidates::plan_candidates_with(
            &r,
            &PlanLimits::default(),
            a.threads,
            &stop,
            &NoReachability,
            &mut |_| {},
        )
        .expect("plan");
        for c in out.candidates.iter().filter(|c| !c.waypoints.is_empty()) {
            let path = holoplan_planner::smoothing::TimedPath {
                waypoints: c.waypoints.clone(),
                length_m: c.length_m,
                duration_s: c.duration_s,
                used_spline: c.used_spline,
            };
            let t = Instant::now();
            std::hint::black_box(reach.assess(&scene, &path, seed, false));
            let us = t.elapsed().as_secs_f64() * 1e6;
            per_path_us.push(us);
            per_segment_us.push(us / (c.waypoints.len().max(2) - 1) as f64);
        }
    }
    println!(
        "assess {:22} {} paths of {} samples: per path p50 {:.0} us p99 {:.0} us, per segment \
         p50 {:.2} us",
        cell.name,
        per_path_us.len(),
        candidates::DEFAULT_SAMPLES_PER_PATH,
        percentile(&mut per_path_us.clone(), 0.5),
        percentile(&mut per_path_us, 0.99),
        percentile(&mut per_segment_us, 0.5),
    );
}

fn main() {
    let a = Args::parse();
    let all = cells::cells();
    let chosen: Vec<&Cell> = all
        .iter()
        .filter(|c| a.cell.is_empty() || c.name == a.cell)
        .collect();
    for cell in chosen {
        match a.only.as_str() {
            "reference" => reference(cell, &a),
            "blind" => blind(cell, &a),
            "assess" => assess_cost(cell, &a),
            "floors" => floors(cell, &a),
            _ => {
                assess_cost(cell, &a);
                floors(cell, &a);
            }
        }
    }
}
