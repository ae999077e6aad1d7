//! The fused rod estimator: the motor's encoder (the drive's position actual, fine and
//! relative) predicts the rod between two AMT203-V counts (coarse and absolute), which correct
//! it. A two-state Kalman filter (docs/MODELS.md "Fused feedback"); no I/O, no clock.
//!
//! State, at the instant of the newest motor sample: s = (r, d), r the rod length (mm), d the
//! drift (mm/s), the rod speed the motor does not drive (leakage, oil compression, the pump's
//! and the areas' gain errors). Per control period:
//!
//! 1. **Time update** with the motor's travel since its last sample. The pump is a
//!    positive-displacement machine: Δn motor turns move Δr = 60·G·Δn of rod (G the rod-speed
//!    gain per rpm of [`crate::control::ControlModel`], G_ext = Dₘ/(gear·60·A1) when the motor
//!    turns forward, G_ret with A2 backward), so
//!    r ← r + Δr − d·Δt, d ← d, P ← F·P·Fᵀ + Q, F = [[1, −Δt], [0, 1]],
//!    Q = diag(σ_t²·k + (σ_g·Δr)², σ_d²·Δt) over k periods (`travel_sigma_mm` per period,
//!    `gain_sigma` of the travel, `drift_rate_sigma` the drift's random walk).
//!    Increments are differenced in wrapping INT32 arithmetic, so a wrap of 0x6064 is no jump.
//!    A step that no motor speed could make (more than the speeds reported, + 50 % + 2 counts)
//!    is a drive that re-based its position (restarted): the speeds carry that step instead and
//!    the new position becomes the reference ([`FusedEstimate::rebases`]).
//! 2. **Extrapolation** to the encoder's instant, `lead` periods after the motor sample (one in
//!    lockstep: the drive's answer to SYNC k reaches the controller with sample k + 1):
//!    e = G·n̄·lead·T with n̄ the mean of the reported start and end speeds.
//! 3. **Measurement update** with the AMT203-V's rod length z (through the linkage):
//!    z = r + e − d·lead·T + v, H = [1, −lead·T], R = σ_z² (`encoder_sigma_mm`).
//!    Innovation y, S = H·P·Hᵀ + R; a reading with |y| > max(`gate_sigma`·√S, `gate_min_mm`)
//!    is implausible and not used; after `lose_lock_after` of them in a row the filter reports
//!    it has lost lock ([`Lock::Lost`]) and goes on predicting from the motor alone until
//!    [`FusedEstimator::reset`].
//!
//! Output: r̂ at the encoder's instant (r + e − d·lead·T), its standard deviation √(H·P·Hᵀ),
//! the rod speed G·n_end − d, the drift, the lock state and the counters.
//!
//! The filter is the standard load-side estimator of an indirect drive from its motor encoder
//! (Chen & Tomizuka, IEEE/ASME Trans. Mechatronics 19(1), 2014, "Direct Joint Space State
//! Estimation in Robots With Multiple Elastic Joints": a kinematic Kalman filter with the motor
//! side as the input and the load-side sensor as the correction), written for a pump: the
//! "transmission" is displacement over area, and its compliance and leakage are the drift d.

use crate::control::{ControlModel, Direction};
use crate::validate::{ConfigError, check_range, check_range_u64};

/// Estimator tuning (`controller.fusion`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Standard deviation of the AMT203-V's rod length, mm (its count through the linkage,
    /// 0.15 mm/√12 ≈ 0.043 mm, plus the ±1-count flicker: 0.1 mm).
    pub encoder_sigma_mm: f64,
    /// Standard deviation of the unmodelled rod travel per period, mm (oil compression as the
    /// load changes, the makeup valves): 0.002 mm.
    pub travel_sigma_mm: f64,
    /// Relative standard deviation of the motor-predicted travel (pump and area gain): 0.02.
    pub gain_sigma: f64,
    /// The drift's random walk, mm/s per √s (how fast leakage and gain error may change):
    /// 1 mm/s/√s.
    pub drift_rate_sigma: f64,
    /// An innovation beyond this many standard deviations is an implausible reading: 6.
    pub gate_sigma: f64,
    /// ... but never one smaller than this, mm (a few counts): 0.6 mm.
    pub gate_min_mm: f64,
    /// Implausible readings in a row after which the filter has lost lock: 25 (50 ms at 500 Hz).
    pub lose_lock_after: u64,
    /// Motor-measured rod travel with the AMT203-V's counts unchanged that makes the encoder
    /// frozen, mm (0.8 mm ≈ 0.5° of knee, five counts: a live encoder's counts change within
    /// one or two).
    pub freeze_travel_mm: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            encoder_sigma_mm: 0.1,
            travel_sigma_mm: 0.002,
            gain_sigma: 0.02,
            drift_rate_sigma: 1.0,
            gate_sigma: 6.0,
            gate_min_mm: 0.6,
            lose_lock_after: 25,
            freeze_travel_mm: 0.8,
        }
    }
}

