//! `polyknee-remote`: see [`polyknee_bridge::remote`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    polyknee_runtime::service::init_tracing();
    let args = polyknee_bridge::remote::RemoteArgs::parse();
    match polyknee_bridge::remote::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("polyknee-remote: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
