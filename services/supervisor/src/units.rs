//! `polyknee units --profile P --out DIR`: the systemd units that run profile P on the board.
//!
//! Written into DIR (where each file goes on the board in brackets):
//! - `polyknee.service` (`/etc/systemd/system/`): `polyknee run --forever` as `Type=notify`
//!   with the watchdog ([`crate::notify`]), `Restart=on-failure` within start limits, the user
//!   `polyknee`, the resource limits the profile's `[rt.<service>]` sections need, the ordered
//!   stop on SIGTERM.
//! - `polyknee-<can>.service` (same place), when the motor drives an EPOS4 over SocketCAN:
//!   brings the CAN interface up at `can.bitrate_bps` with `restart-ms` before the graph starts.
//! - `sysusers.d/polyknee.conf` (`/usr/lib/sysusers.d/`): the system user and its groups.
//! - `tmpfiles.d/polyknee.conf` (`/usr/lib/tmpfiles.d/`): `/var/lib/polyknee` and its `runs/`.
//! - `udev/rules.d/60-polyknee-spidev.rules` (`/etc/udev/rules.d/`), when the encoder reads an
//!   AMT203-V on spidev: the device node to the group `spi`.
//!
//! The texts are made by [`units`] (no I/O); [`units_main`] loads the profile and writes them.
//! docs/DEPLOY.md ("systemd") explains each choice.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use polyknee_common::msg::ServiceId;
use polyknee_common::profile::{
    CanTransportKind, EncoderBackend, MotorBackend, Profile, ProfileError, SpiLink,
};

use crate::supervise::{Timing, policy};

/// The system user (and its primary group) the graph runs as.
pub const USER: &str = "polyknee";

/// The group that owns `/dev/spidev*` (Raspberry Pi OS's name; the udev rule sets it elsewhere).
pub const SPI_GROUP: &str = "spi";

/// The state directory: working directory and `runs/` of the recordings.
pub const STATE_DIR: &str = "/var/lib/polyknee";

/// What a restarted service may take to report READY again, s, in [`watchdog_sec`]: ~0.1 s in
/// simulation (`polyknee bench faults`), an EPOS4's start-up over CAN ~1 s.
pub const RESTART_ALLOWANCE_S: f64 = 5.0;

/// What the stop sequence may take after STOP and SIGTERM/SIGKILL to write the summary and
/// close the recording, s, in [`timeout_stop_sec`].
pub const SUMMARY_ALLOWANCE_S: u64 = 10;

/// `restart-ms` of the CAN interface: the controller leaves bus-off by itself after this, ms.
pub const CAN_RESTART_MS: u64 = 100;

/// At most this many starts of `polyknee.service` within [`START_LIMIT_INTERVAL_S`]; then
/// systemd leaves it failed until `systemctl reset-failed polyknee`.
pub const START_LIMIT_BURST: u32 = 5;

/// The window of [`START_LIMIT_BURST`], s.
pub const START_LIMIT_INTERVAL_S: u32 = 600;

/// `RestartSec` of `polyknee.service`, s.
pub const RESTART_SEC: u32 = 2;

/// `ip` as Debian installs it.
pub const IP: &str = "/usr/sbin/ip";

/// Arguments of `polyknee units`.
#[derive(Debug, Clone, clap::Args)]
pub struct UnitsArgs {
    /// The profile the units run (TOML), e.g. profiles/hardware.toml.
    #[arg(long)]
    pub profile: PathBuf,
    /// Directory the units are written to (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Override a profile value, as `polyknee run --set` (repeatable; passed on to ExecStart).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Where `polyknee` and its services are installed on the board.
    #[arg(long, default_value = "/usr/bin")]
    pub bin_dir: PathBuf,
    /// Where the profile is installed on the board (ExecStart reads it from there).
    #[arg(long, default_value = "/etc/polyknee")]
    pub config_dir: PathBuf,
    /// CPUs of the board (for CPUAffinity: the ones no real-time service is pinned to).
    #[arg(long, default_value_t = 4)]
    pub cpus: usize,
}

