//! `polyknee units` (issue 11): the systemd units of a profile pass `systemd-analyze verify`
//! (where the tool is installed; the test says it skipped otherwise) and hold `Type=notify`,
//! `WatchdogSec=`, `Restart=on-failure`; bad input gives a clear error and writes nothing.

use std::path::{Path, PathBuf};
use std::process::Output;

use polyknee_tests::{TestRun, bin_dir, text};

/// The `ip` the CAN unit runs (as `polyknee units` writes it).
const IP: &str = "/usr/sbin/ip";

/// `polyknee units ARGS…` in `t`'s directory.
fn units(t: &TestRun, args: &[&str]) -> Output {
    t.polyknee()
        .arg("units")
        .args(args)
        .output()
        .expect("polyknee units")
}

/// `polyknee units --profile PROFILE --out OUT --bin-dir target/<profile>` (ExecStart then
/// names binaries that exist here, as `systemd-analyze verify` wants).
fn generate(t: &TestRun, profile: &str, out: &Path) -> Output {
    let bins = bin_dir().display().to_string();
    let out_arg = out.display().to_string();
    units(
        t,
        &["--profile", profile, "--out", &out_arg, "--bin-dir", &bins],
    )
}

/// `systemd-analyze`, if installed.
fn systemd_analyze() -> Option<PathBuf> {
    let candidates = ["/usr/bin/systemd-analyze", "/bin/systemd-analyze"];
    candidates
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
        .or_else(|| {
            let path = std::env::var_os("PATH")?;
            std::env::split_paths(&path)
                .map(|d| d.join("systemd-analyze"))
                .find(|p| p.is_file())
        })
}

/// `systemd-analyze verify --man=no` on `units`; `None` when the tool is absent.
fn verify(units: &[PathBuf]) -> Option<Output> {
    let Some(tool) = systemd_analyze() else {
        eprintln!("skipped: systemd-analyze not found");
        return None;
    };
    // PID 1 need not be systemd: verify reads the files themselves
    Some(
        std::process::Command::new(tool)
            .args(["verify", "--man=no"])
            .args(units)
            .env("SYSTEMD_LOG_LEVEL", "notice")
            .output()
            .expect("systemd-analyze verify"),
    )
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_hardware_units_pass_systemd_analyze_verify_and_hold_notify_watchdog_and_restart() {
    let t = TestRun::new("units_hw");
    let out = t.dir.join("units");
    let o = generate(&t, "profiles/hardware.toml", &out);
    assert!(o.status.success(), "{}", text(&o));
    let main = out.join("polyknee.service");
    let can = out.join("polyknee-can0.service");
    let service = read(&main);
    for line in ["Type=notify", "Restart=on-failure", "NotifyAccess=main"] {
        assert!(
            service.lines().any(|l| l == line),
            "{line} missing:\n{service}"
        );
    }
    let watchdog = service
        .lines()
        .find_map(|l| l.strip_prefix("WatchdogSec="))
        .unwrap_or_else(|| panic!("no WatchdogSec=:\n{service}"));
    assert_eq!(
        watchdog, "7",
        "the hardware profile's [supervisor] defaults"
    );
    let exec = format!(
        "ExecStart={} run --forever --quiet --profile /etc/polyknee/hardware.toml",
        bin_dir().join("polyknee").display()
    );
    assert!(service.lines().any(|l| l == exec), "{exec}:\n{service}");
    let bring_up = read(&can);
    assert!(
        bring_up.contains("bitrate 1000000 restart-ms 100")
            && bring_up.contains("Before=polyknee.service"),
        "{bring_up}"
    );
    for f in [
        "sysusers.d/polyknee.conf",
        "tmpfiles.d/polyknee.conf",
        "udev/rules.d/60-polyknee-spidev.rules",
    ] {
        assert!(out.join(f).is_file(), "{f} missing: {}", text(&o));
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("/etc/systemd/system/polyknee.service"),
        "where each file goes: {stdout}"
    );
    let ip = Path::new(IP);
    let mut to_verify = vec![main];
    if ip.is_file() {
        to_verify.push(can);
    } else {
        eprintln!("{} not found: the CAN unit is not verified", ip.display());
    }
    if let Some(v) = verify(&to_verify) {
        assert!(
            v.status.success(),
            "systemd-analyze verify {to_verify:?}: {}",
            text(&v)
        );
        eprintln!(
            "systemd-analyze verify: passed on {} units ({})",
            to_verify.len(),
            String::from_utf8_lossy(&v.stderr).trim()
        );
    }
    assert!(t.leftovers().is_empty());
}

#[test]
fn the_simulation_profile_gets_a_unit_without_the_can_bus_that_verifies_too() {
    let t = TestRun::new("units_sim");
    let out = t.dir.join("units");
    let o = generate(&t, "profiles/sim.toml", &out);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!out.join("polyknee-can0.service").exists());
    let service = read(&out.join("polyknee.service"));
    assert!(!service.contains("can0") && service.contains("WatchdogSec="));
    if let Some(v) = verify(&[out.join("polyknee.service")]) {
        assert!(v.status.success(), "{}", text(&v));
    }
}

#[test]
fn an_unreadable_or_invalid_profile_or_an_unusable_out_dir_is_a_clear_error() {
    let t = TestRun::new("units_bad");
    let out = t.dir.join("units");
    let out_arg = out.display().to_string();
    let err = |o: &Output| String::from_utf8_lossy(&o.stderr).into_owned();
    // a profile that is not there
    let o = units(&t, &["--profile", "profiles/nope.toml", "--out", &out_arg]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        err(&o).contains("cannot read profile `profiles/nope.toml`"),
        "{}",
        text(&o)
    );
    // a value out of range
    let o = units(
        &t,
        &[
            "--profile",
            "profiles/hardware.toml",
            "--set",
            "supervisor.backoff_ms=999999",
            "--out",
            &out_arg,
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(err(&o).contains("`supervisor.backoff_ms`"), "{}", text(&o));
    // not TOML
    let bad = t.dir.join("bad.toml");
    std::fs::write(&bad, "[run\nrate_hz = 500\n").expect("write");
    let o = units(
        &t,
        &["--profile", &bad.display().to_string(), "--out", &out_arg],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(err(&o).contains("not valid TOML"), "{}", text(&o));
    assert!(!out.exists(), "nothing written on bad input");
    // --out under a regular file
    let file = t.dir.join("a-file");
    std::fs::write(&file, "x").expect("write");
    let under = file.join("units").display().to_string();
    let o = units(
        &t,
        &["--profile", "profiles/hardware.toml", "--out", &under],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        err(&o).contains(&format!("--out `{under}` cannot be used")),
        "{}",
        text(&o)
    );
    let o = units(
        &t,
        &[
            "--profile",
            "profiles/hardware.toml",
            "--out",
            &file.display().to_string(),
        ],
    );
    assert!(err(&o).contains("it is not a directory"), "{}", text(&o));
    // a relative --bin-dir
    let o = units(
        &t,
        &[
            "--profile",
            "profiles/hardware.toml",
            "--out",
            &out_arg,
            "--bin-dir",
            "target/debug",
        ],
    );
    assert!(
        err(&o).contains("--bin-dir `target/debug` is not an absolute path"),
        "{}",
        text(&o)
    );
}
