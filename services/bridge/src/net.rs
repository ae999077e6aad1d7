//! The network side: a thread of its own with a tokio runtime, the Foxglove WebSocket server and
//! the Zenoh session. It takes samples from the [`Shared`] queue (the iceoryx2 side never waits
//! for it) and hands the operator's stops back over a channel.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, mpsc};
use std::time::Duration;

use foxglove::{PartialMetadata, RawChannel, Schema};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use crate::core::{DropOldest, Inbound, InboundCore, Keys, Source, StopRequest};
use crate::handshake;
use crate::sample::{self, ChannelSpec, Sample};

/// Why the network side could not start.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The runtime or its thread.
    #[error("bridge: cannot start the network thread: {0}")]
    Runtime(#[from] std::io::Error),
    /// The Foxglove server.
    #[error("bridge: Foxglove WebSocket server on `{addr}` (bridge.foxglove_addr): {reason}")]
    Foxglove {
        /// The address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// The Zenoh configuration file.
    #[error(
        "bridge: Zenoh configuration `{}` (bridge.zenoh_config): {reason}",
        path.display()
    )]
    ZenohConfig {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The Zenoh session.
    #[error(
        "bridge: Zenoh session (listen {listen:?}, connect {connect:?}; bridge.zenoh_listen / bridge.zenoh_connect): {reason}"
    )]
    Zenoh {
        /// Endpoints listened on.
        listen: Vec<String>,
        /// Endpoints connected to.
        connect: Vec<String>,
        /// Why.
        reason: String,
    },
    /// The thread ended before it said whether it started.
    #[error("bridge: the network thread ended during its start")]
    Gone,
}

/// What the network side needs to know.
#[derive(Debug, Clone)]
pub struct NetConfig {
    /// Foxglove WebSocket server address (`host:port`), if on.
    pub foxglove: Option<String>,
    /// Zenoh, if on.
    pub zenoh: Option<ZenohSetup>,
    /// The domain's keys.
    pub keys: Keys,
    /// CLOCK_MONOTONIC → unix time, ns (the Foxglove log times are unix times).
    pub unix_offset_ns: i128,
}

/// The Zenoh session of the bridge.
#[derive(Debug, Clone)]
pub struct ZenohSetup {
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A Zenoh configuration file (TLS, access control), loaded first.
    pub config_file: Option<PathBuf>,
}

/// Between the iceoryx2 side and the network side.
pub struct Shared {
    queue: Mutex<DropOldest<Sample>>,
    wake: tokio::sync::Notify,
    closing: AtomicBool,
    forwarded: AtomicU64,
    inbound: Mutex<InboundCore>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shared {
    /// A queue of `cap` samples and the inbound decisions of `keys`.
    pub fn new(cap: usize, keys: &Keys) -> Self {
        Self {
            queue: Mutex::new(DropOldest::new(cap)),
            wake: tokio::sync::Notify::new(),
            closing: AtomicBool::new(false),
            forwarded: AtomicU64::new(0),
            inbound: Mutex::new(InboundCore::new(keys)),
        }
    }

    /// Queues `s` for the network (drops the oldest when full) and wakes the network side.
    pub fn push(&self, s: Sample) {
        lock(&self.queue).push(s);
        self.wake.notify_one();
    }

    /// Samples handed to the network so far.
    pub fn forwarded(&self) -> u64 {
        self.forwarded.load(Ordering::Relaxed)
    }

    /// Samples the queue dropped so far (the network side was behind).
    pub fn queue_dropped(&self) -> u64 {
        lock(&self.queue).dropped()
    }

    /// The inbound counters.
    pub fn inbound(&self) -> crate::core::InboundCounts {
        lock(&self.inbound).counts()
    }
}

/// What the network side opened.
#[derive(Debug, Clone, Default)]
pub struct NetReady {
    /// The Foxglove server's port (the configured one, or the one picked for port 0).
    pub foxglove_port: Option<u16>,
    /// This bridge's Zenoh id.
    pub zenoh_id: Option<String>,
}

/// The running network side.
pub struct Net {
    shared: Arc<Shared>,
    done: mpsc::Receiver<()>,
    /// What it opened.
    pub ready: NetReady,
}

impl Net {
    /// Starts the network thread; returns once the server and the session are open (or
    /// failed). Stops go to `stops`.
    pub fn start(
        cfg: NetConfig,
        shared: Arc<Shared>,
        stops: mpsc::Sender<StopRequest>,
    ) -> Result<Self, NetError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("bridge-net")
            .enable_all()
            .build()?;
        let (ready_tx, ready_rx) = mpsc::channel();
        let (done_tx, done) = mpsc::channel();
        let sh = shared.clone();
        std::thread::Builder::new()
            .name("bridge-net".into())
            .spawn(move || {
                rt.block_on(async move {
                    match Ends::open(&cfg, &sh, stops).await {
                        Ok(ends) => {
                            let _ = ready_tx.send(Ok(ends.ready()));
                            ends.forward(&sh, cfg.unix_offset_ns).await;
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                        }
                    }
                });
                let _ = done_tx.send(());
            })?;
        let ready = ready_rx.recv().map_err(|_| NetError::Gone)??;
        Ok(Self {
            shared,
            done,
            ready,
        })
    }

