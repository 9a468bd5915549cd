//! Planner benchmarks on the scenes of `data/scenes.json` (or any file in its format, given as
//! the first non-flag argument): raw RRT* success, time to first solution and path length after
//! 2,000 and 10,000 iterations relative to the file's reference length, then the product path
//! (`plan_candidates`, 8 candidates, smoothing and reachability, 2 threads).
//!
//! For comparability with the file's validity rule (boxes inflated L-infinity by its margin),
//! the boxes' half extents are grown by the margin and the tool margin is 0.
//!
//! Run: `cargo bench -p holoplan-planner --bench plan [-- [scenes.json] [--seeds N]
//! [--product-seeds N] [--product-iters 4000,1000,500] [--only raw|product]]`.
// Benchmarks measure wall time: Instant is the point here (the results are figures, not outputs).
#![allow(clippy::disallowed_types, clippy::disallowed_methods)]
#![allow(missing_docs)]

use holoplan_planner::candidates::{self, NoReachability, PlanLimits, PlanRequest};
use holoplan_planner::math::{Point, Pose, Real, Vec3};
use holoplan_planner::model::RobotModel;
use holoplan_planner::rrt::{RrtConfig, RrtStar};
use holoplan_planner::scene::{Bounds, ObjectShape, Scene, SceneObject};
use holoplan_planner::seeds;
use serde_json::Value;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

struct BenchScene {
    name: String,
    scene: Scene,
    start: Point,
    goal: Point,
    reference: Real,
}

fn p3(v: &Value) -> Point {
    let f = |i: usize| v[i].as_f64().unwrap_or(f64::NAN);
    Point::new(f(0), f(1), f(2))
}

fn load(path: &str) -> Vec<BenchScene> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let doc: Value = serde_json::from_str(&text).expect("scenes json");
    let margin = doc["margin"].as_f64().unwrap_or(0.0);
    let bounds = Bounds {
        low_m: p3(&doc["bounds"]["low"]),
        high_m: p3(&doc["bounds"]["high"]),
    };
    let mut out = Vec::new();
    for s in doc["scenes"].as_array().into_iter().flatten() {
        let obstacles = s["boxes"]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
            .map(|(i, b)| {
                let c = p3(&b["center"]);
                let h = p3(&b["half_extents"]);
                SceneObject {
                    id: format!("box{i}"),
                    base_from_object: Pose::translation(c.x, c.y, c.z),
                    shape: ObjectShape::Box {
                        half_extents_m: Vec3::new(h.x + margin, h.y + margin, h.z + margin),
                    },
                }
            })
            .collect();
        let reference = s["reference_optimum"]
            .as_f64()
            .or_else(|| s["best_known_cost"].as_f64())
            .unwrap_or(f64::NAN);
        out.push(BenchScene {
            name: s["name"].as_str().unwrap_or("?").to_owned(),
            scene: Scene {
                obstacles,
                protection_zones: vec![],
                bounds,
                margin_m: 0.0,
            },
            start: p3(&s["start"]),
            goal: p3(&s["goal"]),
            reference,
        });
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn raw_rrt(s: &BenchScene, seeds_n: u64) {
    let prepared = s.scene.prepare(256).expect("scene");
    let cfg = RrtConfig {
        try_direct: false,
        ..RrtConfig::default()
    };
    let (mut first_ms, mut first_it, mut r2k, mut r10k, mut t2k, mut t10k) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut ok2k, mut ok10k) = (0, 0);
    for seed in 0..seeds_n {
        let mut rng = seeds::rng(seed, seeds::RRT_CANDIDATE_BASE);
        let t0 = Instant::now();
        let mut tree = RrtStar::new(&prepared, s.start, s.goal, cfg, 10_000);
        let mut got_first = false;
        for it in 1..=10_000u32 {
            tree.step(&mut rng);
            if !got_first && tree.first_solution_iteration().is_some() {
                got_first = true;
                first_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                first_it.push(it as f64);
            }
            if it == 2_000 {
                t2k.push(t0.elapsed().as_secs_f64() * 1e3);
                if let Some(c) = tree.best_cost() {
                    ok2k += 1;
                    r2k.push(c / s.reference);
                }
            }
        }
        t10k.push(t0.elapsed().as_secs_f64() * 1e3);
        if let Some(c) = tree.best_cost() {
            ok10k += 1;
            r10k.push(c / s.reference);
        }
    }
    println!(
        "raw RRT* {:12} seeds {seeds_n}: success@2k {ok2k}/{seeds_n} @10k {ok10k}/{seeds_n}; first solution median {:.3} ms (p90 {:.3}), iteration median {:.0}; \
         ratio@2k median {:.4} (p90 {:.4}); ratio@10k median {:.4} (p90 {:.4}); time 2k median {:.2} ms, 10k median {:.2} ms",
        s.name,
        median(&mut first_ms.clone()),
        pct(&mut first_ms, 0.9),
        median(&mut first_it),
        median(&mut r2k.clone()),
        pct(&mut r2k, 0.9),
        median(&mut r10k.clone()),
        pct(&mut r10k, 0.9),
        median(&mut t2k),
        median(&mut t10k),
    );
}

