//! `polyknee-motor`: see the crate documentation.
fn main() -> std::process::ExitCode {
    polyknee_runtime::service::service_main(
        "motor",
        "Drives the EHA motor and guards the actuator",
        polyknee_motor::shell::run,
    )
}
