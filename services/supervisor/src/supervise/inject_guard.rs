//! No fault injection on hardware unless asked for.
//!
//! `--inject` (and `inject.faults` in a profile) makes a service misbehave on purpose: NaN speed
//! commands, a frozen or jumping encoder. On a simulated leg that is a test; with a real drive
//! or a real encoder in the loop it moves real hardware (and a leg strapped to it). So a profile
//! with a hardware backend and an injection is refused unless `--allow-inject-on-hardware` is
//! given. `polyknee batch` runs the cores in one process without any backend and is not checked.

use polyknee_common::profile::{CanTransportKind, EncoderBackend, MotorBackend, Profile, SpiLink};

/// An injection on a profile with hardware backends, refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "refusing to inject faults ({faults}) on a profile with hardware backends ({hardware}): an injected fault drives real hardware; use a simulation profile (profiles/sim.toml, profiles/sim-wire.toml), remove the injection (--inject / inject.faults), or pass --allow-inject-on-hardware if the rig is safe to fault"
)]
pub struct InjectOnHardware {
    /// The injections asked for, comma-separated.
    pub faults: String,
    /// The hardware backends of the profile, semicolon-separated.
    pub hardware: String,
}

/// The profile's backends that are real hardware, one description each: an EPOS4 on
/// SocketCAN, or on cannelloni with no simulated drive in plant-sim (a gateway to a real bus);
/// an AMT203-V on spidev.
pub fn hardware_backends(profile: &Profile) -> Vec<String> {
    let s = &profile.services;
    let mut hw = Vec::new();
    if s.motor == MotorBackend::Epos4 {
        match profile.can.transport {
            CanTransportKind::Socketcan => hw.push(format!(
                "services.motor = \"epos4\" on SocketCAN `{}`",
                profile.can.interface
            )),
            CanTransportKind::Cannelloni if !s.sim_epos4 => hw.push(format!(
                "services.motor = \"epos4\" over cannelloni to {} without services.sim_epos4",
                profile.can.cannelloni.peer_addr
            )),
            CanTransportKind::Cannelloni => {}
        }
    }
    if s.encoder == EncoderBackend::Amt203 && profile.encoder.link == SpiLink::Spidev {
        hw.push(format!(
            "services.encoder = \"amt203\" on spidev `{}`",
            profile.encoder.amt203.device_path
        ));
    }
    hw
}

/// Refuses a profile that injects faults while it has hardware backends, unless `allow`
/// (`--allow-inject-on-hardware`).
pub fn check(profile: &Profile, allow: bool) -> Result<(), InjectOnHardware> {
    if allow || profile.inject.faults.is_empty() {
        return Ok(());
    }
    let hardware = hardware_backends(profile);
    if hardware.is_empty() {
        return Ok(());
    }
    Err(InjectOnHardware {
        faults: profile.inject.faults.join(", "),
        hardware: hardware.join("; "),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(file: Option<&str>, sets: &[&str]) -> Profile {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let path = file.map(|f| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../profiles")
                .join(f)
        });
        Profile::load(path.as_deref(), &sets).expect("profile")
    }

    const INJECT: &str = "inject.faults=[\"encoder:freeze@3\"]";

    #[test]
    fn injection_on_a_simulation_profile_is_allowed() {
        for f in [None, Some("sim.toml"), Some("sim-wire.toml")] {
            let p = profile(f, &[INJECT]);
            assert!(hardware_backends(&p).is_empty(), "{f:?}");
            assert_eq!(check(&p, false), Ok(()), "{f:?}");
        }
    }

    #[test]
    fn injection_on_hardware_is_refused_naming_the_backends_and_the_fix() {
        for (f, names) in [
            (
                "hardware.toml",
                &["SocketCAN `can0`", "spidev `/dev/spidev0.0`"][..],
            ),
            ("hil-motor.toml", &["SocketCAN `can0`"][..]),
        ] {
            let p = profile(Some(f), &[INJECT]);
            let e = check(&p, false).expect_err(f).to_string();
            for n in names {
                assert!(e.contains(n), "{f}: `{n}` missing from: {e}");
            }
            assert!(e.contains("encoder:freeze@3"), "{e}");
            assert!(e.contains("--allow-inject-on-hardware"), "{e}");
            assert!(e.contains("profiles/sim.toml"), "{e}");
            assert_eq!(check(&p, true), Ok(()), "{f}: allowed when asked for");
        }
    }

    #[test]
    fn hardware_without_injection_runs() {
        let p = profile(Some("hardware.toml"), &[]);
        assert_eq!(hardware_backends(&p).len(), 2);
        assert_eq!(check(&p, false), Ok(()));
    }

    #[test]
    fn an_epos4_over_cannelloni_without_the_simulated_drive_is_hardware() {
        let p = profile(Some("sim-wire.toml"), &[INJECT, "services.sim_epos4=false"]);
        let e = check(&p, false).expect_err("a real drive behind a cannelloni gateway");
        assert!(e.to_string().contains("cannelloni"), "{e}");
    }
}
