//! The only module of `common` that touches iceoryx2: domains, nodes and typed ports.
//!
//! A [`Domain`] is an iceoryx2 prefix plus a private root directory; processes of different
//! domains never see each other, so two runs (or two tests) on one machine do not collide.
//! Ports are opened through a [`Topic`] contract, so every process uses the same QoS.
//! Each data topic is paired with an event service of the same name: [`Pub::publish`] sends
//! the sample and then notifies; a [`Sub`]'s listener can be attached to a WaitSet.
//!
//! A notify costs a system call only when the listener's previous notification was consumed
//! (iceoryx2 keeps a per-listener "notified" flag in shared memory and sends its datagram only
//! on the idle → notified edge). So a reader consumes its notifications only right before it
//! blocks ([`block_on`], [`handoff`]): while it finds its input by polling, its listener stays
//! "notified" and the writer's publish makes no system call; once it blocks, the next publish
//! wakes it.

use std::fmt::Debug;
use std::path::PathBuf;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::{Notifier, NotifierNotifyError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::clock::now_ns;
use polyknee_common::msg::HasHeader;
use polyknee_common::topics::Topic;

/// Environment variable that selects the domain (overrides the profile's `run.domain`).
pub const DOMAIN_ENV: &str = "POLYKNEE_DOMAIN";
/// Event id of "new data".
pub const EVENT_DATA: EventId = EventId::new(1);
/// Event id emitted when a publisher's process died and was cleaned up.
pub const EVENT_PUBLISHER_DEAD: EventId = EventId::new(14);
/// Event id emitted when a publisher was dropped normally.
pub const EVENT_PUBLISHER_GONE: EventId = EventId::new(13);

/// Errors of the IPC layer; each names the topic or domain and the likely fix.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The domain name is not usable as an iceoryx2 prefix.
    #[error(
        "domain `{0}` is not a valid iceoryx2 prefix; use 1–64 characters from [A-Za-z0-9_-] (set `run.domain` or {DOMAIN_ENV})"
    )]
    BadDomain(String),
    /// A second process tried to publish on a single-publisher topic.
    #[error(
        "topic `{topic}` already has its {max} publisher(s) in domain `{domain}`: another process is publishing it (one writer per topic; for motor commands: one commander only); stop it or use another domain"
    )]
    PublisherTaken {
        /// Topic name.
        topic: &'static str,
        /// Maximum publishers of the topic.
        max: usize,
        /// Domain prefix.
        domain: String,
    },
    /// Any other iceoryx2 failure.
    #[error("{what} `{topic}` in domain `{domain}`: {detail}")]
    Iceoryx {
        /// What was attempted.
        what: &'static str,
        /// Topic or node name.
        topic: String,
        /// Domain prefix.
        domain: String,
        /// iceoryx2's error.
        detail: String,
    },
}

/// Waits on `listener` for a notification for at most `timeout`, never longer: iceoryx2's
/// timed wait sets the socket's receive timeout in whole µs, where 0 means "until an event
/// comes", so a timeout under 1 µs only looks.
pub fn wait_event(listener: &Listener<ipc::Service>, timeout: std::time::Duration) {
    if timeout.as_micros() == 0 {
        let _ = listener.try_wait(|_| {});
    } else {
        let _ = listener.timed_wait(|_| {}, timeout);
    }
}

/// The directory under which every domain has its root (`$TMPDIR/polyknee-iox2`).
pub fn domains_root() -> PathBuf {
    std::env::temp_dir().join("polyknee-iox2")
}

/// The domains that have a root directory here (running, or left by a crashed run), sorted.
pub fn known_domains() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(domains_root())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| polyknee_common::topics::is_valid_domain(n))
        .collect();
    names.sort();
    names
}

/// An iceoryx2 domain: prefix + private root path.
#[derive(Debug, Clone)]
pub struct Domain {
    /// iceoryx2 configuration used by every node of this domain.
    pub config: Config,
    /// The prefix (domain name).
    pub prefix: String,
    root: String,
}

