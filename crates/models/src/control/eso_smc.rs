//! `eso-smc`: the sliding mode law of eq. 19–27 on the states of an extended state observer
//! ([`super::eso`]) that estimates the rod-speed disturbance d and its rate ḋ, instead of the
//! 3 Hz (x, d) observer of the `smc` law. ESO-based SMC: Han 2009 (ADRC), Gao 2003 (linear
//! ESO, bandwidth parameterisation); ESO-based robust control of hydraulic actuators: Yao, Jiao &
//! Ma 2014 (IEEE TIE), Guo, Wei, Fang, Feng & Wang 2015 (Mechatronics); gain adaptation with
//! projection after Yao, Bu, Reedy & Chiu 2000 (adaptive robust control of single-rod
//! hydraulic actuators). Cited from memory. Measured comparison: docs/MODELS.md "eso-smc".
//!
//! - ẋ̂ = θ̂G·ω̂ + d̂, ẍ̂ = θ̂G·ω̂̇ + r̂ (ESO; θ̂ the adapted gain ratio of the direction),
//!   e = x̂ − x_d, s = ë + 2λė + λ²e, mm/s².
//! - f̂ = −a1·θ̂G·ω̂ − a2·θ̂G·ω̂̇ (the motor-driven part; d enters x‴ as d̈, taken as 0), mm/s³.
//! - û = −f̂ + x_d‴ − 2λë − λ²ė, k = β(F + η) + (β − 1)·|û| (eq. 25), mm/s³.
//! - u = (θ̂·b̂)⁻¹(û − k·sat(s/Φ)) (eq. 27), rpm, θ̂ and b̂ of the direction of u, then
//!   saturated to ±max speed.
//!
//! With the disturbance estimated (and its ramp), the bound F only covers what the ESO misses,
//! so k and the boundary-layer slope k/Φ, which carry the encoder noise into the command, can
//! be lower than the `smc` law's at the same error.

use super::Reference;
use super::eso::EsoEstimate;
use super::model::{ControlModel, Direction};
use super::smc::{sat, switching_gain, validate_sliding};
use crate::validate::{ConfigError, check_range};

/// `eso-smc` tuning (`controller.eso_smc`). Defaults hand-tuned with
/// `polyknee batch --scenarios scenarios/` (docs/MODELS.md "eso-smc").
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EsoSmcConfig {
    /// λ of the sliding surface s = ë + 2λė + λ²e, 1/s.
    pub lambda_per_s: f64,
    /// Boundary layer thickness Φ of sat(s/Φ), mm/s².
    pub boundary_layer_mm_s2: f64,
    /// Reaching rate η, mm/s³.
    pub eta_mm_s3: f64,
    /// Bound F of what the ESO leaves of the model error, mm/s³.
    pub disturbance_mm_s3: f64,
    /// Bandwidth of the ESO's correction, Hz (every error pole there).
    pub eso_bandwidth_hz: f64,
    /// Estimate the disturbance's rate ḋ too (a third extended state); `false`: d only.
    pub eso_ramp: bool,
    /// Rate of the adaptation of the rod-speed gain ratios θ̂ per direction at full rod speed,
    /// 1/s (0 = off): moves the part of d̂ proportional to the rod speed into the model.
    pub gain_adaptation_per_s: f64,
}

impl Default for EsoSmcConfig {
    fn default() -> Self {
        Self {
            lambda_per_s: 40.0,
            boundary_layer_mm_s2: 300.0,
            eta_mm_s3: 20_000.0,
            disturbance_mm_s3: 10_000.0,
            eso_bandwidth_hz: 1.0,
            eso_ramp: true,
            gain_adaptation_per_s: 3.0,
        }
    }
}

