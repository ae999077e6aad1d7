//! `polyknee-recorder --out PATH.mcap`: see the crate documentation.
//!
//! The same start-up as `polyknee_common::service::service_main`, with the extra `--out`.
use clap::Parser;

fn main() -> std::process::ExitCode {
    polyknee_common::service::init_tracing();
    let args = polyknee_recorder::shell::RecorderArgs::parse();
    match polyknee_recorder::shell::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("recorder: {e}");
            eprintln!("polyknee-recorder: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
