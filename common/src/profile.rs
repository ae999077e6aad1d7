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
}

/// `[recorder]`: where and how `polyknee run` records (polyknee-recorder, MCAP).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Record the run (`--no-record` turns it off).
    pub enabled: bool,
    /// Directory of the run directories `<dir>/<timestamp>/`, relative to the working
    /// directory.
    pub dir: String,
    /// Bounded disk use, MiB: before a run, and whenever a recording splits, the oldest run
    /// directories under `dir` and then the recording's oldest split files are removed until
    /// everything uses at most this much.
    pub max_total_mib: u64,
    /// Uncompressed chunk size of the MCAP files, KiB: a killed recorder loses at most the
    /// chunk being written (at most `chunk_s` of data).
    pub chunk_kib: u64,
    /// A chunk open this long is closed and flushed, s: a killed recorder loses at most this
    /// much of the run.
    pub chunk_s: f64,
    /// A recording file closes at the first chunk past this size, MiB, and the next one
    /// starts (`run-0001.mcap` …); 0: no split by size.
    pub split_mib: u64,
    /// A recording file closes before the first message this long after its first one, s
    /// (log time); 0: no split by time.
    pub split_s: f64,
    /// Write chunk and message indexes (Foxglove seeks in a file instead of loading it whole,
    /// at 16 bytes more per message: about +48 KB/s at 500 Hz).
    pub index: bool,
    /// Write a PNG plot (`polyknee plot`) at the end of the run.
    pub plot: bool,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: "runs".into(),
            max_total_mib: 2048,
            chunk_kib: 4096,
            chunk_s: 10.0,
            split_mib: 32,
            split_s: 0.0,
            index: false,
            plot: true,
        }
    }
}

impl RecorderConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        if self.dir.trim().is_empty() {
            return Err(crate::validate::relation_error(
                p,
                "dir",
                format!("{:?}", self.dir),
                "a directory such as \"runs\"",
            ));
        }
        check_range_u64(p, "max_total_mib", self.max_total_mib, 1, 1 << 30, "MiB")?;
        check_range_u64(p, "chunk_kib", self.chunk_kib, 4, 65_536, "KiB")?;
        check_range(p, "chunk_s", self.chunk_s, 0.1, 3600.0, "s")?;
        check_range_u64(p, "split_mib", self.split_mib, 0, 1 << 20, "MiB")?;
        if self.split_mib > self.max_total_mib {
            return Err(crate::validate::relation_error(
                p,
                "split_mib",
                self.split_mib.to_string(),
                &format!(
                    "at most recorder.max_total_mib ({}): one file must fit the budget",
                    self.max_total_mib
                ),
            ));
        }
        if self.split_s != 0.0 && !(1.0..=31_536_000.0).contains(&self.split_s) {
            return Err(crate::validate::relation_error(
                p,
                "split_s",
                format!("{} s", self.split_s),
                "0 (no split by time) or 1..=31536000 s",
            ));
        }
        Ok(())
    }

    /// [`Self::split_s`] in ns (0: no split by time).
    pub fn split_ns(&self) -> u64 {
        (self.split_s * 1e9) as u64
    }
}

/// When the supervisor restarts a service whose process ended during a run.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never: the run stops (every other service is stopped, the actuator holds).
    Never,
    /// When it died of a signal or exited with an error.
    #[default]
    OnFailure,
    /// Whenever it ended.
    Always,
}

/// `[supervisor]`: restart policy per service, limits and backoff.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Policy of polyknee-encoder.
    pub encoder: RestartPolicy,
    /// Policy of polyknee-motor.
    pub motor: RestartPolicy,
    /// Policy of polyknee-controller.
    pub controller: RestartPolicy,
    /// Policy of polyknee-planner.
    pub planner: RestartPolicy,
    /// Policy of polyknee-plant-sim.
    pub plant_sim: RestartPolicy,
    /// Policy of polyknee-recorder.
    pub recorder: RestartPolicy,
    /// Policy of polyknee-bridge (its death never disarms the graph; given up, the run goes on
    /// without it).
    pub bridge: RestartPolicy,
    /// At most this many restarts of one service within `window_s`; then the run stops.
    pub max_restarts: u64,
    /// Window of `max_restarts`, s.
    pub window_s: f64,
    /// Wait before the first restart, ms; doubles with every restart inside the window.
    pub backoff_ms: u64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            encoder: RestartPolicy::OnFailure,
            motor: RestartPolicy::OnFailure,
            controller: RestartPolicy::OnFailure,
            planner: RestartPolicy::OnFailure,
            plant_sim: RestartPolicy::OnFailure,
            recorder: RestartPolicy::OnFailure,
            bridge: RestartPolicy::OnFailure,
            max_restarts: 3,
            window_s: 60.0,
            backoff_ms: 50,
        }
    }
}