    /// Sends what is queued, closes the server and the session; waits at most `grace`.
    pub fn stop(self, grace: Duration) {
        self.shared.closing.store(true, Ordering::Relaxed);
        self.shared.wake.notify_one();
        if self.done.recv_timeout(grace).is_err() {
            tracing::warn!("bridge: the network side did not close within {grace:?}; leaving");
        }
    }
}

/// The open ends: the Foxglove channels and server, the Zenoh session.
struct Ends {
    foxglove: Option<Foxglove>,
    zenoh: Option<Zenoh>,
    /// Held while the network side runs: the iceoryx2 side takes a closed channel for the
    /// network side's end (also without Zenoh, where nothing else holds it).
    _stops: mpsc::Sender<StopRequest>,
}

struct Foxglove {
    /// The SDK's server holds its context weakly: without this one, no client would be given
    /// the channels (their advertisement goes through the context).
    _context: Arc<foxglove::Context>,
    channels: Vec<Arc<RawChannel>>,
    server: foxglove::WebSocketServerHandle,
    port: u16,
}

struct Zenoh {
    session: zenoh::Session,
    publishers: Vec<zenoh::pubsub::Publisher<'static>>,
    _inbound: zenoh::pubsub::Subscriber<()>,
}

impl Ends {
    async fn open(
        cfg: &NetConfig,
        shared: &Arc<Shared>,
        stops: mpsc::Sender<StopRequest>,
    ) -> Result<Self, NetError> {
        let specs = sample::channels();
        let foxglove = match &cfg.foxglove {
            Some(addr) => Some(Foxglove::open(addr, &specs).await?),
            None => None,
        };
        let zenoh = match &cfg.zenoh {
            Some(z) => {
                Some(Zenoh::open(z, &cfg.keys, &specs, shared.clone(), stops.clone()).await?)
            }
            None => None,
        };
        Ok(Self {
            foxglove,
            zenoh,
            _stops: stops,
        })
    }

    fn ready(&self) -> NetReady {
        NetReady {
            foxglove_port: self.foxglove.as_ref().map(|f| f.port),
            zenoh_id: self.zenoh.as_ref().map(|z| z.session.zid().to_string()),
        }
    }

    /// Sends every queued sample to each end, until closed.
    async fn forward(self, shared: &Shared, unix_offset_ns: i128) {
        let mut batch = Vec::new();
        let mut put_failed = false;
        loop {
            let _ = tokio::time::timeout(Duration::from_millis(100), shared.wake.notified()).await;
            lock(&shared.queue).take_all(&mut batch);
            for s in batch.drain(..) {
                let ch = s.channel();
                let json = s.json();
                if let Some(f) = &self.foxglove
                    && let Some(c) = f.channels.get(ch)
                    && c.has_sinks()
                {
                    let t = (i128::from(s.log_time_ns()) + unix_offset_ns).max(0) as u64;
                    c.log_with_meta(&json, PartialMetadata { log_time: Some(t) });
                }
                if let Some(z) = &self.zenoh
                    && let Some(p) = z.publishers.get(ch)
                    && let Err(e) = p.put(json).await
                    && !put_failed
                {
                    put_failed = true;
                    tracing::warn!("bridge: Zenoh put on `{}` failed: {e}", p.key_expr());
                }
                shared.forwarded.fetch_add(1, Ordering::Relaxed);
            }
            if shared.closing.load(Ordering::Relaxed) {
                break;
            }
        }
        if let Some(f) = self.foxglove {
            f.server.stop().wait().await;
        }
        if let Some(z) = self.zenoh
            && let Err(e) = z.session.close().await
        {
            tracing::warn!("bridge: closing the Zenoh session: {e}");
        }
    }
}

