//! iceoryx2 used directly, for comparison with our helpers: default QoS, loan → write → send,
//! a notify only when the receiver blocks, a bare listener. Both sides `open_or_create`.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::{Notifier, NotifierNotifyError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::PerfError;

/// The iceoryx2 service flavour.
pub(crate) type Iox = ipc::Service;

fn s(e: impl Debug) -> PerfError {
    PerfError::Ipc(format!("raw iceoryx2: {e:?}"))
}

/// A node of `domain` (signals left to us).
pub(crate) fn node(domain: &str) -> Result<Node<Iox>, PerfError> {
    let d =
        polyknee_runtime::ipc::Domain::new(domain).map_err(|e| PerfError::Ipc(e.to_string()))?;
    NodeBuilder::new()
        .config(&d.config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Iox>()
        .map_err(s)
}

type Services<T> = (
    publish_subscribe::PortFactory<Iox, T, ()>,
    event::PortFactory<Iox>,
);

/// Opens (or creates) the data and event services `name`; retries the race of two processes
/// creating them at once.
fn services<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Iox>,
    name: &str,
) -> Result<Services<T>, PerfError> {
    let service_name = ServiceName::new(name).map_err(s)?;
    let mut last = String::new();
    for _ in 0..100 {
        let data = node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .open_or_create();
        let ev = node.service_builder(&service_name).event().open_or_create();
        match (data, ev) {
            (Ok(d), Ok(e)) => return Ok((d, e)),
            (d, e) => last = format!("{:?} / {:?}", d.err(), e.err()),
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Err(PerfError::Ipc(format!(
        "raw iceoryx2: cannot open `{name}`: {last}"
    )))
}

/// A sending port.
pub(crate) struct RawTx<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Iox, T, ()>,
    notifier: Notifier<Iox>,
    /// Notify after each send (the receiver blocks).
    pub notify: bool,
    _services: Services<T>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> RawTx<T> {
    /// Opens `name` for sending.
    pub(crate) fn open(node: &Node<Iox>, name: &str, notify: bool) -> Result<Self, PerfError> {
        let sv = services::<T>(node, name)?;
        Ok(Self {
            publisher: sv.0.publisher_builder().create().map_err(s)?,
            notifier: sv.1.notifier_builder().create().map_err(s)?,
            notify,
            _services: sv,
        })
    }

    /// Loans a sample, writes `v`, sends it; then notifies if asked to.
    pub(crate) fn send(&self, v: T) -> Result<(), PerfError> {
        let sample = self.publisher.loan_uninit().map_err(s)?;
        sample.write_payload(v).send().map_err(s)?;
        if self.notify {
            match self.notifier.notify() {
                Ok(_) | Err(NotifierNotifyError::MissedDeadline) => {}
                Err(e) => return Err(s(e)),
            }
        }
        Ok(())
    }
}

/// A receiving port.
pub(crate) struct RawRx<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<Iox, T, ()>,
    listener: Listener<Iox>,
    _services: Services<T>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> RawRx<T> {
    /// Opens `name` for receiving.
    pub(crate) fn open(node: &Node<Iox>, name: &str) -> Result<Self, PerfError> {
        let sv = services::<T>(node, name)?;
        Ok(Self {
            subscriber: sv.0.subscriber_builder().create().map_err(s)?,
            listener: sv.1.listener_builder().create().map_err(s)?,
            _services: sv,
        })
    }

    /// The newest queued sample, if any (never blocks).
    pub(crate) fn try_recv(&self) -> Result<Option<T>, PerfError> {
        let mut last = None;
        while let Some(v) = self.subscriber.receive().map_err(s)? {
            last = Some(*v.payload());
        }
        Ok(last)
    }

    /// Blocks until a notification or `timeout` (and consumes the notifications).
    pub(crate) fn wait(&self, timeout: Duration) -> Result<(), PerfError> {
        // a zero timeout would block for good (SO_RCVTIMEO 0 means "no timeout")
        let r = if timeout < Duration::from_micros(1) {
            self.listener.try_wait(|_| {})
        } else {
            self.listener.timed_wait(|_| {}, timeout)
        };
        r.map(|_| ()).map_err(s)
    }
}