impl SupervisorConfig {
    /// The policy of `id`.
    pub fn policy(&self, id: crate::msg::ServiceId) -> RestartPolicy {
        use crate::msg::ServiceId::*;
        match id {
            Encoder => self.encoder,
            Motor => self.motor,
            Controller => self.controller,
            Planner => self.planner,
            PlantSim => self.plant_sim,
            Recorder => self.recorder,
            Bridge => self.bridge,
        }
    }

    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(p, "max_restarts", self.max_restarts, 0, 1000, "")?;
        check_range(p, "window_s", self.window_s, 0.1, 86_400.0, "s")?;
        check_range_u64(p, "backoff_ms", self.backoff_ms, 0, 60_000, "ms")
    }
}

/// `[inject]`: faults to inject, never active unless listed.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InjectConfig {
    /// Entries `service:kind@seconds`, e.g. `controller:nan@5`, `encoder:freeze@3`,
    /// `encoder:spike@4`, `motor:can-drop@3`, `motor:can-delay@6`.
    pub faults: Vec<String>,
    /// Length of a `motor:can-drop` / `motor:can-delay` window, ms (default 150, 1..=5000):
    /// every CAN frame the motor service sends or receives in it is lost (drop) or held back
    /// until its end and then delivered in order (delay).
    pub can_window_ms: u64,
}

/// The default `inject.can_window_ms`, ms: longer than the drive's RPDO timeout (3 control
/// periods) and its heartbeat consumer (100 ms), so both watchdogs act.
pub const CAN_WINDOW_MS_DEFAULT: u64 = 150;

impl Default for InjectConfig {
    fn default() -> Self {
        Self {
            faults: Vec::new(),
            can_window_ms: CAN_WINDOW_MS_DEFAULT,
        }
    }
}

/// One injected fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// Kind (`nan`, `freeze`, `spike`).
    pub kind: InjectKind,
    /// From this simulated/run time on, s.
    pub at_s: f64,
}

/// Kinds of injected faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InjectKind {
    /// controller: NaN speed commands.
    Nan,
    /// encoder: the reading stops changing.
    Freeze,
    /// encoder: one reading jumps by a quarter turn.
    Spike,
    /// motor (CAN backend only): every CAN frame sent or received is lost for
    /// `inject.can_window_ms`.
    CanDrop,
    /// motor (CAN backend only): every CAN frame sent or received is held back for
    /// `inject.can_window_ms`, then delivered in order.
    CanDelay,
}

impl InjectKind {
    /// True for the kinds that act on the motor service's CAN link.
    pub fn is_can(self) -> bool {
        matches!(self, InjectKind::CanDrop | InjectKind::CanDelay)
    }
}

/// What an injection entry looks like, for error messages.
pub const INJECT_SYNTAX: &str = "SERVICE:KIND@SECONDS with controller:nan, encoder:freeze, encoder:spike, motor:can-drop or motor:can-delay (the last two on a CAN motor, services.motor = \"epos4\") and a time ≥ 0 s, e.g. encoder:freeze@3";

/// Why an injection entry (`--inject` or `inject.faults`) is malformed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InjectError {
    /// Not `SERVICE:KIND@SECONDS`.
    #[error(
        "`{0}` is not SERVICE:KIND@SECONDS; write e.g. --inject encoder:freeze@3 (faults: controller:nan, encoder:freeze, encoder:spike, motor:can-drop, motor:can-delay)"
    )]
    Syntax(String),
    /// The time is not a finite number of seconds ≥ 0.
    #[error(
        "`{entry}`: `{at}` is not a time in seconds ≥ 0; write e.g. --inject {service}:{kind}@5"
    )]
    Time {
        /// The entry as given.
        entry: String,
        /// Its part after `@`.
        at: String,
        /// Its service.
        service: String,
        /// Its kind.
        kind: String,
    },
    /// A service/kind pair no injector knows.
    #[error(
        "`{entry}`: no fault `{kind}` for service `{service}`; the faults are controller:nan, encoder:freeze and encoder:spike, and on a CAN motor (services.motor = \"epos4\") motor:can-drop and motor:can-delay"
    )]
    Unknown {
        /// The entry as given.
        entry: String,
        /// Its service.
        service: String,
        /// Its kind.
        kind: String,
    },
}

impl Injection {
    /// Parses `SERVICE:KIND@SECONDS` (an optional `s` after the time); returns the service name
    /// and the injection.
    pub fn parse(entry: &str) -> Result<(String, Injection), InjectError> {
        let syntax = || InjectError::Syntax(entry.to_string());
        let (svc, rest) = entry.split_once(':').ok_or_else(syntax)?;
        let (kind, at) = rest.split_once('@').ok_or_else(syntax)?;
        let at_s = at
            .trim_end_matches('s')
            .parse::<f64>()
            .ok()
            .filter(|t| t.is_finite() && *t >= 0.0)
            .ok_or_else(|| InjectError::Time {
                entry: entry.to_string(),
                at: at.to_string(),
                service: svc.to_string(),
                kind: kind.to_string(),
            })?;
        let kind = match (svc, kind) {
            ("controller", "nan") => InjectKind::Nan,
            ("encoder", "freeze") => InjectKind::Freeze,
            ("encoder", "spike") => InjectKind::Spike,
            ("motor", "can-drop") => InjectKind::CanDrop,
            ("motor", "can-delay") => InjectKind::CanDelay,
            _ => {
                return Err(InjectError::Unknown {
                    entry: entry.to_string(),
                    service: svc.to_string(),
                    kind: kind.to_string(),
                });
            }
        };
        Ok((svc.to_string(), Injection { kind, at_s }))
    }
}