/// Where the units point on the board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// Directory of `polyknee` and the services (absolute).
    pub bin_dir: PathBuf,
    /// The profile as installed (absolute).
    pub profile_path: PathBuf,
    /// `--set` overrides passed on to `polyknee run`.
    pub set: Vec<String>,
    /// CPUs of the board.
    pub cpus: usize,
}

/// One file to write.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnitFile {
    /// Path relative to `--out`.
    pub rel_path: PathBuf,
    /// Where it goes on the board.
    pub install_to: &'static str,
    /// Its text.
    pub text: String,
}

/// Why `polyknee units` wrote nothing.
#[derive(Debug, thiserror::Error)]
pub enum UnitsError {
    /// The profile does not load.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// `--out` cannot be used.
    #[error("--out `{}` cannot be used: {reason}; pass a directory you can write to", path.display())]
    Out {
        /// The directory.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file cannot be written.
    #[error("cannot write `{}`: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A path the units name is not absolute.
    #[error("{arg} `{}` is not an absolute path (systemd needs one)", path.display())]
    NotAbsolute {
        /// `--bin-dir` or `--config-dir`.
        arg: &'static str,
        /// The path given.
        path: PathBuf,
    },
    /// A value in a path or a unit name that systemd would read differently.
    #[error("{what} {value:?} cannot go into a unit: {reason}")]
    Unsafe {
        /// What it is.
        what: &'static str,
        /// Its value.
        value: String,
        /// Why.
        reason: &'static str,
    },
    /// `--cpus` is out of range.
    #[error("--cpus {0} is out of range; pass the board's CPU count, 1–1024")]
    Cpus(usize),
    /// A service is pinned to a CPU the board does not have.
    #[error("`rt.{service}.cpus` names CPU {cpu}, but the board has {cpus} (CPUs 0–{}); fix the profile or pass --cpus", cpus - 1)]
    CpuOutOfRange {
        /// The service's section name.
        service: String,
        /// The CPU.
        cpu: usize,
        /// `--cpus`.
        cpus: usize,
    },
}

/// `WatchdogSec` of `polyknee.service`, s: how long the graph may be unhealthy before systemd
/// kills it. The supervisor stops `WATCHDOG=1` while a service is down, so the watchdog must
/// outlast one legitimate restart:
///
/// `WatchdogSec = ⌈ heartbeat timeout + longest back-off + RESTART_ALLOWANCE_S ⌉`
///
/// with the heartbeat timeout 1 s ([`Timing::heartbeat_timeout_ns`]), the longest back-off the
/// policy allows before it gives up, `backoff_ms × 2^(max_restarts − 1)` (doubling capped at
/// 2¹⁰; 0 without restarts), and [`RESTART_ALLOWANCE_S`] for the new instance to report READY.
/// The defaults (50 ms, 3 restarts) give ⌈1 + 0.2 + 5⌉ = 7 s.
pub fn watchdog_sec(profile: &Profile) -> u64 {
    let s = &profile.supervisor;
    let backoff_ns = match s.max_restarts {
        0 => 0,
        n => policy::backoff_ns(s.backoff_ms, (n - 1).min(10) as usize),
    };
    let hb_ns = Timing::default().heartbeat_timeout_ns;
    let total_s = (hb_ns + backoff_ns) as f64 * 1e-9 + RESTART_ALLOWANCE_S;
    total_s.ceil() as u64
}

/// `TimeoutStopSec`, s: the stop sequence's grace after STOP and after SIGTERM
/// ([`Timing::stop_grace_ns`], [`Timing::term_grace_ns`]: 3 s + 2 s) plus
/// [`SUMMARY_ALLOWANCE_S`] for the summary and the recording: 15 s.
pub fn timeout_stop_sec() -> u64 {
    let t = Timing::default();
    (t.stop_grace_ns + t.term_grace_ns).div_ceil(1_000_000_000) + SUMMARY_ALLOWANCE_S
}

/// `TimeoutStartSec`, s: the ordered start gives each service 20 s to report READY
/// ([`Timing::start_timeout_ns`]); systemd waits for all of them, plus 10 s.
pub fn timeout_start_sec() -> u64 {
    let per = Timing::default().start_timeout_ns.div_ceil(1_000_000_000);
    per * ServiceId::ALL.len() as u64 + 10
}

/// The CAN interface the units bring up, if the profile drives an EPOS4 over SocketCAN.
fn can_interface(profile: &Profile) -> Option<&str> {
    (profile.services.motor == MotorBackend::Epos4
        && profile.can.transport == CanTransportKind::Socketcan)
        .then_some(profile.can.interface.as_str())
}

/// The spidev node the encoder reads, if it reads a real AMT203-V.
fn spidev(profile: &Profile) -> Option<&str> {
    (profile.services.encoder == EncoderBackend::Amt203 && profile.encoder.link == SpiLink::Spidev)
        .then_some(profile.encoder.amt203.device_path.as_str())
}

/// The real-time settings the unit must allow: highest SCHED_FIFO priority, whether any
/// service locks its memory, the CPUs of the real-time (SCHED_FIFO) services.
fn rt_needs(profile: &Profile, cpus: usize) -> Result<(u32, bool, Vec<usize>), UnitsError> {
    let (mut prio, mut mlock, mut rt_cpus) = (0, false, Vec::new());
    for id in ServiceId::ALL {
        let rt = profile.rt.for_service(id);
        prio = prio.max(rt.fifo_priority);
        mlock |= rt.mlockall;
        for &cpu in &rt.cpus {
            if cpu >= cpus {
                return Err(UnitsError::CpuOutOfRange {
                    service: id.name().replace('-', "_"),
                    cpu,
                    cpus,
                });
            }
            if rt.fifo_priority > 0 && !rt_cpus.contains(&cpu) {
                rt_cpus.push(cpu);
            }
        }
    }
    rt_cpus.sort_unstable();
    Ok((prio, mlock, rt_cpus))
}

/// A command-line word for ExecStart: quoted when it holds anything but plain characters,
/// `%` and `$` escaped (systemd's specifiers and variables).
fn exec_word(w: &str) -> String {
    let plain = !w.is_empty()
        && w.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@".contains(c));
    let escaped = w.replace('%', "%%").replace('$', "$$");
    if plain {
        escaped
    } else {
        format!("\"{}\"", escaped.replace('\\', "\\\\").replace('"', "\\\""))
    }
}

/// `name` escaped as systemd escapes a path component in a unit name (`-` → `\x2d`).
fn unit_escape(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == ':' || c == '.' {
                c.to_string()
            } else {
                format!("\\x{:02x}", c as u32)
            }
        })
        .collect()
}

