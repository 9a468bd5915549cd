//! Executable candidates as the headset sees them: StreamCandidates over loopback gRPC, with
//! recording on (the service's default), on the Gen3 bench cells of
//! `services/planner/data/cells.json`, from each cell's start joints, at the server's default
//! budget unless told otherwise. One session per seed.
//!
//! Prints, per cell: the time to the first OK (executable) candidate streamed and to the
//! stream's end, p50 and p99, the plans with an OK candidate, and the OK candidates per plan.
//! Candidates stream in candidate order, so the first OK one is the first OK in that order.
//!
//! Run: `cargo bench --bench cells_stream [-- --seeds N --candidates N --iterations N
//! --threads N --cell NAME --no-record]` (iterations 0, the default, is the server's default
//! budget).
// Measuring wall-clock latency is the point of this bench; no result depends on it.
#![allow(clippy::disallowed_types, clippy::disallowed_methods, missing_docs)]

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::{Duration, Instant};

use clap::{ArgAction, Parser};
use holoplan_proto::pb;
use support::cells_wire::{pose_to_wire, scene_to_wire};
use support::{Client, TestServer, TestSession, cells, load::percentile};
use tokio_stream::StreamExt;

/// The bench's options (`-- --help` lists them).
#[derive(Parser, Debug)]
struct Options {
    /// Plans (one session each) per cell.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// Candidates per plan.
    #[arg(long, default_value_t = 8)]
    candidates: u32,
    /// RRT* iterations per candidate; 0 is the server's default budget.
    #[arg(long, default_value_t = 0)]
    iterations: u32,
    /// Planner threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Only this cell.
    #[arg(long)]
    cell: Option<String>,
    /// Serve without recording.
    #[arg(long = "no-record", action = ArgAction::SetFalse)]
    record: bool,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// What one streamed plan showed.
struct Streamed {
    first_ok: Option<Duration>,
    all: Duration,
    ok: usize,
}

async fn stream_plan(client: &mut Client, cell: &cells::Cell, seed: u64, o: &Options) -> Streamed {
    let session = TestSession::seeded(client, seed).await;
    let request = pb::PlanCandidatesRequest {
        scene: Some(scene_to_wire(cell)),
        candidates: o.candidates,
        iterations: o.iterations,
        start_joints_rad: cell.start_joints_rad.clone(),
        ..session.plan(pose_to_wire(&cell.start), pose_to_wire(&cell.goal))
    };
    let started = Instant::now();
    let mut stream = client
        .stream_candidates(request)
        .await
        .expect("StreamCandidates")
        .into_inner();
    let (mut first_ok, mut ok) = (None, 0);
    while let Some(item) = stream.next().await {
        let item = item.expect("a streamed candidate");
        let is_ok = item
            .candidate
            .is_some_and(|c| c.status == pb::CandidateStatus::Ok as i32);
        if is_ok {
            ok += 1;
            first_ok.get_or_insert_with(|| started.elapsed());
        }
    }
    let all = started.elapsed();
    client
        .close_session(session.close())
        .await
        .expect("CloseSession");
    Streamed { first_ok, all, ok }
}

fn main() {
    let o = Options::parse();
    let runtime = tokio::runtime::Runtime::new().expect("a runtime");
    println!(
        "StreamCandidates over loopback, recording {}, {} candidates, iterations {}, {} planning \
         threads, {} seeds per cell",
        if o.record { "on" } else { "off" },
        o.candidates,
        if o.iterations == 0 {
            "the server's default".to_owned()
        } else {
            o.iterations.to_string()
        },
        o.threads,
        o.seeds
    );
    println!(
        "{:22} {:>12} {:>12} {:>10} {:>10} {:>9} {:>10}",
        "cell", "first OK p50", "first OK p99", "all p50", "all p99", "with OK", "OK median"
    );
    runtime.block_on(async {
        let (threads, record) = (o.threads, o.record);
        let server = TestServer::start_with(move |c| {
            c.planning_threads = threads;
            c.record_sessions = record;
        })
        .await;
        let mut client = server.client().await;
        for cell in cells::cells()
            .iter()
            .filter(|c| o.cell.as_ref().is_none_or(|name| &c.name == name))
        {
            let (mut first, mut all, mut oks) = (Vec::new(), Vec::new(), Vec::new());
            for seed in 0..o.seeds {
                let s = stream_plan(&mut client, cell, seed, &o).await;
                first.extend(s.first_ok);
                all.push(s.all);
                oks.push(s.ok);
            }
            first.sort();
            all.sort();
            oks.sort();
            let with_ok = oks.iter().filter(|k| **k > 0).count();
            let pct = |v: &[Duration], p: f64| {
                if v.is_empty() {
                    f64::NAN
                } else {
                    ms(percentile(v, p))
                }
            };
            println!(
                "{:22} {:>12.1} {:>12.1} {:>10.1} {:>10.1} {:>5}/{:<3} {:>10}",
                cell.name,
                pct(&first, 0.5),
                pct(&first, 0.99),
                pct(&all, 0.5),
                pct(&all, 0.99),
                with_ok,
                oks.len(),
                oks.get(oks.len() / 2).copied().unwrap_or(0),
            );
        }
        server.shutdown().await;
    });
}
