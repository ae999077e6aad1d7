//! The arguments of the commands that run a profile (run, batch, soak, tune).

use std::path::PathBuf;

use clap::Args;

#[derive(Args, Default)]
pub struct RunArgs {
    /// Profile file (TOML); default: profiles/sim.toml, the paper's experiment in simulation.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Run length, s (overrides run.duration_s).
    #[arg(long, conflicts_with = "forever")]
    pub duration: Option<f64>,
    /// Run until SIGTERM, SIGINT or `polyknee stop` (run.duration_s = "forever").
    #[arg(long)]
    pub forever: bool,
    /// Deterministic lockstep instead of real time.
    #[arg(long)]
    pub lockstep: bool,
    /// Override a profile value, e.g. --set controller.kind=pid (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Inject a fault, SERVICE:KIND@SECONDS: controller:nan@5, encoder:freeze@3, encoder:spike@4
    /// (repeatable; never active unless asked).
    #[arg(
        long = "inject",
        value_name = "SERVICE:KIND@SECONDS",
        value_parser = polyknee_common::profile::parse_inject_arg
    )]
    pub inject: Vec<String>,
    /// Allow `--inject` (or the profile's `inject.faults`) on a profile with hardware backends
    /// (an EPOS4 on SocketCAN, an AMT203-V on spidev): refused without it.
    #[arg(long)]
    pub allow_inject_on_hardware: bool,
    /// Write the summary as JSON.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Write the sampled signals as CSV (one row per control period).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// iceoryx2 domain (overrides run.domain and POLYKNEE_DOMAIN).
    #[arg(long)]
    pub domain: Option<String>,
    /// Directory for the services' logs and the resolved profile (default: a temp dir).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// No progress line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not record (no recorder process, no run directory).
    #[arg(long)]
    pub no_record: bool,
    /// Base directory of the run directories (overrides recorder.dir and POLYKNEE_RUNS_DIR).
    #[arg(long)]
    pub runs_dir: Option<PathBuf>,
}

#[derive(Args)]
pub struct SoakArgs {
    /// Length of the run, s.
    #[arg(long, default_value_t = 3600.0)]
    pub duration: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000)]
    pub rate: u64,
    /// CPU-hog threads running beside the graph for the whole run (0: none).
    #[arg(long, default_value_t = 0)]
    pub stress: usize,
    /// Length of the tracking windows at the start (after run.settle_s) and at the end, s.
    #[arg(long, default_value_t = 60.0)]
    pub window: f64,
    /// Directory for the recording (soak.mcap) and the services' logs (work/); kept.
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// Profile file (TOML); profiles/sim.toml if present, else the built-in default.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Override a profile value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args)]
pub struct TuneArgs {
    /// The controller whose gains are searched: smc, pid or eso-smc.
    #[arg(long)]
    pub controller: String,
    /// The scenario directory (scenarios/): the worst case is taken over the scenarios expected
    /// to follow; the others are reported.
    #[arg(long, value_name = "DIR", default_value = "scenarios")]
    pub scenarios: PathBuf,
    /// Most candidate gain sets to evaluate (rounded up to whole generations of the optimiser).
    #[arg(long, default_value_t = 200)]
    pub budget: usize,
    /// The optimiser's seed (the same seed, the same file).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the tuned profile overlay here (TOML).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Override a profile value in every scenario run, e.g. --set run.duration_s=20 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Evaluate every candidate on N random rigs drawn around each followable scenario (leg
    /// mass, friction, air, wear, oil temperature, delay, encoder noise and latency: docs/CONTROL.md
    /// "Random rigs"), the same rigs for every candidate; 0: the scenarios as written.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub rigs: usize,
    /// The seed of the random rigs.
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub rig_seed: u64,
    /// With --rigs: the objective's RMS term is this quantile of the true RMS over every
    /// scenario × rig, in (0, 1] (1: the worst rig).
    #[arg(long, value_name = "Q", default_value_t = 0.9)]
    pub quantile: f64,
    /// Scenarios the search never sees, reported for the tuned and the default gains
    /// (default: DIR/validation when it exists).
    #[arg(long, value_name = "DIR")]
    pub validation: Option<PathBuf>,
    /// Report the 90th percentile of the true RMS over the followable scenarios × N random rigs
    /// of another seed than the search's (--rig-seed + 1000000); 0: no check.
    #[arg(long, value_name = "N", default_value_t = 50)]
    pub check_rigs: usize,
    /// No progress line.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Args, Default)]
pub struct BatchArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Run every scenario file (`*.toml`) of this directory (scenarios/) instead of one
    /// profile; `--set` and `--duration` apply to each.
    #[arg(long, value_name = "DIR")]
    pub scenarios: Option<PathBuf>,
    /// With --scenarios: the controllers to run each scenario with, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "smc,pid")]
    pub controllers: Vec<String>,
    /// With --scenarios: write the results as JSON (the same inputs give the same file).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// With --scenarios: draw max and RMS error per scenario and controller side by side (PNG).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// With --scenarios: worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// With --scenarios: also run every scenario × controller on N random rigs drawn around it
    /// (those of `polyknee tune --rigs`) and print the quantiles 50/90/max of the true RMS.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub rigs: usize,
    /// With --rigs: the seed of the rigs (`polyknee tune`'s check uses its --rig-seed + 1000000).
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub rig_seed: u64,
}
