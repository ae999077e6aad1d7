//! # Control laws: the SMC of eq. 27, a PID baseline, open loop, `eso-smc`, the rod observer
//!
//! `eso-smc` ([`EsoSmc`], beyond the paper) is the same sliding-mode law on an extended state
//! observer ([`Eso`]) that also estimates the rate of the rod-speed disturbance and adapts the
//! rod-speed gain per direction; see `control/eso.rs` and docs/MODELS.md "eso-smc".
//!
//! [`Controller`] is the core one control period calls: measured rod length (mm) and the
//! reference of the same instant ([`Reference`]) in, a motor speed command (rpm, ±max speed)
//! and the law's internals ([`ControlOutput`]) out. It holds one law ([`ControllerKind`]) and a
//! [`RodObserver`] that gives x, ẋ, ẍ from the quantised rod length and the command sent.
//! No I/O; the period is fixed at construction, time advances one period per `step`.
//! Sign convention: positive rpm extends the rod (rod length grows).
//!
//! ## The control-oriented model: a deliberate departure from eq. 26's coefficients
//! The paper writes the plant as x‴ = f(x, ẋ, ẍ) + b·u (eq. 23/26) with
//! a1 = 4βₑĀ²/(mVₜ) + K/m ≈ 7.9·10⁶ s⁻² and b = 4βₑĀDₘ/(mVₜs̃ᵣ): those coefficients describe
//! the ≈ 450 Hz hydraulic mode (oil compliance against the moved mass). A 500 Hz loop samples
//! below that mode's Nyquist rate and cannot cancel it; the literal law is ill-conditioned
//! (u would cancel a1·ẋ ≈ 2.4·10⁸ mm/s³ at 31 mm/s from sampled, quantised estimates). What
//! the controller does see is the motor drive's velocity loop (≈ 20 Hz, ζ ≈ 0.8), the pump's
//! flow-to-speed gain and the leakage. We keep the structure of eq. 23–27 and use those
//! dynamics ([`ControlModel`]): x‴ = −a1·ẋ − a2·ẍ + b·u with a1 = ω_m² (1/s²),
//! a2 = 2ζω_m (1/s), b = G·ω_m² (mm/s³ per rpm), G the rod-speed gain (mm/s per rpm),
//! G_ext = Dₘ/(6·60·A1) when extending, G_ret = Dₘ/(6·60·A2) when retracting. The hydraulic
//! mode is left to the plant's damping and the robustness margin; b ∝ 1/m over the mass range
//! as in eq. 26 gives β = √(1.8/1.4) and b̂ = √(b_min·b_max). The choice is dimensionally
//! consistent; it belongs in the project notes as a stated departure from the paper.
//!
//! Corrections of the printed equations (docs/MODELS.md, where it departs from the printed text): û = −f̂ + x_d‴ − 2λë − λ²ė (one
//! derivative higher than printed), β = √(b_max/b_min) ≥ 1. One addition: f̂ uses the
//! motor-driven rod speed ẋ − d̂ (d̂ the observer's leakage bias, [`SmcConfig::bias_compensation`]).
//!
//! ## Defaults and what they achieve
//! Tuned on the test plant of `control/closed_loop_tests.rs` (2nd-order 20 Hz ζ 0.8 motor,
//! 60 000 rpm/s, ±5000 rpm, A1/A2 gains with 3 % leakage loss, rod quantised to 0.15 mm, ZOH)
//! on the paper's 0.1 Hz sine 139.05 → 38.9 mm, errors of the true rod over 10–30 s:
//! - SMC λ = 30 1/s, Φ = 300 mm/s², η = 20 000 mm/s³, F = 10 000 mm/s³ + 0.1·a2·|ẍ|,
//!   observer 3 Hz: max 0.028 mm, RMS 0.013 mm at 500 Hz and at 1 kHz (literal f̂ without
//!   the bias: max 0.069 mm, RMS 0.052 mm);
//! - PID Kp = 1500 rpm/mm, Ki = 3000 rpm/(mm·s), Kd = 5 rpm/(mm/s), 20 Hz derivative filter,
//!   feedforward on: max 0.043 mm, RMS 0.019 mm.
//!
//! Retuning: the boundary layer closes s-dynamics ṡ ≈ −(k/Φ)·s; keep k/Φ·T ≲ 0.5 at the peak
//! k ≈ β(F + η) + (β − 1)·a1·|ẋ|max (Φ = 100 mm/s² with η = 50 000 mm/s³ chatters at 500 Hz).
//! The steady error is ≈ s/λ², so Φ/λ² sets the error the b-uncertainty leaves.
//!
//! ## Inputs that are not numbers
//! A non-finite measurement or reference gives a hold: speed 0 rpm, `hold = true`. The
//! observer then skips its correction but still predicts with the 0 rpm actually sent, the PID
//! does not integrate; nothing non-finite enters any state.