impl EsoSmcConfig {
    /// Checks every field's range; errors name `{prefix}.{field}`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        validate_sliding(
            prefix,
            self.lambda_per_s,
            self.boundary_layer_mm_s2,
            self.eta_mm_s3,
            self.disturbance_mm_s3,
        )?;
        check_range(
            prefix,
            "eso_bandwidth_hz",
            self.eso_bandwidth_hz,
            0.01,
            100.0,
            "Hz",
        )?;
        check_range(
            prefix,
            "gain_adaptation_per_s",
            self.gain_adaptation_per_s,
            0.0,
            1000.0,
            "1/s",
        )
    }
}

/// Everything one `eso-smc` evaluation computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EsoSmcTerms {
    /// Sliding variable s, mm/s².
    pub s: f64,
    /// Equivalent control û, mm/s³.
    pub u_hat: f64,
    /// Switching gain k, mm/s³.
    pub k: f64,
    /// Command before saturation, rpm.
    pub unsaturated_rpm: f64,
    /// Command after saturation to ±max speed, rpm.
    pub speed_rpm: f64,
    /// Whether the saturation was active.
    pub saturated: bool,
}

/// The law: stateless; the state comes from the ESO.
#[derive(Debug, Clone)]
pub struct EsoSmc {
    cfg: EsoSmcConfig,
    a1: f64,
    a2: f64,
    beta: f64,
    b_hat_extend: f64,
    b_hat_retract: f64,
    max_speed_rpm: f64,
}

impl EsoSmc {
    /// Builds the law from validated configuration and model (β and b̂ of the model's mass
    /// range, as the `smc` law with `gain_uncertainty = 0`).
    pub fn new(cfg: &EsoSmcConfig, model: &ControlModel) -> Self {
        Self {
            cfg: cfg.clone(),
            a1: model.a1_per_s2(),
            a2: model.a2_per_s(),
            beta: model.beta(0.0),
            b_hat_extend: model.b_hat(Direction::Extend, 0.0),
            b_hat_retract: model.b_hat(Direction::Retract, 0.0),
            max_speed_rpm: model.max_speed_rpm,
        }
    }

    /// b̂ for a direction, mm/s³ per rpm.
    pub fn b_hat(&self, dir: Direction) -> f64 {
        match dir {
            Direction::Extend => self.b_hat_extend,
            Direction::Retract => self.b_hat_retract,
        }
    }

