//! The observer's I/O: a node `polyknee-top` in the domain that only subscribes, feeding a
//! [`TopModel`]; one [`Snapshot`] per interval goes to the view.
//!
//! The node exists only while another node of the domain is alive: `polyknee run` refuses a
//! domain with live processes, so an observer waiting on an empty domain must not be one of
//! them. It detaches as soon as the supervisor sends STOP (the supervisor removes the domain's
//! files right after the services have left), when its run control goes away or when no other
//! node is left, and attaches again to the next graph (see [`super::nodes::Lineage`]).

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{Node, ipc as ipc_service};
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, Health, MotorCommand, MotorState, PlantState, ReferenceSample,
    RunControl, run_command,
};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, Domain, IpcError, Sub, Wake};

use super::TopError;
use super::model::{Snapshot, TopModel};
use super::nodes::{Lineage, LiveNode, NODE_NAME, attached_note, graph_nodes};

/// Longest wait between two looks at the keyboard, ms.
const KEY_POLL_MS: u64 = 50;

/// What the view wants after a frame or a look at the keyboard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep watching.
    Continue,
    /// Stop watching.
    Quit,
}

/// Where the frames go: drawn on a terminal, or printed once.
pub trait View {
    /// Shows one frame.
    fn frame(&mut self, snap: &Snapshot) -> Result<Flow, TopError>;
    /// Looks at the keyboard (without blocking).
    fn keys(&mut self) -> Result<Flow, TopError>;
}

/// How a session with a graph ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    /// The view or a signal asked to stop.
    Quit,
    /// The supervisor sent STOP or its run control went away (the run is over; its services
    /// may still be stopping, and the supervisor removes the domain's files once they are
    /// gone), or no node other than observers is left.
    Over,
}

/// Watches `domain` until the view quits or a signal arrives. With `fail_on_attach_error`
/// an error opening the topics ends the watch; otherwise it is shown and retried.
pub fn watch(
    domain: &Domain,
    interval: Duration,
    view: &mut dyn View,
    fail_on_attach_error: bool,
) -> Result<(), TopError> {
    let mut model = TopModel::new(&domain.prefix, now_ns());
    let waiting = format!(
        "no graph in domain `{}`; waiting for `polyknee run`",
        domain.prefix
    );
    model.set_note(waiting.clone());
    let mut lineage = Lineage::default();
    loop {
        if polyknee_runtime::signals::stop_requested() || view.keys()? == Flow::Quit {
            return Ok(());
        }
        let nodes = graph_nodes(domain);
        if nodes.is_empty() {
            model.set_note(waiting.clone());
        }
        if lineage.should_attach(&nodes) {
            match session(domain, interval, &nodes, &mut model, view) {
                Ok(End::Quit) => return Ok(()),
                Ok(End::Over) => lineage.end(&graph_nodes(domain)),
                Err(e) if fail_on_attach_error => return Err(e),
                Err(e) => model.set_note(format!("{e}; retrying")),
            }
        }
        // no graph (or it just ended): one frame per interval, keys in between
        if view.frame(&model.snapshot(now_ns()))? == Flow::Quit {
            return Ok(());
        }
        let until = now_ns() + interval.as_nanos() as u64;
        while now_ns() < until {
            if polyknee_runtime::signals::stop_requested() || view.keys()? == Flow::Quit {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(KEY_POLL_MS));
        }
    }
}

/// The observer's subscribers, one per topic.
struct Taps {
    enc: Sub<EncoderSample>,
    reference: Sub<ReferenceSample>,
    cmd: Sub<MotorCommand>,
    motor: Sub<MotorState>,
    plant: Sub<PlantState>,
    status: Sub<ControllerStatus>,
    health: Sub<Health>,
    run: Sub<RunControl>,
}

/// The [`TopError::Watch`] of `source` in `domain`, with a hint where one helps.
fn watch_error(domain: &Domain, source: IpcError) -> TopError {
    // iceoryx2's error name is all `IpcError::Iceoryx` carries
    let hint = if source
        .to_string()
        .contains("ExceedsMaxSupportedSubscribers")
    {
        " (every subscriber slot of the topic is taken: is another `polyknee top` watching \
         this domain? close it)"
    } else {
        ""
    };
    TopError::Watch {
        domain: domain.prefix.clone(),
        source: Box::new(source),
        hint,
    }
}

impl Taps {
    /// Subscribes `node` to every topic of `domain`.
    fn open(domain: &Domain, node: &Node<ipc_service::Service>) -> Result<Self, TopError> {
        let fail = |source: IpcError| watch_error(domain, source);
        let buf = topics::RECORDER_BUFFER;
        Ok(Self {
            enc: domain
                .subscriber(node, &topics::ENCODER, buf)
                .map_err(fail)?,
            reference: domain
                .subscriber(node, &topics::REFERENCE, buf)
                .map_err(fail)?,
            cmd: domain
                .subscriber(node, &topics::MOTOR_COMMAND, buf)
                .map_err(fail)?,
            motor: domain
                .subscriber(node, &topics::MOTOR_STATE, buf)
                .map_err(fail)?,
            plant: domain
                .subscriber(node, &topics::PLANT_STATE, buf)
                .map_err(fail)?,
            status: domain
                .subscriber(node, &topics::CONTROLLER_STATUS, buf)
                .map_err(fail)?,
            health: domain
                .subscriber(node, &topics::HEALTH, 256)
                .map_err(fail)?,
            run: domain
                .subscriber(node, &topics::RUN_CONTROL, 16)
                .map_err(fail)?,
        })
    }

