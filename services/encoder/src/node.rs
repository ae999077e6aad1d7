//! The encoder's per-tick rules ([`Node`]). Lockstep: each plant tick once, in order → one
//! sample of that tick. Real time: a sample every period by its own clock, the plant's latest
//! state as the simulated encoder's truth (none once the plant is silent past its deadline);
//! a clock overrun of a whole period skips the missed samples and realigns (the readers count
//! the deadlines that pass without a sample; the overruns are logged).

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::inject::FaultInjector;
use polyknee_common::msg::{EncoderSample, PlantState, RunControl, ServiceId, service_state};
use polyknee_common::node::{Node, NodeReport, Wake};
use polyknee_common::profile::Profile;
use polyknee_common::timing::{self, InputClock};
use polyknee_common::topics;

use crate::backend::{EncoderBackend, EncoderReadError, SimEncoder};
use crate::core::{EncoderCore, EncoderCoreError};

/// Where the counts come from: the model-level simulation, or the AMT203-V driver on some SPI
/// link.
pub enum Source {
    /// Model level: quantises the plant's true angle.
    Sim(SimEncoder),
    /// The AMT203-V driver (its SPI transfer is the one I/O of a pass).
    Device(Box<dyn EncoderBackend>),
}

impl Source {
    /// The model-level encoder of `profile` (noise from its seed).
    pub fn sim(profile: &Profile) -> Self {
        let e = &profile.encoder;
        Source::Sim(SimEncoder::new(
            e.counts_per_turn as u32,
            e.noise_counts,
            profile.run.seed,
        ))
    }

    fn set_truth(&mut self, encoder_deg: f64) {
        if let Source::Sim(s) = self {
            s.set_truth(encoder_deg);
        }
    }

    /// The simulated plant went silent: the model-level encoder has nothing to read (as a real
    /// encoder whose link is gone), so the controller sees "no reading" and holds.
    fn clear_truth(&mut self) {
        if let Source::Sim(s) = self {
            s.clear_truth();
        }
    }

    fn read_counts(&mut self) -> Result<u32, EncoderReadError> {
        match self {
            Source::Sim(s) => s.read_counts(),
            Source::Device(d) => d.read_counts(),
        }
    }
}

/// The encoder service's node: [`EncoderCore`], its count source and injected faults.
pub struct EncoderNode {
    core: EncoderCore,
    source: Source,
    faults: FaultInjector,
    plant_clock: InputClock,
    /// The plant's state is expected (plant-sim in the graph): its deadline is supervised.
    plant_in_graph: bool,
    period_ns: u64,
    lockstep: bool,
    start_ns: u64,
    /// Real time: the tick of the next sample (due at `start_ns + tick × period`).
    next_tick: u64,
    /// Real time: the plant's newest true angle since the last sample, deg.
    truth: Option<f64>,
    last_tick: Option<u64>,
    /// Whole periods the clock overran.
    pub overruns: u64,
    faults_seen: u64,
    out: VecDeque<EncoderSample>,
}

impl EncoderNode {
    /// The encoder of `profile` reading from `source`, with its `--inject encoder:…` faults
    /// (announced).
    pub fn new(profile: &Profile, source: Source) -> Result<Self, EncoderCoreError> {
        let faults = FaultInjector::for_service(profile, ServiceId::Encoder);
        for a in faults.armed() {
            tracing::warn!("encoder: injected fault armed: {a}");
        }
        let period_ns = profile.run.period_ns();
        Ok(Self {
            core: EncoderCore::new(profile)?,
            source,
            faults,
            plant_clock: InputClock::new(&topics::PLANT_STATE, Duration::from_nanos(period_ns)),
            plant_in_graph: profile.services.plant_sim,
            period_ns,
            lockstep: true,
            start_ns: 0,
            next_tick: 0,
            truth: None,
            last_tick: None,
            overruns: 0,
            faults_seen: 0,
            out: VecDeque::new(),
        })
    }

    /// Reads, injects, converts: the sample of `tick`.
    fn sample(&mut self, tick: u64) {
        let counts = match self.source.read_counts() {
            Ok(c) => {
                let (c, event) = self.faults.counts(tick, c);
                if let Some(e) = event {
                    tracing::warn!("encoder: injected fault: {e}");
                }
                Some(c)
            }
            Err(e) => {
                self.faults_seen += 1;
                tracing::debug!("encoder: {e}");
                None
            }
        };
        let before = self.core.implausible;
        let s = self.core.convert(tick, counts);
        if self.core.implausible > before {
            self.faults_seen += 1;
            tracing::warn!(
                "encoder: implausible reading {} counts at tick {tick}: rejected",
                s.counts
            );
        }
        self.last_tick = Some(tick);
        self.out.push_back(s);
    }
}

impl Node for EncoderNode {
    type Input = PlantState;
    type Output = EncoderSample;

    fn handle_start(&mut self, start: &RunControl, now_ns: u64) {
        self.lockstep = start.lockstep == 1;
        self.start_ns = start.start_ns;
        let start_fig_ns = timing::start_of(start);
        if self.lockstep {
            self.plant_clock.start(start_fig_ns);
            return;
        }
        self.next_tick = now_ns.saturating_sub(start.start_ns) / self.period_ns + 1;
        // with plant-sim in the graph its state is due from a period after the start
        if self.plant_in_graph {
            self.plant_clock
                .arm(start_fig_ns, now_ns.max(start.start_ns + self.period_ns));
        }
    }

    fn handle_input(&mut self, s: PlantState, now_ns: u64) {
        self.plant_clock.on_sample(s.header.stamp_ns, now_ns);
        if !self.lockstep {
            self.truth = Some(s.encoder_deg);
            return;
        }
        let tick = s.header.tick;
        if self.last_tick.is_some_and(|t| tick <= t) {
            return;
        }
        self.source.set_truth(s.encoder_deg);
        self.sample(tick);
    }

    fn handle_timeout(&mut self, now_ns: u64) {
        let due = self.start_ns + self.next_tick * self.period_ns;
        if self.lockstep || now_ns < due {
            return;
        }
        if now_ns > due + self.period_ns {
            let late = (now_ns - due) / self.period_ns;
            self.overruns += late;
            if self.overruns.is_power_of_two() || late > 1 {
                tracing::warn!(
                    "encoder: clock overran {late} period(s) at tick {} ({} so far)",
                    self.next_tick,
                    self.overruns
                );
            }
            self.next_tick += late;
        }
        if let Some(deg) = self.truth.take() {
            self.source.set_truth(deg);
        } else if !self.plant_clock.fresh(now_ns) {
            self.source.clear_truth();
        }
        self.plant_clock.check(now_ns);
        self.sample(self.next_tick);
        self.next_tick += 1;
    }

    fn handle_stop(&mut self, _now_ns: u64) {}

    fn poll_output(&mut self) -> Option<EncoderSample> {
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Wake {
        // the clock of the graph: an absolute sleep, or sleep-then-spin (rt.encoder.wait)
        Wake::At {
            at_ns: self.start_ns + self.next_tick * self.period_ns,
        }
    }

    fn report(&self) -> NodeReport {
        let inputs = [self.plant_clock.health(), Default::default()];
        NodeReport {
            tick: self.last_tick.unwrap_or(0),
            state: service_state::RUNNING,
            inputs,
            deadline_misses: timing::misses_of(&inputs),
            faults: self.faults_seen,
        }
    }
}

#[cfg(test)]
#[path = "node_tests.rs"]
mod tests;