impl FusionConfig {
    /// Checks every field's range; `prefix` is the dotted section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            prefix,
            "encoder_sigma_mm",
            self.encoder_sigma_mm,
            1e-4,
            10.0,
            "mm",
        )?;
        check_range(
            prefix,
            "travel_sigma_mm",
            self.travel_sigma_mm,
            1e-6,
            1.0,
            "mm",
        )?;
        check_range(prefix, "gain_sigma", self.gain_sigma, 0.0, 1.0, "")?;
        check_range(
            prefix,
            "drift_rate_sigma",
            self.drift_rate_sigma,
            1e-4,
            1000.0,
            "mm/s/√s",
        )?;
        check_range(prefix, "gate_sigma", self.gate_sigma, 2.0, 100.0, "")?;
        check_range(prefix, "gate_min_mm", self.gate_min_mm, 0.0, 100.0, "mm")?;
        check_range_u64(
            prefix,
            "lose_lock_after",
            self.lose_lock_after,
            1,
            100_000,
            "readings",
        )?;
        check_range(
            prefix,
            "freeze_travel_mm",
            self.freeze_travel_mm,
            0.01,
            100.0,
            "mm",
        )
    }
}

/// One motor sample: the drive's position actual and the speeds of the period it answers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorSample {
    /// The tick of the command the sample answers (its position is the period's start).
    pub tick: u64,
    /// Position actual 0x6064, increments (wrapping INT32).
    pub position_inc: i32,
    /// Speed at the start of the period, rpm.
    pub speed_start_rpm: f64,
    /// Speed at the end of the period, rpm.
    pub speed_rpm: f64,
}

/// Whether the filter still follows the AMT203-V.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lock {
    /// Not started: no motor sample and encoder reading yet.
    Waiting,
    /// Motor and encoder agree.
    Locked,
    /// `lose_lock_after` implausible readings in a row: the estimate is the motor's alone.
    Lost,
}

/// The estimate at the encoder's instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedEstimate {
    /// Rod length, mm.
    pub rod_mm: f64,
    /// Its standard deviation, mm.
    pub sigma_mm: f64,
    /// Rod speed, mm/s.
    pub rod_mm_s: f64,
    /// The drift d, mm/s (rod speed the motor does not drive).
    pub drift_mm_s: f64,
    /// Lock state.
    pub lock: Lock,
    /// Readings rejected as implausible so far.
    pub rejected: u64,
    /// Motor positions found re-based (a drive restart) so far.
    pub rebases: u64,
}

/// The estimator; see the module doc. Calling contract per control period:
/// [`FusedEstimator::motor`] with each new motor sample, then [`FusedEstimator::correct`] with
/// the period's encoder reading (rod mm, tick) or none, then read the result.
#[derive(Debug, Clone)]
pub struct FusedEstimator {
    cfg: FusionConfig,
    gain_extend_mm_per_turn: f64,
    gain_retract_mm_per_turn: f64,
    turns_per_inc: f64,
    max_turns_per_s: f64,
    period_s: f64,
    started: bool,
    last: Option<MotorSample>,
    r_mm: f64,
    d_mm_s: f64,
    p: [[f64; 2]; 2],
    lock: Lock,
    rejected_in_row: u64,
    rejected: u64,
    rebases: u64,
    /// Lead of the last extrapolation (encoder tick − motor tick), s.
    lead_s: f64,
    extrapolated_mm: f64,
}