fn product(s: &BenchScene, seeds_n: u64, threads: usize, print_all: bool, reach: bool, iters: u32) {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let limits = PlanLimits::default();
    let (mut wall_ms, mut best_ratio) = (vec![], vec![]);
    let (mut ok, mut total, mut plans_all_ok) = (0, 0, 0);
    let mut distinct = vec![];
    for seed in 0..seeds_n {
        let mut req = PlanRequest::new(
            s.scene.clone(),
            Pose::translation(s.start.x, s.start.y, s.start.z),
            Pose::translation(s.goal.x, s.goal.y, s.goal.z),
            seed,
        );
        req.candidates = 8;
        req.iterations = vec![iters];
        if let Some(step) = step_override() {
            req.step_m = step;
        }
        if let Some(t) = std::env::var("HOLOPLAN_BENCH_TRIES")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            req.replacement_tries = vec![t];
        }
        let t0 = Instant::now();
        let out = if reach {
            candidates::plan_candidates_streaming(
                &model,
                &req,
                &limits,
                threads,
                &stop,
                &mut |_| {},
            )
        } else {
            candidates::plan_candidates_with(
                &req,
                &limits,
                threads,
                &stop,
                &NoReachability,
                &mut |_| {},
            )
        }
        .expect("plan");
        wall_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let ratios: Vec<f64> = out
            .candidates
            .iter()
            .filter(|c| c.status == candidates::CandidateStatus::Ok)
            .map(|c| c.length_m / s.reference)
            .collect();
        ok += ratios.len();
        for c in out
            .candidates
            .iter()
            .filter(|c| c.status != candidates::CandidateStatus::Ok)
        {
            println!(
                "  failed: {} seed {seed} candidate {} {:?} iterations {} tries {}",
                s.name, c.index, c.status, c.iterations_run, c.replacement_tries_run
            );
        }
        total += out.candidates.len();
        if ratios.len() == out.candidates.len() {
            plans_all_ok += 1;
        }
        distinct.push(
            out.candidates
                .iter()
                .filter(|c| c.status == candidates::CandidateStatus::Ok && c.similar_to.is_none())
                .count() as f64,
        );
        if let Some(b) = ratios.iter().copied().min_by(f64::total_cmp) {
            best_ratio.push(b);
        }
        if print_all && seed == 0 {
            let all: Vec<String> = out
                .candidates
                .iter()
                .map(|c| {
                    format!(
                        "#{} {:?} {:.4} it {} tries {} sim {:?} spline {} reach {:?}/{}",
                        c.index,
                        c.status,
                        c.length_m / s.reference,
                        c.iterations_run,
                        c.replacement_tries_run,
                        c.similar_to,
                        c.used_spline,
                        c.reachability.first_unreachable_sample,
                        c.reachability.arm_clear
                    )
                })
                .collect();
            println!("  seed 0 candidates on {}: {}", s.name, all.join("; "));
        }
    }
    println!(
        "product {:12} 8 candidates x {iters} it, {threads} threads, reachability {reach}, {seeds_n} seeds: wall median {:.2} ms (p90 {:.2}, max {:.2}); \
         candidate success {ok}/{total}, plans with all 8 ok {plans_all_ok}/{seeds_n}; best ratio median {:.4} (max {:.4}); distinct (not flagged) median {:.0}",
        s.name,
        median(&mut wall_ms.clone()),
        pct(&mut wall_ms.clone(), 0.9),
        pct(&mut wall_ms, 1.0),
        median(&mut best_ratio.clone()),
        pct(&mut best_ratio, 1.0),
        median(&mut distinct),
    );
}

/// `HOLOPLAN_BENCH_STEP_M` overrides the product runs' RRT* step, `HOLOPLAN_BENCH_TRIES` their
/// replacement tries (for tuning).
fn step_override() -> Option<f64> {
    std::env::var("HOLOPLAN_BENCH_STEP_M")
        .ok()
        .and_then(|v| v.parse().ok())
}

fn main() {
    let mut path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/scenes.json").to_owned();
    let mut seeds_n = 100;
    let mut product_seeds = 20;
    let mut only = String::new();
    let mut product_iters: Vec<u32> = vec![candidates::DEFAULT_ITERATIONS, 1000, 500];
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--seeds" => {
                i += 1;
                seeds_n = args.get(i).and_then(|v| v.parse().ok()).unwrap_or(seeds_n);
            }
            "--product-seeds" => {
                i += 1;
                product_seeds = args
                    .get(i)
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(product_seeds);
            }
            "--product-iters" => {
                i += 1;
                if let Some(v) = args.get(i) {
                    product_iters = v.split(',').filter_map(|x| x.parse().ok()).collect();
                }
            }
            "--only" => {
                i += 1;
                only = args.get(i).cloned().unwrap_or_default();
            }
            a if a.starts_with("--") => {} // cargo's --bench and friends
            a => path = a.to_owned(),
        }
        i += 1;
    }
    let scenes = load(&path);
    println!("scenes from {path}");
    if only.is_empty() || only == "raw" {
        for s in &scenes {
            raw_rrt(s, seeds_n);
        }
    }
    if only.is_empty() || only == "product" {
        for &iters in &product_iters {
            for s in &scenes {
                if s.name == "cluttered20" || s.name == "wall_gap" {
                    product(s, product_seeds, 2, true, true, iters);
                }
            }
            if let Some(s) = scenes.iter().find(|s| s.name == "cluttered20") {
                product(s, product_seeds, 2, false, false, iters);
                product(s, product_seeds.min(5), 1, false, true, iters);
            }
        }
    }
}
