//! The one process runner: drives any service [`Node`] over iceoryx2.
//!
//! A pass takes what arrived (each sample with the time it was taken), hands the node the run
//! control, in real time one [`Node::handle_timeout`], publishes every output in the node's
//! order and sends the heartbeat; then it waits: in lockstep a hand-off on the inputs, in real
//! time what [`Node::poll_timeout`] asks for (its own clock with the service's
//! `rt.<service>.wait`, or the next input). On STOP or a signal the node's final outputs (its
//! hold) go out and the last heartbeat says STOPPING. All decisions are the node's: this loop
//! only moves data.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;

use polyknee_common::msg::{HasHeader, RunControl, service_state};
use polyknee_common::node::{Node, Wake};

use crate::clock::now_ns;
use crate::ipc::{self, Awaited, IpcError, PortListener, Pub, Sub};
use crate::service::{ServiceContext, ServiceError};

/// The longest a lockstep hand-off blocks before the loop looks at its run control again.
const LOCKSTEP_WAIT: Duration = Duration::from_millis(100);

/// The longest the runner waits for a node's last outputs after STOP (the EPOS4 gives up on
/// a drive's answer after 500 ms).
const LEAVE_WAIT: Duration = Duration::from_secs(1);

/// A node's subscribers.
pub trait Inputs<N: Node> {
    /// Hands every queued sample to `node`, with the time it was taken, in the service's order.
    fn take(&self, node: &mut N) -> Result<(), IpcError>;
    /// The subscribers whose samples wake the loop.
    fn awaited(&self) -> Vec<&dyn Awaited>;
    /// Their listeners, to attach to the loop's waitset.
    fn listeners(&self) -> Vec<&PortListener>;
    /// Waits up to `timeout` for the device `node` awaits an answer from ([`Wake::Device`]);
    /// default: yields the CPU once (a node with no device never asks).
    fn wait_device(&self, _node: &N, _timeout: Duration) {
        std::thread::yield_now();
    }
}

/// A node's publishers.
pub trait Outputs<N: Node> {
    /// Publishes one output of `N`.
    fn put(&mut self, out: N::Output) -> Result<(), IpcError>;
}

/// Runs `node` from the START `start` until STOP or a signal (see the module).
pub fn run<N, I, O>(
    ctx: &mut ServiceContext,
    node: &mut N,
    inputs: &I,
    outputs: &mut O,
    start: &RunControl,
) -> Result<(), ServiceError>
where
    N: Node,
    I: Inputs<N>,
    O: Outputs<N>,
{
    let lockstep = start.lockstep == 1;
    node.handle_start(start, now_ns());
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let mut listeners = inputs.listeners();
    listeners.push(run.listener());
    let _guards = ipc::attach_all(&ws, &listeners)?;
    let mut awaited = inputs.awaited();
    let input_count = awaited.len();
    awaited.push(&run);
    let strategy = ctx.profile.rt.for_service(ctx.id).strategy();
    let mut waiter = crate::rt::Waiter::new(strategy);
    let spin = ctx.profile.run.lockstep_spin();
    loop {
        pass(ctx, node, inputs, outputs, lockstep)?;
        if ctx.should_stop() {
            break;
        }
        let wake = node.poll_timeout();
        let go_on = if let Wake::Device { within_ns } = wake {
            inputs.wait_device(node, Duration::from_nanos(within_ns));
            !crate::signals::stop_requested()
        } else if lockstep {
            ipc::handoff(&ws, &awaited, spin, LOCKSTEP_WAIT)?
        } else {
            match wake {
                Wake::At { at_ns } => {
                    crate::rt::sleep_until(strategy, at_ns);
                    !crate::signals::stop_requested()
                }
                Wake::Input {
                    expected_ns,
                    within_ns,
                } => waiter.wait(
                    expected_ns,
                    Duration::from_nanos(within_ns),
                    || awaited[..input_count].iter().any(|a| a.ready()),
                    |t| ipc::block_on(&ws, &awaited, t),
                )?,
                Wake::Device { .. } => true,
            }
        };
        if !go_on {
            break;
        }
    }
    node.handle_stop(now_ns());
    leave(ctx, node, inputs, outputs);
    ctx.send_health(node.report().tick, service_state::STOPPING);
    Ok(())
}