/// Checks that `value` has no character that would change the meaning of a unit line.
fn check_plain(what: &'static str, value: &str) -> Result<(), UnitsError> {
    if value.is_empty() || value.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(UnitsError::Unsafe {
            what,
            value: value.into(),
            reason: "it must be non-empty without spaces or control characters",
        });
    }
    if value.contains(['%', '$', '"', '\'', '\\', ';']) {
        return Err(UnitsError::Unsafe {
            what,
            value: value.into(),
            reason: "it must not hold % $ \" ' \\ or ;",
        });
    }
    Ok(())
}

/// Every file for `profile` laid out as `layout` says (no I/O).
pub fn units(profile: &Profile, layout: &Layout) -> Result<Vec<UnitFile>, UnitsError> {
    if !(1..=1024).contains(&layout.cpus) {
        return Err(UnitsError::Cpus(layout.cpus));
    }
    for (arg, path) in [
        ("--bin-dir", &layout.bin_dir),
        ("--config-dir", &layout.profile_path),
    ] {
        if !path.is_absolute() {
            return Err(UnitsError::NotAbsolute {
                arg,
                path: path.clone(),
            });
        }
        check_plain("the path", &path.display().to_string())?;
    }
    let can = can_interface(profile);
    if let Some(iface) = can {
        check_plain("the CAN interface", iface)?;
    }
    let spi = spidev(profile);
    if let Some(dev) = spi {
        check_plain("the spidev path", dev)?;
    }
    let mut files = vec![UnitFile {
        rel_path: "polyknee.service".into(),
        install_to: "/etc/systemd/system/polyknee.service",
        text: main_unit(profile, layout, can, spi.is_some())?,
    }];
    if let Some(iface) = can {
        files.push(UnitFile {
            rel_path: format!("polyknee-{iface}.service").into(),
            install_to: "/etc/systemd/system/",
            text: can_unit(profile, iface),
        });
    }
    files.push(UnitFile {
        rel_path: "sysusers.d/polyknee.conf".into(),
        install_to: "/usr/lib/sysusers.d/polyknee.conf",
        text: sysusers(spi.is_some()),
    });
    files.push(UnitFile {
        rel_path: "tmpfiles.d/polyknee.conf".into(),
        install_to: "/usr/lib/tmpfiles.d/polyknee.conf",
        text: tmpfiles(),
    });
    if let Some(dev) = spi {
        files.push(UnitFile {
            rel_path: "udev/rules.d/60-polyknee-spidev.rules".into(),
            install_to: "/etc/udev/rules.d/60-polyknee-spidev.rules",
            text: udev_rule(dev),
        });
    }
    Ok(files)
}

