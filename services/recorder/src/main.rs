//! `polyknee-recorder --out PATH.mcap`: see the crate documentation.
//!
//! The same start-up as `polyknee_runtime::service::service_main`, with the extra `--out`. Its
//! log and its exit never panic on a full disk (`init_tracing`, `exit_code`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    polyknee_runtime::service::init_tracing();
    let args = polyknee_recorder::shell::RecorderArgs::parse();
    polyknee_runtime::service::exit_code("recorder", polyknee_recorder::shell::run(&args))
}
