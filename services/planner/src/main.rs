//! `polyknee-planner`: see the crate documentation.
fn main() -> std::process::ExitCode {
    polyknee_runtime::service::service_main(
        "planner",
        "Publishes the knee and rod reference on `polyknee/reference`",
        polyknee_planner::shell::run,
    )
}
