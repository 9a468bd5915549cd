//! holoctl: the operator's command line for a holoplan server.
//!
//! The flow of a session is one subcommand per step (`session create`, `calibrate`, `plan`,
//! `select`, `solve`, `execute --confirm`, with `watch` and `stop` at any time), plus `demo`
//! which runs the paper's pick-and-place flow end to end. Output is text for people or JSON
//! (`--json`) for scripts; a failure prints the gRPC code and the server's message, which names
//! the offending field, and exits with status 1.
//!
//! # Layout
//! - [`cli`]: the clap command line.
//! - [`commands`]: one module per subcommand, and [`commands::run`].
//! - [`scene`]: scene files (JSON or TOML) to wire scenes and plan requests.
//! - [`view`]: what is printed, as text or JSON; [`table`] the candidate table; [`progress`]
//!   the execution bar.
//! - [`rpc`]: connecting, and gRPC codes by name.

pub mod cli;
pub mod commands;
pub mod progress;
pub mod rpc;
pub mod scene;
pub mod table;
pub mod view;

/// Prints `error` on stderr: `holoctl: <what failed>: <CODE>: <server message>` when an RPC
/// failed, the error chain otherwise; with `json` also a `{"error": {"code", "message"}}`
/// document on stdout for scripts.
pub fn report(error: &anyhow::Error, json: bool) {
    let (code, message) = match rpc::status_of(error) {
        Some(status) => {
            let code = rpc::code_name(status.code());
            // The outermost context says which call failed; the status is the cause.
            eprintln!("holoctl: {error}: {code}: {}", status.message());
            (Some(code), status.message().to_owned())
        }
        None => {
            eprintln!("holoctl: {error:#}");
            (None, format!("{error:#}"))
        }
    };
    if json {
        println!(
            "{}",
            serde_json::json!({"error": {"code": code, "message": message}})
        );
    }
}
