//! The fused rod estimator: the motor's encoder (the drive's position actual, fine and
//! relative) predicts the rod between two AMT203-V counts (coarse and absolute), which correct
//! it. A two-state Kalman filter (docs/MODELS.md "Fused feedback"); no I/O, no clock.
//!
//! State, at the instant of the newest motor sample: s = (r, d, g₊, g₋), r the rod length
//! (mm), d the drift (mm/s: leakage, oil compression, the rod speed the motor does not drive),
//! g₊ and g₋ the gain errors extending and retracting (the rod moves (1 + g) times the model's
//! displacement over area per motor turn: a loaded single-rod cylinder retracts metered by its
//! cap side, at ≈ 75 % of Dₘ/A2, docs/MODELS.md "eso-smc"). Per control period:
//!
//! 1. **Time update** with the motor's travel since its last sample. The pump is a
//!    positive-displacement machine: Δn motor turns move a = 60·G_ext·Δn (Δn > 0, cap side A1)
//!    or b = 60·G_ret·Δn (Δn < 0, annulus A2) of rod at the model's gains
//!    ([`crate::control::ControlModel`]), so
//!    r ← r + (1 + g₊)·a + (1 + g₋)·b − d·Δt, P ← F·P·Fᵀ + Q,
//!    F = I + [row r: (0, −Δt, a, b)], Q = diag(σ_t²·k + (σ_g·(a + b))², σ_d²·Δt, σ_θ²·Δt,
//!    σ_θ²·Δt) over k periods (`travel_sigma_mm` per period, `gain_sigma` of the travel,
//!    `drift_rate_sigma` and `gain_rate_sigma` the random walks). The gain errors stay within
//!    ±0.5.
//!    Increments are differenced in wrapping INT32 arithmetic, so a wrap of 0x6064 is no jump.
//!    A step that no motor speed could make (more than the speeds reported, + 50 % + 2 counts)
//!    is a drive that re-based its position (restarted): the speeds carry that step instead and
//!    the new position becomes the reference ([`FusedEstimate::rebases`]).
//! 2. **Extrapolation** to the encoder's instant, `lead` periods after the motor sample (one in
//!    lockstep: the drive's answer to SYNC k reaches the controller with sample k + 1): the
//!    travel (a_e, b_e) of n̄·lead·T turns, n̄ the mean of the reported start and end speeds.
//! 3. **Measurement update** with the AMT203-V's rod length z (through the linkage):
//!    z = r + (1 + g₊)·a_e + (1 + g₋)·b_e − d·lead·T + v, H = (1, −lead·T, a_e, b_e),
//!    R = σ_z² (`encoder_sigma_mm`).
//!    Innovation y, S = H·P·Hᵀ + R; a reading with |y| > max(`gate_sigma`·√S, `gate_min_mm`)
//!    is implausible and not used; after `lose_lock_after` of them in a row the filter reports
//!    it has lost lock ([`Lock::Lost`]) and goes on predicting from the motor alone until
//!    [`FusedEstimator::reset`].
//!
//! Output: r̂ at the encoder's instant (H·s), its standard deviation √(H·P·Hᵀ), the rod speed
//! (1 + g)·G·n_end − d, the drift, the lock state and the counters; the gain errors by
//! [`FusedEstimator::gain_errors`].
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
    /// The gain errors' random walk, per √s (the metering changes with the load): 0.02.
    pub gain_rate_sigma: f64,
    /// The gain errors' standard deviation at the start (a loaded single-rod cylinder retracts
    /// metered by its cap side, at 75 % of the model's speed): 0.2.
    pub initial_gain_sigma: f64,
    /// The leakage-per-torque state's random walk, mm/s per mN·m per √s (0.001).
    pub leak_rate_sigma: f64,
    /// Its standard deviation at the start, mm/s per mN·m (0.02: the paper's leakage
    /// coefficients at the pressures a 200 W motor makes, ≈ 0.01).
    pub initial_leak_sigma: f64,
    /// An innovation beyond this many standard deviations is an implausible reading: 6.
    pub gate_sigma: f64,
    /// ... but never one smaller than this, mm (a few counts): 0.6 mm.
    pub gate_min_mm: f64,
    /// Implausible readings in a row after which the filter has lost lock: 25 (50 ms at 500 Hz).
    pub lose_lock_after: u64,
    /// The law takes the rod speed from the estimator (the motor's measured speed through the
    /// learnt gains, less the drift) instead of its own observer's model of the drive (false).
    pub rate_to_law: bool,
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
            gain_rate_sigma: 0.02,
            initial_gain_sigma: 0.2,
            leak_rate_sigma: 0.001,
            initial_leak_sigma: 0.02,
            gate_sigma: 6.0,
            gate_min_mm: 0.6,
            lose_lock_after: 25,
            freeze_travel_mm: 0.8,
            rate_to_law: false,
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
        check_range(
            prefix,
            "gain_rate_sigma",
            self.gain_rate_sigma,
            0.0,
            10.0,
            "1/√s",
        )?;
        check_range(
            prefix,
            "initial_gain_sigma",
            self.initial_gain_sigma,
            0.0,
            1.0,
            "",
        )?;
        check_range(
            prefix,
            "leak_rate_sigma",
            self.leak_rate_sigma,
            0.0,
            10.0,
            "mm/s per mN·m per √s",
        )?;
        check_range(
            prefix,
            "initial_leak_sigma",
            self.initial_leak_sigma,
            0.0,
            10.0,
            "mm/s per mN·m",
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
    /// Torque actual 0x6077, mN·m, when the drive reports it: the pump's pressure difference
    /// that drives the leakage.
    pub torque_mnm: Option<f64>,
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
    /// The part of it the motor drives, (1 + g)·G·n, mm/s.
    pub driven_mm_s: f64,
    /// The drift d, mm/s (rod speed the motor does not drive).
    pub drift_mm_s: f64,
    /// Lock state.
    pub lock: Lock,
    /// Readings rejected as implausible so far.
    pub rejected: u64,
    /// Motor positions found re-based (a drive restart) so far.
    pub rebases: u64,
}

