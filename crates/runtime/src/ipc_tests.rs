//! The wake-up contract of [`block_on`] and [`handoff`]: notifications are consumed only
//! before blocking, and no sample published around that moment is slept through.

use std::time::{Duration, Instant};

use super::*;
use polyknee_common::msg::EncoderSample;
use polyknee_common::topics;

/// A domain of its own per test (parallel tests never share shared memory), removed on drop.
struct TestDomain(Domain);

impl TestDomain {
    fn new(tag: &str) -> Self {
        let prefix = format!("pkipc-{tag}-{}", std::process::id());
        match Domain::new(&prefix) {
            Ok(d) => Self(d),
            Err(e) => panic!("{e}"),
        }
    }
}

impl Drop for TestDomain {
    fn drop(&mut self) {
        self.0.remove_files();
    }
}

fn ok<T, E: std::fmt::Display>(r: Result<T, E>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

fn sample(tick: u64) -> EncoderSample {
    let mut s = EncoderSample::default();
    s.header.tick = tick;
    s
}

#[test]
fn a_queued_sample_ends_the_handoff_at_once() {
    let d = TestDomain::new("queued");
    let node = ok(d.0.node("t"));
    let mut p = ok(d.0.publisher(&node, &topics::ENCODER));
    let sub =
        ok(d.0.subscriber(&node, &topics::ENCODER, topics::CONTROL_BUFFER));
    let ws = ok(waitset());
    let _g = ok(ws
        .attach_notification(sub.listener())
        .map_err(|e| format!("{e:?}")));
    ok(p.publish(sample(1)));
    assert!(ok(handoff(
        &ws,
        &[&sub],
        Duration::ZERO,
        Duration::from_secs(30)
    )));
    assert_eq!(ok(sub.latest()).map(|s| s.header.tick), Some(1));
}

#[test]
fn a_notification_left_by_polling_does_not_end_the_next_block_early() {
    let d = TestDomain::new("stale");
    let node = ok(d.0.node("t"));
    let mut p = ok(d.0.publisher(&node, &topics::ENCODER));
    let sub =
        ok(d.0.subscriber(&node, &topics::ENCODER, topics::CONTROL_BUFFER));
    let ws = ok(waitset());
    let _g = ok(ws
        .attach_notification(sub.listener())
        .map_err(|e| format!("{e:?}")));
    // the reader finds the sample by polling and leaves the notification pending
    ok(p.publish(sample(1)));
    assert!(sub.ready());
    assert_eq!(ok(sub.latest()).map(|s| s.header.tick), Some(1));
    // nothing new: the block must last its whole timeout, not return on the stale notification
    let timeout = Duration::from_millis(50);
    let t0 = Instant::now();
    assert!(ok(block_on(&ws, &[&sub], timeout)));
    assert!(t0.elapsed() >= timeout, "woke after {:?}", t0.elapsed());
    assert!(!sub.ready());
}

#[test]
fn a_sample_published_while_the_reader_blocks_wakes_it() {
    let d = TestDomain::new("wake");
    let domain = d.0.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let writer = std::thread::spawn(move || {
        let node = ok(domain.node("writer"));
        let mut p = ok(domain.publisher(&node, &topics::ENCODER));
        // publish once the reader is (about to be) blocked; a publish before its rearm is
        // found by block_on's look after the rearm, one after it by the wake-up
        let _ = ready_rx.recv();
        ok(p.publish(sample(7)));
        // keep the publisher (and its sample) alive until the reader took it
        let _ = ready_rx.recv();
    });
    let node = ok(d.0.node("reader"));
    let sub =
        ok(d.0.subscriber(&node, &topics::ENCODER, topics::CONTROL_BUFFER));
    let ws = ok(waitset());
    let _g = ok(ws
        .attach_notification(sub.listener())
        .map_err(|e| format!("{e:?}")));
    let timeout = Duration::from_secs(60);
    let t0 = Instant::now();
    let _ = ready_tx.send(());
    let mut got = None;
    // a wake-up may also come from the writer's port connecting: wait until the sample is there
    while got.is_none() && t0.elapsed() < timeout {
        assert!(ok(handoff(
            &ws,
            &[&sub],
            Duration::from_micros(50),
            timeout
        )));
        got = ok(sub.latest());
    }
    let _ = ready_tx.send(());
    assert_eq!(
        got.map(|s| s.header.tick),
        Some(7),
        "no sample within {timeout:?}"
    );
    let _ = writer.join();
}

/// The pure `TypeName` of every message equals the iceoryx2 type name the derive gives it
/// (recordings name their types with the first, shared memory checks the second).
#[test]
fn pure_type_names_agree_with_the_zero_copy_ones() {
    use iceoryx2::prelude::ZeroCopySend;
    use polyknee_common::msg::*;
    use polyknee_common::timing::InputHealth;
    fn same<T: ZeroCopySend + TypeName>() {
        // SAFETY: reading the name has no precondition.
        assert_eq!(unsafe { <T as ZeroCopySend>::type_name() }, T::TYPE_NAME);
    }
    same::<Header>();
    same::<EncoderSample>();
    same::<ReferenceSample>();
    same::<MotorCommand>();
    same::<MotorState>();
    same::<PlantState>();
    same::<ControllerStatus>();
    same::<Health>();
    same::<RunControl>();
    same::<ArmRequest>();
    same::<EventLog>();
    same::<OperatorRequest>();
    same::<OperatorReply>();
    same::<InputHealth>();
}