mod drive_step;
mod eso;
mod eso_smc;
mod model;
mod observer;
mod pid;
mod rejoin;
mod smc;

#[cfg(test)]
mod closed_loop_tests;

pub use eso::{Eso, EsoEstimate, eso_gains};
pub use eso_smc::{EsoSmc, EsoSmcConfig, EsoSmcTerms};
pub use model::{ControlModel, Direction, rod_gain_mm_s_per_rpm};
pub use observer::{ObserverConfig, RodEstimate, RodObserver};
pub use pid::{Pid, PidConfig, PidTerms};
pub use rejoin::Rejoin;
pub use smc::{Smc, SmcConfig, SmcTerms, sat, switching_gain};

pub use crate::reference::Reference;
use crate::sensing::fusion::FusionConfig;
use crate::validate::{ConfigError, check_range, key, relation_error};

/// Which law runs.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Sliding mode control, eq. 27 (`"smc"`).
    #[default]
    Smc,
    /// PID baseline (`"pid"`).
    Pid,
    /// Constant speed command, for identification (`"open-loop"`).
    OpenLoop,
    /// The SMC on an extended state observer of the rod-speed disturbance and its rate
    /// (`"eso-smc"`, [`EsoSmc`]).
    EsoSmc,
}

impl ControllerKind {
    /// Every kind, in the order of their status numbers.
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Smc,
        ControllerKind::Pid,
        ControllerKind::OpenLoop,
        ControllerKind::EsoSmc,
    ];

    /// The name a profile writes (`controller.kind`): `"smc"`, `"pid"`, `"open-loop"`,
    /// `"eso-smc"`.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Smc => "smc",
            ControllerKind::Pid => "pid",
            ControllerKind::OpenLoop => "open-loop",
            ControllerKind::EsoSmc => "eso-smc",
        }
    }
}

/// The `controller` section of a profile.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// The law that runs.
    pub kind: ControllerKind,
    /// Open loop only: the constant motor speed command, rpm (|speed| ≤ the model's max).
    pub speed_rpm: f64,
    /// When tracking restarts more than [`REJOIN_MIN_MM`] off the reference, the time over
    /// which the reference is blended from the measured rod length back onto the trajectory,
    /// s (0 = at once, at up to the motor's speed limit).
    pub rejoin_s: f64,
    /// SMC tuning.
    pub smc: SmcConfig,
    /// PID tuning.
    pub pid: PidConfig,
    /// `eso-smc` tuning (`[controller.eso_smc]`).
    pub eso_smc: EsoSmcConfig,
    /// Observer tuning.
    pub observer: ObserverConfig,
    /// What the law's rod length comes from (`"encoder"`: the AMT203-V; `"fused"`: the
    /// AMT203-V fused with the drive's motor encoder, [`crate::sensing::fusion`]).
    pub feedback: Feedback,
    /// The fused estimator's tuning (`[controller.fusion]`, used with `feedback = "fused"`).
    pub fusion: FusionConfig,
}

/// The feedback the law runs on (`controller.feedback`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feedback {
    /// The AMT203-V's knee angle through the linkage, as in the paper (`"encoder"`).
    #[default]
    Encoder,
    /// The AMT203-V fused with the motor's encoder (`"fused"`, beyond the paper).
    Fused,
}

impl Feedback {
    /// The word a profile writes.
    pub fn name(self) -> &'static str {
        match self {
            Feedback::Encoder => "encoder",
            Feedback::Fused => "fused",
        }
    }
}

/// Smallest offset between the measured rod length and the reference at a restart of
/// tracking for which the reference is blended back ([`ControllerConfig::rejoin_s`]), mm.
pub const REJOIN_MIN_MM: f64 = 0.5;

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kind: ControllerKind::default(),
            speed_rpm: 0.0,
            rejoin_s: 1.0,
            smc: SmcConfig::default(),
            pid: PidConfig::default(),
            eso_smc: EsoSmcConfig::default(),
            observer: ObserverConfig::default(),
            feedback: Feedback::default(),
            fusion: FusionConfig::default(),
        }
    }
}

