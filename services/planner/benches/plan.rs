//! Planner benchmarks on the scenes of `data/scenes.json` (or any file in its format, given as
//! the first non-flag argument): raw RRT* success, time to first solution and path length after
//! 2,000 and 10,000 iterations relative to the file's reference length, then the product path
//! (`plan_candidates`, 8 candidates, smoothing and reachability, 2 threads).
//!
//! For comparability with the file's validity rule (boxes inflated L-infinity by its margin),
//! the boxes' half extents are grown by the margin and the tool margin is 0.
//!
//! Run: `cargo bench -p holoplan-planner --bench plan [-- [scenes.json] [--seeds N]
//! [--product-seeds N] [--product-iters 4000,1000,500] [--only raw|product|digest|phases] [--scene NAME]]`.
//!
//! `--threads N` sets the product and digest thread count (2). With `HOLOPLAN_BENCH_AS_SERVER`
//! set, product plans ask what the server asks by default: the gripper's reach as tool
//! clearance, dropped where it closes the way.
//!
//! `--only digest` prints a SHA-256 over every product outcome (the `to_bits` of every
//! waypoint and metric) per scene and budget, so that an optimization meant to leave the
//! results unchanged can be checked against the digest printed before it.
// Benchmarks measure wall time: Instant is the point here (the results are figures, not outputs).
#![allow(clippy::disallowed_types, clippy::disallowed_methods)]
#![allow(missing_docs)]

