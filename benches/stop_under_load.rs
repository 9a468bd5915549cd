//! Stop latency under load (issue 16, points 1 and 10): with 127 CPU-heavy SolveIK calls in
//! flight (the largest size, every pose out of reach) plus the Execute, the server's 128-call
//! limit is full; each round starts a motion, sends Stop, and measures
//!
//! - the Stop round trip (client to answer), and
//! - call to standstill (the simulated arm no longer executing): from the client's send, so it
//!   bounds from above the time from the call's arrival at the server to the arm being
//!   commanded to stop (the goal below), which the server does not timestamp itself,
//!
//! then prints p50/p99 of each, the load held (calls answered per second) and how many Stop
//! calls failed (must be none). Run with `cargo bench --bench stop_under_load` (add
//! `-- --rounds N --calls N --poses N`). Goals from issue 16: Stop answered within 50 ms p99,
//! the arm commanded to stop within 10 ms of the call arriving.
#![allow(missing_docs)]

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::Duration;

use clap::Parser;
use support::load::{percentile, stop_rounds_on_a_fresh_server};

/// The bench's options (`-- --help` lists them).
#[derive(Parser, Debug)]
struct Options {
    /// Stop-latency rounds.
    #[arg(long, default_value_t = 20)]
    rounds: usize,
    /// SolveIK calls (of unreachable poses: CPU-heavy) held in flight.
    #[arg(long, default_value_t = 127)]
    calls: usize,
    /// Unreachable poses per SolveIK call of the load.
    #[arg(long, default_value_t = 5_000)]
    poses: usize,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

async fn run(o: &Options) {
    let figures = stop_rounds_on_a_fresh_server(o.calls, o.poses, o.rounds).await;

    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "stop_under_load: {} rounds, {} SolveIK calls of {} unreachable poses in flight",
        o.rounds, o.calls, o.poses
    );
    let (round_trips, standstills) = (&figures.round_trips, &figures.standstills);
    if !round_trips.is_empty() {
        println!(
            "  Stop round trip      p50 {:8.2} ms  p99 {:8.2} ms  max {:8.2} ms",
            ms(percentile(round_trips, 0.5)),
            ms(percentile(round_trips, 0.99)),
            ms(*round_trips.last().unwrap())
        );
    }
    println!(
        "  call to standstill   p50 {:8.2} ms  p99 {:8.2} ms  max {:8.2} ms",
        ms(percentile(standstills, 0.5)),
        ms(percentile(standstills, 0.99)),
        ms(*standstills.last().unwrap())
    );
    println!(
        "  load held            {:.1} SolveIK calls/s answered (shed ones included) over {:.1} s",
        figures.load_calls_per_s, figures.held_s
    );
    println!("  Stop calls failed    {}", figures.failed_stops);
}

fn main() {
    let o = Options::parse();
    let runtime = support::runtime(2);
    runtime.block_on(run(&o));
}
