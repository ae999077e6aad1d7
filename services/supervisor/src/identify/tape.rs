//! What a rig measures, from a recording, by tick: the applied command and the drive's speed
//! (`polyknee/motor/state`), its torque where the drive reports it, and the AMT203-V's knee
//! angle and rod length (`polyknee/encoder`). Never `polyknee/plant/state`: that exists only
//! in simulation.

use polyknee_common::msg::{EncoderSample, MotorState, drive_state, encoder_status, motor_sensing};

/// One tick with every signal the fit reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Tick.
    pub tick: u64,
    /// Speed the motor service applied after its guards, rpm.
    pub applied_rpm: f64,
    /// The drive's speed at the start and end of the period, rpm.
    pub speed_start_rpm: f64,
    /// The drive's speed at the end of the period, rpm.
    pub speed_rpm: f64,
    /// The drive's torque at the start of the period, mN·m (`None`: not reported).
    pub torque_mnm: Option<f64>,
    /// The AMT203-V's knee angle at the tick, deg (`None`: no valid reading).
    pub knee_deg: Option<f64>,
    /// Its rod length, mm.
    pub rod_mm: Option<f64>,
    /// The drive was enabled and following (running or holding).
    pub enabled: bool,
}

/// The recording's samples, ordered by tick, only ticks with a motor state.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    /// Samples by tick (gaps where the recording has none).
    pub samples: Vec<Sample>,
    /// Control period, s.
    pub period_s: f64,
}

impl Tape {
    /// Joins motor states and encoder samples by tick (the first of each per tick).
    pub fn new(motor: &[MotorState], encoder: &[EncoderSample], period_s: f64) -> Self {
        let mut enc = std::collections::BTreeMap::new();
        for e in encoder {
            enc.entry(e.header.tick).or_insert(*e);
        }
        let mut by_tick = std::collections::BTreeMap::new();
        for m in motor {
            by_tick.entry(m.header.tick).or_insert(*m);
        }
        let samples = by_tick
            .into_values()
            .map(|m| {
                let e = enc
                    .get(&m.header.tick)
                    .filter(|e| e.status == encoder_status::OK && e.knee_deg.is_finite());
                let finite = |v: f64| v.is_finite().then_some(v);
                Sample {
                    tick: m.header.tick,
                    applied_rpm: if m.applied_rpm.is_finite() {
                        m.applied_rpm
                    } else {
                        0.0
                    },
                    speed_start_rpm: m.speed_start_rpm,
                    speed_rpm: m.speed_rpm,
                    torque_mnm: (m.sensing & motor_sensing::TORQUE != 0)
                        .then_some(m.torque_mnm)
                        .and_then(finite),
                    knee_deg: e.map(|e| e.knee_deg),
                    rod_mm: e.map(|e| e.rod_mm).and_then(finite),
                    enabled: matches!(m.drive_state, drive_state::RUNNING | drive_state::HOLDING)
                        && m.speed_rpm.is_finite()
                        && m.speed_start_rpm.is_finite(),
                }
            })
            .collect();
        Self { samples, period_s }
    }

    /// Seconds of samples.
    pub fn duration_s(&self) -> f64 {
        self.samples.len() as f64 * self.period_s
    }

    /// Whether the drive reported its torque in most ticks.
    pub fn has_torque(&self) -> bool {
        let n = self
            .samples
            .iter()
            .filter(|s| s.torque_mnm.is_some())
            .count();
        n * 2 > self.samples.len()
    }

    /// Largest |applied command|, rpm.
    pub fn max_applied_rpm(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.applied_rpm.abs())
            .fold(0.0, f64::max)
    }

    /// Largest |measured speed|, rpm.
    pub fn max_speed_rpm(&self) -> f64 {
        self.samples
            .iter()
            .filter(|s| s.enabled)
            .map(|s| s.speed_rpm.abs())
            .fold(0.0, f64::max)
    }

    /// Segments of at most `len` consecutive ticks (no gap, drive enabled, a valid encoder
    /// reading at the first) in `[from, to)` of the samples' indexes: multiple shooting
    /// restarts the simulation at each one's first tick. Shorter remnants under `len / 2`
    /// are dropped.
    pub fn segments(&self, from: usize, to: usize, len: usize) -> Vec<std::ops::Range<usize>> {
        let mut out = Vec::new();
        let mut i = from;
        let to = to.min(self.samples.len());
        while i < to {
            // a start with a reading, the drive enabled
            if !(self.samples[i].enabled && self.samples[i].rod_mm.is_some()) {
                i += 1;
                continue;
            }
            let mut j = i + 1;
            while j < to
                && j - i < len
                && self.samples[j].enabled
                && self.samples[j].tick == self.samples[j - 1].tick + 1
            {
                j += 1;
            }
            if j - i >= len / 2 {
                out.push(i..j);
            }
            i = j;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::Header;

    fn motor(tick: u64, state: u32) -> MotorState {
        MotorState {
            header: Header {
                tick,
                ..Header::default()
            },
            drive_state: state,
            sensing: motor_sensing::TORQUE,
            torque_mnm: 3.0,
            ..MotorState::default()
        }
    }

    fn enc(tick: u64, status: u32) -> EncoderSample {
        EncoderSample {
            header: Header {
                tick,
                ..Header::default()
            },
            status,
            knee_deg: 20.0,
            rod_mm: 120.0,
            ..EncoderSample::default()
        }
    }

    #[test]
    fn segments_break_at_gaps_and_disabled_ticks_and_start_on_a_reading() {
        let mut m: Vec<_> = (0..40).map(|k| motor(k, drive_state::RUNNING)).collect();
        m.retain(|s| s.header.tick != 20); // a gap
        m[5].drive_state = drive_state::FAULT;
        let mut e: Vec<_> = (0..40).map(|k| enc(k, encoder_status::OK)).collect();
        e[6].status = encoder_status::NO_READING;
        let tape = Tape::new(&m, &e, 0.002);
        assert!(tape.has_torque());
        assert_eq!(tape.samples[6].knee_deg, None);
        let segs = tape.segments(0, tape.samples.len(), 8);
        let ticks: Vec<(u64, u64)> = segs
            .iter()
            .map(|r| (tape.samples[r.start].tick, tape.samples[r.end - 1].tick))
            .collect();
        // 0..4 (fault at 5), 7.. (6 has no reading), broken at the gap 20 and by length 8
        assert_eq!(ticks[0], (0, 4));
        assert_eq!(ticks[1], (7, 14));
        assert!(
            ticks
                .iter()
                .all(|&(a, b)| !(a..=b).contains(&20) && b - a < 8)
        );
    }
}