fn header(profile: &Profile, what: &str) -> String {
    format!(
        "# {what}: written by `polyknee units` for the profile \"{}\"; docs/DEPLOY.md (\"systemd\").\n",
        profile.name.replace(['\n', '\r'], " ")
    )
}

/// `polyknee.service`.
fn main_unit(
    profile: &Profile,
    layout: &Layout,
    can: Option<&str>,
    spi: bool,
) -> Result<String, UnitsError> {
    let (prio, mlock, rt_cpus) = rt_needs(profile, layout.cpus)?;
    let mut exec = vec![
        layout.bin_dir.join("polyknee").display().to_string(),
        "run".into(),
        "--forever".into(),
        "--quiet".into(),
        "--profile".into(),
        layout.profile_path.display().to_string(),
    ];
    for s in &layout.set {
        exec.push("--set".into());
        exec.push(s.clone());
    }
    let exec: Vec<String> = exec.iter().map(|w| exec_word(w)).collect();
    let mut u = header(profile, "polyknee.service");
    unit_section(&mut u, profile, can);
    service_lifecycle(&mut u, profile, &exec);
    service_identity(&mut u, spi);
    service_limits(&mut u, prio, mlock, &rt_cpus, layout.cpus);
    service_logs_and_install(&mut u);
    Ok(u)
}

/// The `[Unit]` section of `polyknee.service`: its description, the CAN interface's unit it
/// needs, the start limit.
fn unit_section(u: &mut String, profile: &Profile, can: Option<&str>) {
    let name = profile.name.replace(['\n', '\r'], " ");
    let _ = writeln!(u, "[Unit]");
    let _ = writeln!(u, "Description=polyknee knee exoskeleton control ({name})");
    if let Some(iface) = can {
        let _ = writeln!(
            u,
            "# the CAN bus is up at its bit rate before the drive is used"
        );
        let _ = writeln!(u, "Requires=polyknee-{iface}.service");
        let _ = writeln!(u, "After=polyknee-{iface}.service");
    }
    let _ = writeln!(
        u,
        "# a graph that keeps failing stays down: at most {START_LIMIT_BURST} starts in {START_LIMIT_INTERVAL_S} s, then\n# `systemctl reset-failed polyknee` and a new start"
    );
    let _ = writeln!(u, "StartLimitIntervalSec={START_LIMIT_INTERVAL_S}");
    let _ = writeln!(u, "StartLimitBurst={START_LIMIT_BURST}");
    let _ = writeln!(u);
}

