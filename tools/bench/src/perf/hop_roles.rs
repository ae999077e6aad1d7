//! One hop, inside the two processes: ping sends an [`EncoderSample`], pong answers with a
//! [`MotorCommand`] of the same tick; ping records round trip / 2. Over our topic helpers, over
//! iceoryx2 used directly, or over a Unix stream socket; blocking or spinning on the input.

use std::fmt::Debug;
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::Duration;

use iceoryx2::prelude::*;
use polyknee_common::msg::{EncoderSample, HasHeader, MotorCommand};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self as pk_ipc, Domain, Pub, Sub};

use super::peer::{PeerResult, PeerSpec, Role, Transport, handshake};
use super::raw::{self, Iox, RawRx, RawTx};
use super::roles::{Meter, out_file};
use super::stats::write_samples;
use super::wire::{self, FrameReader, Pod};
use super::{PerfError, file_err};

/// Tick of the last message: the pong leaves.
const STOP_TICK: u64 = u64::MAX;
/// How long an answer may take before the bench gives up.
const PATIENCE: Duration = Duration::from_secs(5);

fn s(e: impl Debug) -> PerfError {
    PerfError::Ipc(format!("{e:?}"))
}

fn ipc(e: pk_ipc::IpcError) -> PerfError {
    PerfError::Ipc(e.to_string())
}

fn sock(source: std::io::Error) -> PerfError {
    PerfError::Io {
        what: "unix socket".into(),
        source,
    }
}

/// One side of the hop: sends `Tx`, receives `Rx`.
trait End<Tx, Rx> {
    fn send(&mut self, v: Tx) -> Result<(), PerfError>;
    /// The next message, or `None` after `PATIENCE` (or when the peer left).
    fn recv(&mut self) -> Result<Option<Rx>, PerfError>;
}

struct Ours<'a, Tx: Debug + ZeroCopySend + 'static, Rx: Debug + ZeroCopySend + 'static> {
    tx: Pub<Tx>,
    rx: &'a Sub<Rx>,
    ws: &'a WaitSet<ipc::Service>,
    spin: bool,
}

impl<Tx, Rx> End<Tx, Rx> for Ours<'_, Tx, Rx>
where
    Tx: Debug + ZeroCopySend + Copy + HasHeader + 'static,
    Rx: Debug + ZeroCopySend + Copy + 'static,
{
    fn send(&mut self, v: Tx) -> Result<(), PerfError> {
        self.tx.publish(v).map_err(ipc)?;
        // the notifications of what was received so far, after the answer is out
        self.rx.consume_events();
        Ok(())
    }
    fn recv(&mut self) -> Result<Option<Rx>, PerfError> {
        let end = now_ns() + PATIENCE.as_nanos() as u64;
        loop {
            if let Some(v) = self.rx.latest().map_err(ipc)? {
                return Ok(Some(v));
            }
            if now_ns() > end {
                return Ok(None);
            }
            if self.spin {
                std::hint::spin_loop();
            } else if !pk_ipc::wait(self.ws, PATIENCE).map_err(ipc)? {
                return Ok(None);
            } else {
                self.rx.consume_events();
            }
        }
    }
}

struct Raw<Tx: Debug + ZeroCopySend + 'static, Rx: Debug + ZeroCopySend + 'static> {
    tx: RawTx<Tx>,
    rx: RawRx<Rx>,
    spin: bool,
    _node: Node<Iox>,
}

impl<Tx, Rx> End<Tx, Rx> for Raw<Tx, Rx>
where
    Tx: Debug + ZeroCopySend + Copy + 'static,
    Rx: Debug + ZeroCopySend + Copy + 'static,
{
    fn send(&mut self, v: Tx) -> Result<(), PerfError> {
        self.tx.send(v)
    }
    fn recv(&mut self) -> Result<Option<Rx>, PerfError> {
        let end = now_ns() + PATIENCE.as_nanos() as u64;
        loop {
            if let Some(v) = self.rx.try_recv()? {
                return Ok(Some(v));
            }
            if now_ns() > end {
                return Ok(None);
            }
            if self.spin {
                std::hint::spin_loop();
            } else {
                self.rx.wait(PATIENCE)?;
            }
        }
    }
}

fn raw<Tx, Rx>(spec: &PeerSpec, tx_name: &str, rx_name: &str) -> Result<Raw<Tx, Rx>, PerfError>
where
    Tx: Debug + ZeroCopySend + Copy + 'static,
    Rx: Debug + ZeroCopySend + Copy + 'static,
{
    let node = raw::node(&spec.domain)?;
    Ok(Raw {
        tx: RawTx::open(&node, tx_name, !spec.spin)?,
        rx: RawRx::open(&node, rx_name)?,
        spin: spec.spin,
        _node: node,
    })
}

struct Uds {
    stream: UnixStream,
    reader: Option<FrameReader>,
}