impl Domain {
    /// A domain named `prefix`; its files live in `/dev/shm/<prefix>*` and
    /// `$TMPDIR/polyknee-iox2/<prefix>/`.
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        if !polyknee_common::topics::is_valid_domain(prefix) {
            return Err(IpcError::BadDomain(prefix.to_string()));
        }
        let root = format!("{}/{prefix}/", domains_root().display());
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|_| IpcError::BadDomain(prefix.into()))?;
        let path = Path::new(root.as_bytes()).map_err(|_| IpcError::BadDomain(prefix.into()))?;
        config.global.set_root_path(&path);
        Ok(Self {
            config,
            prefix: prefix.to_string(),
            root,
        })
    }

    /// The domain from `POLYKNEE_DOMAIN` if set, else `default_prefix` (the profile's).
    pub fn from_env_or(default_prefix: &str) -> Result<Self, IpcError> {
        match std::env::var(DOMAIN_ENV) {
            Ok(p) if !p.is_empty() => Self::new(&p),
            _ => Self::new(default_prefix),
        }
    }

    pub(crate) fn err(&self, what: &'static str, topic: &str, e: impl Debug) -> IpcError {
        IpcError::Iceoryx {
            what,
            topic: topic.to_string(),
            domain: self.prefix.clone(),
            detail: format!("{e:?}"),
        }
    }

    /// The domain's prefix (its name).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Creates a node named `name` (shown by the supervisor and in dead-node reports).
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, IpcError> {
        let node_name: NodeName = name
            .try_into()
            .map_err(|e| self.err("node name", name, e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| self.err("create node", name, e))
    }

    fn open<T: Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
    ) -> Result<Ports<T>, IpcError> {
        let name: ServiceName = topic
            .name
            .try_into()
            .map_err(|e| self.err("service name", topic.name, e))?;
        let data = node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(topic.history)
            .subscriber_max_buffer_size(topic.max_buffer)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .max_publishers(topic.max_publishers)
            .max_subscribers(topic.max_subscribers)
            .max_nodes(16)
            .open_or_create()
            .map_err(|e| self.err("open topic", topic.name, e))?;
        let event = node
            .service_builder(&name)
            .event()
            .max_notifiers(topic.max_publishers)
            .max_listeners(topic.max_subscribers + 2)
            .max_nodes(16)
            .event_id_max_value(15)
            .notifier_dead_event(EVENT_PUBLISHER_DEAD)
            .notifier_dropped_event(EVENT_PUBLISHER_GONE)
            .open_or_create()
            .map_err(|e| self.err("open event", topic.name, e))?;
        Ok(Ports { data, event })
    }

    /// Opens `topic` for publishing. Fails with [`IpcError::PublisherTaken`] when the topic
    /// already has all its publishers (e.g. a second controller).
    pub fn publisher<T: Debug + ZeroCopySend + Copy + HasHeader + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
    ) -> Result<Pub<T>, IpcError> {
        let ports = self.open(node, topic)?;
        let publisher = ports.data.publisher_builder().create().map_err(|e| {
            if matches!(
                e,
                iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers
            ) {
                IpcError::PublisherTaken {
                    topic: topic.name,
                    max: topic.max_publishers,
                    domain: self.prefix.clone(),
                }
            } else {
                self.err("create publisher", topic.name, e)
            }
        })?;
        let notifier = ports
            .event
            .notifier_builder()
            .default_event_id(EVENT_DATA)
            .create()
            .map_err(|e| {
                if matches!(
                    e,
                    iceoryx2::port::notifier::NotifierCreateError::ExceedsMaxSupportedNotifiers
                ) {
                    IpcError::PublisherTaken {
                        topic: topic.name,
                        max: topic.max_publishers,
                        domain: self.prefix.clone(),
                    }
                } else {
                    self.err("create notifier", topic.name, e)
                }
            })?;
        Ok(Pub {
            topic: topic.name,
            publisher,
            notifier,
            seq: 0,
            _ports: ports,
        })
    }

    /// Opens `topic` for receiving with a queue of `buffer` samples (newest wins on overflow).
    pub fn subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
        buffer: usize,
    ) -> Result<Sub<T>, IpcError> {
        let ports = self.open(node, topic)?;
        let subscriber = ports
            .data
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, topic.max_buffer))
            .create()
            .map_err(|e| self.err("create subscriber", topic.name, e))?;
        let listener = ports
            .event
            .listener_builder()
            .create()
            .map_err(|e| self.err("create listener", topic.name, e))?;
        Ok(Sub {
            topic: topic.name,
            subscriber,
            listener,
            _ports: ports,
        })
    }

    /// Number of publishers currently registered on `topic` (dead ones count until cleanup).
    pub fn publisher_count<T: Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        topic: &Topic<T>,
    ) -> Result<usize, IpcError> {
        let ports = self.open(node, topic)?;
        Ok(ports.data.dynamic_config().number_of_publishers())
    }

    /// Files of this domain in `/dev/shm` and under its root directory.
    pub fn files(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    out.push(e.path());
                }
            }
        }
        fn walk(dir: &std::path::Path, out: &mut Vec<PathBuf>) {
            if let Ok(rd) = std::fs::read_dir(dir) {
                for e in rd.flatten() {
                    let p = e.path();
                    if p.is_dir() {
                        walk(&p, out);
                    } else {
                        out.push(p);
                    }
                }
            }
        }
        walk(std::path::Path::new(&self.root), &mut out);
        out
    }

    /// Removes every file of this domain. Only call it when no process of the domain is alive.
    /// Returns the number of files removed.
    pub fn remove_files(&self) -> usize {
        let files = self.files();
        let mut n = 0;
        for f in &files {
            if std::fs::remove_file(f).is_ok() {
                n += 1;
            }
        }
        let _ = std::fs::remove_dir_all(&self.root);
        n
    }

    /// The live nodes of this domain as (iceoryx2 node id, node name), in listing order.
    pub fn live_nodes(&self) -> Vec<(String, String)> {
        use iceoryx2::node::NodeView;
        let mut out = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(v) = state {
                let name = v
                    .details()
                    .as_ref()
                    .map(|d| d.name().to_string())
                    .unwrap_or_else(|| "unnamed".into());
                out.push((v.id().to_string(), name));
            }
            CallbackProgression::Continue
        });
        out
    }

    /// Removes the resources of dead nodes of this domain; returns the names of the nodes cleaned.
    pub fn cleanup_dead_nodes(&self) -> Vec<String> {
        use iceoryx2::node::NodeView;
        let mut cleaned = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                let who = view
                    .details()
                    .as_ref()
                    .map(|d| d.name().to_string())
                    .unwrap_or_else(|| "unnamed".into());
                if view.try_remove_stale_resources().is_ok() {
                    cleaned.push(who);
                }
            }
            CallbackProgression::Continue
        });
        cleaned
    }
}

