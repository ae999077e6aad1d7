//! Extended state observer (ESO) of the rod channel for the `eso-smc` law: the drive model
//! of [`ControlModel`] driven by the command sent, plus a rod-speed disturbance d and, with
//! `ramp = true`, its rate r = ḋ as extended states (Han 2009; Gao 2003's bandwidth
//! parameterisation: every error pole at one frequency).
//!
//! - Prediction over one period T with the command held: the motor (ω, ω̇) by RK4 substeps as
//!   in [`super::observer`], the rod x⁺ = x + ∫G(ω)·ω dt + T·d + T²/2·r, d⁺ = d + T·r, r⁺ = r.
//! - Correction with the innovation ε = y − x̂ of the quantised rod length y: x += l1·ε,
//!   d += l2·ε, r += l3·ε. The error matrix A(I − L·C) has every pole at p = exp(−2π·f_o·T):
//!   with q = 1 − p, `ramp`: l1 = 1 − p³, l2 = (3q² − 1.5q³)/T, l3 = q³/T²; without:
//!   l1 = 1 − p², l2 = q²/T (the gains of [`super::observer::RodObserver`]).
//! - Gain adaptation (`adapt_per_s` = γ > 0): the rod-speed gain ratios θ̂_ext, θ̂_ret
//!   (reality/model, in [`GAIN_RATIO_RANGE`]) multiply G in the prediction and follow
//!   θ̂ += γ·T·d̂·v/v_max² (v = θ̂·G·ω̂, v_max the fastest rod speed), a normalised gradient
//!   with projection; what θ̂ takes over is taken out of d̂, so ẋ̂ does not jump.
//!
//! Why the ramp state: on the simulated leg the load pushes the rod in, so a retraction is
//! metered by the cap side (G_ext) while the model assumes the annulus (G_ret): d ≈ −25 % of
//! the rod speed, i.e. a disturbance that ramps with the rod's acceleration. A constant-d
//! observer follows a ramp with a steady lag ṙ/l2-like in x̂; the third state removes that lag
//! (a type-3 observer), and ẍ̂ = G·ω̇ + r̂ carries it into the sliding variable.
//! No I/O; the period is fixed at construction.

use super::drive_step::{DriveState, drive_substep};
use super::model::ControlModel;

/// The rod state the ESO gives (after [`Eso::correct`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EsoEstimate {
    /// Rod length x̂, mm.
    pub rod_mm: f64,
    /// Rod speed ẋ̂ = G·ω̂ + d̂, mm/s.
    pub rod_mm_s: f64,
    /// Rod acceleration ẍ̂ = G·ω̂̇ + r̂, mm/s².
    pub rod_mm_s2: f64,
    /// The motor-driven rod speed G·ω̂, mm/s.
    pub driven_mm_s: f64,
    /// The motor-driven rod acceleration G·ω̂̇, mm/s².
    pub driven_mm_s2: f64,
    /// Rod-speed disturbance d̂ (reality = G·ω + d), mm/s.
    pub bias_mm_s: f64,
    /// Its rate r̂ = ḋ̂, mm/s² (0 without the ramp state).
    pub bias_mm_s2: f64,
    /// Adapted rod-speed gain ratios θ̂ (reality/model) when extending and retracting
    /// (dimensionless, 1 without adaptation); `driven_*` already include them.
    pub gain_ratio: [f64; 2],
}

/// Range of the adapted gain ratios θ̂ (dimensionless): the annulus/cap ratio of the paper's
/// cylinder is 0.75, a retraction metered by the cap side.
pub const GAIN_RATIO_RANGE: (f64, f64) = (0.5, 1.5);

/// The observer. Calling contract per control period: [`Eso::correct`] with this instant's
/// measurement (none when there is none), read [`Eso::estimate`], then [`Eso::predict`] with the
/// command sent for the coming period.
#[derive(Debug, Clone)]
pub struct Eso {
    model: ControlModel,
    substeps: u32,
    h_s: f64,
    period_s: f64,
    ramp: bool,
    l: [f64; 3],
    bias_limit_mm_s: f64,
    initialized: bool,
    x_mm: f64,
    w_rpm: f64,
    wd_rpm_s: f64,
    d_mm_s: f64,
    r_mm_s2: f64,
    adapt_per_s: f64,
    theta: [f64; 2],
}

