//! Profiles: TOML → typed, validated configuration, with `--set a.b=value` overrides.
//!
//! A profile describes one process graph and its hardware: which backend each service uses,
//! the control rate, the linkage, the EHA, the motor, the controller and the reference. Every
//! key is checked: an unknown key, a value of the wrong type or out of its range gives a
//! [`ProfileError`] that names the key, the value and what is allowed — and nothing starts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::control::{ControlModel, ControllerConfig, rod_gain_mm_s_per_rpm};
use crate::hydraulics::{HydraulicsConfig, MotorConfig};
use crate::kinematics::{FourBar, LinkageConfig};
use crate::trajectory::PlannerConfig;
use crate::validate::{ConfigError, check_range, check_range_u64};

mod bridge;
pub use bridge::BridgeConfig;
mod disturbance;
pub use disturbance::DisturbanceConfig;
mod scenario;
pub use scenario::{Scenario, ScenarioError};
mod tuned;
pub use tuned::TunedInfo;
mod identified;
pub use identified::{IdentifiedInfo, IdentifiedParameter};

mod encoder;
mod error;
mod inject;
mod load;
mod recorder;
mod run;
mod safety;
mod services;
mod supervisor;
pub use encoder::*;
pub use error::*;
pub use inject::*;
pub use recorder::*;
pub use run::*;
pub use safety::*;
pub use services::*;
pub use supervisor::*;

/// The default profile (`profiles/sim.toml`): the paper's experiment in full simulation.
pub const DEFAULT_PROFILE_TOML: &str = include_str!("../../profiles/sim.toml");

