//! `polyknee-bridge`: see the crate documentation. `--role planner` is the planner slot of a
//! run with `[services] planner = "zenoh"` ([`polyknee_bridge::relay`]).
use clap::Parser;

use polyknee_runtime::service::{ServiceArgs, exit_code, init_tracing};

/// What this process is in the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Role {
    /// The bridge service: live view, Zenoh topics, the operator's stop.
    Bridge,
    /// The planner slot: references from a planner on another host over Zenoh.
    Planner,
}

#[derive(Debug, Parser)]
#[command(
    name = "polyknee-bridge",
    version,
    about = "Live view (Foxglove WebSocket) and Zenoh link of a run, with the operator's stop; with --role planner, the planner slot of a remote planner"
)]
struct Cli {
    #[command(flatten)]
    args: ServiceArgs,
    /// `bridge` (the service) or `planner` (the planner slot for `[services] planner = "zenoh"`).
    #[arg(long, value_enum, default_value = "bridge")]
    role: Role,
}

fn main() -> std::process::ExitCode {
    init_tracing();
    let cli = Cli::parse();
    match cli.role {
        Role::Bridge => exit_code("bridge", polyknee_bridge::shell::run(&cli.args)),
        Role::Planner => exit_code("planner", polyknee_bridge::relay::run(&cli.args)),
    }
}
