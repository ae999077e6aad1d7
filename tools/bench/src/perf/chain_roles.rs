//! The chain's three roles inside their processes: encoder-like publisher (absolute clock),
//! controller-like relay, motor-like receiver; over our topics or over Unix sockets.
//!
//! The relay copies the low 32 bits of the encoder sample's publish stamp into the command's
//! `reserved` field, so the receiver gets receive time − encoder publish stamp from one sample
//! (exact while the chain takes less than 4.29 s) over both transports alike.

use std::os::unix::net::{UnixListener, UnixStream};
use std::time::Duration;

use polyknee_common::msg::{EncoderSample, Header, MotorCommand};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, Domain};
use polyknee_runtime::rt::{self, WaitStrategy, Waiter, tick_due_ns};

use super::PerfError;
use super::peer::{PeerResult, PeerSpec, Role, Transport, handshake};
use super::raw::{self, RawRx, RawTx};
use super::roles::{Meter, out_file};
use super::stats::write_samples;
use super::wire::{self, FrameReader};

/// How long one blocking wait lasts before the loop checks its end, ms.
const BLOCK_SLICE: Duration = Duration::from_millis(10);

fn s(e: impl std::fmt::Display) -> PerfError {
    PerfError::Ipc(e.to_string())
}

fn sock_err(source: std::io::Error) -> PerfError {
    PerfError::Io {
        what: "unix socket".into(),
        source,
    }
}

pub(crate) fn run(spec: &PeerSpec) -> Result<PeerResult, PerfError> {
    match spec.transport {
        Transport::Raw => run_raw(spec),
        Transport::Ours => run_ours(spec),
        Transport::Uds => run_uds(spec),
    }
}

/// The role over iceoryx2 used directly.
fn run_raw(spec: &PeerSpec) -> Result<PeerResult, PerfError> {
    let node = raw::node(&spec.domain)?;
    // the receivers poll: a notify only when they block
    let notify = spec.rt.strategy() == WaitStrategy::Block;
    match spec.role {
        Role::Encoder => {
            let tx = RawTx::open(&node, topics::ENCODER.name, notify)?;
            encoder(spec, |mut v| {
                v.header.stamp_ns = now_ns();
                tx.send(v)
            })
        }
        Role::Controller => {
            let rx = RawRx::<EncoderSample>::open(&node, topics::ENCODER.name)?;
            let tx = RawTx::open(&node, topics::MOTOR_COMMAND.name, notify)?;
            let mut input = || rx.try_recv().ok().flatten();
            let block = |t| rx.wait(t).map(|_| true);
            relay(spec, &mut input, block, |v| {
                let mut c = relay_command(&v);
                c.header.stamp_ns = now_ns();
                tx.send(c)
            })
        }
        _ => {
            let rx = RawRx::<MotorCommand>::open(&node, topics::MOTOR_COMMAND.name)?;
            let mut input = || rx.try_recv().ok().flatten();
            let block = |t| rx.wait(t).map(|_| true);
            motor(spec, &mut input, block)
        }
    }
}

/// The role over our topic helpers.
fn run_ours(spec: &PeerSpec) -> Result<PeerResult, PerfError> {
    let domain = Domain::new(&spec.domain).map_err(s)?;
    let node = domain
        .node(&format!("bench-{:?}", spec.role).to_lowercase())
        .map_err(s)?;
    match spec.role {
        Role::Encoder => {
            let mut p = domain.publisher(&node, &topics::ENCODER).map_err(s)?;
            encoder(spec, |v| p.publish(v).map_err(s))
        }
        Role::Controller => {
            let sub = domain
                .subscriber(&node, &topics::ENCODER, topics::CONTROL_BUFFER)
                .map_err(s)?;
            let mut p = domain.publisher(&node, &topics::MOTOR_COMMAND).map_err(s)?;
            let ws = ipc::waitset().map_err(s)?;
            let _g = ws
                .attach_notification(sub.listener())
                .map_err(|e| PerfError::Ipc(format!("attach: {e:?}")))?;
            let mut input = || sub.latest().ok().flatten();
            // notifications are consumed only before blocking: while this reader polls, the
            // encoder's publish makes no system call
            let block = |t| ipc::block_on(&ws, &[&sub], t).map_err(s);
            relay(spec, &mut input, block, |v| {
                p.publish(relay_command(&v)).map_err(s)
            })
        }
        _ => {
            let sub = domain
                .subscriber(&node, &topics::MOTOR_COMMAND, topics::CONTROL_BUFFER)
                .map_err(s)?;
            let ws = ipc::waitset().map_err(s)?;
            let _g = ws
                .attach_notification(sub.listener())
                .map_err(|e| PerfError::Ipc(format!("attach: {e:?}")))?;
            let mut input = || sub.latest().ok().flatten();
            let block = |t| ipc::block_on(&ws, &[&sub], t).map_err(s);
            motor(spec, &mut input, block)
        }
    }
}

