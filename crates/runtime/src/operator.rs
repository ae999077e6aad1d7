//! The operator's acknowledged commands (`polyknee arm`, `disarm`, `stop`): iceoryx2
//! request-response on [`topics::OPERATOR_SERVICE`], served by the supervisor.
//!
//! Nobody waits on a clock: the asker notifies `…/request` after sending, which wakes the
//! supervisor's pass at once ([`OperatorServer::wait`] is the pass's wait); the supervisor
//! notifies `…/reply` after each answer, which wakes the asker ([`ask`]). A stop is answered
//! twice: `accepted` at once, `stopped after N s` when the run has ended
//! ([`OperatorServer::finish`]); arm and disarm once.

use std::fmt::Debug;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::request_response::PortFactory;
use polyknee_common::msg::{OperatorReply, OperatorRequest, operator_outcome};
use polyknee_common::topics;

use crate::ipc::{Domain, IpcError, wait_event};

type Factory = PortFactory<ipc::Service, OperatorRequest, (), OperatorReply, ()>;
type Active = ActiveRequest<ipc::Service, OperatorRequest, (), OperatorReply, ()>;

/// Most operator commands in flight at once (askers).
const MAX_CLIENTS: usize = 8;

fn event(
    domain: &Domain,
    node: &Node<ipc::Service>,
    which: &str,
) -> Result<EventFactory<ipc::Service>, IpcError> {
    let name = format!("{}/{which}", topics::OPERATOR_SERVICE);
    let service: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| domain.err("service name", &name, e))?;
    node.service_builder(&service)
        .event()
        .max_notifiers(MAX_CLIENTS + 1)
        .max_listeners(MAX_CLIENTS + 1)
        .max_nodes(MAX_CLIENTS + 2)
        .open_or_create()
        .map_err(|e| domain.err("open event", &name, e))
}

/// The two event services of the exchange: `…/request` (wakes the server), `…/reply` (wakes
/// the asker).
struct Events {
    listen: EventFactory<ipc::Service>,
    notify: EventFactory<ipc::Service>,
}

impl Events {
    /// The server's view: it listens on `…/request` and notifies `…/reply`.
    fn open(domain: &Domain, node: &Node<ipc::Service>) -> Result<Self, IpcError> {
        Ok(Self {
            listen: event(domain, node, "request")?,
            notify: event(domain, node, "reply")?,
        })
    }

    /// The asker's view: listens on `…/reply`, notifies `…/request`.
    fn swapped(self) -> Self {
        Self {
            listen: self.notify,
            notify: self.listen,
        }
    }

    /// A listener on the one and a notifier of the other.
    fn ports(
        &self,
        domain: &Domain,
    ) -> Result<(Listener<ipc::Service>, Notifier<ipc::Service>), IpcError> {
        let listener = self
            .listen
            .listener_builder()
            .create()
            .map_err(|e| domain.err("create listener", topics::OPERATOR_SERVICE, e))?;
        let notifier = self
            .notify
            .notifier_builder()
            .create()
            .map_err(|e| domain.err("create notifier", topics::OPERATOR_SERVICE, e))?;
        Ok((listener, notifier))
    }
}

fn service_name(domain: &Domain) -> Result<ServiceName, IpcError> {
    topics::OPERATOR_SERVICE
        .try_into()
        .map_err(|e| domain.err("service name", topics::OPERATOR_SERVICE, e))
}

/// The supervisor's side: takes requests, answers them, holds stops until the run has ended.
pub struct OperatorServer {
    server: Server<ipc::Service, OperatorRequest, (), OperatorReply, ()>,
    requests: Listener<ipc::Service>,
    replies: Notifier<ipc::Service>,
    held: Vec<(Active, Instant)>,
    _events: Events,
    _service: Factory,
}

impl Debug for OperatorServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OperatorServer")
            .field("held", &self.held.len())
            .finish()
    }
}

/// What the server does with one request, decided by the caller (the supervisor's core).
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// Answer once with this reply.
    Final(OperatorReply),
    /// Answer with this reply now, and again when the run has ended ([`OperatorServer::finish`]).
    Hold(OperatorReply),
}

impl OperatorServer {
    /// Serves [`topics::OPERATOR_SERVICE`] in `domain` (one server: the supervisor).
    pub fn open(domain: &Domain, node: &Node<ipc::Service>) -> Result<Self, IpcError> {
        let name = service_name(domain)?;
        let service = node
            .service_builder(&name)
            .request_response::<OperatorRequest, OperatorReply>()
            .max_servers(1)
            .max_clients(MAX_CLIENTS)
            .max_active_requests_per_client(2)
            .max_response_buffer_size(4)
            .max_nodes(MAX_CLIENTS + 2)
            .open_or_create()
            .map_err(|e| domain.err("open service", topics::OPERATOR_SERVICE, e))?;
        let server = service
            .server_builder()
            .create()
            .map_err(|e| domain.err("create server", topics::OPERATOR_SERVICE, e))?;
        let events = Events::open(domain, node)?;
        let (requests, replies) = events.ports(domain)?;
        Ok(Self {
            server,
            requests,
            replies,
            held: Vec::new(),
            _events: events,
            _service: service,
        })
    }

