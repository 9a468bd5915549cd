//! The command line: global options and one subcommand per step of the session flow.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// holoctl: drive a holoplan server from a terminal or a script.
///
/// The flow: `session create`, `calibrate`, `plan`, `select`, `solve`, `execute --confirm`;
/// `watch`, `stop` at any time; `demo` runs the whole pick-and-place flow. Errors print the
/// gRPC code and the server's message (which names the field) and exit with status 1.
#[derive(Debug, Parser)]
#[command(name = "holoctl", version, after_help = EXAMPLES)]
pub struct Cli {
    /// The server's URL.
    #[arg(
        long,
        global = true,
        env = "HOLOPLAN_SERVER",
        default_value = "http://127.0.0.1:50051"
    )]
    pub server: String,
    /// A file whose first line is the operator token (or set HOLOPLAN_TOKEN; kept out of the
    /// command line so that it never shows in `ps`). Robot-moving RPCs need it when the server
    /// has one.
    #[arg(long, global = true)]
    pub token_file: Option<PathBuf>,
    /// Print answers as JSON (proto3 JSON conventions) for scripts.
    #[arg(long, global = true)]
    pub json: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// One example per subcommand, shown by `holoctl --help` (and each by its own `--help`).
/// `$S` is a session id as `session create` prints it; ids in the other examples are the ones
/// `plan` and `solve` print.
pub const EXAMPLES: &str = "\
Examples:
  holoctl session create --label cell-3 --seed 7
  holoctl calibrate --session $S --pair 0,0,0=0.3,-0.4,0.05 --pair 0.4,0,0.1=0.3,0,0.15 \\
      --pair 0,0.5,0.2=-0.2,-0.4,0.25
  holoctl plan --session $S clients/cli/examples/pick_place.toml --candidates 4
  holoctl select --session $S plan-1.c2
  holoctl solve --session $S --time-law time-optimal
  holoctl execute --session $S traj-1 --confirm --approach
  holoctl watch robot --rate-hz 10 --count 5
  holoctl stop --emergency
  holoctl demo --seed 7
  holoctl --json session get $S";

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Create, describe or close a session.
    #[command(
        subcommand,
        after_help = "Example:\n  holoctl session create --label cell-3 --seed 7"
    )]
    Session(SessionCommand),
    /// Fit the headset world frame to the robot base from point pairs.
    #[command(
        after_help = "Example:\n  holoctl calibrate --session $S --pair 0,0,0=0.3,-0.4,0.05 \\\n      --pair 0.4,0,0.1=0.3,0,0.15 --pair 0,0.5,0.2=-0.2,-0.4,0.25"
    )]
    Calibrate(CalibrateArgs),
    /// Plan candidate paths for a scene file (JSON or TOML).
    #[command(
        after_help = "Example:\n  holoctl plan --session $S clients/cli/examples/pick_place.toml --candidates 4"
    )]
    Plan(PlanArgs),
    /// Select a candidate of the session's current plan.
    #[command(after_help = "Example:\n  holoctl select --session $S plan-1.c2")]
    Select(SelectArgs),
    /// Solve the selected candidate into a joint trajectory.
    #[command(after_help = "Example:\n  holoctl solve --session $S --time-law time-optimal")]
    Solve(SolveArgs),
    /// Execute a solved trajectory (needs --confirm), with a progress bar on a terminal (one
    /// line per status change otherwise).
    #[command(after_help = "Example:\n  holoctl execute --session $S traj-1 --confirm --approach")]
    Execute(ExecuteArgs),
    /// Stream the robot's state or the session's selection events.
    #[command(
        subcommand,
        after_help = "Example:\n  holoctl watch robot --rate-hz 10 --count 5"
    )]
    Watch(WatchCommand),
    /// Stop the robot now (or apply the emergency stop).
    #[command(after_help = "Example:\n  holoctl stop --emergency")]
    Stop(StopArgs),
    /// Run the paper's pick-and-place flow end to end on the server's robot.
    #[command(after_help = "Example:\n  holoctl demo --seed 7")]
    Demo(DemoArgs),
}

