//! `holoplan`: the product binary. It only parses the command line and calls the libraries.

use std::{path::PathBuf, process::ExitCode};

use clap::{Args, Parser, Subcommand};
use holoplan_server::{Config, RawConfig};

/// holoplan: plan, select, solve and execute robot arm motions from an AR headset.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once at start-up and matched at once: the size of the largest variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Serve the holoplan gRPC API (gRPC, gRPC-Web, reflection, health) on one port.
    Serve(ServeArgs),
    /// Serve a simulated Kinova arm over the Kortex TCP protocol, to rehearse without a robot
    /// (`holoplan serve --robot kortex://127.0.0.1:10000`).
    KortexSim {
        /// Address to listen on (a real robot's Kortex port is 10000).
        #[arg(long, default_value = "127.0.0.1:10000")]
        listen: String,
    },
    /// Replay recorded sessions bit for bit: prints one line per file (`OK`, the first
    /// `MISMATCH`, `REFUSED` when this build does not replay the recording's format or robot
    /// model, `ERROR`), a summary for several files, and exits 1 unless every file is OK.
    Replay {
        /// Session recordings (.mcap), or directories: every .mcap under them.
        #[arg(required = true, value_name = "FILE_OR_DIR")]
        files: Vec<PathBuf>,
        /// Rewrite each file with what this server answers now (regenerates a golden file on
        /// purpose).
        #[arg(long, conflicts_with = "diff")]
        update: bool,
        /// Run each recording to its end and report every differing call with its first
        /// difference, instead of stopping at the first one.
        #[arg(long)]
        diff: bool,
        /// Files replayed at once (default: the number of cores).
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
        jobs: Option<u16>,
        /// Print the results as one JSON document (`files`, `summary`) instead of lines.
        #[arg(long)]
        json: bool,
    },
    /// Summarize a recording: RPCs, timings, candidates, the selection, the outcome.
    Inspect {
        /// A session recording (.mcap).
        file: PathBuf,
    },
    /// Write the golden recordings (the scripted sessions of `replay::golden`) into DIR.
    RecordGolden {
        /// Where to write them (the repository's recordings/).
        dir: PathBuf,
    },
}

// The flags of `serve`: the RawConfig fields that come from the command line. A plain comment,
// not a doc comment, so that the variant's doc stays the subcommand's help.
#[derive(Debug, Args)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "HOLOPLAN_LISTEN", default_value = "127.0.0.1:50051")]
    listen: String,
    /// Where session recordings (.mcap) are written; never the golden recordings/ folder.
    #[arg(long, env = "HOLOPLAN_SESSIONS_DIR", default_value = "./sessions")]
    sessions_dir: String,
    /// The robot: `sim` (embedded simulated arm) or `kortex://[USER:PASSWORD@]HOST[:PORT]`
    /// (login otherwise from HOLOPLAN_KORTEX_USER / HOLOPLAN_KORTEX_PASSWORD, default
    /// admin/admin; prefer the variables: flags show in `ps`).
    #[arg(long, env = "HOLOPLAN_ROBOT", default_value = "sim")]
    robot: String,
    /// A file whose first line is the operator token (or set HOLOPLAN_TOKEN).
    #[arg(long, env = "HOLOPLAN_TOKEN_FILE")]
    token_file: Option<String>,
    /// Serve on a non-loopback address without an operator token or TLS.
    #[arg(long)]
    insecure: bool,
    /// Serve TLS (rustls) with this PEM certificate chain (needs --tls-key).
    #[arg(long, env = "HOLOPLAN_TLS_CERT")]
    tls_cert: Option<String>,
    /// The PEM private key of --tls-cert.
    #[arg(long, env = "HOLOPLAN_TLS_KEY")]
    tls_key: Option<String>,
    /// With an operator token: an origin gRPC-Web CORS allows (repeatable; none by default).
    #[arg(long = "allow-origin")]
    allow_origins: Vec<String>,
    /// HTTP/2 keepalive ping period, ms (default 1000).
    #[arg(long)]
    keepalive_interval_ms: Option<u64>,
    /// Close a connection whose keepalive ping goes unanswered this long, ms (default 2000).
    #[arg(long)]
    keepalive_timeout_ms: Option<u64>,
    /// Stop the arm when an execution that needs heartbeats (every gRPC-Web one) has had
    /// none for this long, ms (default 3000).
    #[arg(long)]
    heartbeat_timeout_ms: Option<u64>,
    /// Quota of the sessions directory, bytes (default 10 GiB): past it CreateSession is
    /// refused RESOURCE_EXHAUSTED.
    #[arg(long, env = "HOLOPLAN_SESSIONS_MAX_BYTES")]
    sessions_max_bytes: Option<u64>,
    /// Past the quota, delete the oldest closed recordings to make room (never by default:
    /// recordings are data).
    #[arg(long)]
    sessions_rotate: bool,
    /// The embedded simulated arm's pace: trajectory seconds per second (default 1, real
    /// time; at most 100), for rehearsals and tests that need not wait out real motions.
    #[arg(long, value_name = "FACTOR")]
    sim_speed: Option<f64>,
}