/// Checks one `--inject` argument (a clap value parser): the argument back when it is
/// `SERVICE:KIND@SECONDS` with a known fault, else why not and how to write it.
pub fn parse_inject_arg(arg: &str) -> Result<String, InjectError> {
    Injection::parse(arg).map(|_| arg.to_string())
}

impl InjectConfig {
    /// The injections for `service` (`controller`, `encoder`).
    pub fn for_service(&self, service: &str) -> Vec<Injection> {
        self.faults
            .iter()
            .filter_map(|e| Injection::parse(e).ok())
            .filter(|(s, _)| s == service)
            .map(|(_, i)| i)
            .collect()
    }

    /// Every entry parses; a CAN fault needs a CAN motor (`services.motor = "epos4"`) in real
    /// time (the drive's watchdogs run on the wall clock); `can_window_ms` in 1..=5000 ms.
    fn validate(&self, motor: MotorBackend, lockstep: bool) -> Result<(), ConfigError> {
        check_range_u64("inject", "can_window_ms", self.can_window_ms, 1, 5000, "ms")?;
        for e in &self.faults {
            let (_, i) = Injection::parse(e).map_err(|_| {
                crate::validate::relation_error("inject", "faults", format!("{e:?}"), INJECT_SYNTAX)
            })?;
            if i.kind.is_can() && motor != MotorBackend::Epos4 {
                return Err(crate::validate::relation_error(
                    "inject",
                    "faults",
                    format!("{e:?}"),
                    "no CAN fault on a motor without CAN (services.motor = \"sim\"): drop the entry, or run a CAN profile (services.motor = \"epos4\", e.g. profiles/sim-wire.toml)",
                ));
            }
            if i.kind.is_can() && lockstep {
                return Err(crate::validate::relation_error(
                    "inject",
                    "faults",
                    format!("{e:?}"),
                    "a CAN fault in real time only (run.lockstep = false): the drive's watchdogs run on the wall clock; drop --lockstep",
                ));
            }
        }
        Ok(())
    }
}

/// `[run]`: timing and domain.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// iceoryx2 domain (prefix); `POLYKNEE_DOMAIN` overrides it.
    pub domain: String,
    /// Control rate, Hz (500 as in the paper, 1000 selectable).
    pub rate_hz: u64,
    /// Run length, s; `"forever"` in the profile (here: `f64::INFINITY`) runs until SIGTERM,
    /// SIGINT or `polyknee stop`.
    #[serde(with = "duration_or_forever")]
    pub duration_s: f64,
    /// Deterministic lockstep instead of real time.
    pub lockstep: bool,
    /// Lockstep: how long a stage polls for its input (yielding the CPU between looks) before
    /// it blocks on the input's event, µs; 0: block at once. Polling hand-offs make no system
    /// call; a blocking one costs a notify and a wake-up. Real-time runs ignore it.
    pub lockstep_spin_us: u64,
    /// Seed of every pseudo-random source (encoder noise).
    pub seed: u64,
    /// Start of the error statistics window, s (the paper's transient is excluded).
    pub settle_s: f64,
    /// `auto`: the graph arms itself once every service runs (simulation); `manual`: the motor
    /// holds until `polyknee arm` (hardware).
    pub arming: Arming,
}

/// How the graph is armed.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Arming {
    /// Armed as soon as every service is running.
    #[default]
    Auto,
    /// Armed by `polyknee arm` once every service is running.
    Manual,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            domain: "polyknee".into(),
            rate_hz: 500,
            duration_s: 30.0,
            lockstep: false,
            lockstep_spin_us: 200,
            seed: 1,
            settle_s: 10.0,
            arming: Arming::Auto,
        }
    }
}