/// Correction gains (l1, l2 in 1/s, l3 in 1/s²) placing every error pole of the ESO at
/// p = exp(−2π·`bandwidth_hz`·`period_s`); l3 = 0 without the ramp state.
pub fn eso_gains(bandwidth_hz: f64, period_s: f64, ramp: bool) -> [f64; 3] {
    let p = (-2.0 * std::f64::consts::PI * bandwidth_hz * period_s).exp();
    let q = 1.0 - p;
    if ramp {
        [
            1.0 - p.powi(3),
            (3.0 * q * q - 1.5 * q.powi(3)) / period_s,
            q.powi(3) / (period_s * period_s),
        ]
    } else {
        [1.0 - p * p, q * q / period_s, 0.0]
    }
}

impl Eso {
    /// A new observer, not yet initialised. `model`, `bandwidth_hz` (> 0), `period_s` (> 0) and
    /// `max_substep_us` (> 0) must have been validated.
    pub fn new(
        model: &ControlModel,
        bandwidth_hz: f64,
        ramp: bool,
        adapt_per_s: f64,
        period_s: f64,
        max_substep_us: f64,
    ) -> Self {
        let substeps = super::model::substeps(period_s, max_substep_us);
        Self {
            model: *model,
            substeps,
            h_s: period_s / substeps as f64,
            period_s,
            ramp,
            l: eso_gains(bandwidth_hz, period_s, ramp),
            bias_limit_mm_s: model.bias_limit_mm_s(),
            initialized: false,
            x_mm: 0.0,
            w_rpm: 0.0,
            wd_rpm_s: 0.0,
            d_mm_s: 0.0,
            r_mm_s2: 0.0,
            adapt_per_s,
            theta: [1.0, 1.0],
        }
    }

    /// Starts at rest at `rod_mm` (motor at rest, no disturbance). Non-finite: uninitialised.
    pub fn reset(&mut self, rod_mm: f64) {
        self.initialized = rod_mm.is_finite();
        self.x_mm = if self.initialized { rod_mm } else { 0.0 };
        self.w_rpm = 0.0;
        self.wd_rpm_s = 0.0;
        self.d_mm_s = 0.0;
        self.r_mm_s2 = 0.0;
    }

    /// Whether a reset with a finite rod length has happened.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// The correction gains [l1, l2 (1/s), l3 (1/s²)].
    pub fn gains(&self) -> [f64; 3] {
        self.l
    }

    /// Measurement update with the rod length of this instant, mm; a non-finite value (or an
    /// uninitialised observer) changes nothing.
    pub fn correct(&mut self, measured_rod_mm: f64) {
        if !self.initialized || !measured_rod_mm.is_finite() {
            return;
        }
        let eps = measured_rod_mm - self.x_mm;
        let lim = self.bias_limit_mm_s;
        self.x_mm += self.l[0] * eps;
        self.d_mm_s = (self.d_mm_s + self.l[1] * eps).clamp(-lim, lim);
        if self.adapt_per_s > 0.0 && self.w_rpm != 0.0 {
            // normalised gradient on d̂ ≈ (θ − θ̂)·G·ω; what θ̂ takes over leaves d̂, so the
            // speed estimate is unchanged by the adaptation itself
            let dir = usize::from(self.w_rpm < 0.0);
            let v = self.model.gain_for_speed(self.w_rpm) * self.w_rpm;
            let (lo, hi) = GAIN_RATIO_RANGE;
            let step = self.adapt_per_s * self.period_s * self.d_mm_s * v
                / (self.bias_limit_mm_s * self.bias_limit_mm_s);
            let new = (self.theta[dir] + step).clamp(lo, hi);
            self.d_mm_s -= (new - self.theta[dir]) * v;
            self.theta[dir] = new;
        }
        if self.ramp {
            // a rate that would take d across its whole range in 0.1 s is not a leakage
            let rlim = 10.0 * lim;
            self.r_mm_s2 = (self.r_mm_s2 + self.l[2] * eps).clamp(-rlim, rlim);
        }
    }

