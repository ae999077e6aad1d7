//! `polyknee-encoder`: see the crate documentation.
fn main() -> std::process::ExitCode {
    polyknee_runtime::service::service_main(
        "encoder",
        "Reads the knee encoder and publishes `polyknee/encoder`",
        polyknee_encoder::shell::run,
    )
}