/// The role over Unix stream sockets.
fn run_uds(spec: &PeerSpec) -> Result<PeerResult, PerfError> {
    let sock = |name: &str| spec.dir.join(format!("{name}.sock"));
    match spec.role {
        Role::Encoder => {
            let out = wire::connect(&sock("controller"), Duration::from_secs(10))?;
            encoder(spec, |mut v| {
                v.header.stamp_ns = now_ns();
                wire::send(&out, &v).map_err(sock_err)
            })
        }
        Role::Controller => {
            let listener = UnixListener::bind(sock("controller")).map_err(sock_err)?;
            let out = wire::connect(&sock("motor"), Duration::from_secs(10))?;
            let (up, _) = listener.accept().map_err(sock_err)?;
            let send = |v: EncoderSample| {
                let mut c = relay_command(&v);
                c.header.stamp_ns = now_ns();
                wire::send(&out, &c).map_err(sock_err)
            };
            uds_input(spec, &up, |input, block| relay(spec, input, block, send))
        }
        _ => {
            let listener = UnixListener::bind(sock("motor")).map_err(sock_err)?;
            let (up, _) = listener.accept().map_err(sock_err)?;
            uds_input(spec, &up, |input, block| motor(spec, input, block))
        }
    }
}

type Input<'a, T> = &'a mut dyn FnMut() -> Option<T>;

/// Feeds a Unix-socket input to `f`: blocking reads for [`WaitStrategy::Block`] (the
/// baseline), non-blocking reads and poll(2) for [`WaitStrategy::SleepThenPoll`].
fn uds_input<T: wire::Pod>(
    spec: &PeerSpec,
    up: &UnixStream,
    f: impl FnOnce(
        Input<'_, T>,
        &mut dyn FnMut(Duration) -> Result<bool, PerfError>,
    ) -> Result<PeerResult, PerfError>,
) -> Result<PeerResult, PerfError> {
    match spec.rt.strategy() {
        WaitStrategy::Block => {
            // the blocking read is the wait: `input` reads with a timeout, `block` does nothing
            wire::set_timeout(up, BLOCK_SLICE).map_err(sock_err)?;
            let mut input = || wire::recv_blocking::<T>(up).ok().flatten();
            f(&mut input, &mut |_| Ok(true))
        }
        WaitStrategy::SleepThenPoll { .. } => {
            let mut reader = FrameReader::new(up).map_err(sock_err)?;
            let mut input = || reader.try_recv::<T>(up).ok().flatten();
            // a timeout is no reason to stop: the loop checks its end itself
            f(&mut input, &mut |t| {
                wire::wait_readable(up, t);
                Ok(true)
            })
        }
    }
}

fn relay_command(v: &EncoderSample) -> MotorCommand {
    let mut c = MotorCommand::run(v.header.tick, v.knee_deg);
    c.reserved = v.header.stamp_ns as u32;
    c
}