struct Ports<T: Debug + ZeroCopySend + 'static> {
    data: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    event: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

/// A typed publisher plus its wake-up notifier.
pub struct Pub<T: Debug + ZeroCopySend + 'static> {
    topic: &'static str,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    seq: u64,
    _ports: Ports<T>,
}

impl<T: Debug + ZeroCopySend + Copy + HasHeader + 'static> Pub<T> {
    /// Stamps the header (sequence, monotonic time; `tick` as given), sends, then notifies.
    pub fn publish(&mut self, mut value: T) -> Result<(), IpcError> {
        let h = value.header_mut();
        h.seq = self.seq;
        h.stamp_ns = now_ns();
        self.seq += 1;
        self.publisher
            .send_copy(value)
            .map_err(|e| ipc_err("send", self.topic, e))?;
        match self.notifier.notify() {
            Ok(_) | Err(NotifierNotifyError::MissedDeadline) => Ok(()),
            Err(e) => Err(ipc_err("notify", self.topic, e)),
        }
    }

    /// Delivers history to late subscribers without sending.
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        self.seq
    }
}

/// A typed subscriber plus its listener.
pub struct Sub<T: Debug + ZeroCopySend + 'static> {
    topic: &'static str,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    _ports: Ports<T>,
}

/// What a subscriber's listener reported.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// New data was announced.
    pub data: bool,
    /// The publisher's process died and was cleaned up.
    pub publisher_dead: bool,
    /// The publisher went away normally.
    pub publisher_gone: bool,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sub<T> {
    /// The listener, to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Consumes pending notifications (must be called after every wake-up).
    pub fn consume_events(&self) -> Wake {
        let mut w = Wake::default();
        let _ = self.listener.try_wait(|a| {
            let id = a.id;
            if id == EVENT_PUBLISHER_DEAD {
                w.publisher_dead = true;
            } else if id == EVENT_PUBLISHER_GONE {
                w.publisher_gone = true;
            } else {
                w.data = true;
            }
        });
        w
    }

    /// Blocks until a notification arrives or `timeout` passes (and consumes it).
    pub fn wait_timeout(&self, timeout: std::time::Duration) {
        wait_event(&self.listener, timeout);
    }

    /// Takes every queued sample, oldest first.
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(s) = self
            .subscriber
            .receive()
            .map_err(|e| ipc_err("receive", self.topic, e))?
        {
            f(*s.payload());
            n += 1;
        }
        Ok(n)
    }

    /// Like [`Sub::drain`], and records each sample's age and arrival in `clock`.
    pub fn drain_timed(
        &self,
        clock: &mut polyknee_common::timing::InputClock,
        mut f: impl FnMut(T),
    ) -> Result<usize, IpcError>
    where
        T: HasHeader,
    {
        self.drain(|s| {
            clock.on_sample(s.header().stamp_ns, crate::clock::now_ns());
            f(s)
        })
    }

    /// Whether a sample is queued (nothing is taken; an error counts as "no").
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// Takes every queued sample and returns the newest.
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut last = None;
        self.drain(|s| last = Some(s))?;
        Ok(last)
    }

    /// Topic name.
    pub fn topic(&self) -> &'static str {
        self.topic
    }
}

