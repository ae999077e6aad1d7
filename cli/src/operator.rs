//! `polyknee arm`, `disarm`, `stop` and `clean`: the operator's commands to a running graph.

use crate::error::CliError;

pub fn domain_name(domain: Option<String>) -> String {
    match domain {
        Some(d) => d,
        None => std::env::var(polyknee_runtime::ipc::DOMAIN_ENV)
            .unwrap_or_else(|_| polyknee_common::profile::RunConfig::default().domain),
    }
}

pub fn cmd_arm(domain: Option<String>, arm: bool) -> Result<(), CliError> {
    let prefix = domain_name(domain);
    polyknee_runtime::ipc::init_iceoryx_logging();
    let d = polyknee_runtime::ipc::Domain::new(&prefix)?;
    if polyknee_supervisor::run::alive_nodes(&d).is_none() {
        return Err(CliError::Usage(format!(
            "domain `{prefix}` has no running graph; start one with `polyknee run` (or pass --domain)"
        )));
    }
    let node = d.node("polyknee-arm")?;
    let mut p = d.publisher(&node, &polyknee_common::topics::ARM)?;
    // the supervisor's subscriber may connect a moment after our publisher appears
    for _ in 0..5 {
        p.publish(polyknee_common::msg::ArmRequest {
            arm: u32::from(arm),
            ..Default::default()
        })?;
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    println!(
        "domain `{prefix}`: {} requested",
        if arm { "arm" } else { "disarm" }
    );
    Ok(())
}

/// The node name of `polyknee run`'s supervisor.
const SUPERVISOR_NODE: &str = "polyknee-supervisor";

/// `polyknee stop`: a [`polyknee_common::msg::StopRequest`] to the supervisor of the domain,
/// then waits (up to 30 s) until the supervisor's node has left it.
pub fn cmd_stop(domain: Option<String>) -> Result<(), CliError> {
    use std::time::{Duration, Instant};
    let prefix = domain_name(domain);
    polyknee_runtime::ipc::init_iceoryx_logging();
    let d = polyknee_runtime::ipc::Domain::new(&prefix)?;
    let supervised = |d: &polyknee_runtime::ipc::Domain| {
        d.live_nodes().iter().any(|(_, n)| n == SUPERVISOR_NODE)
    };
    if !supervised(&d) {
        let running = polyknee_supervisor::run::alive_nodes(&d)
            .map_or(String::new(), |a| format!(" (running: {a})"));
        return Err(CliError::Usage(format!(
            "domain `{prefix}` has no `polyknee run`{running}; pass the run's --domain"
        )));
    }
    {
        let node = d.node("polyknee-stop")?;
        let mut p = d.publisher(&node, &polyknee_common::topics::STOP)?;
        // the supervisor's subscriber may connect a moment after our publisher appears
        for _ in 0..5 {
            p.publish(polyknee_common::msg::StopRequest {
                pid: std::process::id(),
                ..Default::default()
            })?;
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    println!("domain `{prefix}`: stop requested");
    let t0 = Instant::now();
    while supervised(&d) {
        if t0.elapsed() > Duration::from_secs(30) {
            return Err(CliError::Usage(format!(
                "domain `{prefix}`: the supervisor is still running 30 s after the stop request; see its log"
            )));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    println!("domain `{prefix}`: the run has ended");
    Ok(())
}

pub fn cmd_clean(domain: Option<String>) -> Result<(), CliError> {
    let prefix = domain_name(domain);
    let d = polyknee_runtime::ipc::Domain::new(&prefix)?;
    let dead = d.cleanup_dead_nodes();
    if let Some(alive) = polyknee_supervisor::run::alive_nodes(&d) {
        return Err(CliError::Usage(format!(
            "domain `{prefix}` has running processes ({alive}); cleaned {} dead node(s) only; stop the run first to remove the rest",
            dead.len()
        )));
    }
    let files = d.files();
    let n = d.remove_files();
    println!(
        "domain `{prefix}`: cleaned {} dead node(s), removed {n} of {} file(s)",
        dead.len(),
        files.len()
    );
    Ok(())
}
