//! `polyknee-plant-sim`: see the crate documentation.
fn main() -> std::process::ExitCode {
    polyknee_runtime::service::service_main(
        "plant-sim",
        "Simulates the EHA and the leg",
        polyknee_plant_sim::shell::run,
    )
}
