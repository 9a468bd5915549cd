//! Re-planning within a headset frame, as the headset sees it: PlanCandidates round trips over
//! loopback gRPC (recording on, as the service runs by default) on the benchmark scenes of
//! `services/planner/data/scenes.json` (read by the planner's `test_util`: boxes inflated by the file's margin, the scene margin
//! 0, as the file's validity rule says), one client, one new seed per request.
//!
//! Prints, per scene and budget: round-trip p50/p90/p99, candidate success, and the best
//! candidate's length over the file's reference length. Run with
//! `cargo bench -p holoplan-server --bench frame` (add `-- --requests N --candidates N
//! --iterations 500,4000 --threads N --tool-clearance M --no-record`; without the last the server's default
//! applies: the gripper's reach, dropped where it closes the way).
// Measuring wall-clock latency is the point of this bench; no result depends on it.
#![allow(clippy::disallowed_types, clippy::disallowed_methods, missing_docs)]

use std::time::{Duration, Instant};

use clap::{ArgAction, Parser};
use holoplan_planner::{scene::ObjectShape, test_util};
use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use holoplan_server::Config;
use tonic::transport::Channel;

mod support;
use support::{
    percentile,
    wire::{at, box_obstacle, create_session, vector3 as vector},
};

/// The bench's options (`-- --help` lists them).
#[derive(Parser, Debug)]
struct Options {
    /// Round trips per scene and budget.
    #[arg(long, default_value_t = 100)]
    requests: u64,
    /// Candidates per plan.
    #[arg(long, default_value_t = 8)]
    candidates: u32,
    /// RRT* budgets to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [500u32, 4000])]
    iterations: Vec<u32>,
    /// Planner threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// The request's gripper clearance (m); without it the server's default.
    #[arg(long = "tool-clearance")]
    tool_clearance_m: Option<f64>,
    /// Serve without recording.
    #[arg(long = "no-record", action = ArgAction::SetFalse)]
    record: bool,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

struct BenchScene {
    name: String,
    scene: pb::Scene,
    start: [f64; 3],
    goal: [f64; 3],
    reference_m: f64,
}

fn xyz(p: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

/// The planner's benchmark scenes (read by its own `test_util`, boxes inflated by the file's
/// margin), as a client sends them.
fn scenes() -> Vec<BenchScene> {
    test_util::bench_scenes_from(test_util::BENCH_SCENES_JSON)
        .into_iter()
        .map(|s| {
            let obstacles = s
                .scene
                .obstacles
                .iter()
                .map(|o| {
                    let ObjectShape::Box { half_extents_m } = o.shape else {
                        panic!("{}: the bench scenes hold boxes only", o.id)
                    };
                    let centre = o.base_from_object.translation.vector;
                    box_obstacle(&o.id, at(xyz(&centre)), xyz(&half_extents_m))
                })
                .collect();
            let bounds = s.scene.bounds;
            BenchScene {
                scene: pb::Scene {
                    obstacles,
                    protection_zones: Vec::new(),
                    bounds: Some(pb::Bounds {
                        low_m: vector(xyz(&bounds.low_m.coords)),
                        high_m: vector(xyz(&bounds.high_m.coords)),
                    }),
                    margin_m: Some(s.scene.margin_m),
                },
                start: xyz(&s.start_m.coords),
                goal: xyz(&s.goal_m.coords),
                reference_m: s.reference_m,
                name: s.name,
            }
        })
        .collect()
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn pose(p: [f64; 3]) -> Option<pb::Pose> {
    Some(at(p))
}

async fn run_scene(
    client: &mut HoloPlanClient<Channel>,
    s: &BenchScene,
    iterations: u32,
    o: &Options,
) {
    let session_id = create_session(client, 1).await;
    let mut latencies = Vec::new();
    let (mut ok, mut total) = (0, 0);
    let mut best = Vec::new();
    let mut clearance = Vec::new();
    for seed in 0..o.requests {
        let request = pb::PlanCandidatesRequest {
            session_id: session_id.clone(),
            start: pose(s.start),
            goal: pose(s.goal),
            scene: Some(s.scene.clone()),
            candidates: o.candidates,
            iterations,
            seed: Some(seed),
            tool_clearance_m: o.tool_clearance_m,
            ..Default::default()
        };
        let started = Instant::now();
        let plan = client.plan_candidates(request).await.unwrap().into_inner();
        latencies.push(started.elapsed());
        total += plan.candidates.len();
        let lengths: Vec<f64> = plan
            .candidates
            .iter()
            .filter(|c| c.status == pb::CandidateStatus::Ok as i32)
            .map(|c| c.length_m)
            .collect();
        ok += lengths.len();
        if let Some(b) = lengths.iter().copied().min_by(f64::total_cmp) {
            best.push(b / s.reference_m);
        }
        clearance.push(plan.tool_clearance_m);
    }
    client
        .close_session(pb::CloseSessionRequest { session_id })
        .await
        .unwrap();
    latencies.sort();
    best.sort_by(f64::total_cmp);
    let median_best = best.get(best.len() / 2).copied().unwrap_or(f64::NAN);
    let kept = clearance.iter().filter(|c| **c > 0.0).count();
    println!(
        "{:12} {:>6} {:>9.2} {:>9.2} {:>9.2}  {ok:>4}/{total:<4} {:>10.4} {:>10.4}  {kept}/{}",
        s.name,
        iterations,
        ms(percentile(&latencies, 0.5)),
        ms(percentile(&latencies, 0.9)),
        ms(percentile(&latencies, 0.99)),
        median_best,
        best.last().copied().unwrap_or(f64::NAN),
        clearance.len(),
    );
}

fn main() {
    let o = Options::parse();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let scenes = scenes();
    println!(
        "PlanCandidates round trips over loopback, recording {}, {} candidates, {} planning threads, {} requests per row",
        if o.record { "on" } else { "off" },
        o.candidates,
        o.threads,
        o.requests
    );
    println!(
        "{:12} {:>6} {:>9} {:>9} {:>9}  {:>9} {:>10} {:>10}  clearance kept",
        "scene", "iters", "p50 ms", "p90 ms", "p99 ms", "cand ok", "best med", "best max",
    );
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let sessions = tempfile::tempdir().unwrap();
        let mut config = Config::new(addr, sessions.path().to_path_buf());
        config.planning_threads = o.threads;
        config.record_sessions = o.record;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(holoplan_server::run(listener, config, async move {
            let _ = stopped.await;
        }));
        let channel = Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut client = HoloPlanClient::new(channel);
        for &iterations in &o.iterations {
            for s in scenes.iter().filter(|s| s.name != "empty") {
                run_scene(&mut client, s, iterations, &o).await;
            }
        }
        let _ = stop.send(());
        server.await.unwrap().unwrap();
    });
}
