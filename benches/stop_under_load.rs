//! Stop latency under load (issue 16, points 1 and 10): with 127 CPU-heavy SolveIK calls in
//! flight (the largest size, every pose out of reach) plus the Execute, the server's 128-call
//! limit is full; each round starts a motion, sends Stop, and measures
//!
//! - the Stop round trip (client to answer), and
//! - call to standstill (the simulated arm no longer executing),
//!
//! then prints p50/p99 of each, the load held (calls answered per second) and how many Stop
//! calls failed (must be none). Run with `cargo bench --bench stop_under_load` (add
//! `-- --rounds N --calls N --poses N`). Goals from issue 16: Stop answered within 50 ms p99,
//! the arm commanded to stop within 10 ms of the call arriving.
// Measuring wall-clock latency is the point of a bench; no result depends on it.
#![allow(clippy::disallowed_types, clippy::disallowed_methods, missing_docs)]

#[path = "../tests/support/mod.rs"]
mod support;

use std::{
    sync::{Arc, atomic::Ordering},
    time::{Duration, Instant},
};

use holoplan_kortex::{RobotDriver, SimArm, SimArmConfig};
use holoplan_proto::pb;
use support::{TestServer, TestSession, load::CpuLoad};
use tokio_stream::StreamExt;

struct Options {
    rounds: usize,
    calls: usize,
    poses: usize,
}

fn options() -> Options {
    let mut o = Options {
        rounds: 20,
        calls: 127,
        poses: 5_000,
    };
    let args: Vec<String> = std::env::args().collect();
    let mut i = 1;
    while i < args.len() {
        let value = args.get(i + 1).and_then(|v| v.parse::<usize>().ok());
        match (args[i].as_str(), value) {
            ("--rounds", Some(v)) => o.rounds = v,
            ("--calls", Some(v)) => o.calls = v,
            ("--poses", Some(v)) => o.poses = v,
            _ => {
                // cargo bench passes `--bench`; anything else unknown is ignored too.
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    o
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

async fn run(o: &Options) {
    let arm = SimArm::new(SimArmConfig::default()).unwrap();
    let server = TestServer::start_with_robot(
        |c| c.limits.max_sessions = o.calls + 8,
        Arc::new(arm.clone()) as Arc<dyn RobotDriver>,
    )
    .await;
    let mut control = server.client().await;
    let session = TestSession::seeded(&mut control, 81).await;
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let home = model.home_rad().to_vec();
    // Up 10 cm and back, 10 s each: each round starts one (an approach move first when a
    // stop left the arm elsewhere) and stops it after 300 ms.
    let up = control
        .solve_ik(session.solve(support::tool_rise(&home, 0.10, 10.0)))
        .await
        .unwrap()
        .into_inner();
    assert!(up.valid, "{:?}", up.validation_errors);
    let load = CpuLoad::start(&server, o.calls, o.poses).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let load_started = Instant::now();
    let answered_before = load.answered.load(Ordering::Relaxed);

    let mut operator = server.client().await;
    let (mut round_trips, mut standstills) = (Vec::new(), Vec::new());
    let mut failed_stops = 0usize;
    for _ in 0..o.rounds {
        let request = pb::ExecuteRequest {
            approach: true,
            ..session.execute(&up.trajectory_id)
        };
        // The 128-call limit is full: retry a shed Execute (Stop never needs to).
        let mut progress = loop {
            match control.execute(request.clone()).await {
                Ok(stream) => break stream.into_inner(),
                Err(e) if e.code() == tonic::Code::ResourceExhausted => {
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
                Err(e) => panic!("Execute: {e}"),
            }
        };
        progress.next().await.unwrap().unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let asked = Instant::now();
        match operator.stop(pb::StopRequest::default()).await {
            Ok(_) => round_trips.push(asked.elapsed()),
            Err(e) => {
                failed_stops += 1;
                eprintln!("Stop failed: {e}");
            }
        }
        while arm.is_executing() {
            tokio::time::sleep(Duration::from_micros(200)).await;
        }
        standstills.push(asked.elapsed());
        while progress.next().await.is_some() {}
    }
    let held_s = load_started.elapsed().as_secs_f64();
    let load_calls = load.answered.load(Ordering::Relaxed) - answered_before;
    load.stop().await;
    server.shutdown().await;

    round_trips.sort();
    standstills.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "stop_under_load: {} rounds, {} SolveIK calls of {} unreachable poses in flight",
        o.rounds, o.calls, o.poses
    );
    if !round_trips.is_empty() {
        println!(
            "  Stop round trip      p50 {:8.2} ms  p99 {:8.2} ms  max {:8.2} ms",
            ms(percentile(&round_trips, 0.5)),
            ms(percentile(&round_trips, 0.99)),
            ms(*round_trips.last().unwrap())
        );
    }
    println!(
        "  call to standstill   p50 {:8.2} ms  p99 {:8.2} ms  max {:8.2} ms",
        ms(percentile(&standstills, 0.5)),
        ms(percentile(&standstills, 0.99)),
        ms(*standstills.last().unwrap())
    );
    println!(
        "  load held            {:.1} SolveIK calls/s answered (shed ones included) over {held_s:.1} s",
        load_calls as f64 / held_s
    );
    println!("  Stop calls failed    {failed_stops}");
}

fn main() {
    let o = options();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(run(&o));
}
