//! Rod state observer: x, ẋ, ẍ from the quantised rod length and the known speed command
//! (docs/MODELS.md, where it departs from the printed text: the SMC needs ẋ and ẍ, which a 12-bit encoder does not give).
//!
//! Structure: a model-based predictor plus a measurement correction.
//! - Prediction: the drive model of [`ControlModel`] (ω̈ = ω_m²(u − ω) − 2ζω_m·ω̇, with the
//!   acceleration and speed limits) driven by the command actually sent, and the rod
//!   ẋ = G(ω)·ω + d, G = G_ext or G_ret by the sign of ω. Integrated with RK4 substeps of at
//!   most `max_substep_us`.
//! - Correction: a 2-state Luenberger correction of (x, d) with the rod-length innovation, both
//!   error poles at z = exp(−2π·`bandwidth_hz`·T). `d` (mm/s) is a slowly varying rod-speed bias:
//!   leakage, gain error between model and reality.
//!
//! Velocity and acceleration come from the model states (ẋ = G·ω + d, ẍ = G·ω̇), not from
//! differences of the quantised measurement, so a one-count step moves ẋ by only
//! l2·count (≈ 0.3 mm/s at 5 Hz, 500 Hz, 0.15 mm) instead of count/period (75 mm/s).
//! No I/O; the period is fixed at construction.

use super::drive_step::{DriveState, drive_substep};
use super::model::ControlModel;
use crate::validate::{ConfigError, check_range};

/// Observer tuning (`controller.observer`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// Bandwidth of the (x, d) correction, Hz (double pole). Lower: smoother ẋ under
    /// quantisation; higher: faster bias tracking. Default 3 Hz (tuned with the SMC defaults on
    /// the test plant: 2–5 Hz all track within 0.05 mm; 3 Hz had the smallest error).
    pub bandwidth_hz: f64,
    /// Largest integration substep of the model prediction, µs. Default 250 µs.
    pub max_substep_us: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            bandwidth_hz: 3.0,
            max_substep_us: 250.0,
        }
    }
}

impl ObserverConfig {
    /// Checks every field's range.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(prefix, "bandwidth_hz", self.bandwidth_hz, 0.01, 200.0, "Hz")?;
        check_range(
            prefix,
            "max_substep_us",
            self.max_substep_us,
            1.0,
            100_000.0,
            "µs",
        )
    }
}

/// Estimated rod state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodEstimate {
    /// Rod length x̂, mm.
    pub rod_mm: f64,
    /// Rod speed ẋ̂, mm/s.
    pub rod_mm_s: f64,
    /// Rod acceleration ẍ̂, mm/s².
    pub rod_mm_s2: f64,
    /// Rod-speed bias d̂ included in `rod_mm_s`, mm/s: the part of the rod speed the motor
    /// does not drive (leakage, gain error); `rod_mm_s − bias_mm_s` = G·ω̂.
    pub bias_mm_s: f64,
}

/// The observer. Calling contract per control period: [`RodObserver::correct`] with the
/// measurement of this instant (skip it when there is none), read [`RodObserver::estimate`],
/// then [`RodObserver::predict`] with the command sent for the coming period.
#[derive(Debug, Clone)]
pub struct RodObserver {
    model: ControlModel,
    substeps: u32,
    h_s: f64,
    period_s: f64,
    l1: f64,
    l2_per_s: f64,
    bias_limit_mm_s: f64,
    initialized: bool,
    x_mm: f64,
    w_rpm: f64,
    wd_rpm_s: f64,
    d_mm_s: f64,
}

impl RodObserver {
    /// A new observer, not yet initialised (the first [`RodObserver::reset`] starts it).
    /// `cfg`, `model` and `period_s` (> 0) must have been validated.
    pub fn new(cfg: &ObserverConfig, model: &ControlModel, period_s: f64) -> Self {
        let substeps = super::model::substeps(period_s, cfg.max_substep_us);
        let p = (-2.0 * std::f64::consts::PI * cfg.bandwidth_hz * period_s).exp();
        Self {
            model: *model,
            substeps,
            h_s: period_s / substeps as f64,
            period_s,
            l1: 1.0 - p * p,
            l2_per_s: (1.0 - p).powi(2) / period_s,
            bias_limit_mm_s: model.bias_limit_mm_s(),
            initialized: false,
            x_mm: 0.0,
            w_rpm: 0.0,
            wd_rpm_s: 0.0,
            d_mm_s: 0.0,
        }
    }

