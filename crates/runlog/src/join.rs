//! The row join: joins the samples of each tick into a [`Row`] (also used to
//! turn an MCAP recording back into rows). It keeps the last 64 ticks of samples; the live run
//! takes the joined rows out after each [`Recorder::finalize`] (`rows` stays short), replay
//! leaves them in.

use std::collections::BTreeMap;

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorState, PlantState, ReferenceSample,
};

use crate::Row;

/// Joins the samples of each tick into a [`Row`] (the supervisor's live recorder; also used to
/// turn an MCAP recording back into rows).
pub struct Recorder {
    /// Encoder samples by tick.
    pub enc: BTreeMap<u64, EncoderSample>,
    /// References by tick.
    pub reference: BTreeMap<u64, ReferenceSample>,
    /// Controller status by tick.
    pub status: BTreeMap<u64, ControllerStatus>,
    /// Motor states by tick.
    pub motor: BTreeMap<u64, MotorState>,
    /// Plant states by tick.
    pub plant: BTreeMap<u64, PlantState>,
    /// Rows joined since they were last taken out.
    pub rows: Vec<Row>,
    /// The next tick to join.
    pub next_tick: u64,
    /// Time of the last row joined, s (0 before the first).
    last_t_s: f64,
    /// Control period, s.
    pub period_s: f64,
}

fn latest_le<T: Copy>(m: &BTreeMap<u64, T>, k: u64) -> Option<T> {
    m.range(..=k).next_back().map(|(_, v)| *v)
}

impl Recorder {
    /// An empty recorder for a control period of `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            enc: BTreeMap::new(),
            reference: BTreeMap::new(),
            status: BTreeMap::new(),
            motor: BTreeMap::new(),
            plant: BTreeMap::new(),
            rows: Vec::new(),
            next_tick: 0,
            last_t_s: 0.0,
            period_s,
        }
    }

    /// Turns every tick up to `upto` into a row (ticks without encoder, reference or status
    /// sample are skipped: nothing was controlled there).
    ///
    /// Only the ticks that have an encoder sample are visited, not every tick since the last
    /// call: a damaged recording's encoder tick of 10^18 must not make replay walk 10^18
    /// ticks (found by the fuzz target `mcap_replay`).
    pub fn finalize(&mut self, upto: u64) {
        if self.next_tick <= upto {
            let ticks: Vec<u64> = self
                .enc
                .range(self.next_tick..=upto)
                .map(|(k, _)| *k)
                .collect();
            for k in ticks {
                if let (Some(e), Some(r), Some(s)) = (
                    self.enc.get(&k),
                    self.reference.get(&k),
                    self.status.get(&k),
                ) {
                    let m = latest_le(&self.motor, k);
                    let p = latest_le(&self.plant, k);
                    let t_s = k as f64 * self.period_s;
                    self.rows
                        .push(Row::from_samples(t_s, e, r, s, m.as_ref(), p.as_ref()));
                    self.last_t_s = t_s;
                }
            }
            match upto.checked_add(1) {
                Some(next) => self.next_tick = next,
                None => {
                    // the last tick there is: joined once, never again
                    self.next_tick = u64::MAX;
                    self.enc.remove(&u64::MAX);
                }
            }
        }
        let keep = upto.saturating_sub(64);
        self.enc = self.enc.split_off(&keep);
        self.reference = self.reference.split_off(&keep);
        self.status = self.status.split_off(&keep);
        self.motor = self.motor.split_off(&keep);
        self.plant = self.plant.split_off(&keep);
    }
}

impl Recorder {
    /// Time of the last row, s (0 before the first).
    pub fn last_t_s(&self) -> f64 {
        self.last_t_s
    }

    /// The newest motor state (by stamp).
    pub fn last_motor(&self) -> Option<MotorState> {
        self.motor
            .values()
            .max_by_key(|m| m.header.stamp_ns)
            .copied()
    }

    /// The newest plant state (by stamp).
    pub fn last_plant(&self) -> Option<PlantState> {
        self.plant
            .values()
            .max_by_key(|p| p.header.stamp_ns)
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn put(r: &mut Recorder, tick: u64) {
        let mut e = EncoderSample::default();
        e.header.tick = tick;
        let mut f = ReferenceSample::default();
        f.header.tick = tick;
        let mut s = ControllerStatus::default();
        s.header.tick = tick;
        r.enc.insert(tick, e);
        r.reference.insert(tick, f);
        r.status.insert(tick, s);
    }

    /// A tick far ahead (a damaged recording) is joined without walking the ticks between
    /// (the fuzz target `mcap_replay` found replay hanging on one), and so is the last tick.
    #[test]
    fn far_ticks_join_at_once() {
        let mut r = Recorder::new(0.001);
        put(&mut r, 3);
        put(&mut r, 1_000_000_000_000_000_000);
        r.finalize(1_000_000_000_000_000_000);
        assert_eq!(r.rows.len(), 2);
        assert_eq!(r.next_tick, 1_000_000_000_000_000_001);
        put(&mut r, u64::MAX);
        r.finalize(u64::MAX);
        r.finalize(u64::MAX);
        assert_eq!(r.rows.len(), 3, "tick u64::MAX joined once");
        // before next_tick: never joined again
        put(&mut r, 5);
        r.finalize(u64::MAX);
        assert_eq!(r.rows.len(), 3);
    }
}
