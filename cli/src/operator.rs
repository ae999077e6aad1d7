//! `polyknee arm`, `disarm`, `stop` and `clean`: the operator's commands to a running graph.

use std::time::Duration;

use polyknee_common::msg::{OperatorRequest, operator_command, operator_outcome};
use polyknee_runtime::ipc::Domain;
use polyknee_runtime::operator;

use crate::error::CliError;

/// The domain named on the command line, else POLYKNEE_DOMAIN, else the default profile's.
pub fn domain_name(domain: Option<String>) -> String {
    match domain {
        Some(d) => d,
        None => std::env::var(polyknee_runtime::ipc::DOMAIN_ENV)
            .unwrap_or_else(|_| polyknee_common::profile::RunConfig::default().domain),
    }
}

/// How long the supervisor has to give its first answer (it answers within one pass).
const FIRST_ANSWER: Duration = Duration::from_secs(3);
/// How long a stop may take from `accepted` to `stopped` (the stop sequence's bound, and more).
const STOP_ANSWER: Duration = Duration::from_secs(30);

/// Asks the supervisor of `domain` for `command`; prints every answer; a refusal is
/// [`CliError::Refused`] (exit 1).
fn ask(domain: Option<String>, command: u32, label: &str) -> Result<(), CliError> {
    let prefix = domain_name(domain);
    polyknee_runtime::ipc::init_iceoryx_logging();
    let d = Domain::new(&prefix)?;
    if !polyknee_runtime::ipc::known_domains().contains(&prefix) {
        // nothing ever ran there: say so without creating the domain by asking
        return Err(CliError::tool(operator::AskError::NoSupervisor {
            domain: prefix,
            service: polyknee_common::topics::OPERATOR_SERVICE,
        }));
    }
    let node = d.node(&format!("polyknee-{label}"))?;
    let request = OperatorRequest {
        command,
        pid: std::process::id(),
    };
    let mut first = true;
    let reply = operator::ask(&d, &node, request, FIRST_ANSWER, STOP_ANSWER, |r| {
        if r.outcome == operator_outcome::ACCEPTED {
            println!("domain `{prefix}`: {label} requested: {}", r.text());
        } else if r.outcome == operator_outcome::DONE {
            let what = if command == operator_command::STOP && !first {
                "the run has ended: "
            } else {
                ""
            };
            println!("domain `{prefix}`: {what}{}", r.text());
        }
        first = false;
    })
    .map_err(CliError::tool)?;
    if reply.outcome == operator_outcome::REFUSED {
        return Err(CliError::Refused(format!(
            "domain `{prefix}`: {label} refused: {}",
            reply.text()
        )));
    }
    Ok(())
}

/// `polyknee arm` (true) / `polyknee disarm` (false): the supervisor's answer, or its refusal.
pub fn cmd_arm(domain: Option<String>, arm: bool) -> Result<(), CliError> {
    if arm {
        ask(domain, operator_command::ARM, "arm")
    } else {
        ask(domain, operator_command::DISARM, "disarm")
    }
}

/// `polyknee stop`: accepted at once, then `stopped after N s` when the run has ended.
pub fn cmd_stop(domain: Option<String>) -> Result<(), CliError> {
    ask(domain, operator_command::STOP, "stop")
}

/// `polyknee clean`: the shared memory and files a crashed run left in a domain.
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

/// `polyknee domains`: every domain with a root here, and its live nodes (a running graph
/// has `polyknee-supervisor` among them).
pub fn cmd_domains() -> Result<(), CliError> {
    polyknee_runtime::ipc::init_iceoryx_logging();
    let names = polyknee_runtime::ipc::known_domains();
    if names.is_empty() {
        println!(
            "no domains under {}",
            polyknee_runtime::ipc::domains_root().display()
        );
    }
    for name in names {
        let d = Domain::new(&name)?;
        let nodes: Vec<String> = d.live_nodes().into_iter().map(|(_, n)| n).collect();
        if nodes.is_empty() {
            println!(
                "{name:<24} no live processes (`polyknee clean --domain {name}` removes what is left)"
            );
        } else {
            println!("{name:<24} {}", nodes.join(", "));
        }
    }
    Ok(())
}