impl Foxglove {
    /// The channels of `specs` and the server. The SDK's server listens on a loopback port of
    /// its own; the configured address is the front door, which lets viewers that ask for the
    /// protocol's older name in ([`handshake`]).
    async fn open(addr: &str, specs: &[ChannelSpec]) -> Result<Self, NetError> {
        let err = |reason: String| NetError::Foxglove {
            addr: addr.to_string(),
            reason,
        };
        let ctx = foxglove::Context::new();
        let channels = specs
            .iter()
            .map(|c| {
                let mut b = ctx
                    .channel_builder(c.topic)
                    .message_encoding(sample::MESSAGE_ENCODING)
                    .schema(Schema::new(
                        c.schema_name,
                        sample::SCHEMA_ENCODING,
                        c.schema.clone(),
                    ));
                if !c.type_name.is_empty() {
                    b = b.add_metadata(polyknee_recording::schema::TYPE_NAME_KEY, c.type_name);
                }
                b.build_raw()
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| err(e.to_string()))?;
        let front = TcpListener::bind(addr)
            .await
            .map_err(|e| err(format!("cannot listen: {e}")))?;
        let port = front.local_addr().map_err(|e| err(e.to_string()))?.port();
        let server = ctx
            .websocket_server()
            .name("polyknee")
            .bind("127.0.0.1", 0)
            .message_backlog_size(256)
            .start()
            .await
            .map_err(|e| err(e.to_string()))?;
        tokio::spawn(front_door(front, server.port()));
        Ok(Self {
            _context: ctx,
            channels,
            server,
            port,
        })
    }
}

/// Accepts viewers on the configured address and splices each to the SDK's server.
async fn front_door(front: TcpListener, inner_port: u16) {
    loop {
        match front.accept().await {
            Ok((client, peer)) => {
                tokio::spawn(async move {
                    if let Err(e) = splice(client, inner_port).await {
                        tracing::debug!("bridge: viewer {peer}: {e}");
                    }
                });
            }
            Err(e) => {
                tracing::warn!("bridge: accepting a viewer: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

/// Reads an HTTP head (up to the blank line); returns it and what followed it.
async fn read_head(s: &mut TcpStream) -> std::io::Result<(Vec<u8>, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        if let Some(end) = handshake::head_end(&buf) {
            let rest = buf.split_off(end);
            return Ok((buf, rest));
        }
        if buf.len() > handshake::MAX_HEAD {
            return Err(std::io::Error::other("HTTP head too long"));
        }
        let n = s.read(&mut chunk).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

async fn splice(mut client: TcpStream, inner_port: u16) -> std::io::Result<()> {
    let _ = client.set_nodelay(true);
    let (head, rest) =
        tokio::time::timeout(Duration::from_secs(10), read_head(&mut client)).await??;
    let (request, legacy) = handshake::rewrite_request(&head);
    let mut server = TcpStream::connect(("127.0.0.1", inner_port)).await?;
    let _ = server.set_nodelay(true);
    server.write_all(&request).await?;
    server.write_all(&rest).await?;
    let (head, rest) = read_head(&mut server).await?;
    client
        .write_all(&handshake::rewrite_response(&head, legacy))
        .await?;
    client.write_all(&rest).await?;
    tokio::io::copy_bidirectional(&mut client, &mut server).await?;
    Ok(())
}

fn json5_list(v: &[String]) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "[]".into())
}

/// The Zenoh configuration of `z`: its file (TLS, access control) first, then peer mode, the
/// endpoints and no multicast scouting (peers meet at the endpoints given) on top.
pub fn zenoh_config(z: &ZenohSetup) -> Result<zenoh::Config, NetError> {
    let err = |reason: String| NetError::Zenoh {
        listen: z.listen.clone(),
        connect: z.connect.clone(),
        reason,
    };
    let mut config = match &z.config_file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| NetError::ZenohConfig {
            path: path.clone(),
            reason: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json5_list(&z.listen)),
        ("connect/endpoints", json5_list(&z.connect)),
        // peers find each other by the endpoints given, not by UDP multicast
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        config
            .insert_json5(key, &value)
            .map_err(|e| err(format!("{key} = {value}: {e}")))?;
    }
    Ok(config)
}

impl Zenoh {
    async fn open(
        z: &ZenohSetup,
        keys: &Keys,
        specs: &[ChannelSpec],
        shared: Arc<Shared>,
        stops: mpsc::Sender<StopRequest>,
    ) -> Result<Self, NetError> {
        let err = |reason: String| NetError::Zenoh {
            listen: z.listen.clone(),
            connect: z.connect.clone(),
            reason,
        };
        let config = zenoh_config(z)?;
        let session = zenoh::open(config).await.map_err(|e| err(e.to_string()))?;
        let mut publishers = Vec::with_capacity(specs.len());
        for c in specs {
            let p = session
                .declare_publisher(keys.topic(c.topic))
                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                .congestion_control(zenoh::qos::CongestionControl::Drop)
                .priority(zenoh::qos::Priority::DataLow)
                .allowed_destination(zenoh::sample::Locality::Remote)
                .await
                .map_err(|e| err(e.to_string()))?;
            publishers.push(p);
        }
        let stop_key = keys.stop();
        let inbound = session
            .declare_subscriber(keys.inbound())
            .allowed_origin(zenoh::sample::Locality::Remote)
            .callback(move |s| on_inbound(&shared, &stops, &stop_key, &s))
            .await
            .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            session,
            publishers,
            _inbound: inbound,
        })
    }
}

/// An inbound sample: the core decides; a stop goes to the iceoryx2 side at once.
fn on_inbound(
    shared: &Shared,
    stops: &mpsc::Sender<StopRequest>,
    stop_key: &str,
    s: &zenoh::sample::Sample,
) {
    let source = Source {
        attachment: s.attachment().map(|a| a.to_bytes().into_owned()),
        zenoh_id: s.timestamp().map(|t| t.get_id().to_string()),
    };
    let payload = s.payload().to_bytes();
    let decision = lock(&shared.inbound).on_sample(s.key_expr().as_str(), &payload, source);
    match decision {
        Inbound::Stop(req) => {
            if stops.send(req).is_err() {
                tracing::error!("bridge: a stop arrived but the iceoryx2 side is gone");
            }
        }
        Inbound::Dropped { key, count } => {
            // the first few, then every 100th: a flood does not flood the log
            if count <= 10 || count.is_multiple_of(100) {
                tracing::warn!(
                    "bridge: inbound sample on `{key}` dropped ({count} so far): the only key the bridge takes is `{stop_key}`"
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(file: Option<PathBuf>) -> ZenohSetup {
        ZenohSetup {
            listen: vec!["tls/0.0.0.0:7447".into()],
            connect: Vec::new(),
            config_file: file,
        }
    }

    #[test]
    fn the_lab_tls_and_access_control_file_loads_under_the_profiles_endpoints() {
        let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/zenoh-lab.json5");
        let c = zenoh_config(&setup(Some(file))).expect("the documented lab configuration");
        let json: String = format!("{c}").split_whitespace().collect();
        assert!(json.contains("\"enable_mtls\":true"), "{json}");
        assert!(json.contains("\"default_permission\":\"deny\""), "{json}");
        assert!(json.contains("tls/0.0.0.0:7447"), "{json}");
        assert!(json.contains("\"therapist-tablet\""), "{json}");
    }

    #[test]
    fn a_bad_configuration_file_names_the_key_and_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let bad = dir.path().join("bad.json5");
        std::fs::write(&bad, "{ access_control: { enabled: maybe } }").expect("write");
        let e = zenoh_config(&setup(Some(bad.clone()))).expect_err("a bad file");
        let msg = e.to_string();
        assert!(msg.contains("bridge.zenoh_config"), "{msg}");
        assert!(msg.contains(&bad.display().to_string()), "{msg}");
        let e = zenoh_config(&setup(Some(dir.path().join("missing.json5")))).expect_err("missing");
        assert!(e.to_string().contains("bridge.zenoh_config"), "{e}");
    }
}