    /// Time update over one period with the command sent for it, rpm (saturated to the
    /// model's limit; non-finite counts as 0, which is what the drive gets then).
    pub fn predict(&mut self, command_rpm: f64) {
        if !self.initialized {
            return;
        }
        let u = self.model.applied_rpm(command_rpm);
        for _ in 0..self.substeps {
            self.substep(u);
        }
        let t = self.period_s;
        let lim = self.bias_limit_mm_s;
        self.x_mm += t * self.d_mm_s + 0.5 * t * t * self.r_mm_s2;
        self.d_mm_s = (self.d_mm_s + t * self.r_mm_s2).clamp(-lim, lim);
    }

    /// The current estimate; NaN when uninitialised.
    pub fn estimate(&self) -> EsoEstimate {
        if !self.initialized {
            let n = f64::NAN;
            return EsoEstimate {
                rod_mm: n,
                rod_mm_s: n,
                rod_mm_s2: n,
                driven_mm_s: n,
                driven_mm_s2: n,
                bias_mm_s: n,
                bias_mm_s2: n,
                gain_ratio: [1.0, 1.0],
            };
        }
        let sign_of = if self.w_rpm == 0.0 {
            self.wd_rpm_s
        } else {
            self.w_rpm
        };
        let g = self.model.gain_for_speed(sign_of) * self.theta[usize::from(sign_of < 0.0)];
        let driven_mm_s = g * self.w_rpm;
        let driven_mm_s2 = g * self.wd_rpm_s;
        EsoEstimate {
            rod_mm: self.x_mm,
            rod_mm_s: driven_mm_s + self.d_mm_s,
            rod_mm_s2: driven_mm_s2 + self.r_mm_s2,
            driven_mm_s,
            driven_mm_s2,
            bias_mm_s: self.d_mm_s,
            bias_mm_s2: self.r_mm_s2,
            gain_ratio: self.theta,
        }
    }