    /// The listeners of every tap, for one waitset.
    fn listeners(&self) -> [&Listener<ipc_service::Service>; 8] {
        [
            self.enc.listener(),
            self.reference.listener(),
            self.cmd.listener(),
            self.motor.listener(),
            self.plant.listener(),
            self.status.listener(),
            self.health.listener(),
            self.run.listener(),
        ]
    }

    /// Consumes the pending notifications; returns the run control's (the supervisor's).
    fn consume_events(&self) -> Wake {
        self.enc.consume_events();
        self.reference.consume_events();
        self.cmd.consume_events();
        self.motor.consume_events();
        self.plant.consume_events();
        self.status.consume_events();
        self.health.consume_events();
        self.run.consume_events()
    }

    fn drain(&self, model: &mut TopModel) -> Result<(), IpcError> {
        self.enc
            .drain(|s| model.on_sample(self.enc.topic(), s.header.stamp_ns, now_ns()))?;
        self.reference
            .drain(|s| model.on_sample(self.reference.topic(), s.header.stamp_ns, now_ns()))?;
        self.cmd
            .drain(|s| model.on_sample(self.cmd.topic(), s.header.stamp_ns, now_ns()))?;
        self.motor.drain(|s| {
            model.on_sample(self.motor.topic(), s.header.stamp_ns, now_ns());
            model.on_motor(&s);
        })?;
        self.plant
            .drain(|s| model.on_sample(self.plant.topic(), s.header.stamp_ns, now_ns()))?;
        self.status.drain(|s| {
            model.on_sample(self.status.topic(), s.header.stamp_ns, now_ns());
            model.on_status(&s);
        })?;
        self.health.drain(|h| model.on_health(&h, now_ns()))?;
        self.run.drain(|r| model.on_run(&r))?;
        Ok(())
    }
}

/// One attachment to a live graph of `nodes`, with a fresh model, until it ends or the view
/// quits.
fn session(
    domain: &Domain,
    interval: Duration,
    nodes: &[LiveNode],
    model: &mut TopModel,
    view: &mut dyn View,
) -> Result<End, TopError> {
    let fail = |source: IpcError| watch_error(domain, source);
    let node = domain.node(NODE_NAME).map_err(fail)?;
    let taps = Taps::open(domain, &node)?;
    let ws = ipc::waitset().map_err(fail)?;
    let mut guards = Vec::with_capacity(8);
    for l in taps.listeners() {
        guards.push(ws.attach_notification(l).map_err(|e| TopError::Wait {
            domain: domain.prefix.clone(),
            what: format!("{e:?}"),
        })?);
    }
    // the first interval starts once every subscriber is in place
    *model = TopModel::new(&domain.prefix, now_ns());
    model.set_note(attached_note(nodes));
    let ended = || {
        format!(
            "the graph in domain `{}` ended; waiting for the next `polyknee run`",
            domain.prefix
        )
    };
    let step = interval.as_nanos() as u64;
    let key_step = KEY_POLL_MS * 1_000_000;
    let mut next = now_ns() + step;
    let mut next_keys = 0;
    loop {
        let run_wake = taps.consume_events();
        taps.drain(model).map_err(fail)?;
        // the waitset wakes on every sample: look at the keyboard every KEY_POLL_MS only
        if now_ns() >= next_keys {
            if view.keys()? == Flow::Quit {
                return Ok(End::Quit);
            }
            next_keys = now_ns() + key_step;
        }
        let stopped = model
            .graph()
            .is_some_and(|g| g.command == run_command::STOP);
        if stopped || run_wake.publisher_gone || run_wake.publisher_dead {
            // detach at once: the supervisor removes the domain's files right after the
            // services have left, and the observer must be gone by then
            model.set_note(ended());
            return Ok(End::Over);
        }
        let now = now_ns();
        if now >= next {
            let nodes = graph_nodes(domain);
            if nodes.is_empty() {
                model.set_note(ended());
                return Ok(End::Over);
            }
            model.set_note(attached_note(&nodes));
            if view.frame(&model.snapshot(now))? == Flow::Quit {
                return Ok(End::Quit);
            }
            next = if next + step > now {
                next + step
            } else {
                now + step
            };
        }
        let left = Duration::from_nanos(next.saturating_sub(now_ns()));
        if !ipc::wait(&ws, left.min(Duration::from_millis(KEY_POLL_MS))).map_err(fail)? {
            return Ok(End::Quit);
        }
    }
}

#[cfg(test)]
mod tests;
