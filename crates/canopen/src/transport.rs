//! The one small transport trait and the in-process implementations: [`MemoryBus`] (a
//! deterministic broadcast bus) and [`FaultyBus`] (seeded drops and bit flips around any
//! transport, after smoltcp's `FaultInjector`). The UDP transport is in
//! [`super::cannelloni`]; SocketCAN is in the motor service (`polyknee_motor::socketcan`).

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};

use super::frame::CanFrame;
use polyknee_validate::{ConfigError, check_range};

/// Why a transport could not send or receive. Messages name the interface and the fix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CanError {
    /// The transport cannot exist here (no AF_CAN, no such interface, port in use).
    #[error("{0}")]
    Unavailable(String),
    /// The transmit queue is full (SocketCAN ENOBUFS): the bus is congested, unpowered or
    /// nobody acknowledges.
    #[error(
        "{0}: transmit queue full (ENOBUFS); check the bus wiring, termination and that the drive is powered"
    )]
    Congested(String),
    /// The controller went bus-off.
    #[error("{0}: CAN controller is bus-off; check the wiring and bit rate")]
    BusOff(String),
    /// Any other I/O error, with context.
    #[error("{context}: {message}")]
    Io {
        /// What was being done, e.g. `cannelloni recv on 127.0.0.1:20000`.
        context: String,
        /// The OS error text.
        message: String,
    },
}

/// A CAN interface: send one frame, receive one frame without blocking. Implementations:
/// [`MemoryEndpoint`], [`FaultyBus`], `polyknee_transport::cannelloni::UdpCannelloni`, and the motor
/// service's `SocketCanTransport`.
pub trait CanTransport {
    /// Queues `frame` for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError>;
    /// The next received frame, `Ok(None)` when nothing is pending (never blocks).
    fn recv(&mut self) -> Result<Option<CanFrame>, CanError>;
}

impl<T: CanTransport + ?Sized> CanTransport for Box<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        (**self).send(frame)
    }
    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        (**self).recv()
    }
}

#[derive(Debug)]
struct BusInner {
    queues: BTreeMap<u64, VecDeque<CanFrame>>,
    next_endpoint: u64,
    capacity: usize,
    sent: u64,
    dropped: u64,
}

/// An in-process broadcast bus. A frame sent by one endpoint is queued, in send order, at every
/// other endpoint (and at the sender too if it was created with `loopback`). No sockets, no
/// threads, no clock: it is deterministic and runs under `cargo test`. A full receive queue
/// drops the new frame for that receiver (as a SocketCAN receive buffer does) and counts it.
/// The bus is `Clone` (shared handle) and `Send`, so endpoints may live on different threads.
#[derive(Debug, Clone)]
pub struct MemoryBus {
    inner: Arc<Mutex<BusInner>>,
}

/// One node's attachment to a [`MemoryBus`]; dropping it detaches it.
#[derive(Debug)]
pub struct MemoryEndpoint {
    inner: Arc<Mutex<BusInner>>,
    id: u64,
    loopback: bool,
}

fn lock(m: &Mutex<BusInner>) -> MutexGuard<'_, BusInner> {
    // a panic elsewhere cannot leave the queues inconsistent: every mutation is one call
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Default for MemoryBus {
    fn default() -> Self {
        Self::new()
    }
}

impl MemoryBus {
    /// A bus whose receive queues hold up to 4096 frames each.
    pub fn new() -> Self {
        Self::with_capacity(4096)
    }

    /// A bus whose receive queues hold up to `capacity` frames each (at least 1).
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            inner: Arc::new(Mutex::new(BusInner {
                queues: BTreeMap::new(),
                next_endpoint: 0,
                capacity: capacity.max(1),
                sent: 0,
                dropped: 0,
            })),
        }
    }

    /// Attaches a node that does not receive its own frames.
    pub fn endpoint(&self) -> MemoryEndpoint {
        self.attach(false)
    }

    /// Attaches a node that also receives its own frames (SocketCAN `recv_own_msgs`); a bus
    /// monitor is an endpoint that never sends.
    pub fn endpoint_with_loopback(&self) -> MemoryEndpoint {
        self.attach(true)
    }

    fn attach(&self, loopback: bool) -> MemoryEndpoint {
        let mut bus = lock(&self.inner);
        let id = bus.next_endpoint;
        bus.next_endpoint += 1;
        bus.queues.insert(id, VecDeque::new());
        MemoryEndpoint {
            inner: Arc::clone(&self.inner),
            id,
            loopback,
        }
    }

    /// Frames sent on the bus so far.
    pub fn frames_sent(&self) -> u64 {
        lock(&self.inner).sent
    }

    /// Deliveries dropped because a receive queue was full.
    pub fn frames_dropped(&self) -> u64 {
        lock(&self.inner).dropped
    }
}