    /// The law on the ESO's estimate and the reference of the same instant (finite inputs).
    pub fn control(&self, est: &EsoEstimate, r: &Reference) -> EsoSmcTerms {
        let lambda = self.cfg.lambda_per_s;
        let e = est.rod_mm - r.rod_mm;
        let e_d = est.rod_mm_s - r.rod_mm_s;
        let e_dd = est.rod_mm_s2 - r.rod_mm_s2;
        let s = e_dd + 2.0 * lambda * e_d + lambda * lambda * e;
        let f_hat = -self.a1 * est.driven_mm_s - self.a2 * est.driven_mm_s2;
        let u_hat = -f_hat + r.rod_mm_s3 - 2.0 * lambda * e_dd - lambda * lambda * e_d;
        let k = switching_gain(
            self.beta,
            self.cfg.disturbance_mm_s3,
            self.cfg.eta_mm_s3,
            u_hat,
        );
        let v = u_hat - k * sat(s, self.cfg.boundary_layer_mm_s2);
        let dir = Direction::of(v);
        let ratio = est.gain_ratio[usize::from(dir == Direction::Retract)];
        let unsaturated_rpm = v / (ratio * self.b_hat(dir));
        let speed_rpm = unsaturated_rpm.clamp(-self.max_speed_rpm, self.max_speed_rpm);
        EsoSmcTerms {
            s,
            u_hat,
            k,
            unsaturated_rpm,
            speed_rpm,
            saturated: unsaturated_rpm.abs() > self.max_speed_rpm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(rod_mm: f64, driven_mm_s: f64, bias_mm_s: f64, bias_mm_s2: f64) -> EsoEstimate {
        EsoEstimate {
            rod_mm,
            rod_mm_s: driven_mm_s + bias_mm_s,
            rod_mm_s2: bias_mm_s2,
            driven_mm_s,
            driven_mm_s2: 0.0,
            bias_mm_s,
            bias_mm_s2,
            gain_ratio: [1.0, 1.0],
        }
    }

    fn still(rod_mm: f64, rod_mm_s: f64) -> Reference {
        Reference {
            rod_mm,
            rod_mm_s,
            rod_mm_s2: 0.0,
            rod_mm_s3: 0.0,
            ..Reference::default()
        }
    }

    fn law(lambda_per_s: f64) -> (EsoSmc, ControlModel) {
        let cfg = EsoSmcConfig {
            lambda_per_s,
            ..EsoSmcConfig::default()
        };
        let model = ControlModel::default();
        (EsoSmc::new(&cfg, &model), model)
    }

    #[test]
    fn sliding_variable_and_equivalent_control_by_hand() {
        let (l, model) = law(10.0);
        // 1 mm above, at rest: s = λ²e = 100 mm/s², û = 0, retract
        let t = l.control(&at(51.0, 0.0, 0.0, 0.0), &still(50.0, 0.0));
        assert!((t.s - 100.0).abs() < 1e-12 && t.u_hat == 0.0);
        assert!(t.speed_rpm < 0.0);
        // k = β(F + η) at û = 0; inside the layer u = −k·s/Φ/b̂
        let beta = model.beta(0.0);
        assert!((t.k - beta * 30_000.0).abs() < 1e-6);
        let b = model.b_hat(Direction::Retract, 0.0);
        assert!((t.speed_rpm - (-t.k * 100.0 / 300.0 / b)).abs() < 1e-9);
        // on the reference, the driven speed 7.07 mm/s plus a leak of −0.3 mm/s: û = a1·G·ω
        // (the motor-driven part only), and the leak's ramp 2 mm/s² enters ë (and s) one to one
        let t = l.control(&at(50.0, 7.0736, -0.3, 2.0), &still(50.0, 6.7736));
        assert!((t.s - 2.0).abs() < 1e-9, "{t:?}");
        let u_hat = model.a1_per_s2() * 7.0736 - 2.0 * 10.0 * 2.0;
        assert!((t.u_hat - u_hat).abs() < 1e-6, "{t:?}");
    }

    #[test]
    fn the_adapted_gain_ratio_scales_the_command() {
        let (l, _) = law(30.0);
        let est = at(50.0, -20.0, 0.0, 0.0);
        let r = still(50.0, -20.0);
        let nominal = l.control(&est, &r).speed_rpm;
        let adapted = EsoEstimate {
            gain_ratio: [1.0, 0.75],
            ..est
        };
        // a retraction metered at 75 % of the model's gain needs 1/0.75 of the speed
        assert!((l.control(&adapted, &r).speed_rpm - nominal / 0.75).abs() < 1e-9);
    }

    #[test]
    fn output_saturates_and_says_so() {
        let (l, _) = law(40.0);
        let t = l.control(&at(0.0, 35.0, 0.0, 0.0), &still(100.0, 0.0));
        assert!(t.saturated && t.speed_rpm == 5000.0 && t.unsaturated_rpm > 5000.0);
        let t = l.control(&at(100.0, -45.0, 0.0, 0.0), &still(0.0, 0.0));
        assert!(t.saturated && t.speed_rpm == -5000.0);
    }

    #[test]
    fn validate_names_the_key() {
        assert!(
            EsoSmcConfig::default()
                .validate("controller.eso_smc")
                .is_ok()
        );
        let c = EsoSmcConfig {
            eso_bandwidth_hz: 0.0,
            ..EsoSmcConfig::default()
        };
        let e = c.validate("controller.eso_smc").unwrap_err();
        assert_eq!(e.key, "controller.eso_smc.eso_bandwidth_hz");
        let c = EsoSmcConfig {
            gain_adaptation_per_s: f64::NAN,
            ..EsoSmcConfig::default()
        };
        let e = c.validate("controller.eso_smc").unwrap_err();
        assert_eq!(e.key, "controller.eso_smc.gain_adaptation_per_s");
    }
}