/// The lifecycle of `polyknee.service`'s `[Service]`: `Type=notify`, `ExecStart` (`exec`), the
/// watchdog, the ordered stop and the restart policy.
fn service_lifecycle(u: &mut String, profile: &Profile, exec: &[String]) {
    let _ = writeln!(u, "[Service]");
    let _ = writeln!(
        u,
        "# READY=1 once every service reported READY; WATCHDOG=1 only while the graph is healthy\n# (every service alive and every input within its deadline); STOPPING=1 when it stops"
    );
    let _ = writeln!(u, "Type=notify");
    let _ = writeln!(u, "NotifyAccess=main");
    let _ = writeln!(u, "ExecStart={}", exec.join(" "));
    let _ = writeln!(
        u,
        "# WatchdogSec = ceil(heartbeat timeout 1 s + longest restart back-off + 5 s for a restarted\n# service to be READY) = {} s for [supervisor] backoff_ms = {}, max_restarts = {}",
        watchdog_sec(profile),
        profile.supervisor.backoff_ms,
        profile.supervisor.max_restarts
    );
    let _ = writeln!(u, "WatchdogSec={}", watchdog_sec(profile));
    let _ = writeln!(u, "TimeoutStartSec={}", timeout_start_sec());
    let _ = writeln!(
        u,
        "# no ExecStop: SIGTERM to `polyknee run` (the main process only) is its ordered stop: the motor\n# holds, the drive is disabled, the summary written; what is left after TimeoutStopSec\n# (stop grace 3 s + SIGTERM grace 2 s + 10 s) is killed"
    );
    let _ = writeln!(u, "KillMode=mixed");
    let _ = writeln!(u, "KillSignal=SIGTERM");
    let _ = writeln!(u, "TimeoutStopSec={}", timeout_stop_sec());
    let _ = writeln!(
        u,
        "# a crash, an error exit or the watchdog restarts it (disarmed, on a manual-arming profile)"
    );
    let _ = writeln!(u, "Restart=on-failure");
    let _ = writeln!(u, "RestartSec={RESTART_SEC}");
}

/// The journal logging of `polyknee.service` and its `[Install]` section.
fn service_logs_and_install(u: &mut String) {
    let _ = writeln!(
        u,
        "# logs to the journal (`journalctl -u polyknee`): no colour, no progress line"
    );
    let _ = writeln!(u, "Environment=RUST_LOG=info");
    let _ = writeln!(u, "Environment=NO_COLOR=1");
    let _ = writeln!(u, "StandardOutput=journal");
    let _ = writeln!(u, "StandardError=journal");
    let _ = writeln!(u, "SyslogIdentifier=polyknee");
    let _ = writeln!(u);
    let _ = writeln!(u, "[Install]");
    let _ = writeln!(u, "WantedBy=multi-user.target");
}

/// User, groups, directories.
fn service_identity(u: &mut String, spi: bool) {
    let _ = writeln!(u, "User={USER}");
    let _ = writeln!(u, "Group={USER}");
    if spi {
        let _ = writeln!(u, "# /dev/spidev* belongs to the group {SPI_GROUP}");
        let _ = writeln!(u, "SupplementaryGroups={SPI_GROUP}");
    }
    let _ = writeln!(
        u,
        "# recordings under {STATE_DIR}/runs; iceoryx2 shares /dev/shm and /tmp with `polyknee arm`\n# (run it as {USER}), so no PrivateTmp"
    );
    let _ = writeln!(u, "StateDirectory=polyknee");
    let _ = writeln!(u, "StateDirectoryMode=0750");
    let _ = writeln!(u, "WorkingDirectory={STATE_DIR}");
    let _ = writeln!(u, "Environment=POLYKNEE_RUNS_DIR={STATE_DIR}/runs");
}

