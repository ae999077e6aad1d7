//! The one service contract: a service's per-tick rules as a state machine over plain values,
//! in the style of quinn-proto's `handle_*` / `poll_*` split.
//!
//! Inputs are handed in with the time they were taken (`handle_start`, `handle_input`,
//! `handle_control`, `handle_timeout`, `handle_stop`); outputs and the next time the node
//! wants to be woken are polled out (`poll_output`, `poll_timeout`). Tick de-duplication,
//! deadline arming, the stale hold, fault injection, the publish order, the final hold and the
//! overrun policy are all decided inside the node, so that a service process
//! (`polyknee_runtime::runner`), `polyknee batch` and `polyknee replay` drive the same rules
//! and give the same samples. Times are ns of CLOCK_MONOTONIC in real time, and the lockstep
//! time the runner keeps in lockstep; a node never reads a clock and never blocks.

use crate::msg::RunControl;
use crate::timing::InputHealth;

/// When a node wants to be woken next (real time only; a lockstep node is woken by its
/// inputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// At `at_ns` by its own clock; inputs do not wake it earlier (a sampling clock: the
    /// encoder, the plant).
    At {
        /// Absolute time, ns.
        at_ns: u64,
    },
    /// When an input arrives, expected at `expected_ns`; at the latest `within_ns` after the
    /// wait began (a reader: the controller, the motor, the planner).
    Input {
        /// When the next input is due, ns (`None`: no expectation, block).
        expected_ns: Option<u64>,
        /// The longest wait, ns.
        within_ns: u64,
    },
    /// An answer from a device the node drives is awaited (in either mode: the drive's TPDO
    /// of the SYNC a lockstep period sent): wait on the device's link for at most `within_ns`,
    /// then pass again.
    Device {
        /// The longest wait, ns.
        within_ns: u64,
    },
}

/// What a node reports in its heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NodeReport {
    /// The last tick done (0 before any).
    pub tick: u64,
    /// `msg::service_state` of the node (RUNNING, DONE).
    pub state: u32,
    /// Timing of up to two subscribed topics.
    pub inputs: [InputHealth; 2],
    /// Input deadlines missed.
    pub deadline_misses: u64,
    /// Rejected or faulty inputs.
    pub faults: u64,
}

/// One service's per-tick rules (see the module).
pub trait Node {
    /// One input sample (an enum over the service's subscribed topics).
    type Input;
    /// One output sample (an enum over its published topics).
    type Output;

    /// The run `start` (the supervisor's START) began; `now_ns` is when it was taken.
    fn handle_start(&mut self, start: &RunControl, now_ns: u64);
    /// `input` was taken at `now_ns`.
    fn handle_input(&mut self, input: Self::Input, now_ns: u64);
    /// The supervisor's run control as it stands at `now_ns` (arming, the recorder's
    /// acknowledged tick); default: not used.
    fn handle_control(&mut self, _run: &RunControl, _now_ns: u64) {}
    /// Real time: one pass of the loop at `now_ns`, after its inputs (the time asked for in
    /// [`Node::poll_timeout`] came, or an input woke it).
    fn handle_timeout(&mut self, now_ns: u64);
    /// The run ends at `now_ns`: the node queues what it leaves behind (the final hold).
    fn handle_stop(&mut self, now_ns: u64);
    /// The next output, in the order it must be published.
    fn poll_output(&mut self) -> Option<Self::Output>;
    /// When to wake the node next (real time).
    fn poll_timeout(&self) -> Wake;
    /// The heartbeat's figures.
    fn report(&self) -> NodeReport;
}
