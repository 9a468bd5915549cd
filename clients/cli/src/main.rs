//! holoctl's entry point: parse, run, report (see the library for everything else).

use std::process::ExitCode;

use clap::Parser as _;

#[tokio::main(flavor = "current_thread")]
async fn main() -> ExitCode {
    let cli = holoctl::cli::Cli::parse();
    let json = cli.json;
    match holoctl::commands::run(cli).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            holoctl::report(&error, json);
            ExitCode::FAILURE
        }
    }
}