impl<Tx: Pod, Rx: Pod> End<Tx, Rx> for Uds {
    fn send(&mut self, v: Tx) -> Result<(), PerfError> {
        wire::send(&self.stream, &v).map_err(sock)
    }
    fn recv(&mut self) -> Result<Option<Rx>, PerfError> {
        let Some(reader) = self.reader.as_mut() else {
            return wire::recv_blocking(&self.stream).map_err(sock);
        };
        let end = now_ns() + PATIENCE.as_nanos() as u64;
        loop {
            if let Some(v) = reader.try_recv(&self.stream).map_err(sock)? {
                return Ok(Some(v));
            }
            if reader.closed || now_ns() > end {
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }
}

fn uds(spec: &PeerSpec) -> Result<Uds, PerfError> {
    let path = spec.dir.join("hop.sock");
    let stream = if spec.role == Role::Pong {
        let l = UnixListener::bind(&path).map_err(file_err(&path))?;
        l.accept().map_err(sock)?.0
    } else {
        wire::connect(&path, Duration::from_secs(10))?
    };
    let reader = if spec.spin {
        Some(FrameReader::new(&stream).map_err(sock)?)
    } else {
        wire::set_timeout(&stream, PATIENCE).map_err(sock)?;
        None
    };
    Ok(Uds { stream, reader })
}

pub(crate) fn run(spec: &PeerSpec) -> Result<PeerResult, PerfError> {
    const PING: &str = "polyknee-bench/raw/ping";
    const PONG: &str = "polyknee-bench/raw/pong";
    let ours = |spec: &PeerSpec| -> Result<_, PerfError> {
        let domain = Domain::new(&spec.domain).map_err(ipc)?;
        let node = domain.node(&format!("bench-{:?}", spec.role).to_lowercase());
        Ok((domain, node.map_err(ipc)?))
    };
    match (spec.role, spec.transport) {
        (Role::Ping, Transport::Ours) => {
            let (d, n) = ours(spec)?;
            let tx = d.publisher(&n, &topics::ENCODER).map_err(ipc)?;
            let rx = d
                .subscriber(&n, &topics::MOTOR_COMMAND, topics::CONTROL_BUFFER)
                .map_err(ipc)?;
            let ws = pk_ipc::waitset().map_err(ipc)?;
            let _g = ws.attach_notification(rx.listener()).map_err(s)?;
            let (rx, ws) = (&rx, &ws);
            ping(
                spec,
                Ours {
                    tx,
                    rx,
                    ws,
                    spin: spec.spin,
                },
            )
        }
        (Role::Pong, Transport::Ours) => {
            let (d, n) = ours(spec)?;
            let tx = d.publisher(&n, &topics::MOTOR_COMMAND).map_err(ipc)?;
            let rx = d
                .subscriber(&n, &topics::ENCODER, topics::CONTROL_BUFFER)
                .map_err(ipc)?;
            let ws = pk_ipc::waitset().map_err(ipc)?;
            let _g = ws.attach_notification(rx.listener()).map_err(s)?;
            let (rx, ws) = (&rx, &ws);
            pong(Ours {
                tx,
                rx,
                ws,
                spin: spec.spin,
            })
        }
        (Role::Ping, Transport::Raw) => ping(spec, raw(spec, PING, PONG)?),
        (Role::Pong, Transport::Raw) => pong(raw(spec, PONG, PING)?),
        (Role::Ping, Transport::Uds) => ping(spec, uds(spec)?),
        (Role::Pong, Transport::Uds) => pong(uds(spec)?),
        (r, _) => Err(PerfError::Args(format!("role {r:?} is not a hop role"))),
    }
}

fn ping(
    spec: &PeerSpec,
    mut end: impl End<EncoderSample, MotorCommand>,
) -> Result<PeerResult, PerfError> {
    let total = spec.warmup + spec.count;
    let mut one_way = Vec::with_capacity(spec.count as usize);
    handshake()?;
    let meter = Meter::start();
    for i in 0..total {
        let mut v = EncoderSample::default();
        v.header.tick = i;
        let t0 = now_ns();
        end.send(v)?;
        loop {
            match end.recv()? {
                Some(c) if c.header.tick == i => break,
                Some(_) => {}
                None => {
                    return Err(PerfError::Protocol(format!(
                        "no answer to round trip {i} within {PATIENCE:?}"
                    )));
                }
            }
        }
        if i >= spec.warmup {
            one_way.push((now_ns() - t0) / 2);
        }
    }
    let mut r = meter.finish();
    let mut v = EncoderSample::default();
    v.header.tick = STOP_TICK;
    end.send(v)?;
    r.samples = one_way.len() as u64;
    write_samples(&out_file(spec, "latency"), &one_way)?;
    Ok(r)
}

fn pong(mut end: impl End<MotorCommand, EncoderSample>) -> Result<PeerResult, PerfError> {
    handshake()?;
    let meter = Meter::start();
    let mut n = 0;
    while let Some(v) = end.recv()? {
        if v.header.tick == STOP_TICK {
            break;
        }
        end.send(MotorCommand::hold(v.header.tick))?;
        n += 1;
    }
    let mut r = meter.finish();
    r.samples = n;
    Ok(r)
}