impl FusedEstimator {
    /// An estimator for the pump and cylinder of `model`, a motor encoder of
    /// `counts_per_turn`, at `period_s`. `cfg` must have been validated.
    pub fn new(
        cfg: &FusionConfig,
        model: &ControlModel,
        counts_per_turn: u64,
        period_s: f64,
    ) -> Self {
        Self {
            cfg: cfg.clone(),
            gain_extend_mm_per_turn: 60.0 * model.gain_mm_s_per_rpm(Direction::Extend),
            gain_retract_mm_per_turn: 60.0 * model.gain_mm_s_per_rpm(Direction::Retract),
            turns_per_inc: 1.0 / counts_per_turn.max(1) as f64,
            max_turns_per_s: model.max_speed_rpm / 60.0,
            period_s,
            started: false,
            last: None,
            r_mm: 0.0,
            d_mm_s: 0.0,
            p: [[0.0; 2]; 2],
            lock: Lock::Waiting,
            rejected_in_row: 0,
            rejected: 0,
            rebases: 0,
            lead_s: 0.0,
            extrapolated_mm: 0.0,
        }
    }

    /// Forgets the state: the next motor sample and reading start the filter again at the
    /// reading (tracking restarts, or the wearer re-arms after a lost lock).
    pub fn reset(&mut self) {
        self.started = false;
        self.last = None;
        self.lock = Lock::Waiting;
        self.rejected_in_row = 0;
        self.d_mm_s = 0.0;
    }

    /// Rod travel of `turns` motor turns, mm.
    fn travel_mm(&self, turns: f64) -> f64 {
        if turns >= 0.0 {
            turns * self.gain_extend_mm_per_turn
        } else {
            turns * self.gain_retract_mm_per_turn
        }
    }

    /// The motor turns the speeds of `s` give over `periods` periods.
    fn turns_of_speeds(&self, s: &MotorSample, periods: f64) -> f64 {
        0.5 * (s.speed_start_rpm + s.speed_rpm) / 60.0 * self.period_s * periods
    }

    /// A new motor sample: the time update from the last one (module doc, 1). Returns the rod
    /// travel the motor measured since the last sample, mm (0 for the first, or a re-based one
    /// carried by its speeds); a sample with non-finite speeds, or older than the last, is
    /// ignored (`None`).
    pub fn motor(&mut self, s: &MotorSample) -> Option<f64> {
        if !(s.speed_start_rpm.is_finite() && s.speed_rpm.is_finite()) {
            return None;
        }
        let Some(last) = self.last else {
            self.last = Some(*s);
            return Some(0.0);
        };
        if s.tick <= last.tick {
            return None;
        }
        let periods = (s.tick - last.tick) as f64;
        let dt = periods * self.period_s;
        let measured =
            f64::from(s.position_inc.wrapping_sub(last.position_inc)) * self.turns_per_inc;
        let by_speed = self.turns_of_speeds(&last, periods);
        let limit = 1.5 * (by_speed.abs().max(self.turns_of_speeds(s, periods).abs()))
            + 2.0 * self.turns_per_inc;
        let plausible =
            measured.abs() <= limit.min(1.5 * self.max_turns_per_s * dt + 2.0 * self.turns_per_inc);
        let turns = if plausible {
            measured
        } else {
            self.rebases += 1;
            by_speed
        };
        self.last = Some(*s);
        let travel = self.travel_mm(turns);
        if self.started {
            self.r_mm += travel - self.d_mm_s * dt;
            let [[p00, p01], [_, p11]] = self.p;
            // F P Fᵀ with F = [[1, −dt], [0, 1]]
            let n00 = p00 - 2.0 * dt * p01 + dt * dt * p11;
            let n01 = p01 - dt * p11;
            let q_r =
                self.cfg.travel_sigma_mm.powi(2) * periods + (self.cfg.gain_sigma * travel).powi(2);
            let q_d = self.cfg.drift_rate_sigma.powi(2) * dt;
            self.p = [[n00 + q_r, n01], [n01, p11 + q_d]];
        }
        Some(travel)
    }

    /// The period's AMT203-V reading (`rod_mm` at `tick`, `None`: no new reading): the
    /// extrapolation and measurement update of the module doc (2, 3); returns the estimate, or
    /// `None` while no motor sample has come.
    pub fn correct(&mut self, tick: u64, rod_mm: Option<f64>) -> Option<FusedEstimate> {
        let last = self.last?;
        let lead_periods = tick.saturating_sub(last.tick) as f64;
        self.lead_s = lead_periods * self.period_s;
        self.extrapolated_mm = self.travel_mm(self.turns_of_speeds(&last, lead_periods));
        let z = rod_mm.filter(|z| z.is_finite());
        if !self.started {
            let z = z?;
            // start at the reading: r is at the motor's instant, the reading at the encoder's
            self.r_mm = z - self.extrapolated_mm;
            self.d_mm_s = 0.0;
            let s2 = self.cfg.encoder_sigma_mm.powi(2);
            // the drift starts unknown within the leakage's order (a few mm/s)
            self.p = [[s2, 0.0], [0.0, 4.0]];
            self.started = true;
            self.lock = Lock::Locked;
            return Some(self.estimate());
        }
        if let Some(z) = z {
            self.update(z);
        }
        Some(self.estimate())
    }