/// A complete, validated profile.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Profile {
    /// Short name shown in logs and summaries.
    pub name: String,
    /// One line on what the profile is for.
    pub description: String,
    /// Rate, duration, mode and domain.
    pub run: RunConfig,
    /// Which backend each service uses.
    pub services: ServicesConfig,
    /// Encoder device parameters.
    pub encoder: EncoderConfig,
    /// Safety limits of the motor service.
    pub safety: SafetyConfig,
    /// Four-bar linkage (eq. 1–7).
    pub kinematics: LinkageConfig,
    /// EHA and leg (eq. 12–17).
    pub hydraulics: HydraulicsConfig,
    /// Motor and drive speed response.
    pub motor: MotorConfig,
    /// `[sensing]`: the drive's motor encoder and torque readings.
    pub sensing: crate::sensing::SensingConfig,
    /// Control law and gains.
    pub controller: ControllerConfig,
    /// Reference trajectory.
    pub planner: PlannerConfig,
    /// The CAN bus to the drive (`epos4` motor backend).
    pub can: CanConfig,
    /// The EPOS4 as the motor service configures and drives it.
    pub drive: crate::canopen::host_config::DriveHostConfig,
    /// The simulated EPOS4 in plant-sim (`services.sim_epos4`).
    pub sim_drive: crate::canopen::device::DriveDeviceConfig,
    /// The simulated AMT203-V in plant-sim (`services.sim_amt203`).
    pub sim_encoder: crate::amt203::Amt203DeviceConfig,
    /// Fault injection for tests and demos (`--inject SERVICE:KIND@SECONDS`); empty = none.
    pub inject: InjectConfig,
    /// Restart policy of each service.
    pub supervisor: SupervisorConfig,
    /// The MCAP recording of a run.
    pub recorder: RecorderConfig,
    /// Real-time options of each service process (`[rt.encoder]`, `[rt.controller]`, …).
    pub rt: crate::rt::RtProfile,
    /// The live view and the Zenoh link (polyknee-bridge); off by default.
    pub bridge: BridgeConfig,
    /// The real device's loads and imperfections (gravity, seal friction, air, the wearer,
    /// drive, encoder, wear); all off by default (docs/MODELS.md "Disturbances").
    pub disturbance: DisturbanceConfig,
    /// Where tuned gains come from (`polyknee tune`); informative, empty by default.
    pub tuned: TunedInfo,
    /// Where identified plant parameters come from (`polyknee identify`); informative, empty
    /// by default.
    pub identified: IdentifiedInfo,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_profile_loads_and_is_the_paper_experiment() {
        let p = Profile::load(None, &[]).expect("built-in profile");
        assert_eq!(p.run.rate_hz, 500);
        assert_eq!(p.planner.min_knee_deg, 10.0);
        assert_eq!(p.planner.max_knee_deg, 70.0);
    }

    #[test]
    fn unknown_key_is_named_with_its_path() {
        let e = Profile::from_toml_str("[controller]\nlamda = 3\n", "x.toml", &[]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("unknown key `controller.lamda`"), "{msg}");
        assert!(msg.contains("x.toml"), "{msg}");
    }

    #[test]
    fn out_of_range_value_names_key_value_and_range() {
        let e = Profile::from_toml_str("[run]\nrate_hz = 5\n", "x.toml", &[]).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("`run.rate_hz`") && msg.contains("5 Hz") && msg.contains("100..=2000"),
            "{msg}"
        );
    }

    #[test]
    fn overrides_apply_and_are_checked() {
        let p = Profile::from_toml_str(
            "",
            "x",
            &["controller.kind=pid".into(), "run.rate_hz=1000".into()],
        )
        .unwrap();
        assert_eq!(p.run.rate_hz, 1000);
        assert_eq!(p.controller.kind, crate::control::ControllerKind::Pid);
        let e = Profile::from_toml_str("", "x", &["run.rate_hz=fast".into()]).unwrap_err();
        assert!(e.to_string().contains("`run.rate_hz`"), "{e}");
        assert!(matches!(
            Profile::from_toml_str("", "x", &["nonsense".into()]),
            Err(ProfileError::BadOverride(_))
        ));
        let e = Profile::from_toml_str("", "x", &["controller.kind=fuzzy".into()]).unwrap_err();
        assert!(e.to_string().contains("`controller.kind`"), "{e}");
    }

    #[test]
    fn forever_runs_until_stopped_from_the_file_and_from_set() {
        let p = Profile::from_toml_str("[run]\nduration_s = \"forever\"\n", "x.toml", &[])
            .expect("forever");
        assert!(p.run.forever() && p.run.duration_s == f64::INFINITY);
        assert_eq!(p.run.end_tick(), u64::MAX);
        assert_eq!(p.run.duration_label(), "until stopped");
        // the resolved profile the services load says "forever" again
        let text = p.to_toml();
        assert!(text.contains("duration_s = \"forever\""), "{text}");
        assert_eq!(Profile::from_toml_str(&text, "resolved", &[]), Ok(p));
        // `--forever` arrives as `--set run.duration_s=forever`; a number still works after it
        for set in ["run.duration_s=forever", "run.duration_s=\"forever\""] {
            let p = Profile::from_toml_str("", "x.toml", &[set.into()]).expect(set);
            assert!(p.run.forever(), "{set}");
        }
        let p = Profile::from_toml_str(
            "[run]\nduration_s = \"forever\"\n",
            "x.toml",
            &["run.duration_s=2.5".into()],
        )
        .expect("a number over forever");
        assert_eq!((p.run.duration_s, p.run.forever()), (2.5, false));
        assert_eq!(p.run.end_tick(), 1250);
        let p = Profile::from_toml_str("[run]\nduration_s = 60\n", "x.toml", &[]).expect("int");
        assert_eq!(p.run.duration_s, 60.0);
    }

    #[test]
    fn fused_feedback_without_tpdo2_is_refused_naming_both_keys() {
        let sets = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let e = Profile::from_toml_str(
            "",
            "x.toml",
            &sets(&[
                "controller.feedback=fused",
                "services.motor=epos4",
                "drive.map_tpdo2=false",
            ]),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("`controller.feedback`") && e.contains("drive.map_tpdo2 = false"),
            "{e}"
        );
        // the drive maps it (the default), or the encoder alone: fine
        for ok in [
            sets(&["controller.feedback=fused", "services.motor=epos4"]),
            sets(&["services.motor=epos4", "drive.map_tpdo2=false"]),
            sets(&["controller.feedback=fused"]),
        ] {
            assert!(Profile::from_toml_str("", "x.toml", &ok).is_ok(), "{ok:?}");
        }
        let e = Profile::from_toml_str("", "x.toml", &sets(&["controller.feedback=both"]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("`controller.feedback`"), "{e}");
    }

    #[test]
    fn a_duration_word_other_than_forever_names_the_key_and_the_fix() {
        let e = Profile::from_toml_str("[run]\nduration_s = \"long\"\n", "x.toml", &[])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "x.toml:2: `run.duration_s` = \"long\" is not allowed; expected a number of seconds (0.01..=86400), or \"forever\" to run until stopped"
        );
        let e = Profile::from_toml_str("", "x.toml", &["run.duration_s=always".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--set run.duration_s=always: `run.duration_s` = \"always\" is not allowed; expected a number of seconds")
                && e.contains("\"forever\""),
            "{e}"
        );
        // an infinite number is not "forever"; out of range names the word too
        let e = Profile::from_toml_str("[run]\nduration_s = inf\n", "x.toml", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`run.duration_s` = inf is not allowed") && e.contains("\"forever\""),
            "{e}"
        );
        let e = Profile::from_toml_str("[run]\nduration_s = 90000\n", "x.toml", &[])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "x.toml:2: `run.duration_s`: 90000 s is outside 0.01..=86400 s (or \"forever\": until stopped); pick a value in that range"
        );
        // a word in another number's place is still the wrong type
        let e =
            Profile::from_toml_str("[run]\nsettle_s = \"forever\"\n", "x.toml", &[]).unwrap_err();
        assert!(matches!(e, ProfileError::WrongType { .. }), "{e:?}");
    }

    #[test]
    fn nan_is_rejected() {
        let e = Profile::from_toml_str("[run]\nduration_s = nan\n", "x", &[]).unwrap_err();
        assert!(e.to_string().contains("`run.duration_s`"), "{e}");
    }

    #[test]
    fn every_shipped_profile_loads() {
        for f in ["sim", "sim-wire", "hil-motor", "hardware"] {
            let path = format!("{}/../profiles/{f}.toml", env!("CARGO_MANIFEST_DIR"));
            let p = Profile::load(Some(std::path::Path::new(&path)), &[])
                .unwrap_or_else(|e| panic!("{f}: {e}"));
            assert_eq!(p.name, f);
        }
        let e = Profile::load(
            Some(std::path::Path::new(&format!(
                "{}/../profiles/hardware.toml",
                env!("CARGO_MANIFEST_DIR")
            ))),
            &["run.lockstep=true".into()],
        )
        .unwrap_err();
        assert!(e.to_string().contains("`run.lockstep`"), "{e}");
    }

    #[test]
    fn resolved_profile_round_trips() {
        let p = Profile::load(None, &[]).unwrap();
        let q = Profile::from_toml_str(&p.to_toml(), "resolved", &[]).unwrap();
        assert_eq!(p, q);
    }

    /// Every enum key: from a file the message names file:line, key, value and the names it
    /// takes; from `--set` it names the argument.
    #[test]
    fn unknown_enum_names_key_value_allowed_and_source() {
        let cases: [(&str, &str, &[&str]); 10] = [
            ("controller", "kind", &["smc", "pid", "open-loop"]),
            ("services", "planner", &["local", "zenoh"]),
            ("planner", "kind", &["sine", "gait", "chirp", "step"]),
            ("services", "encoder", &["sim", "amt203"]),
            ("services", "motor", &["sim", "epos4"]),
            ("kinematics", "branch", &["plus", "minus"]),
            ("encoder", "link", &["virtual", "spidev"]),
            ("can", "transport", &["cannelloni", "socketcan"]),
            ("run", "arming", &["auto", "manual"]),
            ("supervisor", "motor", &["never", "on-failure", "always"]),
        ];
        for (section, field, names) in cases {
            let key = format!("{section}.{field}");
            let file = format!("# comment\n\n[{section}]\n{field} = \"fuzzy\"\n");
            let msg = Profile::from_toml_str(&file, "x.toml", &[])
                .unwrap_err()
                .to_string();
            assert!(
                msg.starts_with("x.toml:4: ") && msg.contains(&format!("`{key}` = \"fuzzy\"")),
                "{msg}"
            );
            for n in names {
                assert!(msg.contains(&format!("\"{n}\"")), "{n} missing: {msg}");
            }
            let set = format!("{key}=fuzzy");
            let e = Profile::from_toml_str("", "x.toml", std::slice::from_ref(&set)).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("--set {set}: `{key}` = \"fuzzy\" is not allowed")),
                "{msg}"
            );
            assert!(matches!(e, ProfileError::BadValue { .. }), "{e:?}");
        }
        let e = Profile::from_toml_str("", "x", &["controller.kind=fuzzy".into()]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--set controller.kind=fuzzy: `controller.kind` = \"fuzzy\" is not allowed; \
             expected one of \"smc\", \"pid\", \"open-loop\", \"eso-smc\""
        );
        // an integer its field cannot hold is named the same way
        let msg = Profile::from_toml_str("[run]\nseed = -1\n", "x.toml", &[])
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("x.toml:2: `run.seed` = -1"), "{msg}");
    }

    #[test]
    fn range_errors_blame_the_set_argument_not_the_file() {
        // the file is fine; the override brings the bad value
        let e = Profile::from_toml_str(
            "[run]\nrate_hz = 500\n",
            "x.toml",
            &["run.rate_hz=5".into()],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("--set run.rate_hz=5: `run.rate_hz`: 5 Hz is outside"),
            "{e}"
        );
        // `--duration 0` arrives as `--set run.duration_s=0`
        let e = Profile::from_toml_str("", "x.toml", &["run.duration_s=0".into()]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--set run.duration_s=0: `run.duration_s`"),
            "{e}"
        );
        // a relation broken by an override of another key
        let e = Profile::from_toml_str(
            "[services]\nplant_sim = false\n",
            "x.toml",
            &["run.lockstep=true".into()],
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--set run.lockstep=true: `run.lockstep`"),
            "{e}"
        );
        // the file's own bad value is the file's, with its line, whatever else is set
        let e = Profile::from_toml_str(
            "name = \"x\"\n[run]\nrate_hz = 5\n",
            "x.toml",
            &["run.duration_s=3".into()],
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("x.toml:3: `run.rate_hz`"), "{e}");
        // an unknown key or a wrong type in a file has its line too
        let e = Profile::from_toml_str("[run]\n\nrate_hz = \"fast\"\n", "x.toml", &[]).unwrap_err();
        assert!(e.to_string().starts_with("x.toml:3: `run.rate_hz`"), "{e}");
        let e = Profile::from_toml_str("[run]\nrat_hz = 1\n", "x.toml", &[]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.toml:2: unknown key `run.rat_hz`"),
            "{e}"
        );
    }

    /// profiles/sim.toml writes out the linkage and every controller gain (see: #2, "put it in
    /// the profile"); those written values are the code's defaults.
    #[test]
    fn sim_profile_writes_the_default_linkage_and_gains() {
        let p = Profile::load(None, &[]).expect("built-in profile");
        assert_eq!(p.kinematics, LinkageConfig::default());
        assert_eq!(p.controller.smc, crate::control::SmcConfig::default());
        assert_eq!(p.controller.pid, crate::control::PidConfig::default());
        assert_eq!(
            p.controller.observer,
            crate::control::ObserverConfig::default()
        );
        assert_eq!(p.controller, ControllerConfig::default());
        let text: toml::Table = toml::from_str(DEFAULT_PROFILE_TOML).expect("toml");
        let written = |path: &[&str]| {
            let mut t = &text;
            for k in path {
                t = t
                    .get(*k)
                    .and_then(|v| v.as_table())
                    .unwrap_or_else(|| panic!("profiles/sim.toml has no [{}]", path.join(".")));
            }
            t.clone()
        };
        let schema = toml::Value::try_from(Profile::default()).expect("schema");
        for path in [
            &["kinematics"][..],
            &["controller", "smc"],
            &["controller", "pid"],
            &["controller", "observer"],
        ] {
            let mut all = &schema;
            for k in path {
                all = &all[*k];
            }
            let all = all.as_table().expect("table");
            let w = written(path);
            for k in all.keys() {
                assert!(
                    w.contains_key(k),
                    "profiles/sim.toml [{}] lacks `{k}`",
                    path.join(".")
                );
            }
        }
        for f in ["sim-wire", "hil-motor", "hardware"] {
            let path = format!("{}/../profiles/{f}.toml", env!("CARGO_MANIFEST_DIR"));
            let p = Profile::load(Some(std::path::Path::new(&path)), &[]).expect(f);
            assert_eq!(p.kinematics, LinkageConfig::default(), "{f}");
        }
    }
}