/// One pass: inputs, run control, (real time) the timeout, outputs, heartbeat.
fn pass<N, I, O>(
    ctx: &mut ServiceContext,
    node: &mut N,
    inputs: &I,
    outputs: &mut O,
    lockstep: bool,
) -> Result<(), ServiceError>
where
    N: Node,
    I: Inputs<N>,
    O: Outputs<N>,
{
    inputs.take(node)?;
    if let Some(r) = ctx.poll_run() {
        node.handle_control(&r, now_ns());
    }
    if !lockstep {
        node.handle_timeout(now_ns());
    }
    flush(ctx, node, outputs)?;
    let r = node.report();
    ctx.counters.inputs = r.inputs;
    ctx.counters.deadline_misses = r.deadline_misses;
    ctx.counters.faults = r.faults;
    if r.state == service_state::DONE && ctx.counters.last_state != service_state::DONE {
        // the run's end is announced at once (the supervisor waits for it)
        ctx.send_health(r.tick, r.state);
    }
    ctx.counters.last_state = r.state;
    ctx.heartbeat(r.tick, r.state);
    Ok(())
}

/// After STOP: the node's last outputs, waiting on its device while it awaits an answer (the
/// drive's to the final hold), for at most [`LEAVE_WAIT`].
fn leave<N, I, O>(ctx: &mut ServiceContext, node: &mut N, inputs: &I, outputs: &mut O)
where
    N: Node,
    I: Inputs<N>,
    O: Outputs<N>,
{
    let until = now_ns().saturating_add(LEAVE_WAIT.as_nanos() as u64);
    loop {
        if let Err(e) = flush(ctx, node, outputs) {
            tracing::warn!(
                "{}: the final outputs were not all sent: {e}",
                ctx.id.name()
            );
            return;
        }
        match node.poll_timeout() {
            Wake::Device { within_ns } if now_ns() < until => {
                inputs.wait_device(node, Duration::from_nanos(within_ns));
            }
            _ => return,
        }
    }
}

/// Publishes every queued output of `node`.
fn flush<N: Node, O: Outputs<N>>(
    ctx: &mut ServiceContext,
    node: &mut N,
    outputs: &mut O,
) -> Result<(), IpcError> {
    while let Some(o) = node.poll_output() {
        outputs.put(o)?;
        ctx.counters.published += 1;
    }
    Ok(())
}

/// The subscriber of a node with one input topic: its samples are the node's inputs.
pub struct OneInput<T: Debug + ZeroCopySend + Copy + 'static>(pub Sub<T>);

impl<T, N> Inputs<N> for OneInput<T>
where
    T: Debug + ZeroCopySend + Copy + 'static,
    N: Node<Input = T>,
{
    fn take(&self, node: &mut N) -> Result<(), IpcError> {
        self.0.drain(|s| node.handle_input(s, now_ns()))?;
        Ok(())
    }
    fn awaited(&self) -> Vec<&dyn Awaited> {
        vec![&self.0]
    }
    fn listeners(&self) -> Vec<&PortListener> {
        vec![self.0.listener()]
    }
}

/// The publisher of a node with one output topic.
pub struct OneOutput<T: Debug + ZeroCopySend + Copy + HasHeader + 'static>(pub Pub<T>);

impl<T, N> Outputs<N> for OneOutput<T>
where
    T: Debug + ZeroCopySend + Copy + HasHeader + 'static,
    N: Node<Output = T>,
{
    fn put(&mut self, out: T) -> Result<(), IpcError> {
        self.0.publish(out)
    }
}