impl RunConfig {
    /// Control period, ns.
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / self.rate_hz.max(1)
    }
    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ns() as f64 * 1e-9
    }
    /// Lockstep: the poll before a hand-off blocks (`polyknee_runtime::ipc::handoff`).
    pub fn lockstep_spin(&self) -> std::time::Duration {
        std::time::Duration::from_micros(self.lockstep_spin_us)
    }
    /// Last tick of the run (`u64::MAX` for a run until stopped).
    pub fn end_tick(&self) -> u64 {
        if self.forever() {
            return u64::MAX;
        }
        (self.duration_s / self.period_s()).round() as u64
    }
    /// The run lasts until it is stopped (`duration_s = "forever"`).
    pub fn forever(&self) -> bool {
        self.duration_s == f64::INFINITY
    }
    /// The run length for people: `12.5 s`, or `until stopped`.
    pub fn duration_label(&self) -> String {
        if self.forever() {
            "until stopped".into()
        } else {
            format!("{} s", self.duration_s)
        }
    }
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(p, "rate_hz", self.rate_hz, 100, 2000, "Hz")?;
        if 1_000_000_000 % self.rate_hz != 0 {
            return Err(crate::validate::relation_error(
                p,
                "rate_hz",
                format!("{} Hz", self.rate_hz),
                "a rate that divides 1 s into whole nanoseconds (e.g. 500 or 1000 Hz)",
            ));
        }
        if !self.forever() {
            check_range(p, "duration_s", self.duration_s, 0.01, 86_400.0, "s").map_err(|e| {
                ConfigError {
                    allowed: format!("{} (or {FOREVER:?}: until stopped)", e.allowed),
                    ..e
                }
            })?;
        }
        check_range(p, "settle_s", self.settle_s, 0.0, 86_400.0, "s")?;
        check_range_u64(
            p,
            "lockstep_spin_us",
            self.lockstep_spin_us,
            0,
            100_000,
            "µs",
        )?;
        if !crate::topics::is_valid_domain(&self.domain) {
            return Err(crate::validate::relation_error(
                p,
                "domain",
                format!("{:?}", self.domain),
                "1–64 characters from [A-Za-z0-9_-]",
            ));
        }
        Ok(())
    }
}

/// The word `run.duration_s` takes for a run until stopped (SIGTERM, SIGINT, `polyknee stop`).
pub const FOREVER: &str = "forever";

/// Keys that take a number or a word (check_keys lets the string through to serde, which
/// names what is allowed).
const NUMBER_OR_WORD_KEYS: [&str; 1] = ["run.duration_s"];

/// `run.duration_s`: seconds (a number), or [`FOREVER`] ↔ `f64::INFINITY`.
mod duration_or_forever {
    use serde::de::{self, Unexpected, Visitor};
    use serde::{Deserializer, Serializer};

    use super::FOREVER;

    const EXPECTED: &str =
        "a number of seconds (0.01..=86400), or \"forever\" to run until stopped";

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if *v == f64::INFINITY {
            s.serialize_str(FOREVER)
        } else {
            s.serialize_f64(*v)
        }
    }

    struct Seconds;

    impl Visitor<'_> for Seconds {
        type Value = f64;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str(EXPECTED)
        }

        fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
            // an infinite number is not a way to say "forever" (NaN goes on to the range check)
            if v.is_infinite() {
                return Err(E::invalid_value(Unexpected::Float(v), &EXPECTED));
            }
            Ok(v)
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
            Ok(v as f64)
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
            Ok(v as f64)
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
            if v == FOREVER {
                Ok(f64::INFINITY)
            } else {
                Err(E::invalid_value(Unexpected::Str(v), &EXPECTED))
            }
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        d.deserialize_any(Seconds)
    }
}

/// Encoder backends.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderBackend {
    /// Quantises the simulated plant's linkage angle (model level).
    #[default]
    Sim,
    /// The AMT203-V over SPI (`encoder.link`: the real spidev or the virtual link to plant-sim).
    Amt203,
}

/// Motor backends.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MotorBackend {
    /// The model-level motor of `[motor]`.
    #[default]
    Sim,
    /// A Maxon EPOS4 over CANopen (CiA 402, cyclic synchronous velocity) on `[can]`.
    Epos4,
}

/// Where the planner's reference comes from.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerBackend {
    /// polyknee-planner, on this machine, from `[planner]`.
    #[default]
    Local,
    /// A planner on another host over Zenoh: the planner slot runs `polyknee-bridge --role
    /// planner`, which forwards `polyknee/<domain>/reference` (see `[bridge]` `planner_*`).
    Zenoh,
}

/// SPI links of the AMT203 backend.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SpiLink {
    /// UDP link to the simulated AMT203 in plant-sim (`encoder.amt203.virtual_addr`).
    #[default]
    Virtual,
    /// Linux spidev (`encoder.amt203.device_path`).
    Spidev,
}

/// CAN transports of the EPOS4 backend.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CanTransportKind {
    /// CAN frames over UDP in the cannelloni v2 format (`can.cannelloni`).
    #[default]
    Cannelloni,
    /// The kernel's SocketCAN on `can.interface`.
    Socketcan,
}

/// `[can]`: the bus between the motor service and the drive.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanConfig {
    /// Transport.
    pub transport: CanTransportKind,
    /// SocketCAN interface (`can0`).
    pub interface: String,
    /// Bit rate the bus is set up with, bit/s (documentation and bus-load figures; set with `ip link`).
    pub bitrate_bps: u64,
    /// The motor service's end of the cannelloni link; plant-sim's simulated drive binds the
    /// peer address and sends back to the bind address.
    pub cannelloni: crate::canopen::cannelloni::CannelloniConfig,
}

impl Default for CanConfig {
    fn default() -> Self {
        Self {
            transport: CanTransportKind::Cannelloni,
            interface: "can0".into(),
            bitrate_bps: 1_000_000,
            cannelloni: crate::canopen::cannelloni::CannelloniConfig {
                bind_addr: "127.0.0.1:21002".into(),
                peer_addr: "127.0.0.1:21001".into(),
            },
        }
    }
}