/// LimitRTPRIO, LimitMEMLOCK, CPUAffinity from the profile's `[rt.<service>]`.
fn service_limits(u: &mut String, prio: u32, mlock: bool, rt_cpus: &[usize], cpus: usize) {
    let _ = writeln!(
        u,
        "# [rt.<service>]: the highest fifo_priority is {prio} (0: no SCHED_FIFO service)"
    );
    let _ = writeln!(u, "LimitRTPRIO={prio}");
    if mlock {
        let _ = writeln!(
            u,
            "# a service locks its memory (mlockall): the shared-memory mappings too"
        );
        let _ = writeln!(u, "LimitMEMLOCK=infinity");
    } else {
        let _ = writeln!(
            u,
            "# LimitMEMLOCK: the default (no [rt.<service>] mlockall)"
        );
    }
    let others: Vec<String> = (0..cpus)
        .filter(|c| !rt_cpus.contains(c))
        .map(|c| c.to_string())
        .collect();
    if rt_cpus.is_empty() {
        let _ = writeln!(
            u,
            "# CPUAffinity: not set (no SCHED_FIFO service is pinned to a CPU)"
        );
    } else if others.is_empty() {
        let _ = writeln!(
            u,
            "# CPUAffinity: not set (the real-time services take every one of the {cpus} CPUs)"
        );
    } else {
        let rt: Vec<String> = rt_cpus.iter().map(|c| c.to_string()).collect();
        let _ = writeln!(
            u,
            "# the supervisor and the unpinned services keep off CPU {} (the SCHED_FIFO services pin\n# themselves there from [rt.<service>] cpus)",
            rt.join(" ")
        );
        let _ = writeln!(u, "CPUAffinity={}", others.join(" "));
    }
}

/// `polyknee-<iface>.service`: the CAN interface up at the profile's bit rate.
fn can_unit(profile: &Profile, iface: &str) -> String {
    let dev = format!("sys-subsystem-net-devices-{}.device", unit_escape(iface));
    let bitrate = profile.can.bitrate_bps;
    let mut u = header(profile, &format!("polyknee-{iface}.service"));
    let _ = writeln!(u, "[Unit]");
    let _ = writeln!(
        u,
        "Description=CAN bus {iface} at {bitrate} bit/s for polyknee (the EPOS4)"
    );
    let _ = writeln!(u, "BindsTo={dev}");
    let _ = writeln!(u, "After={dev}");
    let _ = writeln!(u, "Before=polyknee.service");
    let _ = writeln!(u);
    let _ = writeln!(u, "[Service]");
    let _ = writeln!(u, "Type=oneshot");
    let _ = writeln!(u, "RemainAfterExit=yes");
    let _ = writeln!(
        u,
        "# down first: the bit rate can only be set on a down interface"
    );
    let _ = writeln!(u, "ExecStartPre=-{IP} link set {iface} down");
    let _ = writeln!(
        u,
        "# restart-ms: out of bus-off by itself after {CAN_RESTART_MS} ms"
    );
    let _ = writeln!(
        u,
        "ExecStart={IP} link set {iface} up type can bitrate {bitrate} restart-ms {CAN_RESTART_MS}"
    );
    let _ = writeln!(u, "ExecStop={IP} link set {iface} down");
    let _ = writeln!(u);
    let _ = writeln!(u, "[Install]");
    let _ = writeln!(u, "WantedBy=multi-user.target");
    u
}

/// `sysusers.d/polyknee.conf`.
fn sysusers(spi: bool) -> String {
    let mut u = String::from(
        "# sysusers.d(5): the system user polyknee runs as; written by `polyknee units`.\n",
    );
    let _ = writeln!(
        u,
        "u {USER} - \"polyknee knee exoskeleton control\" {STATE_DIR} -"
    );
    if spi {
        let _ = writeln!(
            u,
            "# /dev/spidev* (the AMT203-V): the group exists on Raspberry Pi OS; made here elsewhere"
        );
        let _ = writeln!(u, "g {SPI_GROUP} -");
        let _ = writeln!(u, "m {USER} {SPI_GROUP}");
    }
    u
}

/// `tmpfiles.d/polyknee.conf`.
fn tmpfiles() -> String {
    format!(
        "# tmpfiles.d(5): the state directory and its recordings; written by `polyknee units`.\n\
         d {STATE_DIR} 0750 {USER} {USER} -\n\
         d {STATE_DIR}/runs 0750 {USER} {USER} -\n"
    )
}