    /// Starts the observer at rest at `rod_mm` (zero motor speed, zero bias). A non-finite
    /// `rod_mm` leaves it uninitialised.
    pub fn reset(&mut self, rod_mm: f64) {
        self.initialized = rod_mm.is_finite();
        self.x_mm = if self.initialized { rod_mm } else { 0.0 };
        self.w_rpm = 0.0;
        self.wd_rpm_s = 0.0;
        self.d_mm_s = 0.0;
    }

    /// Whether a reset with a finite rod length has happened.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Measurement update with the rod length measured at this instant, mm. A non-finite
    /// value, or an uninitialised observer, leaves the state unchanged.
    pub fn correct(&mut self, measured_rod_mm: f64) {
        if !self.initialized || !measured_rod_mm.is_finite() {
            return;
        }
        let innovation = measured_rod_mm - self.x_mm;
        self.x_mm += self.l1 * innovation;
        self.d_mm_s = (self.d_mm_s + self.l2_per_s * innovation)
            .clamp(-self.bias_limit_mm_s, self.bias_limit_mm_s);
    }

    /// Time update over one period with the speed command sent for it, rpm (saturated to the
    /// model's limit; a non-finite command counts as 0, which is what the drive gets then).
    pub fn predict(&mut self, command_rpm: f64) {
        if !self.initialized {
            return;
        }
        let u = self.model.applied_rpm(command_rpm);
        for _ in 0..self.substeps {
            self.substep(u);
        }
        self.x_mm += self.d_mm_s * self.period_s;
    }

    /// The current estimate (after [`RodObserver::correct`]); NaN when uninitialised.
    pub fn estimate(&self) -> RodEstimate {
        if !self.initialized {
            return RodEstimate {
                rod_mm: f64::NAN,
                rod_mm_s: f64::NAN,
                rod_mm_s2: f64::NAN,
                bias_mm_s: f64::NAN,
            };
        }
        let g = if self.w_rpm == 0.0 {
            self.model.gain_for_speed(self.wd_rpm_s)
        } else {
            self.model.gain_for_speed(self.w_rpm)
        };
        RodEstimate {
            rod_mm: self.x_mm,
            rod_mm_s: g * self.w_rpm + self.d_mm_s,
            rod_mm_s2: g * self.wd_rpm_s,
            bias_mm_s: self.d_mm_s,
        }
    }

    /// The modelled motor speed, rpm.
    pub fn motor_speed_rpm(&self) -> f64 {
        self.w_rpm
    }

    /// The estimated rod-speed bias d (model minus reality, with sign: reality = G·ω + d), mm/s.
    pub fn bias_mm_s(&self) -> f64 {
        self.d_mm_s
    }

    /// Correction gains (l1, l2 in 1/s) of the (x, d) update.
    pub fn gains(&self) -> (f64, f64) {
        (self.l1, self.l2_per_s)
    }

