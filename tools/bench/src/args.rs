//! The command-line flags the `polyknee bench` subcommands share, each declared once and
//! flattened (`#[command(flatten)]`) into the subcommands that take it.

use std::path::PathBuf;

use polyknee_common::profile::{Profile, ProfileError};

/// `--profile` and `--set`: the profile a bench runs (`faults`, `chaos`, `startup`).
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct ProfileArgs {
    /// Profile file (TOML); the built-in default profile when omitted.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Override a profile value, e.g. `--set drive.consumer_heartbeat_ms=12` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl ProfileArgs {
    /// The profile: `--profile` (the built-in default when omitted) with every `--set` applied.
    pub fn load(&self) -> Result<Profile, ProfileError> {
        Profile::load(self.profile.as_deref(), &self.set)
    }
}

/// The flags of the benches that run the process graph in real time and print a table or JSON
/// (`faults`, `chaos`): `--runs`, `--json`, `--profile`, `--set`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct GraphBenchArgs {
    /// Runs.
    #[arg(long, default_value_t = 20)]
    pub runs: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// The profile the runs start from.
    #[command(flatten)]
    pub profile: ProfileArgs,
}