/// `60-polyknee-spidev.rules`: the encoder's spidev node to the group `spi`.
fn udev_rule(dev: &str) -> String {
    let kernel = Path::new(dev)
        .file_name()
        .map_or(dev.to_string(), |n| n.to_string_lossy().into_owned());
    format!(
        "# udev: {dev} (the AMT203-V) readable by the group {SPI_GROUP}; written by `polyknee units`.\n\
         SUBSYSTEM==\"spidev\", KERNEL==\"{kernel}\", GROUP=\"{SPI_GROUP}\", MODE=\"0660\"\n"
    )
}

/// Creates `out` and writes `files` into it; returns the paths written.
pub fn write(out: &Path, files: &[UnitFile]) -> Result<Vec<PathBuf>, UnitsError> {
    let bad_out = |reason: String| UnitsError::Out {
        path: out.to_path_buf(),
        reason,
    };
    if out.exists() && !out.is_dir() {
        return Err(bad_out("it is not a directory".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| bad_out(e.to_string()))?;
    let mut written = Vec::new();
    for f in files {
        let path = out.join(&f.rel_path);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| bad_out(e.to_string()))?;
        }
        std::fs::write(&path, &f.text).map_err(|source| UnitsError::Write {
            path: path.clone(),
            source,
        })?;
        written.push(path);
    }
    Ok(written)
}