    /// One RK4 substep of (x, ω, ω̇) with the command held, then the drive limits (as
    /// [`super::observer::RodObserver`]).
    fn substep(&mut self, u: f64) {
        let m = &self.model;
        let th = self.theta;
        let s = DriveState {
            x_mm: self.x_mm,
            w_rpm: self.w_rpm,
            wd_rpm_s: self.wd_rpm_s,
        };
        // the learnt gain ratio per direction scales the model's rod gain
        let s = drive_substep(m, s, self.h_s, u, |w| {
            m.gain_for_speed(w) * th[usize::from(w < 0.0)]
        });
        (self.x_mm, self.w_rpm, self.wd_rpm_s) = (s.x_mm, s.w_rpm, s.wd_rpm_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 0.002;

    fn eso(ramp: bool, adapt_per_s: f64) -> Eso {
        let mut o = Eso::new(&ControlModel::default(), 1.0, ramp, adapt_per_s, T, 250.0);
        o.reset(80.0);
        o
    }

    /// Characteristic polynomial coefficients of the 3×3 error matrix A(I − L·C).
    fn char_poly(l: [f64; 3]) -> (f64, f64, f64) {
        let a = [[1.0, T, 0.5 * T * T], [0.0, 1.0, T], [0.0, 0.0, 1.0]];
        let mut m = a;
        for (row, a_row) in m.iter_mut().zip(a.iter()) {
            // (A·L·C) has A·L in the first column
            let al: f64 = a_row.iter().zip(l.iter()).map(|(x, y)| x * y).sum();
            row[0] -= al;
        }
        let tr = m[0][0] + m[1][1] + m[2][2];
        let minors = m[0][0] * m[1][1] - m[0][1] * m[1][0] + m[0][0] * m[2][2] - m[0][2] * m[2][0]
            + m[1][1] * m[2][2]
            - m[1][2] * m[2][1];
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        (tr, minors, det)
    }

    #[test]
    fn every_error_pole_is_at_the_bandwidth() {
        // (z − p)³ = z³ − 3p z² + 3p² z − p³: trace 3p, sum of 2×2 minors 3p², det p³
        let p = (-2.0 * std::f64::consts::PI * 1.0 * T).exp();
        let (tr, minors, det) = char_poly(eso_gains(1.0, T, true));
        assert!((tr - 3.0 * p).abs() < 1e-12, "{tr}");
        assert!((minors - 3.0 * p * p).abs() < 1e-12, "{minors}");
        assert!((det - p.powi(3)).abs() < 1e-12, "{det}");
        // by hand at 1 Hz, 2 ms: p = e^(−0.0125664) = 0.9875127, l1 = 1 − e^(−0.0376991)
        // = 0.0369973, l3 = (0.0124873)³/(0.002 s)² = 0.48685 1/s²
        let l = eso_gains(1.0, T, true);
        assert!((l[0] - 0.0369973).abs() < 1e-6, "{l:?}");
        assert!((l[2] - 0.48685).abs() < 1e-4, "{l:?}");
        // without the ramp state: the (x, d) gains of RodObserver
        let l = eso_gains(3.0, T, false);
        let p3 = (-2.0 * std::f64::consts::PI * 3.0 * T).exp();
        assert_eq!(l, [1.0 - p3 * p3, (1.0 - p3).powi(2) / T, 0.0]);
    }

    #[test]
    fn follows_a_ramping_disturbance_without_a_steady_lag() {
        // reality: at rest, then the rod creeps with d = 2 mm/s² · t (a ramp in speed)
        let mut lag = [0.0f64; 2];
        for (k, ramp) in [false, true].into_iter().enumerate() {
            let mut o = eso(ramp, 0.0);
            let mut x = 80.0;
            for n in 0..5000 {
                o.correct(x);
                if n == 4999 {
                    lag[k] = (o.estimate().rod_mm - x).abs();
                    if ramp {
                        assert!((o.estimate().bias_mm_s2 - 2.0).abs() < 1e-3);
                    }
                }
                o.predict(0.0);
                let t = n as f64 * T;
                x += 2.0 * (t + 0.5 * T) * T;
            }
        }
        // d only: a steady lag of ḋ/(l2/T)-order; with the ramp state it vanishes
        assert!(lag[0] > 0.01, "{lag:?}");
        assert!(lag[1] < 1e-4, "{lag:?}");
    }

    #[test]
    fn adaptation_moves_a_speed_proportional_disturbance_into_the_gain_ratio() {
        // reality retracts at 75 % of the model's annulus gain (cap-side metering)
        let m = ControlModel::default();
        let v_true = -0.75 * 2000.0 * m.gain_retract_mm_s_per_rpm;
        let mut o = eso(true, 3.0);
        let mut x = 120.0;
        o.reset(x);
        for _ in 0..20_000 {
            o.correct(x);
            o.predict(-2000.0);
            x += v_true * T;
        }
        let e = o.estimate();
        assert!((e.gain_ratio[1] - 0.75).abs() < 0.01, "{e:?}");
        assert_eq!(e.gain_ratio[0], 1.0, "extension was never seen");
        assert!(e.bias_mm_s.abs() < 0.2, "{e:?}");
        assert!((e.rod_mm_s - v_true).abs() < 0.05, "{e:?}");
    }

    #[test]
    fn non_finite_inputs_leave_the_state_finite() {
        let mut o = eso(true, 3.0);
        o.correct(f64::NAN);
        o.predict(f64::INFINITY);
        o.correct(f64::NEG_INFINITY);
        o.predict(f64::NAN);
        let e = o.estimate();
        assert_eq!(e.rod_mm, 80.0);
        assert!(e.rod_mm_s == 0.0 && e.rod_mm_s2 == 0.0 && e.gain_ratio == [1.0, 1.0]);
        let mut u = Eso::new(&ControlModel::default(), 1.0, true, 0.0, T, 250.0);
        assert!(u.estimate().rod_mm.is_nan() && !u.is_initialized());
        u.correct(1.0);
        u.predict(100.0);
        assert!(!u.is_initialized());
        u.reset(f64::NAN);
        assert!(!u.is_initialized());
    }
}
