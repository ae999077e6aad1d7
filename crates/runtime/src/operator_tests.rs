//! The acknowledged exchange in one process: a server thread answering as the supervisor's
//! pass does, the asker's answers, a held stop's final answer, and waits that never hang.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};

use super::*;
use polyknee_common::msg::operator_command;

/// A domain of its own per test, its files removed on drop.
struct TestDomain(Domain);

impl TestDomain {
    fn new(tag: &str) -> Self {
        let prefix = format!("pkop-{tag}-{}", std::process::id());
        Self(Domain::new(&prefix).unwrap_or_else(|e| panic!("{e}")))
    }
}

impl Drop for TestDomain {
    fn drop(&mut self) {
        self.0.remove_files();
    }
}

/// Runs `f` on a thread and fails the test if it has not returned within `limit` (a wait
/// that blocks forever would otherwise hang the test run).
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit)
        .unwrap_or_else(|_| panic!("did not return within {limit:?}"))
}

#[test]
fn waits_shorter_than_a_microsecond_return_instead_of_blocking() {
    let d = TestDomain::new("wait");
    let domain = d.0.clone();
    within(Duration::from_secs(20), move || {
        let node = domain
            .node("polyknee-supervisor")
            .unwrap_or_else(|e| panic!("{e}"));
        let server = OperatorServer::open(&domain, &node).unwrap_or_else(|e| panic!("{e}"));
        for t in [
            Duration::ZERO,
            Duration::from_nanos(500),
            Duration::from_micros(3),
        ] {
            server.wait(t);
        }
    });
}

#[test]
fn answers_reach_the_asker_and_a_held_stop_gets_its_final_answer() {
    let d = TestDomain::new("ask");
    let domain = d.0.clone();
    let up = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let (up2, done2, dom2) = (Arc::clone(&up), Arc::clone(&done), domain.clone());
    let server = std::thread::spawn(move || {
        let node = dom2
            .node("polyknee-supervisor")
            .unwrap_or_else(|e| panic!("{e}"));
        let mut server = OperatorServer::open(&dom2, &node).unwrap_or_else(|e| panic!("{e}"));
        up2.store(true, Ordering::SeqCst);
        let mut stops = 0;
        while !done2.load(Ordering::SeqCst) {
            server.wait(Duration::from_millis(20));
            server.serve(|r| match r.command {
                operator_command::ARM => {
                    Answer::Final(OperatorReply::new(operator_outcome::DONE, "armed"))
                }
                operator_command::STOP => {
                    stops += 1;
                    Answer::Hold(OperatorReply::new(operator_outcome::ACCEPTED, "stopping"))
                }
                _ => Answer::Final(OperatorReply::new(operator_outcome::REFUSED, "no")),
            });
            if stops > 0 {
                server.finish();
                stops = 0;
            }
        }
    });
    while !up.load(Ordering::SeqCst) {
        std::thread::yield_now();
    }
    let node = domain
        .node("polyknee-arm")
        .unwrap_or_else(|e| panic!("{e}"));
    let req = |command| OperatorRequest { command, pid: 1 };
    let s = Duration::from_secs(10);
    let mut seen = Vec::new();
    let r = ask(&domain, &node, req(operator_command::ARM), s, s, |r| {
        seen.push(r.text().to_string())
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((r.outcome, r.text()), (operator_outcome::DONE, "armed"));
    let r = ask(&domain, &node, req(operator_command::DISARM), s, s, |_| {})
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.outcome, operator_outcome::REFUSED);
    let r = ask(&domain, &node, req(operator_command::STOP), s, s, |r| {
        seen.push(r.text().to_string())
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.outcome, operator_outcome::DONE);
    assert!(r.text().starts_with("stopped after "), "{}", r.text());
    assert_eq!(seen[..2], ["armed".to_string(), "stopping".to_string()]);
    done.store(true, Ordering::SeqCst);
    server.join().unwrap_or_else(|_| panic!("server thread"));
    // nobody serves any more: the asker says so at once
    let e =
        ask(&domain, &node, req(operator_command::ARM), s, s, |_| {}).expect_err("no supervisor");
    assert!(matches!(e, AskError::NoSupervisor { .. }), "{e}");
}