/// `polyknee units`: loads the profile, writes its units, prints where each goes.
pub fn units_main(args: &UnitsArgs) -> Result<(), UnitsError> {
    let profile = Profile::load(Some(&args.profile), &args.set)?;
    let file_name = args.profile.file_name().map_or_else(
        || "profile.toml".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    let layout = Layout {
        bin_dir: args.bin_dir.clone(),
        profile_path: args.config_dir.join(file_name),
        set: args.set.clone(),
        cpus: args.cpus,
    };
    let files = units(&profile, &layout)?;
    let written = write(&args.out, &files)?;
    for (f, path) in files.iter().zip(&written) {
        println!("{:<50} → {}", path.display(), f.install_to);
    }
    println!(
        "install the profile as {} and the binaries in {}; then `systemctl daemon-reload` (docs/DEPLOY.md)",
        layout.profile_path.display(),
        layout.bin_dir.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hardware() -> Profile {
        let text = include_str!("../../../profiles/hardware.toml");
        Profile::from_toml_str(text, "hardware.toml", &[]).expect("hardware profile")
    }

    fn layout() -> Layout {
        Layout {
            bin_dir: "/usr/bin".into(),
            profile_path: "/etc/polyknee/hardware.toml".into(),
            set: Vec::new(),
            cpus: 4,
        }
    }

    fn text_of<'a>(files: &'a [UnitFile], name: &str) -> &'a str {
        files
            .iter()
            .find(|f| f.rel_path == Path::new(name))
            .map(|f| f.text.as_str())
            .unwrap_or_else(|| panic!("{name} missing"))
    }

    #[test]
    fn the_hardware_profile_gets_a_notify_unit_with_its_watchdog_the_can_bus_and_the_user() {
        let files = units(&hardware(), &layout()).expect("units");
        let main = text_of(&files, "polyknee.service");
        for line in [
            "Type=notify",
            "NotifyAccess=main",
            "WatchdogSec=7",
            "Restart=on-failure",
            "StartLimitBurst=5",
            "User=polyknee",
            "SupplementaryGroups=spi",
            "Requires=polyknee-can0.service",
            "KillMode=mixed",
            "TimeoutStopSec=15",
            "LimitRTPRIO=0",
            "ExecStart=/usr/bin/polyknee run --forever --quiet --profile /etc/polyknee/hardware.toml",
        ] {
            assert!(main.lines().any(|l| l == line), "{line} missing:\n{main}");
        }
        assert!(!main.contains("\nCPUAffinity="), "nothing pinned: {main}");
        let can = text_of(&files, "polyknee-can0.service");
        assert!(can.contains(
            "ExecStart=/usr/sbin/ip link set can0 up type can bitrate 1000000 restart-ms 100"
        ));
        assert!(can.contains("Before=polyknee.service"));
        assert!(can.contains("BindsTo=sys-subsystem-net-devices-can0.device"));
        let users = text_of(&files, "sysusers.d/polyknee.conf");
        assert!(users.contains("u polyknee - ") && users.contains("m polyknee spi"));
        let udev = text_of(&files, "udev/rules.d/60-polyknee-spidev.rules");
        assert!(
            udev.contains("KERNEL==\"spidev0.0\", GROUP=\"spi\""),
            "{udev}"
        );
        assert!(text_of(&files, "tmpfiles.d/polyknee.conf").contains("/var/lib/polyknee/runs"));
    }

    #[test]
    fn rt_sections_set_the_limits_and_keep_the_supervisor_off_the_real_time_cpus() {
        let mut p = hardware();
        p.rt.controller.fifo_priority = 80;
        p.rt.controller.cpus = vec![3];
        p.rt.encoder.fifo_priority = 70;
        p.rt.encoder.cpus = vec![2, 3];
        p.rt.motor.mlockall = true;
        p.rt.recorder.cpus = vec![1]; // pinned but not real-time: no CPU of its own
        let main = units(&p, &layout()).expect("units")[0].text.clone();
        assert!(main.contains("\nLimitRTPRIO=80\n"), "{main}");
        assert!(main.contains("\nLimitMEMLOCK=infinity\n"), "{main}");
        assert!(main.contains("\nCPUAffinity=0 1\n"), "{main}");
        // every CPU real-time: no affinity; a CPU the board lacks: an error
        let l = Layout {
            cpus: 4,
            ..layout()
        };
        p.rt.planner.fifo_priority = 10;
        p.rt.planner.cpus = vec![0, 1];
        let main = units(&p, &l).expect("units")[0].text.clone();
        assert!(!main.contains("\nCPUAffinity="), "{main}");
        let e = units(
            &p,
            &Layout {
                cpus: 2,
                ..layout()
            },
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "`rt.encoder.cpus` names CPU 2, but the board has 2 (CPUs 0–1); fix the profile or pass --cpus"
        );
    }

    #[test]
    fn the_watchdog_outlasts_the_longest_restart_the_policy_allows() {
        let mut p = Profile::default();
        assert_eq!(watchdog_sec(&p), 7, "1 s + 50 ms × 4 + 5 s");
        p.supervisor.max_restarts = 0;
        assert_eq!(watchdog_sec(&p), 6);
        p.supervisor.max_restarts = 5;
        p.supervisor.backoff_ms = 1000;
        assert_eq!(watchdog_sec(&p), 22, "1 s + 16 s + 5 s");
        assert_eq!(timeout_stop_sec(), 15);
    }

    #[test]
    fn simulation_profiles_get_no_can_unit_and_set_overrides_reach_exec_start() {
        let l = Layout {
            set: vec!["run.domain=\"a b\"".into(), "controller.kind=pid".into()],
            ..layout()
        };
        let files = units(&Profile::default(), &l).expect("units");
        assert_eq!(files.len(), 3, "service, sysusers, tmpfiles");
        let main = &files[0].text;
        assert!(!main.contains("can0") && !main.contains("SupplementaryGroups"));
        assert!(
            main.contains(r#"--set "run.domain=\"a b\"" --set controller.kind=pid"#),
            "{main}"
        );
        assert_eq!(exec_word("50%$x"), "\"50%%$$x\"");
        assert_eq!(unit_escape("can-1"), "can\\x2d1");
    }

    #[test]
    fn relative_or_odd_paths_are_refused() {
        let l = Layout {
            bin_dir: "target/debug".into(),
            ..layout()
        };
        assert!(matches!(
            units(&hardware(), &l),
            Err(UnitsError::NotAbsolute {
                arg: "--bin-dir",
                ..
            })
        ));
        let l = Layout {
            bin_dir: "/opt/my bins".into(),
            ..layout()
        };
        assert!(matches!(
            units(&hardware(), &l),
            Err(UnitsError::Unsafe { .. })
        ));
        assert!(matches!(
            units(
                &hardware(),
                &Layout {
                    cpus: 0,
                    ..layout()
                }
            ),
            Err(UnitsError::Cpus(0))
        ));
    }
}
