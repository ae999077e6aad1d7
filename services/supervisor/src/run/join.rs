//! The supervisor's live recorder: joins the samples of each tick into a [`Row`] (also used to
//! turn an MCAP recording back into rows). It keeps the last 64 ticks of samples; the live run
//! takes the joined rows out after each [`Recorder::finalize`] (`rows` stays short), replay
//! leaves them in.

use std::collections::BTreeMap;

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorState, PlantState, ReferenceSample,
};

use crate::record::Row;

/// Joins the samples of each tick into a [`Row`] (the supervisor's live recorder; also used to
/// turn an MCAP recording back into rows).
pub(crate) struct Recorder {
    pub(crate) enc: BTreeMap<u64, EncoderSample>,
    pub(crate) reference: BTreeMap<u64, ReferenceSample>,
    pub(crate) status: BTreeMap<u64, ControllerStatus>,
    pub(crate) motor: BTreeMap<u64, MotorState>,
    pub(crate) plant: BTreeMap<u64, PlantState>,
    /// Rows joined since they were last taken out.
    pub(crate) rows: Vec<Row>,
    pub(crate) next_tick: u64,
    /// Time of the last row joined, s (0 before the first).
    last_t_s: f64,
    pub(crate) period_s: f64,
}

fn latest_le<T: Copy>(m: &BTreeMap<u64, T>, k: u64) -> Option<T> {
    m.range(..=k).next_back().map(|(_, v)| *v)
}

impl Recorder {
    /// An empty recorder for a control period of `period_s`.
    pub(crate) fn new(period_s: f64) -> Self {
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
    pub(crate) fn finalize(&mut self, upto: u64) {
        while self.next_tick <= upto {
            let k = self.next_tick;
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
            self.next_tick += 1;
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
    pub(crate) fn last_t_s(&self) -> f64 {
        self.last_t_s
    }

    /// The newest motor state (by stamp).
    pub(crate) fn last_motor(&self) -> Option<MotorState> {
        self.motor
            .values()
            .max_by_key(|m| m.header.stamp_ns)
            .copied()
    }

    /// The newest plant state (by stamp).
    pub(crate) fn last_plant(&self) -> Option<PlantState> {
        self.plant
            .values()
            .max_by_key(|p| p.header.stamp_ns)
            .copied()
    }
}
