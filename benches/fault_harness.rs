//! The fault harness (issue 16, point 10): one run injects every fault family into real
//! servers and prints one Markdown table of what was injected, whether every promise about
//! it held (survived), and its figures:
//!
//! - load held: SolveIK calls/s answered with `--calls` CPU-heavy calls in flight, and the
//!   Stop round trip and call-to-standstill p50/p99 under it (`--rounds` Stop rounds);
//! - a frozen HTTP/2 client (its bytes stall at a proxy, as a SIGSTOPped headset's do);
//! - the robot link half-open, stalled and dropped (the Kortex simulator over TCP);
//! - the sessions disk full (a small tmpfs, or RLIMIT_FSIZE where mounting is not allowed);
//! - `holoplan serve` killed with SIGKILL mid-stream, the file then read (and `holoplan
//!   inspect`): calls lost beyond the last second (must be none);
//! - `--bad-inputs` mutated requests over the wire: none answered INTERNAL/UNKNOWN, the
//!   recording intact.
//!
//! Each fault family runs `--fault-rounds` times (default 1). What "survived" means for each
//! is the contract of its scenario in `tests/support/faults.rs`, which the end-to-end tests
//! assert too. Run: `cargo bench --profile dev --bench fault_harness` (add `-- --rounds N
//! --calls N --poses N --fault-rounds N --bad-inputs N`); about two minutes with the defaults.
#![allow(missing_docs)]

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::Duration;

use clap::Parser;
use support::{
    disk::SmallDisk,
    faults::{self, LinkFault},
    load::{percentile, stop_rounds_on_a_fresh_server},
};