/// `session ...`.
#[derive(Debug, Subcommand)]
pub enum SessionCommand {
    /// Open a session and print it.
    Create(CreateArgs),
    /// Describe a session.
    Get {
        /// The session id.
        session: String,
    },
    /// Close a session (finishes its recording).
    Close {
        /// The session id.
        session: String,
    },
}

/// The client's world handedness.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HandednessArg {
    /// Right-handed coordinates, unchanged.
    Right,
    /// Unity: left-handed, y up, z forward.
    Unity,
}

/// The built-in robot models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// Gen3 7-DOF with a Robotiq 2F-85.
    Gen3Robotiq,
    /// Gen3 7-DOF without a gripper.
    Gen3NoGripper,
}

/// `session create`.
#[derive(Debug, Args)]
pub struct CreateArgs {
    /// Free text for the operator.
    #[arg(long, default_value = "")]
    pub label: String,
    /// Session seed; absent means the server draws one.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The client's world handedness.
    #[arg(long, value_enum, default_value = "right")]
    pub handedness: HandednessArg,
    /// The robot model.
    #[arg(long, value_enum)]
    pub model: Option<ModelArg>,
    /// Hologram-motion selection threshold, metres.
    #[arg(long, allow_negative_numbers = true)]
    pub motion_threshold_m: Option<f64>,
}

/// `calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// The session id.
    #[arg(long)]
    pub session: String,
    /// A point pair `WX,WY,WZ=BX,BY,BZ` (world = base, metres); repeat for each pair.
    #[arg(long = "pair", value_name = "WORLD=BASE", allow_hyphen_values = true)]
    pub pairs: Vec<String>,
    /// A JSON or TOML file of pairs: `pairs = [{ world_m = [..], base_m = [..], weight = 1 }]`.
    #[arg(long)]
    pub pairs_file: Option<PathBuf>,
    /// RANSAC seed; absent means derived from the session seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Outlier threshold, metres.
    #[arg(long, allow_negative_numbers = true)]
    pub outlier_threshold_m: Option<f64>,
    /// Refuse a fit whose RMS exceeds this, metres.
    #[arg(long, allow_negative_numbers = true)]
    pub max_rms_m: Option<f64>,
}

/// `plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The session id.
    #[arg(long)]
    pub session: String,
    /// The scene file (`*.toml` is TOML, anything else JSON).
    pub scene: PathBuf,
    /// Number of candidates (overrides the file).
    #[arg(long)]
    pub candidates: Option<u32>,
    /// RRT* iterations per candidate (overrides the file).
    #[arg(long)]
    pub iterations: Option<u32>,
    /// Seed (overrides the file).
    #[arg(long)]
    pub seed: Option<u64>,
}

/// `select`.
#[derive(Debug, Args)]
pub struct SelectArgs {
    /// The session id.
    #[arg(long)]
    pub session: String,
    /// The candidate id (as `plan` prints it).
    pub candidate: String,
}

/// The time law of a solved path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TimeLawArg {
    /// The paper's cosine law.
    Cosine,
    /// Time-optimal under the joint limits.
    TimeOptimal,
}

/// `solve`.
#[derive(Debug, Args)]
pub struct SolveArgs {
    /// The session id.
    #[arg(long)]
    pub session: String,
    /// Seed for IK restarts.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Time law.
    #[arg(long, value_enum, default_value = "cosine")]
    pub time_law: TimeLawArg,
    /// Fraction of the joint limits to use, in (0, 1]; absent means the server's.
    #[arg(long, allow_negative_numbers = true)]
    pub speed_fraction: Option<f64>,
}

/// `execute`.
#[derive(Debug, Args)]
pub struct ExecuteArgs {
    /// The session id.
    #[arg(long)]
    pub session: String,
    /// The trajectory id (as `solve` prints it).
    pub trajectory: String,
    /// The operator's confirmation, after watching the preview. Without it the server refuses.
    #[arg(long)]
    pub confirm: bool,
    /// Move to the trajectory's first point first when the robot is elsewhere.
    #[arg(long)]
    pub approach: bool,
}