impl MemoryEndpoint {
    /// Frames waiting at this endpoint.
    pub fn pending(&self) -> usize {
        lock(&self.inner)
            .queues
            .get(&self.id)
            .map_or(0, |q| q.len())
    }
}

impl Drop for MemoryEndpoint {
    fn drop(&mut self) {
        lock(&self.inner).queues.remove(&self.id);
    }
}

impl CanTransport for MemoryEndpoint {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let mut bus = lock(&self.inner);
        bus.sent += 1;
        let capacity = bus.capacity;
        let mut dropped = 0;
        for (&id, q) in bus.queues.iter_mut() {
            if id == self.id && !self.loopback {
                continue;
            }
            if q.len() >= capacity {
                dropped += 1;
            } else {
                q.push_back(*frame);
            }
        }
        bus.dropped += dropped;
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        Ok(lock(&self.inner)
            .queues
            .get_mut(&self.id)
            .and_then(|q| q.pop_front()))
    }
}

/// Fault injection settings for [`FaultyBus`] (section e.g. `motor.can.faults`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Seed of the pseudo-random generator (same seed, same faults).
    pub seed: u64,
    /// Probability that a sent frame is lost, 0..=1 (default 0).
    pub drop_tx_probability: f64,
    /// Probability that a received frame is lost, 0..=1 (default 0).
    pub drop_rx_probability: f64,
    /// Probability that a received frame has one data bit flipped, 0..=1 (default 0; a real
    /// bus's CRC catches this, so it tests the codecs' and state machines' robustness only).
    pub bit_flip_probability: f64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            drop_tx_probability: 0.0,
            drop_rx_probability: 0.0,
            bit_flip_probability: 0.0,
        }
    }
}

impl FaultConfig {
    /// Checks every probability is in 0..=1.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            prefix,
            "drop_tx_probability",
            self.drop_tx_probability,
            0.0,
            1.0,
            "",
        )?;
        check_range(
            prefix,
            "drop_rx_probability",
            self.drop_rx_probability,
            0.0,
            1.0,
            "",
        )?;
        check_range(
            prefix,
            "bit_flip_probability",
            self.bit_flip_probability,
            0.0,
            1.0,
            "",
        )
    }
}

/// What a [`FaultyBus`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultStats {
    /// Sent frames dropped.
    pub dropped_tx: u64,
    /// Received frames dropped.
    pub dropped_rx: u64,
    /// Received frames with a flipped bit.
    pub flipped: u64,
}

/// Wraps a transport and loses or corrupts frames with seeded, reproducible randomness
/// (SplitMix64). Probabilities outside 0..=1 or NaN act as 0 (validate the config first).
#[derive(Debug)]
pub struct FaultyBus<T> {
    inner: T,
    cfg: FaultConfig,
    state: u64,
    stats: FaultStats,
}

impl<T> FaultyBus<T> {
    /// Wraps `inner`.
    pub fn new(inner: T, cfg: &FaultConfig) -> Self {
        Self {
            inner,
            cfg: cfg.clone(),
            state: cfg.seed,
            stats: FaultStats::default(),
        }
    }

    /// What was dropped or corrupted so far.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// The wrapped transport.
    pub fn into_inner(self) -> T {
        self.inner
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn chance(&mut self, p: f64) -> bool {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        p.is_finite() && u < p
    }
}

impl<T: CanTransport> CanTransport for FaultyBus<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        if self.chance(self.cfg.drop_tx_probability) {
            self.stats.dropped_tx += 1;
            return Ok(());
        }
        self.inner.send(frame)
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        loop {
            let Some(frame) = self.inner.recv()? else {
                return Ok(None);
            };
            if self.chance(self.cfg.drop_rx_probability) {
                self.stats.dropped_rx += 1;
                continue;
            }
            if !frame.is_empty() && self.chance(self.cfg.bit_flip_probability) {
                let bit = (self.next_u64() % (8 * u64::from(frame.len()))) as usize;
                let mut data = frame.raw_data();
                data[bit / 8] ^= 1 << (bit % 8);
                self.stats.flipped += 1;
                return Ok(Some(CanFrame::from_parts(frame.id(), frame.len(), data)));
            }
            return Ok(Some(frame));
        }
    }
}