/// The harness's options (`-- --help` lists them).
#[derive(Parser, Debug)]
struct Options {
    /// Stop-latency rounds.
    #[arg(long, default_value_t = 20, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    rounds: usize,
    /// SolveIK calls (of unreachable poses: CPU-heavy) held in flight.
    #[arg(long, default_value_t = 127)]
    calls: usize,
    /// Unreachable poses per SolveIK call of the load.
    #[arg(long, default_value_t = 2_000)]
    poses: usize,
    /// Times each fault family runs.
    #[arg(long, default_value_t = 1, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    fault_rounds: usize,
    /// Bad requests sent.
    #[arg(long, default_value_t = 1_000)]
    bad_inputs: usize,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

/// One line of the table.
struct Row {
    family: String,
    injected: String,
    survived: String,
    figures: String,
}

/// Runs `scenario` `rounds` times; survived when every round kept every promise. The figures
/// are those of the last round that kept them (and the first broken promise, if any).
async fn family<T, F, Fut>(
    rows: &mut Vec<Row>,
    family: &str,
    rounds: usize,
    mut scenario: F,
    show: impl Fn(&T) -> String,
) where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, String>>,
{
    eprintln!("fault_harness: {family} ...");
    let (mut survived, mut last, mut broken) = (0usize, None, None);
    for _ in 0..rounds {
        match tokio::time::timeout(Duration::from_secs(300), scenario()).await {
            Ok(Ok(figures)) => {
                survived += 1;
                last = Some(figures);
            }
            Ok(Err(why)) => broken = broken.or(Some(why)),
            Err(_) => broken = broken.or(Some("hung for 300 s".to_owned())),
        }
    }
    let mut figures = last.as_ref().map(&show).unwrap_or_default();
    if let Some(why) = broken {
        figures = format!("{figures} BROKEN: {why}");
    }
    rows.push(Row {
        family: family.to_owned(),
        injected: format!("{rounds}"),
        survived: if survived == rounds {
            format!("yes ({survived}/{rounds})")
        } else {
            format!("NO ({survived}/{rounds})")
        },
        figures: figures.replace('|', "/"),
    });
}

fn ms(d: Duration) -> String {
    format!("{:.1} ms", d.as_secs_f64() * 1e3)
}

fn s(d: Duration) -> String {
    format!("{:.2} s", d.as_secs_f64())
}

async fn run(o: &Options) -> bool {
    let mut rows = Vec::new();

    eprintln!("fault_harness: load and Stop ...");
    let stops = stop_rounds_on_a_fresh_server(o.calls, o.poses, o.rounds).await;
    rows.push(Row {
        family: format!(
            "load held: {} SolveIK calls of {} unreachable poses in flight, Stop",
            o.calls, o.poses
        ),
        injected: format!("{} Stop", o.rounds),
        survived: if stops.failed_stops == 0 {
            "yes (0 Stop failed)".to_owned()
        } else {
            format!("NO ({} Stop failed)", stops.failed_stops)
        },
        figures: format!(
            "{:.1} calls/s over {:.1} s; Stop round trip p50 {} p99 {}; call to standstill \
             (bounds arrival to stop commanded) p50 {} p99 {}",
            stops.load_calls_per_s,
            stops.held_s,
            ms(percentile(&stops.round_trips, 0.5)),
            ms(percentile(&stops.round_trips, 0.99)),
            ms(percentile(&stops.standstills, 0.5)),
            ms(percentile(&stops.standstills, 0.99)),
        ),
    });

    let rounds = o.fault_rounds;
    family(
        &mut rows,
        "client process frozen by SIGSTOP (grpcurl, HTTP/2) mid-Execute",
        rounds,
        || faults::frozen_client(faults::Freeze::Sigstop),
        |d| {
            format!(
                "arm still {} after the freeze; recorded ABORTED, why",
                s(*d)
            )
        },
    )
    .await;
    for (fault, name) in [
        (
            LinkFault::HalfOpen,
            "robot link half-open (Kortex sim answers nothing)",
        ),
        (
            LinkFault::Stall,
            "robot link stall (nothing moves, nothing closes)",
        ),
        (
            LinkFault::Drop,
            "robot link drop (closed, reconnects refused)",
        ),
    ] {
        family(
            &mut rows,
            &format!("{name} mid-Execute"),
            rounds,
            || faults::robot_link(fault),
            |f| {
                format!(
                    "Execute UNAVAILABLE {} after; robot stopped {} after the link returned",
                    s(f.noticed_after),
                    s(f.stopped_after)
                )
            },
        )
        .await;
    }
    family(
        &mut rows,
        "sessions disk full mid-Execute",
        rounds,
        || faults::disk_full(SmallDisk::new(4 << 20)),
        |f| {
            format!(
                "{:?}: Execute ABORTED {} after, at {:.0} %; GetSession FAILED ({}); \
                 Execute/CommandGripper FAILED_PRECONDITION; Stop OK; other sessions served",
                f.mode,
                s(f.aborted_after),
                f.fraction * 100.0,
                f.failure
            )
        },
    )
    .await;
    family(
        &mut rows,
        "kill -9 mid-stream of calls, then read",
        rounds,
        || async {
            let figures = faults::kill9_then_read(Duration::from_secs(3)).await?;
            faults::ensure(figures.lost_older == 0, || {
                format!("{} calls older than 1 s lost", figures.lost_older)
            })?;
            Ok(figures)
        },
        |f| {
            format!(
                "{} answered, {} recorded; lost: {} within the last second, {} beyond it; \
                 holoplan inspect OK",
                f.answered, f.recorded, f.lost_last_second, f.lost_older
            )
        },
    )
    .await;
    let bad_inputs = o.bad_inputs;
    family(
        &mut rows,
        "bad inputs (mutated fuzz corpus, every request RPC, over the wire)",
        rounds,
        || faults::bad_inputs(bad_inputs, 1),
        |f| {
            format!(
                "{} tried: {} accepted, refused {:?}; none INTERNAL/UNKNOWN; recording OK, \
                 {} calls recorded",
                f.tried, f.accepted, f.refused, f.recorded
            )
        },
    )
    .await;

    println!("fault_harness: one run");
    println!();
    println!("| fault family | injected | survived | figures |");
    println!("|---|---|---|---|");
    for row in &rows {
        println!(
            "| {} | {} | {} | {} |",
            row.family, row.injected, row.survived, row.figures
        );
    }
    rows.iter().all(|r| r.survived.starts_with("yes"))
}

fn main() -> std::process::ExitCode {
    let o = Options::parse();
    let runtime = support::runtime(2);
    if runtime.block_on(run(&o)) {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}