impl CanConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(
            p,
            "bitrate_bps",
            self.bitrate_bps,
            20_000,
            1_000_000,
            "bit/s",
        )?;
        if self.interface.is_empty() || self.interface.len() > 15 {
            return Err(crate::validate::relation_error(
                p,
                "interface",
                format!("{:?}", self.interface),
                "a network interface name of 1–15 characters, e.g. \"can0\"",
            ));
        }
        self.cannelloni
            .validate(&crate::validate::key(p, "cannelloni"))
    }
}

/// `[services]`: the process graph.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServicesConfig {
    /// Encoder backend.
    pub encoder: EncoderBackend,
    /// Motor backend.
    pub motor: MotorBackend,
    /// Planner: `local` (polyknee-planner) or `zenoh` (a planner on another host).
    pub planner: PlannerBackend,
    /// Run the plant simulation process.
    pub plant_sim: bool,
    /// plant-sim simulates the EPOS4 node on the `[can]` link (for the `epos4` motor backend).
    pub sim_epos4: bool,
    /// plant-sim simulates the AMT203-V on the virtual SPI link (for the `amt203` encoder).
    pub sim_amt203: bool,
}

impl Default for ServicesConfig {
    fn default() -> Self {
        Self {
            encoder: EncoderBackend::Sim,
            motor: MotorBackend::Sim,
            planner: PlannerBackend::Local,
            plant_sim: true,
            sim_epos4: false,
            sim_amt203: false,
        }
    }
}

/// `[encoder]`: the AMT203-V as the encoder service sees it.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderConfig {
    /// Counts per turn (AMT203-V: 12 bits = 4096).
    pub counts_per_turn: u64,
    /// Standard deviation of simulated noise, counts (0 = none).
    pub noise_counts: f64,
    /// SPI link of the `amt203` backend.
    pub link: SpiLink,
    /// Fastest physically possible linkage motion, deg/s: a larger step between two readings is
    /// rejected as implausible and counted.
    pub max_speed_deg_s: f64,
    /// The AMT203-V driver (timing, retries, device path, virtual address).
    pub amt203: crate::amt203::Amt203Config,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            counts_per_turn: 4096,
            noise_counts: 0.0,
            link: SpiLink::Virtual,
            max_speed_deg_s: 400.0,
            amt203: crate::amt203::Amt203Config::default(),
        }
    }
}

impl EncoderConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(
            p,
            "counts_per_turn",
            self.counts_per_turn,
            256,
            1 << 20,
            "counts",
        )?;
        check_range(p, "noise_counts", self.noise_counts, 0.0, 50.0, "counts")?;
        check_range(
            p,
            "max_speed_deg_s",
            self.max_speed_deg_s,
            1.0,
            100_000.0,
            "deg/s",
        )?;
        self.amt203.validate(&crate::validate::key(p, "amt203"))
    }
}

/// `[safety]`: the motor service's guard.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// A command older than this many control periods is stale: the motor holds.
    pub command_deadline_periods: u64,
    /// Largest accepted speed command, rpm (beyond it: hold and count).
    pub max_command_rpm: f64,
    /// Largest change of the applied speed, rpm/s (the guard ramps faster commands).
    pub max_accel_rpm_per_s: f64,
    /// Soft limit of the range of motion at the extended end, degrees (inside 0..90): no
    /// motion further out (positive speed extends the rod and lowers the knee angle).
    pub soft_min_knee_deg: f64,
    /// Soft limit at the flexed end, degrees: no motion further out (negative speed).
    pub soft_max_knee_deg: f64,
    /// Disable the drive after holding this long without a valid command, s (0 = never).
    pub disable_after_hold_s: f64,
    /// Rod travel the motor would have caused while the encoder did not change by a single
    /// count, mm: beyond it the encoder is taken as frozen and the controller holds.
    pub frozen_travel_mm: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            command_deadline_periods: 3,
            max_command_rpm: 5000.0,
            max_accel_rpm_per_s: 60_000.0,
            soft_min_knee_deg: 2.0,
            soft_max_knee_deg: 88.0,
            disable_after_hold_s: 0.0,
            frozen_travel_mm: 3.0,
        }
    }
}

impl SafetyConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(
            p,
            "command_deadline_periods",
            self.command_deadline_periods,
            1,
            100,
            "periods",
        )?;
        check_range(
            p,
            "max_command_rpm",
            self.max_command_rpm,
            0.0,
            10_000.0,
            "rpm",
        )
    }
}