    /// One RK4 substep of (x, ω, ω̇) with the command held, then the drive limits.
    fn substep(&mut self, u: f64) {
        let m = &self.model;
        let s = DriveState {
            x_mm: self.x_mm,
            w_rpm: self.w_rpm,
            wd_rpm_s: self.wd_rpm_s,
        };
        let s = drive_substep(m, s, self.h_s, u, |w| m.gain_for_speed(w));
        (self.x_mm, self.w_rpm, self.wd_rpm_s) = (s.x_mm, s.w_rpm, s.wd_rpm_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 0.002;

    fn observer() -> RodObserver {
        let mut o = RodObserver::new(&ObserverConfig::default(), &ControlModel::default(), T);
        o.reset(80.0);
        o
    }

    #[test]
    fn correction_poles_are_at_the_bandwidth() {
        let o = observer();
        let (l1, l2) = o.gains();
        // error matrix [[1-l1, (1-l1)T], [-l2, 1-l2 T]]: trace 2p, det p²
        let p = (-2.0 * std::f64::consts::PI * ObserverConfig::default().bandwidth_hz * T).exp();
        let tr = (1.0 - l1) + (1.0 - l2 * T);
        let det = (1.0 - l1) * (1.0 - l2 * T) + l2 * (1.0 - l1) * T;
        assert!((tr - 2.0 * p).abs() < 1e-12 && (det - p * p).abs() < 1e-12);
    }

    #[test]
    fn model_prediction_reaches_the_steady_rod_speed() {
        let mut o = observer();
        for _ in 0..500 {
            o.predict(1000.0);
        }
        let e = o.estimate();
        // 1000 rpm × 0.0070736 mm/s per rpm
        assert!((e.rod_mm_s - 7.0736).abs() < 1e-3, "{e:?}");
        assert!(e.rod_mm_s2.abs() < 1e-3);
        for _ in 0..500 {
            o.predict(-1000.0);
        }
        assert!((o.estimate().rod_mm_s + 9.4314).abs() < 1e-3);
    }

    #[test]
    fn quantisation_steps_give_no_velocity_spike() {
        // one count step at rest: ẋ moves by l2·count, not count/period (75 mm/s)
        let mut o = observer();
        o.correct(80.15);
        let (_, l2) = o.gains();
        assert!((o.estimate().rod_mm_s - l2 * 0.15).abs() < 1e-9);
        assert!(o.estimate().rod_mm_s < 0.3);
        // at rest, the measurement flickers between two counts 0.15 mm apart at 36 Hz
        let mut o = observer();
        let mut max_v: f64 = 0.0;
        for k in 0..2000 {
            let y = if (k / 7) % 2 == 0 { 80.0 } else { 80.15 };
            o.correct(y);
            max_v = max_v.max(o.estimate().rod_mm_s.abs());
            o.predict(0.0);
        }
        // a raw difference would give 0.15 mm / 2 ms = 75 mm/s
        assert!(max_v < 2.0, "max |v| = {max_v} mm/s");
    }

    #[test]
    fn leakage_bias_is_estimated() {
        // reality moves 3 % slower than the model at 2000 rpm
        let mut o = observer();
        let v_true = 0.97 * 2000.0 * ControlModel::default().gain_extend_mm_s_per_rpm;
        let mut x_true = 80.0;
        let (mut sum_v, mut sum_d, mut max_dev) = (0.0, 0.0, 0.0f64);
        for k in 0..3500 {
            o.correct((x_true / 0.15_f64).round() * 0.15);
            let e = o.estimate();
            if k >= 3000 {
                sum_v += e.rod_mm_s;
                sum_d += e.bias_mm_s;
                max_dev = max_dev.max((e.rod_mm_s - v_true).abs());
                assert!((e.rod_mm - x_true).abs() < 0.1);
            }
            o.predict(2000.0);
            x_true += v_true * T;
        }
        // mean over the last second, and the quantisation ripple around it
        assert!(
            (sum_v / 500.0 - v_true).abs() < 0.01,
            "{} vs {v_true}",
            sum_v / 500.0
        );
        assert!((sum_d / 500.0 + 0.03 / 0.97 * v_true).abs() < 0.01);
        assert!(max_dev < 0.3, "{max_dev}");
    }

    #[test]
    fn non_finite_inputs_leave_the_state_finite() {
        let mut o = observer();
        o.correct(f64::NAN);
        o.predict(f64::INFINITY);
        let e = o.estimate();
        assert_eq!(e.rod_mm, 80.0);
        assert!(e.rod_mm_s.is_finite());
        let mut u = RodObserver::new(&ObserverConfig::default(), &ControlModel::default(), T);
        assert!(u.estimate().rod_mm.is_nan());
        u.correct(1.0);
        assert!(!u.is_initialized());
        u.reset(f64::NAN);
        assert!(!u.is_initialized());
    }

    #[test]
    fn validate_names_the_key() {
        let c = ObserverConfig {
            bandwidth_hz: 0.0,
            ..ObserverConfig::default()
        };
        assert_eq!(
            c.validate("controller.observer").unwrap_err().key,
            "controller.observer.bandwidth_hz"
        );
    }
}