fn ipc_err(what: &'static str, topic: &str, e: impl Debug) -> IpcError {
    IpcError::Iceoryx {
        what,
        topic: topic.to_string(),
        domain: String::new(),
        detail: format!("{e:?}"),
    }
}

/// Quiets iceoryx2's own log (routed into `tracing`) to warnings and above.
pub fn init_iceoryx_logging() {
    set_log_level(LogLevel::Warn);
}

/// A WaitSet that leaves signals to [`crate::signals`].
pub fn waitset() -> Result<WaitSet<ipc::Service>, IpcError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ipc_err("create waitset", "-", e))
}

/// Attaches every listener of `listeners` to `ws`; the guards keep them attached (the loops'
/// one way to build their waitset).
pub fn attach_all<'ws, 'l>(
    ws: &'ws WaitSet<ipc::Service>,
    listeners: &[&'l Listener<ipc::Service>],
) -> Result<Vec<iceoryx2::waitset::WaitSetGuard<'ws, 'l, ipc::Service>>, IpcError> {
    listeners
        .iter()
        .map(|l| {
            ws.attach_notification(*l)
                .map_err(|e| ipc_err("attach to the waitset", "-", e))
        })
        .collect()
}

/// A listener of a port in a polyknee domain (what a waitset attaches).
pub type PortListener = Listener<ipc::Service>;

/// An input a loop waits on: a queue in shared memory plus the listener that announces it.
pub trait Awaited {
    /// Whether a sample is queued (a shared-memory check, no system call).
    fn ready(&self) -> bool;
    /// Consumes the listener's pending notifications, so that the next publish wakes it.
    fn rearm(&self);
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Awaited for Sub<T> {
    fn ready(&self) -> bool {
        self.has_samples()
    }
    fn rearm(&self) {
        self.consume_events();
    }
}

impl<A: Awaited + ?Sized> Awaited for std::rc::Rc<A> {
    fn ready(&self) -> bool {
        (**self).ready()
    }
    fn rearm(&self) {
        (**self).rearm()
    }
}

/// Blocks on `ws` until one of `inputs` (whose listeners are attached to it) has a sample, or
/// `timeout` passes: consumes their notifications first and looks once more, so that a sample
/// published in between is not slept through. Returns `false` when the process was asked to
/// stop.
pub fn block_on(
    ws: &WaitSet<ipc::Service>,
    inputs: &[&dyn Awaited],
    timeout: std::time::Duration,
) -> Result<bool, IpcError> {
    for i in inputs {
        i.rearm();
    }
    if inputs.iter().any(|i| i.ready()) {
        return Ok(!crate::signals::stop_requested());
    }
    wait(ws, timeout)
}

/// A lockstep hand-off: polls `inputs` for up to `spin` (yielding the CPU between looks, so
/// that the stage it waits for can run on it), then [`block_on`]. While the input comes within
/// `spin`, neither side makes a system call for the hand-off. Returns `false` when the process
/// was asked to stop.
pub fn handoff(
    ws: &WaitSet<ipc::Service>,
    inputs: &[&dyn Awaited],
    spin: std::time::Duration,
    timeout: std::time::Duration,
) -> Result<bool, IpcError> {
    if !spin.is_zero() {
        let end = now_ns().saturating_add(spin.as_nanos().min(u64::MAX.into()) as u64);
        loop {
            if inputs.iter().any(|i| i.ready()) {
                return Ok(!crate::signals::stop_requested());
            }
            if crate::signals::stop_requested() {
                return Ok(false);
            }
            if now_ns() >= end {
                break;
            }
            std::thread::yield_now();
        }
    }
    block_on(ws, inputs, timeout)
}

/// Waits until a listener attached to `ws` fires or `timeout` passes. Returns `false` when
/// the process was asked to stop (SIGINT/SIGTERM).
pub fn wait(ws: &WaitSet<ipc::Service>, timeout: std::time::Duration) -> Result<bool, IpcError> {
    if crate::signals::stop_requested() {
        return Ok(false);
    }
    ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
        .map_err(|e| ipc_err("wait", "-", e))?;
    Ok(!crate::signals::stop_requested())
}

#[cfg(test)]
#[path = "ipc_tests.rs"]
mod tests;