/// Why a profile could not be used; the message names the source, key, value and fix.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("cannot read profile `{path}`: {reason}; pass an existing file to --profile")]
    Read {
        /// Path given.
        path: String,
        /// OS error.
        reason: String,
    },
    /// The file is not valid TOML.
    #[error("{source_name}: not valid TOML: {reason}")]
    Syntax {
        /// File name or `--set`.
        source_name: String,
        /// Parser message.
        reason: String,
    },
    /// A key that no section has.
    #[error("{source_name}: unknown key `{key}`; allowed here: {allowed}")]
    UnknownKey {
        /// File name and line, or the `--set KEY=VALUE` argument.
        source_name: String,
        /// Full dotted key.
        key: String,
        /// Keys allowed at that level.
        allowed: String,
    },
    /// A value of the wrong type.
    #[error("{source_name}: `{key}` = {value} has the wrong type; expected {expected}")]
    WrongType {
        /// File name and line, or the `--set KEY=VALUE` argument.
        source_name: String,
        /// Full dotted key.
        key: String,
        /// Value given.
        value: String,
        /// Expected type (and example).
        expected: String,
    },
    /// A value of the right type that its key does not take: a name an enum key does not know
    /// (`controller.kind = "fuzzy"`) or an integer its field cannot hold.
    #[error("{source_name}: `{key}` = {value} is not allowed; expected {allowed}")]
    BadValue {
        /// File name and line (`x.toml:12`), or the `--set KEY=VALUE` argument.
        source_name: String,
        /// Full dotted key.
        key: String,
        /// Value given (as TOML).
        value: String,
        /// What the key takes, e.g. `one of "smc", "pid", "open-loop"`.
        allowed: String,
    },
    /// A malformed `--set` argument.
    #[error("--set `{0}`: expected KEY=VALUE, e.g. --set controller.kind=pid")]
    BadOverride(String),
    /// A value out of its range.
    #[error("{source_name}: {error}")]
    Invalid {
        /// File name and line (`x.toml:12`, when the file writes the key), or the
        /// `--set KEY=VALUE` argument that brought the value in.
        source_name: String,
        /// The range error.
        error: ConfigError,
    },
    /// Anything serde reported that the checks above did not catch.
    #[error("{source_name}: {reason}")]
    Other {
        /// File name.
        source_name: String,
        /// Message.
        reason: String,
    },
}

impl Profile {
    /// Loads `path` (or the built-in default profile when `None`), applies `overrides`
    /// (`a.b=value`, TOML literals; bare words are strings) and validates everything.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ProfileError> {
        let (text, source_name) = match path {
            Some(p) => (
                std::fs::read_to_string(p).map_err(|e| ProfileError::Read {
                    path: p.display().to_string(),
                    reason: e.to_string(),
                })?,
                p.display().to_string(),
            ),
            None => (
                DEFAULT_PROFILE_TOML.to_string(),
                "profiles/sim.toml (built in)".into(),
            ),
        };
        Self::from_toml_str(&text, &source_name, overrides)
    }

    /// As [`Profile::load`], from TOML text; `source_name` is used in error messages.
    pub fn from_toml_str(
        text: &str,
        source_name: &str,
        overrides: &[String],
    ) -> Result<Self, ProfileError> {
        let mut value: toml::Value = toml::from_str(text).map_err(|e| ProfileError::Syntax {
            source_name: source_name.into(),
            reason: e.to_string(),
        })?;
        let schema =
            toml::Value::try_from(Profile::default()).map_err(|e| ProfileError::Other {
                source_name: "built-in schema".into(),
                reason: e.to_string(),
            })?;
        check_keys(&value, &schema, "", source_name).map_err(|e| e.at_line(text))?;
        let file_value = value.clone();
        for o in overrides {
            apply_override(&mut value, o)?;
            check_keys(&value, &schema, "", &format!("--set {o}"))?;
        }
        let blame = Blame {
            text,
            source_name,
            file_value: &file_value,
            overrides,
        };
        let profile: Profile = value
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| blame.rejected_value(&value, &schema, &e))?;
        profile.validate().map_err(|error| ProfileError::Invalid {
            source_name: blame.range_error(&error),
            error,
        })?;
        Ok(profile)
    }

    /// Checks every section's ranges and that the linkage closes.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.run.validate("run")?;
        self.encoder.validate("encoder")?;
        self.safety.validate("safety")?;
        self.kinematics.validate("kinematics")?;
        self.hydraulics.validate("hydraulics")?;
        self.motor.validate("motor")?;
        self.controller.validate("controller")?;
        self.planner.validate("planner")?;
        self.can.validate("can")?;
        self.drive.validate("drive")?;
        self.sim_drive.validate("sim_drive")?;
        self.sim_encoder.validate("sim_encoder")?;
        self.inject
            .validate(self.services.motor, self.run.lockstep)?;
        self.supervisor.validate("supervisor")?;
        self.recorder.validate("recorder")?;
        self.rt.validate("rt")?;
        self.bridge.validate("bridge")?;
        self.disturbance.validate("disturbance")?;
        if self.run.lockstep && !self.services.plant_sim {
            return Err(crate::validate::relation_error(
                "run",
                "lockstep",
                "true".into(),
                "false when `services.plant_sim = false` (the simulated plant heads the lockstep chain)",
            ));
        }
        if (self.services.sim_epos4 || self.services.sim_amt203) && !self.services.plant_sim {
            return Err(crate::validate::relation_error(
                "services",
                "plant_sim",
                "false".into(),
                "true when `services.sim_epos4` or `services.sim_amt203` is on (plant-sim hosts the simulated devices)",
            ));
        }
        if self.services.encoder == EncoderBackend::Amt203
            && self.encoder.link == SpiLink::Virtual
            && !self.services.sim_amt203
        {
            return Err(crate::validate::relation_error(
                "services",
                "sim_amt203",
                "false".into(),
                "true when the encoder reads the virtual link (`encoder.link = \"virtual\"`), or use `encoder.link = \"spidev\"`",
            ));
        }
        if self.services.sim_epos4 && self.sim_drive.node_id != self.drive.node_id {
            return Err(crate::validate::relation_error(
                "sim_drive",
                "node_id",
                self.sim_drive.node_id.to_string(),
                &format!(
                    "the node id the motor service drives (`drive.node_id` = {})",
                    self.drive.node_id
                ),
            ));
        }
        self.control_model()
            .validate("controller (model from hydraulics and motor)")?;
        FourBar::new(&self.kinematics).map_err(|e| ConfigError {
            key: "kinematics".into(),
            value: format!("{e}"),
            allowed: "a closed Grashof double-rocker over the knee range 0..=90 deg".into(),
            rule: true,
        })?;
        Ok(())
    }

    /// The controller's nominal model, from the hardware this profile describes: rod-speed gains
    /// from the pump displacement, gear and cylinder areas, the drive's speed response, the speed
    /// limit (the smaller of the motor's and the guard's) and the nominal mass and mass range of
    /// `controller.smc` (not the simulated leg's `hydraulics.mass_kg`).
    pub fn control_model(&self) -> ControlModel {
        let h = &self.hydraulics;
        let disp_mm3 = h.displacement_cc_per_rev * 1000.0;
        ControlModel {
            gain_extend_mm_s_per_rpm: rod_gain_mm_s_per_rpm(
                disp_mm3,
                h.gear_ratio,
                h.cap_area_mm2(),
            ),
            gain_retract_mm_s_per_rpm: rod_gain_mm_s_per_rpm(
                disp_mm3,
                h.gear_ratio,
                h.annulus_area_mm2(),
            ),
            motor_response_hz: self.motor.response_hz,
            motor_damping: self.motor.damping,
            max_speed_rpm: self.motor.max_speed_rpm.min(self.safety.max_command_rpm),
            max_accel_rpm_s: self.motor.max_accel_rpm_per_s,
            mass_nominal_kg: self.controller.smc.mass_nominal_kg,
            mass_min_kg: self.controller.smc.mass_min_kg,
            mass_max_kg: self.controller.smc.mass_max_kg,
        }
    }

    /// The profile as TOML (what the supervisor hands to its services).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Writes the resolved profile to `path`.
    pub fn write(&self, path: &Path) -> std::io::Result<PathBuf> {
        std::fs::write(path, self.to_toml())?;
        Ok(path.to_path_buf())
    }
}