    fn update(&mut self, z: f64) {
        let h1 = -self.lead_s;
        let [[p00, p01], [_, p11]] = self.p;
        // P Hᵀ and S = H P Hᵀ + R with H = [1, h1]
        let ph0 = p00 + p01 * h1;
        let ph1 = p01 + p11 * h1;
        let s = ph0 + h1 * ph1 + self.cfg.encoder_sigma_mm.powi(2);
        let y = z - self.predicted_mm();
        let gate = (self.cfg.gate_sigma * s.sqrt()).max(self.cfg.gate_min_mm);
        if !(y.abs() <= gate) {
            self.rejected += 1;
            self.rejected_in_row += 1;
            if self.rejected_in_row >= self.cfg.lose_lock_after {
                self.lock = Lock::Lost;
            }
            return;
        }
        self.rejected_in_row = 0;
        if self.lock == Lock::Lost {
            // lock is found again only by a reset (a person decides)
            return;
        }
        let (k0, k1) = (ph0 / s, ph1 / s);
        self.r_mm += k0 * y;
        self.d_mm_s += k1 * y;
        // Joseph-free form, kept symmetric: P − K S Kᵀ
        let n00 = p00 - k0 * k0 * s;
        let n01 = p01 - k0 * k1 * s;
        let n11 = p11 - k1 * k1 * s;
        self.p = [[n00.max(0.0), n01], [n01, n11.max(0.0)]];
    }

    fn predicted_mm(&self) -> f64 {
        self.r_mm + self.extrapolated_mm - self.d_mm_s * self.lead_s
    }

    /// The estimate at the last reading's instant.
    pub fn estimate(&self) -> FusedEstimate {
        let h1 = -self.lead_s;
        let [[p00, p01], [_, p11]] = self.p;
        let var = p00 + 2.0 * h1 * p01 + h1 * h1 * p11;
        let speed = self.last.map_or(0.0, |s| s.speed_rpm);
        let gain = if speed >= 0.0 {
            self.gain_extend_mm_per_turn
        } else {
            self.gain_retract_mm_per_turn
        } / 60.0;
        FusedEstimate {
            rod_mm: self.predicted_mm(),
            sigma_mm: var.max(0.0).sqrt(),
            rod_mm_s: gain * speed - self.d_mm_s,
            drift_mm_s: self.d_mm_s,
            lock: self.lock,
            rejected: self.rejected,
            rebases: self.rebases,
        }
    }
}

/// The frozen-encoder cross-check: the motor measured rod travel while the AMT203-V's counts
/// stood still. A live encoder changes its count within one or two counts of travel (its
/// flicker even sooner); `freeze_travel_mm` of travel without a change is a frozen one.
#[derive(Debug, Clone)]
pub struct FreezeWatch {
    limit_mm: f64,
    last_counts: Option<u32>,
    travel_mm: f64,
}

impl FreezeWatch {
    /// A watch that trips after `limit_mm` of motor-measured travel on one count.
    pub fn new(limit_mm: f64) -> Self {
        Self {
            limit_mm,
            last_counts: None,
            travel_mm: 0.0,
        }
    }

    /// One period: the encoder's `counts` and the rod travel the motor measured since the last
    /// period, mm; true while the encoder is frozen.
    pub fn step(&mut self, counts: u32, motor_travel_mm: f64) -> bool {
        if self.last_counts == Some(counts) {
            if motor_travel_mm.is_finite() {
                self.travel_mm += motor_travel_mm.abs();
            }
        } else {
            self.last_counts = Some(counts);
            self.travel_mm = 0.0;
        }
        self.travel_mm > self.limit_mm
    }

    /// Travel since the count last changed, mm.
    pub fn travel_mm(&self) -> f64 {
        self.travel_mm
    }

    /// Starts over (a new run, or tracking restarts).
    pub fn reset(&mut self) {
        self.last_counts = None;
        self.travel_mm = 0.0;
    }
}

#[cfg(test)]
#[path = "fusion_tests.rs"]
mod tests;