/// The number of states.
const N: usize = 5;
type Vec4 = nalgebra::SVector<f64, N>;
type Mat4 = nalgebra::SMatrix<f64, N, N>;

/// State indices: rod (mm), drift (mm/s), gain errors extending and retracting, leakage per
/// torque (mm/s per mN·m).
const R: usize = 0;
const D: usize = 1;
const G_EXT: usize = 2;
const G_RET: usize = 3;
const LEAK: usize = 4;
/// The gain errors are kept within ±this (a pump that moves the rod at half or 1.5 times the
/// model's displacement over area is no longer the rig the profile describes).
const GAIN_LIMIT: f64 = 0.5;

/// Rod travel of a motor motion split by direction, mm at the model's gains: (extending,
/// retracting).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Travel {
    ext_mm: f64,
    ret_mm: f64,
}

impl Travel {
    /// The travel with the gain errors of `x`, mm.
    fn with_gains(self, x: &Vec4) -> f64 {
        (1.0 + x[G_EXT]) * self.ext_mm + (1.0 + x[G_RET]) * self.ret_mm
    }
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
    x: Vec4,
    p: Mat4,
    lock: Lock,
    rejected_in_row: u64,
    rejected: u64,
    rebases: u64,
    /// Lead of the last extrapolation (encoder tick − motor tick), s.
    lead_s: f64,
    lead: Travel,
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
            x: Vec4::zeros(),
            p: Mat4::zeros(),
            lock: Lock::Waiting,
            rejected_in_row: 0,
            rejected: 0,
            rebases: 0,
            lead_s: 0.0,
            lead: Travel::default(),
        }
    }

    /// Forgets the rod and the drift: the next motor sample and reading start the filter
    /// again at the reading (tracking restarts, or after a lost lock). The gain errors it
    /// learnt are kept: they belong to the rig, not to the run.
    pub fn reset(&mut self) {
        self.started = false;
        self.last = None;
        self.lock = Lock::Waiting;
        self.rejected_in_row = 0;
        self.x[D] = 0.0;
    }

    /// Rod travel of `turns` motor turns at the model's gains, mm.
    fn travel(&self, turns: f64) -> Travel {
        if turns >= 0.0 {
            Travel {
                ext_mm: turns * self.gain_extend_mm_per_turn,
                ret_mm: 0.0,
            }
        } else {
            Travel {
                ext_mm: 0.0,
                ret_mm: turns * self.gain_retract_mm_per_turn,
            }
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
        let travel = self.travel(turns);
        let tau = last.torque_mnm.filter(|t| t.is_finite()).unwrap_or(0.0);
        if self.started {
            let mut f = Mat4::identity();
            f[(R, D)] = -dt;
            f[(R, G_EXT)] = travel.ext_mm;
            f[(R, G_RET)] = travel.ret_mm;
            f[(R, LEAK)] = -tau * dt;
            self.x[R] += travel.with_gains(&self.x) - (self.x[D] + self.x[LEAK] * tau) * dt;
            let moved = travel.ext_mm + travel.ret_mm;
            let mut q = Mat4::zeros();
            q[(R, R)] =
                self.cfg.travel_sigma_mm.powi(2) * periods + (self.cfg.gain_sigma * moved).powi(2);
            q[(D, D)] = self.cfg.drift_rate_sigma.powi(2) * dt;
            q[(G_EXT, G_EXT)] = self.cfg.gain_rate_sigma.powi(2) * dt;
            q[(G_RET, G_RET)] = self.cfg.gain_rate_sigma.powi(2) * dt;
            q[(LEAK, LEAK)] = self.cfg.leak_rate_sigma.powi(2) * dt;
            self.p = f * self.p * f.transpose() + q;
        }
        Some(travel.with_gains(&self.x))
    }

    /// The period's AMT203-V reading (`rod_mm` at `tick`, `None`: no new reading): the
    /// extrapolation and measurement update of the module doc (2, 3); returns the estimate, or
    /// `None` while no motor sample has come.
    pub fn correct(&mut self, tick: u64, rod_mm: Option<f64>) -> Option<FusedEstimate> {
        let last = self.last?;
        let lead_periods = tick.saturating_sub(last.tick) as f64;
        self.lead_s = lead_periods * self.period_s;
        self.lead = self.travel(self.turns_of_speeds(&last, lead_periods));
        let z = rod_mm.filter(|z| z.is_finite());
        if !self.started {
            let z = z?;
            // start at the reading: r is at the motor's instant, the reading at the encoder's
            self.x[D] = 0.0;
            self.x[R] = 0.0;
            self.x[R] = z - self.predicted_mm();
            let mut p = Mat4::zeros();
            p[(R, R)] = self.cfg.encoder_sigma_mm.powi(2);
            // the drift starts unknown within the leakage's order (a few mm/s)
            p[(D, D)] = 4.0;
            // the gain errors within the metering of a loaded single-rod cylinder (±25 %)
            let g0 = self.cfg.initial_gain_sigma.powi(2);
            p[(G_EXT, G_EXT)] = if self.p[(G_EXT, G_EXT)] > 0.0 {
                self.p[(G_EXT, G_EXT)]
            } else {
                g0
            };
            p[(G_RET, G_RET)] = if self.p[(G_RET, G_RET)] > 0.0 {
                self.p[(G_RET, G_RET)]
            } else {
                g0
            };
            p[(LEAK, LEAK)] = if self.p[(LEAK, LEAK)] > 0.0 {
                self.p[(LEAK, LEAK)]
            } else {
                self.cfg.initial_leak_sigma.powi(2)
            };
            self.p = p;
            self.started = true;
            self.lock = Lock::Locked;
            return Some(self.estimate());
        }
        if let Some(z) = z {
            self.update(z);
        }
        Some(self.estimate())
    }

    /// The torque of the newest motor sample, mN·m (0 without one).
    fn lead_torque_mnm(&self) -> f64 {
        self.last
            .and_then(|s| s.torque_mnm)
            .filter(|t| t.is_finite())
            .unwrap_or(0.0)
    }

    /// H of the reading: z = r + (1 + g)·lead travel − (d + c·τ)·lead.
    fn h(&self) -> Vec4 {
        Vec4::from([
            1.0,
            -self.lead_s,
            self.lead.ext_mm,
            self.lead.ret_mm,
            -self.lead_torque_mnm() * self.lead_s,
        ])
    }

    fn update(&mut self, z: f64) {
        let h = self.h();
        let ph = self.p * h;
        let s = h.dot(&ph) + self.cfg.encoder_sigma_mm.powi(2);
        let y = z - self.predicted_mm();
        let gate = (self.cfg.gate_sigma * s.sqrt()).max(self.cfg.gate_min_mm);
        if y.is_nan() || y.abs() > gate {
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
        let k = ph / s;
        self.x += k * y;
        for g in [G_EXT, G_RET] {
            self.x[g] = self.x[g].clamp(-GAIN_LIMIT, GAIN_LIMIT);
        }
        // P − K S Kᵀ, kept symmetric
        let p = self.p - k * k.transpose() * s;
        self.p = (p + p.transpose()) * 0.5;
        for i in 0..N {
            self.p[(i, i)] = self.p[(i, i)].max(0.0);
        }
    }

    fn predicted_mm(&self) -> f64 {
        self.x[R] + self.lead.with_gains(&self.x)
            - (self.x[D] + self.x[LEAK] * self.lead_torque_mnm()) * self.lead_s
    }

    /// The leakage learnt: rod speed per mN·m of motor torque, mm/s per mN·m.
    pub fn leak_mm_s_per_mnm(&self) -> f64 {
        self.x[LEAK]
    }

    /// The gain errors learnt, (extending, retracting): the rod moves (1 + g) times the
    /// model's displacement over area per motor turn.
    pub fn gain_errors(&self) -> (f64, f64) {
        (self.x[G_EXT], self.x[G_RET])
    }

    /// The estimate at the last reading's instant.
    pub fn estimate(&self) -> FusedEstimate {
        let h = self.h();
        let var = h.dot(&(self.p * h));
        let speed = self.last.map_or(0.0, |s| s.speed_rpm);
        let per_s = self.travel(speed / 60.0);
        FusedEstimate {
            rod_mm: self.predicted_mm(),
            sigma_mm: var.max(0.0).sqrt(),
            rod_mm_s: per_s.with_gains(&self.x) - self.x[D] - self.x[LEAK] * self.lead_torque_mnm(),
            driven_mm_s: per_s.with_gains(&self.x),
            drift_mm_s: self.x[D],
            lock: self.lock,
            rejected: self.rejected,
            rebases: self.rebases,
        }
    }
}

/// The frozen-encoder cross-check: the motor measured net rod travel while the AMT203-V's
/// counts stood still. A live encoder changes its count within one or two counts of travel (its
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

    /// One period: the encoder's `counts` and the signed rod travel the motor measured since
    /// the last period, mm; true while the encoder is frozen. The travel counts net: a motor
    /// that dithers back and forth inside one count (a hold, a reversal) moves no count.
    pub fn step(&mut self, counts: u32, motor_travel_mm: f64) -> bool {
        if self.last_counts == Some(counts) {
            if motor_travel_mm.is_finite() {
                self.travel_mm += motor_travel_mm;
            }
        } else {
            self.last_counts = Some(counts);
            self.travel_mm = 0.0;
        }
        self.travel_mm.abs() > self.limit_mm
    }

    /// Net travel since the count last changed, mm (its magnitude).
    pub fn travel_mm(&self) -> f64 {
        self.travel_mm.abs()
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