/// `watch ...`.
#[derive(Debug, Subcommand)]
pub enum WatchCommand {
    /// The robot's state.
    Robot {
        /// Session on whose behalf (may be omitted).
        #[arg(long, default_value = "")]
        session: String,
        /// Messages per second.
        #[arg(long, default_value_t = 5)]
        rate_hz: u32,
        /// Stop after this many messages (0 = until interrupted).
        #[arg(long, default_value_t = 0)]
        count: u64,
    },
    /// The session's selection events.
    Selection {
        /// The session id.
        #[arg(long)]
        session: String,
        /// Stop after this many events (0 = until interrupted).
        #[arg(long, default_value_t = 0)]
        count: u64,
    },
}

/// `stop`.
#[derive(Debug, Args)]
pub struct StopArgs {
    /// Session on whose behalf (may be omitted).
    #[arg(long, default_value = "")]
    pub session: String,
    /// Apply the emergency stop (clear faults afterwards).
    #[arg(long)]
    pub emergency: bool,
}

/// `demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Session seed (the demo is reproducible by default).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Number of candidates.
    #[arg(long, default_value_t = 4)]
    pub candidates: u32,
    /// RRT* iterations per candidate (0 = the server's default).
    #[arg(long, default_value_t = 0)]
    pub iterations: u32,
    /// Keep the session open at the end (its id is printed).
    #[arg(long)]
    pub keep_session: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn the_help_shows_an_example_of_every_subcommand_that_parses() {
        let mut command = Cli::command();
        let help = command.render_long_help().to_string();
        let examples: Vec<&str> = EXAMPLES
            .lines()
            .filter_map(|l| l.trim_start().strip_prefix("holoctl "))
            .collect();
        for sub in Cli::command().get_subcommands() {
            let name = sub.get_name();
            if name == "help" {
                continue;
            }
            assert!(
                examples
                    .iter()
                    .any(|e| e.split_whitespace().any(|w| w == name)),
                "no example of `{name}` in EXAMPLES"
            );
            let own = sub.clone().render_long_help().to_string();
            assert!(own.contains(&format!("holoctl {name}")), "{name}: {own}");
        }
        assert!(help.contains(EXAMPLES.lines().nth(1).unwrap()), "{help}");
        // Every example parses (with the session variable filled in).
        let joined = EXAMPLES.replace("\\\n", " ");
        for example in joined
            .lines()
            .filter_map(|l| l.trim_start().strip_prefix("holoctl "))
        {
            let args = std::iter::once("holoctl").chain(
                example
                    .split_whitespace()
                    .map(|w| if w == "$S" { "s-1" } else { w }),
            );
            if let Err(e) = Cli::try_parse_from(args) {
                panic!("example `{example}` does not parse: {e}");
            }
        }
    }

    #[test]
    fn global_flags_go_anywhere() {
        let cli = Cli::try_parse_from([
            "holoctl",
            "session",
            "get",
            "abc",
            "--json",
            "--server",
            "http://h:1",
        ])
        .unwrap();
        assert!(cli.json);
        assert_eq!(cli.server, "http://h:1");
        assert!(
            matches!(cli.command, Command::Session(SessionCommand::Get { ref session }) if session == "abc")
        );
    }

    #[test]
    fn negative_numbers_reach_the_server_for_it_to_judge() {
        let cli =
            Cli::try_parse_from(["holoctl", "session", "create", "--motion-threshold-m", "-1"])
                .unwrap();
        let Command::Session(SessionCommand::Create(args)) = cli.command else {
            panic!("parsed as {:?}", cli.command);
        };
        assert_eq!(args.motion_threshold_m, Some(-1.0));
        let cli = Cli::try_parse_from([
            "holoctl",
            "calibrate",
            "--session",
            "s",
            "--pair",
            "-0.1,0,0=0,-2,0",
        ])
        .unwrap();
        let Command::Calibrate(args) = cli.command else {
            panic!("parsed as {:?}", cli.command);
        };
        assert_eq!(args.pairs, ["-0.1,0,0=0,-2,0"]);
    }
}