impl ProfileError {
    /// Adds the line of the key to a file's key error (`x.toml` → `x.toml:12`).
    fn at_line(self, text: &str) -> Self {
        match self {
            ProfileError::UnknownKey {
                source_name,
                key,
                allowed,
            } => ProfileError::UnknownKey {
                source_name: located(&source_name, text, &key),
                key,
                allowed,
            },
            ProfileError::WrongType {
                source_name,
                key,
                value,
                expected,
            } => ProfileError::WrongType {
                source_name: located(&source_name, text, &key),
                key,
                value,
                expected,
            },
            other => other,
        }
    }
}

/// `name:line` where the file writes `key`, else `name`.
fn located(source_name: &str, text: &str, key: &str) -> String {
    match crate::validate::toml_line_of(text, key) {
        Some(line) => format!("{source_name}:{line}"),
        None => source_name.to_string(),
    }
}

/// The key of a `--set KEY=VALUE` argument.
fn override_key(o: &str) -> &str {
    o.split_once('=').map_or(o, |(k, _)| k).trim()
}

/// `a` is `b`, inside it or contains it (dotted keys).
fn keys_overlap(a: &str, b: &str) -> bool {
    a == b || a.starts_with(&format!("{b}.")) || b.starts_with(&format!("{a}."))
}

/// Who is to blame for an error: the file (with its line) or one `--set` argument.
struct Blame<'a> {
    text: &'a str,
    source_name: &'a str,
    file_value: &'a toml::Value,
    overrides: &'a [String],
}

