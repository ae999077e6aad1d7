//! `polyknee-controller`: see the crate documentation.
fn main() -> std::process::ExitCode {
    polyknee_runtime::service::service_main(
        "controller",
        "Sliding-mode (or PID, open-loop) control of the knee EHA",
        polyknee_controller::shell::run,
    )
}
