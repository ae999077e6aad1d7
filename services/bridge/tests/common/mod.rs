//! What the bridge's tests share: a free loopback port, waiting for a listener, the run's
//! files.

#![allow(dead_code)]

use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use polyknee_tests::*;

/// A loopback port nobody listens on now (the OS picks it; each test asks for its own).
pub fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("local addr").port()
}

/// Waits until something accepts TCP connections on `127.0.0.1:port`.
pub fn wait_listening(port: u16, what: &str, timeout: Duration) {
    wait_until(
        &format!("{what} listening on 127.0.0.1:{port}"),
        timeout,
        || {
            TcpStream::connect(("127.0.0.1", port))
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

/// The only run directory under `runs`.
pub fn run_dir(runs: &Path) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(runs)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(
        dirs.len(),
        1,
        "one run directory under {}: {dirs:?}",
        runs.display()
    );
    dirs[0].clone()
}

/// `polyknee-remote` (this crate's binary).
pub fn remote(port: u16, domain: &str) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_polyknee-remote"));
    c.arg("--connect")
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--domain")
        .arg(domain)
        .env("RUST_LOG", "warn");
    c
}

/// The file's text, or a note that it is missing.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| format!("<{}: {e}>", path.display()))
}