impl ServeArgs {
    fn into_raw_config(self) -> RawConfig {
        RawConfig {
            listen: self.listen,
            sessions_dir: self.sessions_dir,
            robot: self.robot,
            // Read here, not in a flag, so the token never shows in `ps`.
            token: std::env::var("HOLOPLAN_TOKEN").ok(),
            token_file: self.token_file,
            insecure: self.insecure,
            tls_cert: self.tls_cert,
            tls_key: self.tls_key,
            allow_origins: self.allow_origins,
            keepalive_interval_ms: self.keepalive_interval_ms,
            keepalive_timeout_ms: self.keepalive_timeout_ms,
            heartbeat_timeout_ms: self.heartbeat_timeout_ms,
            sessions_max_bytes: self.sessions_max_bytes,
            sessions_rotate: self.sessions_rotate,
            sim_speed: self.sim_speed,
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // A log line that cannot be written is dropped, never escalated: by default the
        // subscriber reports a failed write with `eprintln!`, which panics when stderr itself is
        // the failing file (a log file on the same full disk as the recordings), and a panic in
        // the execution task would leave the arm moving.
        .log_internal_errors(false)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => serve(args.into_raw_config()),
        Command::KortexSim { listen } => kortex_sim(&listen),
        Command::Replay {
            files,
            update,
            diff,
            jobs,
            json,
        } => replay(&files, update, diff, jobs, json),
        Command::Inspect { file } => inspect(&file),
        Command::RecordGolden { dir } => record_golden(&dir),
    }
}

fn replay(paths: &[PathBuf], update: bool, diff: bool, jobs: Option<u16>, json: bool) -> ExitCode {
    use holoplan_server::replay::{
        ReplayMode,
        batch::{self, Action, Tally},
    };
    let action = match (update, diff) {
        (true, _) => Action::Update,
        (false, true) => Action::Replay(ReplayMode::AllDifferences),
        (false, false) => Action::Replay(ReplayMode::FirstDifference),
    };
    let jobs = jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, usize::from),
        usize::from,
    );
    let inputs = batch::expand(paths);
    let results = batch::run(&inputs, jobs, action, |result| {
        if !json {
            for line in result.lines() {
                println!("{line}");
            }
        }
    });
    let tally = Tally::of(&results);
    if json {
        println!("{:#}", batch::json_document(&results));
    } else if inputs.len() > 1 || paths.iter().any(|p| p.is_dir()) {
        println!("{}", tally.line());
    }
    if tally.all_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn inspect(file: &std::path::Path) -> ExitCode {
    match holoplan_server::replay::inspect_file(file) {
        Ok(summary) => {
            print!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("holoplan inspect {}: {e}", file.display());
            ExitCode::FAILURE
        }
    }
}

fn record_golden(dir: &std::path::Path) -> ExitCode {
    match holoplan_server::replay::golden::write_all(dir) {
        Ok(files) => {
            for f in files {
                println!("wrote {}", f.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("holoplan record-golden: {e}");
            ExitCode::FAILURE
        }
    }
}

fn kortex_sim(listen: &str) -> ExitCode {
    let Ok(addr) = listen.parse::<std::net::SocketAddr>() else {
        eprintln!(
            "holoplan kortex-sim: listen {listen:?}: expected an address like 127.0.0.1:10000"
        );
        return ExitCode::from(2);
    };
    serve_on("kortex-sim", addr, |listener| {
        tracing::info!(%addr, "kortex simulator serving");
        let config = holoplan_kortex::KortexSimConfig::default();
        holoplan_kortex::serve_kortex_sim(listener, config, shutdown_signal())
    })
}

fn serve(raw: RawConfig) -> ExitCode {
    let config = match Config::from_raw(&raw) {
        Ok(config) => config,
        Err(errors) => {
            eprintln!("holoplan serve: {errors}");
            return ExitCode::from(2);
        }
    };
    serve_on("serve", config.listen, move |listener| {
        holoplan_server::run(listener, config, shutdown_signal())
    })
}

/// Runs `serve` on a new runtime with a listener bound to `addr`, until it ends. A runtime that
/// does not start, an address that cannot be bound and an error of `serve` are said on stderr as
/// `holoplan <command>: ...` and exit FAILURE.
fn serve_on<F, E>(
    command: &str,
    addr: std::net::SocketAddr,
    serve: impl FnOnce(tokio::net::TcpListener) -> F,
) -> ExitCode
where
    F: std::future::Future<Output = Result<(), E>>,
    E: std::fmt::Display,
{
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("holoplan {command}: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    runtime.block_on(async move {
        let listener = match tokio::net::TcpListener::bind(addr).await {
            Ok(l) => l,
            Err(e) => {
                eprintln!("holoplan {command}: cannot listen on {addr}: {e}");
                return ExitCode::FAILURE;
            }
        };
        match serve(listener).await {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("holoplan {command}: {e}");
                ExitCode::FAILURE
            }
        }
    })
}

/// Resolves on SIGINT or SIGTERM, so in-flight calls can finish before the process exits.
async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("no SIGTERM handler: {e}");
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
    tracing::info!("shutting down: letting in-flight calls finish");
}
