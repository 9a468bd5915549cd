//! One module per subcommand; [`run`] dispatches. Each command connects, calls its RPCs, and
//! prints a [`crate::view`] as text or JSON.

mod calibrate;
mod demo;
mod execute;
mod plan;
mod session;

use crate::cli::{Cli, Command};

/// Runs the parsed command line.
pub async fn run(cli: Cli) -> anyhow::Result<()> {
    let json = cli.json;
    let token = crate::rpc::OperatorToken::from_env_or_file(
        std::env::var("HOLOPLAN_TOKEN").ok(),
        cli.token_file.as_deref(),
    )?;
    let mut client = crate::rpc::connect(&cli.server, token).await?;
    match cli.command {
        Command::Session(cmd) => session::run(&mut client, cmd, json).await,
        Command::Calibrate(args) => calibrate::run(&mut client, args, json).await,
        Command::Plan(args) => plan::plan(&mut client, args, json).await,
        Command::Select(args) => plan::select(&mut client, args, json).await,
        Command::Solve(args) => plan::solve(&mut client, args, json).await,
        Command::Execute(args) => execute::execute(&mut client, args, json).await,
        Command::Watch(cmd) => execute::watch(&mut client, cmd, json).await,
        Command::Stop(args) => execute::stop(&mut client, args, json).await,
        Command::Demo(args) => demo::run(&mut client, args, json).await,
    }
}