use clap::Parser;
use holoplan_planner::candidates::{self, NoReachability, PlanLimits, PlanRequest};
use holoplan_planner::math::Point;
use holoplan_planner::model::RobotModel;
use holoplan_planner::rrt::{RrtConfig, RrtStar};
use holoplan_planner::seeds;
use holoplan_planner::test_util::{self, BenchScene};
use sha2::{Digest, Sha256};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The scenes of the file at `path` (the committed `data/scenes.json` format).
fn load(path: &str) -> Vec<BenchScene> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    test_util::bench_scenes_from(&text)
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
        let mut tree = RrtStar::new(&prepared, s.start_m, s.goal_m, cfg, 10_000);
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
                    r2k.push(c / s.reference_m);
                }
            }
        }
        t10k.push(t0.elapsed().as_secs_f64() * 1e3);
        if let Some(c) = tree.best_cost() {
            ok10k += 1;
            r10k.push(c / s.reference_m);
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
    let (mut ok, mut total, mut plans_all_ok, mut tries) = (0, 0, 0, 0);
    let mut distinct = vec![];
    let cpu0 = process_cpu_ms();
    for seed in 0..seeds_n {
        let mut req = PlanRequest::new(s.scene.clone(), s.start_pose(), s.goal_pose(), seed);
        req.candidates = 8;
        req.iterations = vec![iters];
        if let Some(step) = step_override() {
            req.step_m = step;
        }
        if std::env::var_os("HOLOPLAN_BENCH_AS_SERVER").is_some() {
            // What the server asks by default: the gripper's reach, dropped if it closes the way.
            req.tool_clearance_m = model.tool_body_reach_m();
            req.drop_tool_clearance_without_path = true;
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
            .map(|c| c.length_m / s.reference_m)
            .collect();
        ok += ratios.len();
        tries += out
            .candidates
            .iter()
            .map(|c| c.replacement_tries_run as usize)
            .sum::<usize>();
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
                        c.length_m / s.reference_m,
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
    let cpu_per_plan = (process_cpu_ms() - cpu0) / seeds_n as f64;
    println!(
        "product {:12} 8 candidates x {iters} it, {threads} threads, reachability {reach}, {seeds_n} seeds: wall median {:.2} ms (p90 {:.2}, p99 {:.2}, max {:.2}); \
         candidate success {ok}/{total}, plans with all 8 ok {plans_all_ok}/{seeds_n}; best ratio median {:.4} (max {:.4}); distinct (not flagged) median {:.0}; replacement tries {:.2} per plan; process CPU {:.1} ms per plan",
        s.name,
        median(&mut wall_ms.clone()),
        pct(&mut wall_ms.clone(), 0.9),
        pct(&mut wall_ms.clone(), 0.99),
        pct(&mut wall_ms, 1.0),
        median(&mut best_ratio.clone()),
        pct(&mut best_ratio, 1.0),
        median(&mut distinct),
        tries as f64 / seeds_n as f64,
        cpu_per_plan,
    );
}

/// User + system CPU time of this process (ms), from `/proc/self/stat` (Linux; NaN
/// elsewhere). Clock ticks are 10 ms, so only sums over many plans mean anything. On a shared
/// machine it is steadier than wall time: waiting for a core is not counted.
fn process_cpu_ms() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    // Fields are numbered from 3 after the name; USER_HZ is 100 on Linux.
    (ticks(14 - 3) + ticks(15 - 3)) * 10.0
}

/// Feeds every bit of an outcome that reaches a response into `h`.
fn digest_outcome(h: &mut Sha256, out: &candidates::PlanOutcome) {
    for c in &out.candidates {
        for w in &c.waypoints {
            h.update(w.time_s.to_bits().to_le_bytes());
            for v in w.position_m.iter().chain(w.orientation.coords.iter()) {
                h.update(v.to_bits().to_le_bytes());
            }
        }
        for v in [c.length_m, c.min_clearance_m, c.duration_s] {
            h.update(v.to_bits().to_le_bytes());
        }
        // Debug prints f64s in round-trip form: the rest (status, counts, reachability) is
        // compared exactly too.
        let rest = candidates::Candidate {
            waypoints: Vec::new(),
            ..c.clone()
        };
        h.update(format!("{rest:?}").as_bytes());
    }
}

/// One digest per (scene, budget) over `seeds_n` seeds, with reachability, on `threads`
/// threads (the digests must not depend on it).
fn digest(scenes: &[BenchScene], seeds_n: u64, iters: &[u32], threads: usize) {
    let model = RobotModel::gen3_robotiq_2f85();
    let stop = AtomicBool::new(false);
    let limits = PlanLimits::default();
    for &it in iters {
        for s in scenes {
            let mut h = Sha256::new();
            for seed in 0..seeds_n {
                let mut req =
                    PlanRequest::new(s.scene.clone(), s.start_pose(), s.goal_pose(), seed);
                req.candidates = 8;
                req.iterations = vec![it];
                let out = candidates::plan_candidates_streaming(
                    &model,
                    &req,
                    &limits,
                    threads,
                    &stop,
                    &mut |_| {},
                )
                .expect("plan");
                digest_outcome(&mut h, &out);
            }
            let d = h.finalize();
            let hex: String = d.iter().map(|b| format!("{b:02x}")).collect();
            println!("digest {:12} {it:>6} it {seeds_n} seeds: {hex}", s.name);
        }
    }
    // Raw RRT* (no straight line, no smoothing): the tree's own best path and size.
    for s in scenes {
        let prepared = s.scene.prepare(256).expect("scene");
        let cfg = RrtConfig {
            try_direct: false,
            ..RrtConfig::default()
        };
        let mut h = Sha256::new();
        for seed in 0..seeds_n {
            let mut rng = seeds::rng(seed, seeds::RRT_CANDIDATE_BASE);
            let mut tree = RrtStar::new(&prepared, s.start_m, s.goal_m, cfg, 3000);
            tree.grow(&mut rng, 3000, &stop);
            let mut path = Vec::new();
            tree.path_into(&mut path);
            for p in &path {
                for v in p.iter() {
                    h.update(v.to_bits().to_le_bytes());
                }
            }
            h.update((tree.tree_size() as u64).to_le_bytes());
        }
        let d = h.finalize();
        let hex: String = d.iter().map(|b| format!("{b:02x}")).collect();
        println!("digest raw {:12} 3000 it {seeds_n} seeds: {hex}", s.name);
    }
}

/// Per-phase CPU time of one candidate's primary run, on one thread, as `plan_candidates` does
/// it (RRT* grow, shortcut, spline and timing, clearance, resampling, reachability), summed
/// over the 8 candidates and reported as the median over seeds. Replacement tries and the
/// Frechet comparisons are not included here; the product figures include them.
fn phases(s: &BenchScene, seeds_n: u64, iters: u32) {
    use holoplan_planner::candidates::ArmReachability;
    use holoplan_planner::candidates::Reachability;
    use holoplan_planner::path_ik::PathIkOptions;
    use holoplan_planner::rrt::LegsPlanner;
    use holoplan_planner::smoothing::{self, PathTiming};
    let model = RobotModel::gen3_robotiq_2f85();
    let reach = ArmReachability {
        model: &model,
        start_rad: model.home_rad().to_vec(),
        options: PathIkOptions::default(),
    };
    let prepared = s.scene.prepare(256).expect("scene");
    let stop = AtomicBool::new(false);
    let names = [
        "grow",
        "shortcut",
        "time_path",
        "clearance",
        "resample",
        "reach",
    ];
    let mut per: Vec<Vec<f64>> = vec![vec![]; names.len()];
    for seed in 0..seeds_n {
        let req = PlanRequest::new(s.scene.clone(), s.start_pose(), s.goal_pose(), seed);
        let cfg = req.tuning.rrt;
        let waypoints = [s.start_m, s.goal_m];
        let orientations = [req.start.rotation, req.goal.rotation];
        let mut acc = [0.0f64; 6];
        for i in 0..8u64 {
            let t = Instant::now();
            let mut planner = LegsPlanner::new(&prepared, &waypoints, cfg, iters);
            let mut rng = seeds::rng(seed, seeds::RRT_CANDIDATE_BASE + i);
            planner.grow(&mut rng, iters, &stop);
            let (mut poly, mut ends, mut scratch) = (Vec::new(), Vec::new(), Vec::new());
            let found = planner.path_into(&mut poly, &mut ends, &mut scratch);
            acc[0] += t.elapsed().as_secs_f64();
            if !found {
                continue;
            }
            let t = Instant::now();
            let mut srng = seeds::rng(seed, seeds::SHORTCUT_BASE + i);
            smoothing::shortcut(
                &prepared,
                &mut poly,
                &mut ends,
                &req.tuning.smoothing,
                &mut srng,
            );
            acc[1] += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let timing = PathTiming {
                samples: req.samples_per_path as usize,
                duration_s: None,
                limits: req.tuning.tool_limits,
            };
            let timed = smoothing::time_path(
                &prepared,
                &poly,
                &ends,
                &orientations,
                &timing,
                &req.tuning.smoothing,
            );
            acc[2] += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let c = timed
                .waypoints
                .windows(2)
                .map(|w| {
                    prepared
                        .segment_clearance(&w[0].position_m, &w[1].position_m)
                        .0
                })
                .fold(f64::INFINITY, f64::min);
            std::hint::black_box(c);
            acc[3] += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let pts: Vec<Point> = timed.waypoints.iter().map(|w| w.position_m).collect();
            let mut res = Vec::new();
            smoothing::resample_uniform(&pts, 32, &mut res);
            std::hint::black_box(&res);
            acc[4] += t.elapsed().as_secs_f64();
            let t = Instant::now();
            std::hint::black_box(reach.assess(&prepared, &timed, seed, false));
            acc[5] += t.elapsed().as_secs_f64();
        }
        for (k, a) in acc.iter().enumerate() {
            per[k].push(a * 1e3);
        }
    }
    let parts: Vec<String> = names
        .iter()
        .zip(per.iter_mut())
        .map(|(n, v)| format!("{n} {:.3}", median(v)))
        .collect();
    println!(
        "phases {:12} 8 primaries x {iters} it, 1 thread, ms summed over candidates (median of {seeds_n} seeds): {}",
        s.name,
        parts.join(", ")
    );
}

/// `HOLOPLAN_BENCH_STEP_M` overrides the product runs' RRT* step, `HOLOPLAN_BENCH_TRIES` their
/// replacement tries (for tuning).
fn step_override() -> Option<f64> {
    std::env::var("HOLOPLAN_BENCH_STEP_M")
        .ok()
        .and_then(|v| v.parse().ok())
}

/// The bench's options (`-- --help` lists them).
#[derive(Parser, Debug)]
struct Args {
    /// The scenes file.
    #[arg(default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/data/scenes.json"))]
    path: String,
    /// Seeds of the raw RRT* runs.
    #[arg(long, default_value_t = 100)]
    seeds: u64,
    /// Seeds of the product runs.
    #[arg(long, default_value_t = 20)]
    product_seeds: u64,
    /// Budgets of the product runs, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [candidates::DEFAULT_ITERATIONS, 1000, 500])]
    product_iters: Vec<u32>,
    /// Product and digest planner threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Only this scene (empty: all).
    #[arg(long, default_value = "")]
    scene: String,
    /// Only this part: raw, product, digest or phases (empty: raw and product).
    #[arg(long, default_value = "")]
    only: String,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn main() {
    let Args {
        path,
        seeds: seeds_n,
        product_seeds,
        product_iters,
        threads,
        scene: scene_filter,
        only,
        bench: _,
    } = Args::parse();
    let mut scenes = load(&path);
    if !scene_filter.is_empty() {
        scenes.retain(|s| s.name == scene_filter);
    }
    println!("scenes from {path}");
    if only.is_empty() || only == "raw" {
        for s in &scenes {
            raw_rrt(s, seeds_n);
        }
    }
    if only == "phases" {
        for &iters in &product_iters {
            for s in &scenes {
                phases(s, product_seeds, iters);
            }
        }
        return;
    }
    if only == "digest" {
        digest(&scenes, product_seeds, &product_iters, threads);
        return;
    }
    if only.is_empty() || only == "product" {
        for &iters in &product_iters {
            for s in &scenes {
                if s.name == "cluttered20" || s.name == "wall_gap" {
                    product(s, product_seeds, threads, true, true, iters);
                }
            }
            if let Some(s) = scenes.iter().find(|s| s.name == "cluttered20") {
                product(s, product_seeds, threads, false, false, iters);
                product(s, product_seeds.min(5), 1, false, true, iters);
            }
        }
    }
}