impl Blame<'_> {
    /// The file and line, or the last `--set` that wrote `key` (or a key inside or around it).
    fn source_of_key(&self, key: &str) -> String {
        match self
            .overrides
            .iter()
            .rev()
            .find(|o| keys_overlap(override_key(o), key))
        {
            Some(o) => format!("--set {o}"),
            None => located(self.source_name, self.text, key),
        }
    }

    /// A value serde rejected: finds the key (each value of the profile alone on the defaults),
    /// names it, its value and what it takes, and who wrote it.
    fn rejected_value(
        &self,
        value: &toml::Value,
        schema: &toml::Value,
        e: &toml::de::Error,
    ) -> ProfileError {
        let mut leaves = Vec::new();
        collect_leaves(value, "", &mut leaves);
        for (key, leaf) in leaves {
            let mut probe = schema.clone();
            if set_dotted(&mut probe, &key, leaf.clone()).is_none() {
                continue;
            }
            if let Err(e) = probe.try_into::<Profile>() {
                return ProfileError::BadValue {
                    source_name: self.source_of_key(&key),
                    allowed: crate::validate::serde_expected(e.message()),
                    key,
                    value: leaf.to_string(),
                };
            }
        }
        ProfileError::Other {
            source_name: self.source_name.into(),
            reason: e.to_string().trim().to_string(),
        }
    }

    /// A range error: blamed on the file if the file alone already gives it, else on the first
    /// `--set` after which it appears (`--duration`/`--lockstep` arrive as `--set run.…`).
    fn range_error(&self, error: &ConfigError) -> String {
        let fails_here = |v: &toml::Value| {
            v.clone()
                .try_into::<Profile>()
                .ok()
                .and_then(|p| p.validate().err())
                .is_some_and(|e| e.key == error.key)
        };
        let mut v = self.file_value.clone();
        if fails_here(&v) {
            return located(self.source_name, self.text, &error.key);
        }
        for o in self.overrides {
            if apply_override(&mut v, o).is_err() {
                break;
            }
            if fails_here(&v) {
                return format!("--set {o}");
            }
        }
        self.source_of_key(&error.key)
    }
}

/// Every non-table value of `v` with its dotted key.
fn collect_leaves<'a>(v: &'a toml::Value, path: &str, out: &mut Vec<(String, &'a toml::Value)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, sub) in t {
                collect_leaves(sub, &crate::validate::key(path, k), out);
            }
        }
        leaf => out.push((path.to_string(), leaf)),
    }
}

/// Sets the dotted `key` in `root`, creating tables on the way; `None` if a non-table is in
/// the way.
fn set_dotted(root: &mut toml::Value, key: &str, value: toml::Value) -> Option<()> {
    let mut cur = root;
    let parts: Vec<&str> = key.split('.').collect();
    let (last, inner) = parts.split_last()?;
    for p in inner {
        cur = cur
            .as_table_mut()?
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    cur.as_table_mut()?.insert(last.to_string(), value);
    Some(())
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// Walks the user's tree against the defaults' tree: unknown keys and wrong types are errors.
fn check_keys(
    v: &toml::Value,
    schema: &toml::Value,
    path: &str,
    source_name: &str,
) -> Result<(), ProfileError> {
    match (v, schema) {
        (toml::Value::Table(t), toml::Value::Table(s)) => {
            for (k, sub) in t {
                let key = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match s.get(k) {
                    Some(ss) => check_keys(sub, ss, &key, source_name)?,
                    None => {
                        let allowed: Vec<&str> = s.keys().map(|k| k.as_str()).collect();
                        return Err(ProfileError::UnknownKey {
                            source_name: source_name.into(),
                            key,
                            allowed: allowed.join(", "),
                        });
                    }
                }
            }
            Ok(())
        }
        (toml::Value::String(_), toml::Value::Float(_)) if NUMBER_OR_WORD_KEYS.contains(&path) => {
            Ok(())
        }
        (toml::Value::Integer(_), toml::Value::Float(_))
        | (toml::Value::Float(_), toml::Value::Float(_))
        | (toml::Value::Integer(_), toml::Value::Integer(_))
        | (toml::Value::String(_), toml::Value::String(_))
        | (toml::Value::Boolean(_), toml::Value::Boolean(_))
        | (toml::Value::Array(_), toml::Value::Array(_)) => Ok(()),
        (other, s) => Err(ProfileError::WrongType {
            source_name: source_name.into(),
            key: path.to_string(),
            value: other.to_string(),
            expected: match s {
                toml::Value::String(d) => format!("a string such as {d:?}"),
                _ => format!("{} such as {s}", type_name(s)),
            },
        }),
    }
}

fn apply_override(root: &mut toml::Value, o: &str) -> Result<(), ProfileError> {
    let (key, raw) = o
        .split_once('=')
        .ok_or_else(|| ProfileError::BadOverride(o.to_string()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|p| p.is_empty()) {
        return Err(ProfileError::BadOverride(o.to_string()));
    }
    let raw = raw.trim();
    let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let mut cur = root;
    let parts: Vec<&str> = key.split('.').collect();
    for p in &parts[..parts.len() - 1] {
        let table = cur
            .as_table_mut()
            .ok_or_else(|| ProfileError::BadOverride(o.to_string()))?;
        cur = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    let table = cur
        .as_table_mut()
        .ok_or_else(|| ProfileError::BadOverride(o.to_string()))?;
    let last = parts[parts.len() - 1];
    // A float field given as an integer (`lambda_per_s=20`) stays a number.
    table.insert(last.to_string(), value);
    Ok(())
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