fn encoder(
    spec: &PeerSpec,
    mut send: impl FnMut(EncoderSample) -> Result<(), PerfError>,
) -> Result<PeerResult, PerfError> {
    let strategy = spec.rt.strategy();
    let period = spec.period_ns.max(1);
    let total = spec.warmup + spec.count;
    let mut lateness = Vec::with_capacity(spec.count as usize);
    let mut period_error = Vec::with_capacity(spec.count as usize);
    let mut publish = Vec::with_capacity(spec.count as usize);
    let start = handshake()?;
    let meter = Meter::start();
    let (mut k, mut misses, mut sent) = (0u64, 0u64, 0u64);
    let mut prev_woke: Option<u64> = None;
    while k < total && !polyknee_runtime::signals::stop_requested() {
        k += 1;
        let due = tick_due_ns(start, period, k);
        let woke = rt::sleep_until(strategy, due);
        let late = woke.saturating_sub(due);
        if k > spec.warmup {
            lateness.push(late);
            if let Some(p) = prev_woke {
                period_error.push(woke.saturating_sub(p).abs_diff(period));
            }
        }
        prev_woke = Some(woke);
        if late >= period {
            // overran a whole period: those samples are lost (as the encoder service does)
            misses += late / period;
            k += late / period;
        }
        let t0 = now_ns();
        send(EncoderSample {
            header: Header {
                tick: k,
                ..Header::default()
            },
            knee_deg: 45.0,
            ..EncoderSample::default()
        })?;
        if k > spec.warmup {
            publish.push(now_ns().saturating_sub(t0));
        }
        sent += 1;
    }
    let mut r = meter.finish();
    r.samples = sent;
    r.misses = misses;
    write_samples(&out_file(spec, "lateness"), &lateness)?;
    write_samples(&out_file(spec, "period"), &period_error)?;
    write_samples(&out_file(spec, "publish"), &publish)?;
    Ok(r)
}

/// The loop of controller and motor: wait for tick `last + 1`, take it, hand it on.
fn follow<T: Copy>(
    spec: &PeerSpec,
    input: Input<'_, T>,
    mut block: impl FnMut(Duration) -> Result<bool, PerfError>,
    tick_of: impl Fn(&T) -> u64,
    mut handle: impl FnMut(T, u64) -> Result<(), PerfError>,
) -> Result<PeerResult, PerfError> {
    let period = spec.period_ns.max(1);
    let total = spec.warmup + spec.count;
    let mut waiter = Waiter::new(spec.rt.strategy());
    let start = handshake()?;
    let meter = Meter::start();
    let end_ns = tick_due_ns(start, period, total + 1) + 1_000_000_000;
    let (mut last, mut samples) = (0u64, 0u64);
    loop {
        let expected = tick_due_ns(start, period, last + 1);
        let mut got: Option<(T, u64)> = None;
        let go = waiter.wait(
            Some(expected),
            BLOCK_SLICE,
            || {
                if got.is_none() {
                    got = input().map(|v| (v, now_ns()));
                }
                got.is_some()
            },
            &mut block,
        )?;
        if got.is_none() {
            got = input().map(|v| (v, now_ns()));
        }
        if let Some((v, rx_ns)) = got
            && tick_of(&v) > last
        {
            last = tick_of(&v);
            samples += 1;
            handle(v, rx_ns)?;
        }
        if !go || last >= total || now_ns() > end_ns {
            break;
        }
    }
    let mut r = meter.finish();
    r.samples = samples;
    r.wait = waiter.stats();
    Ok(r)
}

fn relay(
    spec: &PeerSpec,
    input: Input<'_, EncoderSample>,
    block: impl FnMut(Duration) -> Result<bool, PerfError>,
    mut send: impl FnMut(EncoderSample) -> Result<(), PerfError>,
) -> Result<PeerResult, PerfError> {
    follow(spec, input, block, |v| v.header.tick, |v, _| send(v))
}

fn motor(
    spec: &PeerSpec,
    input: Input<'_, MotorCommand>,
    block: impl FnMut(Duration) -> Result<bool, PerfError>,
) -> Result<PeerResult, PerfError> {
    let mut latency = Vec::with_capacity(spec.count as usize);
    let mut to_ctl = Vec::with_capacity(spec.count as usize);
    let mut to_motor = Vec::with_capacity(spec.count as usize);
    let warmup = spec.warmup;
    let r = follow(
        spec,
        input,
        block,
        |c| c.header.tick,
        |c, rx_ns| {
            if c.header.tick > warmup {
                let total = u64::from((rx_ns as u32).wrapping_sub(c.reserved));
                let enc_stamp = rx_ns.saturating_sub(total);
                latency.push(total);
                // the stages: encoder publish → controller publish → motor receive
                to_ctl.push(c.header.stamp_ns.saturating_sub(enc_stamp));
                to_motor.push(rx_ns.saturating_sub(c.header.stamp_ns));
            }
            Ok(())
        },
    )?;
    write_samples(&out_file(spec, "latency"), &latency)?;
    write_samples(&out_file(spec, "stage1"), &to_ctl)?;
    write_samples(&out_file(spec, "stage2"), &to_motor)?;
    Ok(r)
}