impl ControllerConfig {
    /// Checks every field of every subsection (`{prefix}.smc.…`, `{prefix}.pid.…`, …).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(prefix, "rejoin_s", self.rejoin_s, 0.0, 10.0, "s")?;
        check_range(
            prefix,
            "speed_rpm",
            self.speed_rpm,
            -100_000.0,
            100_000.0,
            "rpm",
        )?;
        self.smc.validate(&key(prefix, "smc"))?;
        self.pid.validate(&key(prefix, "pid"))?;
        self.eso_smc.validate(&key(prefix, "eso_smc"))?;
        self.observer.validate(&key(prefix, "observer"))?;
        self.fusion.validate(&key(prefix, "fusion"))
    }
}

/// Rod speeds measured by a fused estimator ([`crate::sensing::fusion::FusedEstimate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredRate {
    /// Rod speed, mm/s.
    pub rod_mm_s: f64,
    /// The part the motor drives, mm/s.
    pub driven_mm_s: f64,
}

/// One period's result. Fields a law does not compute are 0 (e.g. `s`, `k` for PID).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Motor speed command, rpm, within ±max speed; 0 on hold.
    pub speed_rpm: f64,
    /// SMC sliding variable s, mm/s² (0 for other laws).
    pub s: f64,
    /// Measured rod length minus reference, mm (e = x − x_d; NaN on hold with bad inputs).
    pub error_mm: f64,
    /// SMC equivalent control û, mm/s³ (0 for other laws).
    pub u_hat: f64,
    /// SMC switching gain k, mm/s³ (0 for other laws).
    pub k: f64,
    /// The command was limited to ±max speed.
    pub saturated: bool,
    /// The inputs were not finite (or the observer had no first sample): the command is a
    /// hold (0 rpm) and no law ran.
    pub hold: bool,
    /// Observer's rod length, mm (NaN before the first finite sample).
    pub rod_est_mm: f64,
    /// Observer's rod speed, mm/s.
    pub rod_est_mm_s: f64,
    /// Observer's rod acceleration, mm/s².
    pub rod_est_mm_s2: f64,
}

#[derive(Debug, Clone)]
enum Law {
    Smc(Smc),
    Pid(Pid),
    OpenLoop {
        speed_rpm: f64,
    },
    /// The law and its own observer (the shared [`RodObserver`] runs beside it, unused).
    EsoSmc(EsoSmc, Box<Eso>),
}

/// The controller core: one law plus the rod observer. See the module doc.
#[derive(Debug, Clone)]
pub struct Controller {
    kind: ControllerKind,
    law: Law,
    observer: RodObserver,
}

impl Controller {
    /// Validates `cfg` (keys `controller.…`), `model` (keys `controller.model.…`) and
    /// `period_s` (10 µs..=100 ms) and builds the controller; the observer starts at the first
    /// finite measurement (or at [`Controller::reset`]).
    pub fn new(
        cfg: &ControllerConfig,
        model: &ControlModel,
        period_s: f64,
    ) -> Result<Self, ConfigError> {
        cfg.validate("controller")?;
        model.validate("controller.model")?;
        check_range("controller", "period_s", period_s, 1e-5, 0.1, "s")?;
        let law = match cfg.kind {
            ControllerKind::Smc => Law::Smc(Smc::new(&cfg.smc, model)),
            ControllerKind::Pid => Law::Pid(Pid::new(&cfg.pid, model, period_s)),
            ControllerKind::EsoSmc => Law::EsoSmc(
                EsoSmc::new(&cfg.eso_smc, model),
                Box::new(Eso::new(
                    model,
                    cfg.eso_smc.eso_bandwidth_hz,
                    cfg.eso_smc.eso_ramp,
                    cfg.eso_smc.gain_adaptation_per_s,
                    period_s,
                    cfg.observer.max_substep_us,
                )),
            ),
            ControllerKind::OpenLoop => {
                if cfg.speed_rpm.abs() > model.max_speed_rpm {
                    return Err(relation_error(
                        "controller",
                        "speed_rpm",
                        format!("{} rpm", cfg.speed_rpm),
                        &format!(
                            "-{0}..={0} rpm (the model's max_speed_rpm)",
                            model.max_speed_rpm
                        ),
                    ));
                }
                Law::OpenLoop {
                    speed_rpm: cfg.speed_rpm,
                }
            }
        };
        Ok(Self {
            kind: cfg.kind,
            law,
            observer: RodObserver::new(&cfg.observer, model, period_s),
        })
    }

    /// The law that runs.
    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    /// The observer (for inspection: motor speed and bias estimates).
    pub fn observer(&self) -> &RodObserver {
        &self.observer
    }

