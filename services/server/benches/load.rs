//! Load generator: PlanCandidates latency (p50, p99) and throughput over loopback with 1, 4 and
//! 16 concurrent clients, with session recording on and off.
//!
//! Starts the server in-process on a port-0 loopback listener; each client has its own HTTP/2
//! connection and session, and sends the same seeded plan (4 candidates around a box) back to
//! back, so every run does the same work. Run with
//! `cargo bench -p holoplan-server --bench load` (add `-- --requests N --iterations N`).
// Measuring wall-clock latency is the point of a load generator; no result depends on it.
#![allow(clippy::disallowed_types, clippy::disallowed_methods, missing_docs)]

use std::time::{Duration, Instant};

use clap::Parser;
use holoplan_proto::pb::{self, holo_plan_client::HoloPlanClient};
use holoplan_server::Config;
use tonic::transport::Channel;

mod support;
use support::{
    percentile,
    wire::{box_obstacle, create_session, home_oriented_pose as pose, scene_of},
};

/// The generator's options (`-- --help` lists them).
#[derive(Parser, Debug, Clone, Copy)]
struct Options {
    /// Requests per configuration, split evenly between the clients.
    #[arg(long, default_value_t = 64)]
    requests: usize,
    /// RRT* iterations per candidate.
    #[arg(long, default_value_t = 1500)]
    iterations: u32,
    /// Candidates per plan.
    #[arg(long, default_value_t = 4)]
    candidates: u32,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn plan(session_id: &str, o: &Options) -> pb::PlanCandidatesRequest {
    pb::PlanCandidatesRequest {
        session_id: session_id.to_owned(),
        start: Some(pose(0.5, -0.2, 0.35)),
        goal: Some(pose(0.5, 0.2, 0.35)),
        scene: Some(scene_of(vec![box_obstacle(
            "camera",
            pose(0.5, 0.0, 0.35),
            [0.03, 0.03, 0.08],
        )])),
        candidates: o.candidates,
        iterations: o.iterations,
        seed: Some(1),
        ..Default::default()
    }
}

/// One client: its own connection and session, `count` plans back to back; their latencies.
async fn client(url: String, count: usize, o: &Options) -> Vec<Duration> {
    let channel = Channel::from_shared(url).unwrap().connect().await.unwrap();
    let mut client = HoloPlanClient::new(channel);
    let session_id = create_session(&mut client, 1).await;
    let mut latencies = Vec::with_capacity(count);
    for _ in 0..count {
        let request = plan(&session_id, o);
        let started = Instant::now();
        let response = client.plan_candidates(request).await.unwrap().into_inner();
        latencies.push(started.elapsed());
        assert_eq!(response.candidates.len(), o.candidates as usize);
    }
    client
        .close_session(pb::CloseSessionRequest { session_id })
        .await
        .unwrap();
    latencies
}

async fn run(clients: usize, record: bool, o: &Options) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let sessions = tempfile::tempdir().unwrap();
    let mut config = Config::new(addr, sessions.path().to_path_buf());
    config.record_sessions = record;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(holoplan_server::run(listener, config, async move {
        let _ = stopped.await;
    }));
    let url = format!("http://{addr}");
    // One warm-up plan, so the first measured call does not pay for model loading.
    client(url.clone(), 1, o).await;

    let per_client = (o.requests / clients).max(1);
    let started = Instant::now();
    let tasks: Vec<_> = (0..clients)
        .map(|_| {
            let url = url.clone();
            let o = *o;
            tokio::spawn(async move { client(url, per_client, &o).await })
        })
        .collect();
    let mut latencies = Vec::new();
    for task in tasks {
        latencies.extend(task.await.unwrap());
    }
    let wall = started.elapsed();
    latencies.sort();
    println!(
        "{clients:>7} {:>9} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>12.2}",
        if record { "on" } else { "off" },
        latencies.len(),
        percentile(&latencies, 0.50).as_secs_f64() * 1e3,
        percentile(&latencies, 0.99).as_secs_f64() * 1e3,
        latencies.iter().sum::<Duration>().as_secs_f64() * 1e3 / latencies.len() as f64,
        latencies.len() as f64 / wall.as_secs_f64(),
    );
    let _ = stop.send(());
    server.await.unwrap().unwrap();
}

fn main() {
    let o = Options::parse();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    println!(
        "PlanCandidates over loopback: {} candidates x {} iterations around a box, {} requests per row",
        o.candidates, o.iterations, o.requests
    );
    println!(
        "{:>7} {:>9} {:>8} {:>10} {:>10} {:>10} {:>12}",
        "clients", "recording", "requests", "p50 ms", "p99 ms", "mean ms", "plans/s"
    );
    runtime.block_on(async {
        for record in [false, true] {
            for clients in [1, 4, 16] {
                run(clients, record, &o).await;
            }
        }
    });
}
