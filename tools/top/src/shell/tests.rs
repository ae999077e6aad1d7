//! The shell against a hand-made graph: one thread publishing encoder samples, heartbeats and
//! run control in a domain of its own.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use polyknee_common::msg::service_state;
use polyknee_common::msg::{EncoderSample, Health, RunControl, ServiceId, run_command};

use super::*;

/// Keeps every frame; quits after `want`.
struct Collect {
    frames: Vec<Snapshot>,
    want: usize,
}

impl View for Collect {
    fn frame(&mut self, snap: &Snapshot) -> Result<Flow, TopError> {
        self.frames.push(snap.clone());
        Ok(if self.frames.len() >= self.want {
            Flow::Quit
        } else {
            Flow::Continue
        })
    }
    fn keys(&mut self) -> Result<Flow, TopError> {
        Ok(Flow::Continue)
    }
}

fn domain(tag: &str) -> Domain {
    let prefix = format!("pktop-{tag}-{}", std::process::id());
    match Domain::new(&prefix) {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    }
}

fn fake_graph(domain: Domain, stop: Arc<AtomicBool>) -> Result<(), IpcError> {
    let node = domain.node("fake-graph")?;
    let mut enc = domain.publisher(&node, &topics::ENCODER)?;
    let mut health = domain.publisher(&node, &topics::HEALTH)?;
    let mut run = domain.publisher(&node, &topics::RUN_CONTROL)?;
    let mut k = 0u64;
    while !stop.load(Ordering::SeqCst) {
        enc.publish(EncoderSample::default())?;
        if k.is_multiple_of(25) {
            health.publish(Health {
                service: ServiceId::Encoder as u32,
                state: service_state::RUNNING,
                pid: 4242,
                published: k,
                ..Health::default()
            })?;
            run.publish(RunControl {
                command: run_command::START,
                armed: 1,
                ..RunControl::default()
            })?;
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

#[test]
fn an_empty_domain_gives_a_no_data_frame_and_leaves_no_files() {
    let d = domain("empty");
    let mut view = Collect {
        frames: Vec::new(),
        want: 1,
    };
    let r = watch(&d, Duration::from_millis(100), &mut view, true);
    assert!(r.is_ok(), "{r:?}");
    assert_eq!(view.frames.len(), 1);
    let f = &view.frames[0];
    assert!(f.note.contains("no graph"), "{}", f.note);
    assert!(f.services.is_empty() && f.graph.is_none());
    assert!(f.topics.iter().all(|t| t.samples == 0));
    assert_eq!(
        d.files(),
        Vec::<std::path::PathBuf>::new(),
        "the observer created nothing"
    );
    d.remove_files();
}

#[test]
fn attaches_to_a_live_graph_counts_its_samples_and_detaches() {
    let d = domain("live");
    let stop = Arc::new(AtomicBool::new(false));
    let graph = {
        let (d, stop) = (d.clone(), stop.clone());
        std::thread::spawn(move || fake_graph(d, stop))
    };
    // a guard against a hang, not a timing assertion
    let t0 = Instant::now();
    while graph_nodes(&d).is_empty() && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut view = Collect {
        frames: Vec::new(),
        want: 2,
    };
    let r = watch(&d, Duration::from_millis(300), &mut view, true);
    let names = d
        .live_nodes()
        .into_iter()
        .map(|(_, n)| n)
        .collect::<Vec<_>>()
        .join(", ");
    stop.store(true, Ordering::SeqCst);
    let published = graph.join();
    assert!(matches!(published, Ok(Ok(()))), "fake graph: {published:?}");
    assert!(r.is_ok(), "{r:?}");
    assert!(
        !names.contains(NODE_NAME),
        "observer detached on quit: {names}"
    );

    let last = &view.frames[1];
    assert!(
        last.note.starts_with("attached; 1 node(s): fake-graph"),
        "{}",
        last.note
    );
    let enc = &last.topics[0];
    assert_eq!(enc.topic, topics::ENCODER.name);
    assert!(enc.samples > 0 && enc.rate_hz > 0.0, "{enc:?}");
    assert!(enc.latency_p50_us.is_some() && enc.age_ms.is_some());
    assert!(last.topics[1..].iter().all(|t| t.samples == 0));
    assert_eq!(last.services.len(), 1);
    let s = &last.services[0];
    assert_eq!((s.name.as_str(), s.pid, s.restarts), ("encoder", 4242, 0));
    assert_eq!(
        last.graph.map(|g| (g.command, g.armed)),
        Some((run_command::START, true))
    );

    // the graph is gone: the next look finds an empty domain
    let mut view = Collect {
        frames: Vec::new(),
        want: 1,
    };
    let r = watch(&d, Duration::from_millis(100), &mut view, true);
    assert!(r.is_ok(), "{r:?}");
    assert!(
        view.frames[0].note.contains("no graph"),
        "{}",
        view.frames[0].note
    );
    d.cleanup_dead_nodes();
    d.remove_files();
}