    /// Starts the observer at rest at `rod_mm` (first sample, or after a hold) and clears the
    /// PID's integrator. A non-finite `rod_mm` leaves the observer waiting for a sample.
    pub fn reset(&mut self, rod_mm: f64) {
        self.observer.reset(rod_mm);
        match &mut self.law {
            Law::Pid(pid) => pid.reset(rod_mm),
            Law::EsoSmc(_, eso) => eso.reset(rod_mm),
            Law::Smc(_) | Law::OpenLoop { .. } => {}
        }
    }

    /// A period without a measurement (a missed sample): the observer predicts with the
    /// command the drive had for it, rpm (0 during a hold), and the PID's integrator holds, so
    /// control resumes from the actual motion instead of from rest.
    pub fn advance(&mut self, command_rpm: f64) {
        match &mut self.law {
            Law::Pid(pid) => pid.skip(),
            Law::EsoSmc(_, eso) => eso.predict(command_rpm),
            Law::Smc(_) | Law::OpenLoop { .. } => {}
        }
        self.observer.predict(command_rpm);
    }

    /// One control period: measured rod length and the reference for the same instant →
    /// motor speed command. Non-finite inputs give a hold (see the module doc).
    pub fn step(&mut self, measured_rod_mm: f64, reference: &Reference) -> ControlOutput {
        self.step_measured(measured_rod_mm, None, reference)
    }

    /// [`Controller::step`] with the rod speed measured by a fused estimator
    /// (`controller.fusion.rate_to_law`): the SMC and eso-smc take it in place of their
    /// observer's drive model; PID and open loop ignore it. A non-finite rate is not used.
    pub fn step_measured(
        &mut self,
        measured_rod_mm: f64,
        rate: Option<MeasuredRate>,
        reference: &Reference,
    ) -> ControlOutput {
        let rate = rate.filter(|r| r.rod_mm_s.is_finite() && r.driven_mm_s.is_finite());
        let measured_ok = measured_rod_mm.is_finite();
        if measured_ok && !self.observer.is_initialized() {
            self.reset(measured_rod_mm);
        }
        self.observer.correct(measured_rod_mm);
        let mut est = self.observer.estimate();
        if let Law::EsoSmc(_, eso) = &mut self.law {
            eso.correct(measured_rod_mm);
            let e = eso.estimate();
            est = RodEstimate {
                rod_mm: e.rod_mm,
                rod_mm_s: e.rod_mm_s,
                rod_mm_s2: e.rod_mm_s2,
                bias_mm_s: e.bias_mm_s,
            };
        }
        if let Some(m) = rate {
            est.rod_mm_s = m.rod_mm_s;
            est.bias_mm_s = m.rod_mm_s - m.driven_mm_s;
        }
        let mut out = ControlOutput {
            speed_rpm: 0.0,
            s: 0.0,
            error_mm: measured_rod_mm - reference.rod_mm,
            u_hat: 0.0,
            k: 0.0,
            saturated: false,
            hold: false,
            rod_est_mm: est.rod_mm,
            rod_est_mm_s: est.rod_mm_s,
            rod_est_mm_s2: est.rod_mm_s2,
        };
        if !(measured_ok && reference.rod_is_finite() && self.observer.is_initialized()) {
            match &mut self.law {
                Law::Pid(pid) => pid.skip(),
                Law::EsoSmc(_, eso) => eso.predict(0.0),
                Law::Smc(_) | Law::OpenLoop { .. } => {}
            }
            out.hold = true;
            self.observer.predict(0.0);
            return out;
        }
        match &mut self.law {
            Law::Smc(smc) => {
                let t = smc.control(&est, reference);
                out.speed_rpm = t.speed_rpm;
                out.s = t.s;
                out.u_hat = t.u_hat;
                out.k = t.k;
                out.saturated = t.saturated;
            }
            Law::Pid(pid) => {
                let t = pid.control(measured_rod_mm, reference);
                out.speed_rpm = t.speed_rpm;
                out.saturated = t.saturated;
            }
            Law::OpenLoop { speed_rpm } => out.speed_rpm = *speed_rpm,
            Law::EsoSmc(law, eso) => {
                let mut e = eso.estimate();
                if let Some(m) = rate {
                    e.rod_mm_s = m.rod_mm_s;
                    e.driven_mm_s = m.driven_mm_s;
                    e.bias_mm_s = m.rod_mm_s - m.driven_mm_s;
                }
                let t = law.control(&e, reference);
                out.speed_rpm = t.speed_rpm;
                out.s = t.s;
                out.u_hat = t.u_hat;
                out.k = t.k;
                out.saturated = t.saturated;
                eso.predict(t.speed_rpm);
            }
        }
        self.observer.predict(out.speed_rpm);
        out
    }
}

#[cfg(test)]
mod tests;