    /// Waits until an operator request is announced or `timeout` passes: the supervisor's
    /// pass waits here instead of sleeping, so an answer never waits for the pass period.
    /// A timeout under 1 µs only looks (the socket's receive timeout counts whole µs, and 0
    /// there means "forever").
    pub fn wait(&self, timeout: Duration) {
        wait_event(&self.requests, timeout);
    }

    /// Answers every request that arrived with `decide`'s answer; returns how many.
    pub fn serve(&mut self, mut decide: impl FnMut(OperatorRequest) -> Answer) -> usize {
        let mut n = 0;
        while let Ok(Some(active)) = self.server.receive() {
            n += 1;
            match decide(*active.payload()) {
                Answer::Final(reply) => {
                    let _ = active.send_copy(reply);
                }
                Answer::Hold(reply) => {
                    let _ = active.send_copy(reply);
                    self.held.push((active, Instant::now()));
                }
            }
        }
        if n > 0 {
            let _ = self.replies.notify();
        }
        n
    }

    /// The run has ended: every held stop gets its final answer, `stopped after N s`.
    pub fn finish(&mut self) {
        for (active, since) in self.held.drain(..) {
            let text = format!("stopped after {:.1} s", since.elapsed().as_secs_f64());
            let _ = active.send_copy(OperatorReply::new(operator_outcome::DONE, &text));
        }
        let _ = self.replies.notify();
    }
}

/// Why [`ask`] has no answer.
#[derive(Debug, thiserror::Error)]
pub enum AskError {
    /// Nobody serves the operator service in the domain.
    #[error(
        "domain `{domain}` has no `polyknee run` answering (no supervisor serves {service}); list the running graphs with `polyknee domains`, then pass --domain NAME"
    )]
    NoSupervisor {
        /// The domain.
        domain: String,
        /// The service name.
        service: &'static str,
    },
    /// The supervisor did not answer in time.
    #[error("domain `{domain}`: the supervisor did not answer within {waited_s:.1} s; see its log")]
    NoAnswer {
        /// The domain.
        domain: String,
        /// How long the asker waited, s.
        waited_s: f64,
    },
    /// The supervisor left before its final answer.
    #[error("domain `{domain}`: the supervisor left without a final answer (after: {last})")]
    Left {
        /// The domain.
        domain: String,
        /// The last answer it gave.
        last: String,
    },
    /// An iceoryx2 failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Sends `request` to the supervisor of `domain` and waits for its answers: the first within
/// `first_within`, the final one (after `accepted`) within `final_within`. `on_reply` sees every
/// answer as it comes. Returns the final answer.
pub fn ask(
    domain: &Domain,
    node: &Node<ipc::Service>,
    request: OperatorRequest,
    first_within: Duration,
    final_within: Duration,
    mut on_reply: impl FnMut(&OperatorReply),
) -> Result<OperatorReply, AskError> {
    let no_supervisor = || AskError::NoSupervisor {
        domain: domain.prefix().to_string(),
        service: topics::OPERATOR_SERVICE,
    };
    let name = service_name(domain)?;
    let service = node
        .service_builder(&name)
        .request_response::<OperatorRequest, OperatorReply>()
        .open()
        .map_err(|_| no_supervisor())?;
    if service.dynamic_config().number_of_servers() == 0 {
        return Err(no_supervisor());
    }
    let client: Client<ipc::Service, OperatorRequest, (), OperatorReply, ()> = service
        .client_builder()
        .create()
        .map_err(|e| domain.err("create client", topics::OPERATOR_SERVICE, e))?;
    // the asker's side: it wakes the supervisor and listens for its replies
    let events = Events::open(domain, node)?.swapped();
    let (replies, wake) = events.ports(domain)?;
    let pending = client
        .send_copy(request)
        .map_err(|e| domain.err("send request", topics::OPERATOR_SERVICE, e))?;
    let _ = wake.notify();
    let t0 = Instant::now();
    let mut deadline = t0 + first_within;
    let mut last: Option<OperatorReply> = None;
    loop {
        while let Ok(Some(r)) = pending.receive() {
            let reply = *r;
            on_reply(&reply);
            if reply.outcome != operator_outcome::ACCEPTED {
                return Ok(reply);
            }
            if last.is_none() {
                deadline = Instant::now() + final_within;
            }
            last = Some(reply);
        }
        if !pending.is_connected() {
            return Err(match last {
                Some(l) => AskError::Left {
                    domain: domain.prefix().to_string(),
                    last: l.text().to_string(),
                },
                None => no_supervisor(),
            });
        }
        let now = Instant::now();
        if now >= deadline {
            return Err(AskError::NoAnswer {
                domain: domain.prefix().to_string(),
                waited_s: (now - t0).as_secs_f64(),
            });
        }
        // woken by the supervisor's reply event; at most 1 s, to see a supervisor that died
        let left = (deadline - now).min(Duration::from_secs(1));
        wait_event(&replies, left);
    }
}

#[cfg(test)]
#[path = "operator_tests.rs"]
mod tests;
