//! [`FaultyLink`]: the motor service's CAN link with the profile's CAN faults applied
//! (`motor:can-drop@T`, `motor:can-delay@T`, `inject.can_window_ms`). The schedule is the
//! sans-IO [`CanFaultGate`]; this shell gives it the run time (the wall clock since the run's
//! START, the motor's tick clock) and logs its windows. Until START it passes every frame.

use std::time::Duration;

use polyknee_common::canopen::{CanError, CanFrame, CanTransport};
use polyknee_common::inject::can::{CanFaultGate, Direction};

use crate::epos4::CanLink;

/// A CAN link whose frames pass through a [`CanFaultGate`].
pub struct FaultyLink<T> {
    inner: T,
    gate: CanFaultGate,
    /// The run's START, clock ns; `None` before it (every frame passes).
    start_ns: Option<u64>,
    clock: fn() -> u64,
}

impl<T: CanLink> FaultyLink<T> {
    /// `inner` behind `gate`, timed by the monotonic clock.
    pub fn new(inner: T, gate: CanFaultGate) -> Self {
        Self::with_clock(inner, gate, polyknee_runtime::clock::now_ns)
    }

    /// `inner` behind `gate`, timed by `clock` (ns; tests pass their own).
    pub fn with_clock(inner: T, gate: CanFaultGate, clock: fn() -> u64) -> Self {
        for a in gate.armed() {
            tracing::warn!("motor: injecting {a} (run time)");
        }
        Self {
            inner,
            gate,
            start_ns: None,
            clock,
        }
    }

    /// The gate (its counters).
    pub fn gate(&self) -> &CanFaultGate {
        &self.gate
    }

    /// Run time now, ns; `None` before START.
    fn run_ns(&self) -> Option<u64> {
        self.start_ns.map(|s| (self.clock)().saturating_sub(s))
    }

    fn log_events(&mut self) {
        while let Some(e) = self.gate.poll_event() {
            tracing::warn!("motor: {e}");
        }
    }

    /// Sends the held frames that are due.
    fn release_tx(&mut self, t: u64) -> Result<(), CanError> {
        while let Some(f) = self.gate.poll(Direction::Tx, t) {
            self.inner.send(&f)?;
        }
        Ok(())
    }
}

impl<T: CanLink> CanTransport for FaultyLink<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let Some(t) = self.run_ns() else {
            return self.inner.send(frame);
        };
        self.release_tx(t)?;
        let out = self.gate.on_frame(Direction::Tx, t, *frame);
        self.log_events();
        match out {
            Some(f) => self.inner.send(&f),
            None => Ok(()),
        }
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        let Some(t) = self.run_ns() else {
            return self.inner.recv();
        };
        self.release_tx(t)?;
        loop {
            if let Some(f) = self.gate.poll(Direction::Rx, t) {
                self.log_events();
                return Ok(Some(f));
            }
            let Some(f) = self.inner.recv()? else {
                self.log_events();
                return Ok(None);
            };
            if let Some(f) = self.gate.on_frame(Direction::Rx, t, f) {
                self.log_events();
                return Ok(Some(f));
            }
        }
    }
}

impl<T: CanLink> CanLink for FaultyLink<T> {
    fn wait(&self, timeout: Duration) {
        if self
            .run_ns()
            .is_some_and(|t| self.gate.has_due(Direction::Rx, t))
        {
            return;
        }
        self.inner.wait(timeout);
    }

    fn start_run(&mut self, start_ns: u64) {
        self.start_ns = Some(start_ns);
        self.inner.start_run(start_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::canopen::transport::{MemoryBus, MemoryEndpoint};
    use polyknee_common::profile::{InjectKind, Injection};
    use std::cell::Cell;

    thread_local! {
        /// The test's clock, ns (one per test thread).
        static NOW_NS: Cell<u64> = const { Cell::new(0) };
    }
    fn clock() -> u64 {
        NOW_NS.with(Cell::get)
    }
    fn set_clock(t: u64) {
        NOW_NS.with(|c| c.set(t));
    }
    const MS: u64 = 1_000_000;

    struct Ep(MemoryEndpoint);
    impl CanTransport for Ep {
        fn send(&mut self, f: &CanFrame) -> Result<(), CanError> {
            self.0.send(f)
        }
        fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
            self.0.recv()
        }
    }
    impl CanLink for Ep {
        fn wait(&self, _timeout: Duration) {}
    }

    fn frame(n: u8) -> CanFrame {
        CanFrame::new(0x181, &[n]).expect("frame")
    }

    #[test]
    fn the_link_drops_both_ways_in_the_window_and_passes_everything_before_start() {
        let bus = MemoryBus::new();
        let (host, mut dev) = (Ep(bus.endpoint()), bus.endpoint());
        let gate = CanFaultGate::new(
            &[Injection {
                kind: InjectKind::CanDrop,
                at_s: 0.01,
            }],
            2 * MS,
            20 * MS,
        );
        set_clock(1_000 * MS);
        let mut link = FaultyLink::with_clock(host, gate, clock);
        // before START: the window is in run time, nothing is dropped
        link.send(&frame(0)).expect("send");
        assert_eq!(dev.recv().expect("recv"), Some(frame(0)));
        link.start_run(1_000 * MS);
        let mut got_dev = Vec::new();
        let mut got_host = Vec::new();
        for ms in 0..40u8 {
            set_clock(1_000 * MS + u64::from(ms) * MS);
            link.send(&frame(ms)).expect("send");
            dev.send(&frame(ms)).expect("send");
            while let Some(f) = dev.recv().expect("recv") {
                got_dev.push(f.data()[0]);
            }
            while let Some(f) = link.recv().expect("recv") {
                got_host.push(f.data()[0]);
            }
        }
        let want: Vec<u8> = (0..10).chain(30..40).collect();
        assert_eq!(got_dev, want);
        assert_eq!(got_host, want);
        assert_eq!(link.gate().dropped, 40);
    }

    #[test]
    fn the_link_delivers_the_held_frames_in_order_after_a_delay_window() {
        let bus = MemoryBus::new();
        let (host, mut dev) = (Ep(bus.endpoint()), bus.endpoint());
        let gate = CanFaultGate::new(
            &[Injection {
                kind: InjectKind::CanDelay,
                at_s: 0.0,
            }],
            2 * MS,
            10 * MS,
        );
        set_clock(0);
        let mut link = FaultyLink::with_clock(host, gate, clock);
        link.start_run(0);
        let (mut got_dev, mut got_host) = (Vec::new(), Vec::new());
        for ms in 0..20u8 {
            set_clock(u64::from(ms) * MS);
            link.send(&frame(ms)).expect("send");
            dev.send(&frame(ms)).expect("send");
            while let Some(f) = dev.recv().expect("recv") {
                got_dev.push((ms, f.data()[0]));
            }
            while let Some(f) = link.recv().expect("recv") {
                got_host.push((ms, f.data()[0]));
            }
        }
        let numbers = |v: &[(u8, u8)]| v.iter().map(|&(_, n)| n).collect::<Vec<_>>();
        assert_eq!(numbers(&got_dev), (0..20).collect::<Vec<u8>>());
        assert_eq!(numbers(&got_host), (0..20).collect::<Vec<u8>>());
        assert!(got_dev[..11].iter().all(|&(ms, _)| ms == 10), "{got_dev:?}");
        assert_eq!(got_dev, got_host);
    }
}
