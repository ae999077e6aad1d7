//! Sliding mode control, eq. 19–27, on the model of [`super::model`].
//!
//! - s = ë + 2λė + λ²e, e = x − x_d (eq. 20), mm/s².
//! - f̂ = −a1·ẋ − a2·ẍ (eq. 26 structure), mm/s³. With `bias_compensation`, ẋ in f̂ is the
//!   motor-driven part ẋ − d̂ = G·ω̂ (d̂ from the observer): leakage is flow the pump does not
//!   deliver, so the motor speed that keeps the rod moving is G⁻¹(ẋ − d), not G⁻¹ẋ. Without it
//!   (the paper's literal form) a 3 % leakage needs a 4 % correction from k·sat(s/Φ), i.e. a
//!   steady s ≠ 0 and a tracking error ∝ Φ/λ².
//! - û = −f̂ + x_d‴ − 2λë − λ²ė, mm/s³ (docs/MODELS.md, where it departs from the printed text: one derivative higher than printed, so
//!   that ṡ = f + b·u − x_d‴ + 2λë + λ²ė vanishes for u = û/b̂ on the model).
//! - k = β(F + η) + |β − 1|·|û| (eq. 25), β = √(b_max/b_min) ≥ 1 (docs/MODELS.md, where it departs from the printed text), mm/s³.
//! - F = `disturbance_mm_s3` + `a1_uncertainty`·a1·|ẋ| + `a2_uncertainty`·a2·|ẍ| bounds
//!   |f − f̂| (the paper's ΔK_max·ẋ + ΔB_max·ẍ + ΔḞ_L,max of eq. 27).
//! - u = b̂⁻¹(û − k·sat(s/Φ)) (eq. 27), rpm, b̂ = √(b_min·b_max) for the direction of u, then
//!   saturated to ±`max_speed_rpm`.

use super::Reference;
use super::model::{ControlModel, Direction};
use super::observer::RodEstimate;
use crate::validate::{ConfigError, check_range};

/// SMC tuning (`controller.smc`). Defaults are tuned on the drive-loop test plant of
/// `control/closed_loop_tests.rs` (see the module doc of [`crate::control`]).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmcConfig {
    /// λ of the sliding surface (eq. 19/20), 1/s: the error dynamics (d/dt + λ)².
    pub lambda_per_s: f64,
    /// Boundary layer thickness Φ of sat(s/Φ) (eq. 27), mm/s².
    pub boundary_layer_mm_s2: f64,
    /// Reaching rate η of the sliding condition s·ṡ ≤ −η|s| (eq. 22), mm/s³.
    pub eta_mm_s3: f64,
    /// Constant part of the model-error bound F (unmodelled disturbance), mm/s³.
    pub disturbance_mm_s3: f64,
    /// Relative uncertainty of a1 = ω_m² (fraction), F term a1_uncertainty·a1·|ẋ|.
    pub a1_uncertainty: f64,
    /// Relative uncertainty of a2 = 2ζω_m (fraction), F term a2_uncertainty·a2·|ẍ|.
    pub a2_uncertainty: f64,
    /// Extra relative uncertainty of b beyond the mass range (fraction; 0 = mass range only).
    pub gain_uncertainty: f64,
    /// Use the observer's rod-speed bias in f̂ (ẋ − d̂ instead of ẋ); `false` is eq. 26 literal.
    pub bias_compensation: bool,
    /// Smallest moved mass the design covers, kg (Table 2: 1.4 kg); gives b_max.
    pub mass_min_kg: f64,
    /// Largest moved mass the design covers, kg (Table 2: 1.8 kg); gives b_min.
    pub mass_max_kg: f64,
    /// The controller's nominal mass m̂, kg (Table 2: 1.6 kg), inside the range; the simulated
    /// leg's `hydraulics.mass_kg` may differ, which is how the range is tested.
    pub mass_nominal_kg: f64,
}

impl Default for SmcConfig {
    fn default() -> Self {
        Self {
            lambda_per_s: 30.0,
            boundary_layer_mm_s2: 300.0,
            eta_mm_s3: 20_000.0,
            disturbance_mm_s3: 10_000.0,
            a1_uncertainty: 0.0,
            a2_uncertainty: 0.1,
            gain_uncertainty: 0.0,
            bias_compensation: true,
            mass_min_kg: 1.4,
            mass_max_kg: 1.8,
            mass_nominal_kg: 1.6,
        }
    }
}

impl SmcConfig {
    /// Checks every field's range.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        validate_sliding(
            prefix,
            self.lambda_per_s,
            self.boundary_layer_mm_s2,
            self.eta_mm_s3,
            self.disturbance_mm_s3,
        )?;
        check_range(prefix, "a1_uncertainty", self.a1_uncertainty, 0.0, 10.0, "")?;
        check_range(prefix, "a2_uncertainty", self.a2_uncertainty, 0.0, 10.0, "")?;
        check_range(
            prefix,
            "gain_uncertainty",
            self.gain_uncertainty,
            0.0,
            0.9,
            "",
        )?;
        check_range(prefix, "mass_min_kg", self.mass_min_kg, 0.1, 100.0, "kg")?;
        check_range(
            prefix,
            "mass_max_kg",
            self.mass_max_kg,
            self.mass_min_kg,
            100.0,
            "kg",
        )?;
        check_range(
            prefix,
            "mass_nominal_kg",
            self.mass_nominal_kg,
            self.mass_min_kg,
            self.mass_max_kg,
            "kg",
        )
    }
}

/// The ranges of the sliding surface's keys every sliding-mode law shares (SMC, eso-smc):
/// `{prefix}.lambda_per_s` (1/s), `boundary_layer_mm_s2`, `eta_mm_s3`, `disturbance_mm_s3`.
pub fn validate_sliding(
    prefix: &str,
    lambda_per_s: f64,
    boundary_layer_mm_s2: f64,
    eta_mm_s3: f64,
    disturbance_mm_s3: f64,
) -> Result<(), ConfigError> {
    check_range(prefix, "lambda_per_s", lambda_per_s, 0.1, 200.0, "1/s")?;
    check_range(
        prefix,
        "boundary_layer_mm_s2",
        boundary_layer_mm_s2,
        1e-3,
        1e7,
        "mm/s²",
    )?;
    check_range(prefix, "eta_mm_s3", eta_mm_s3, 0.0, 1e9, "mm/s³")?;
    check_range(
        prefix,
        "disturbance_mm_s3",
        disturbance_mm_s3,
        0.0,
        1e9,
        "mm/s³",
    )
}

/// sat(s/Φ) of eq. 27: s/Φ inside the boundary layer, sgn(s/Φ) outside; `phi > 0`.
pub fn sat(s: f64, phi: f64) -> f64 {
    (s / phi).clamp(-1.0, 1.0)
}

/// k = β(F + η) + |β − 1|·|û| (eq. 25), mm/s³.
pub fn switching_gain(beta: f64, f_bound: f64, eta: f64, u_hat: f64) -> f64 {
    beta * (f_bound + eta) + (beta - 1.0).abs() * u_hat.abs()
}

/// Everything one SMC evaluation computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmcTerms {
    /// Sliding variable s = ë + 2λė + λ²e, mm/s².
    pub s: f64,
    /// Equivalent control û, mm/s³.
    pub u_hat: f64,
    /// Model-error bound F, mm/s³.
    pub f_bound: f64,
    /// Switching gain k, mm/s³.
    pub k: f64,
    /// Command before saturation, rpm.
    pub unsaturated_rpm: f64,
    /// Command after saturation to ±max speed, rpm.
    pub speed_rpm: f64,
    /// Whether the saturation was active.
    pub saturated: bool,
}

/// The SMC law: stateless; the state comes from the observer.
#[derive(Debug, Clone)]
pub struct Smc {
    cfg: SmcConfig,
    a1: f64,
    a2: f64,
    beta: f64,
    b_hat_extend: f64,
    b_hat_retract: f64,
    max_speed_rpm: f64,
}

impl Smc {
    /// Builds the law from validated configuration and model.
    pub fn new(cfg: &SmcConfig, model: &ControlModel) -> Self {
        Self {
            cfg: cfg.clone(),
            a1: model.a1_per_s2(),
            a2: model.a2_per_s(),
            beta: model.beta(cfg.gain_uncertainty),
            b_hat_extend: model.b_hat(Direction::Extend, cfg.gain_uncertainty),
            b_hat_retract: model.b_hat(Direction::Retract, cfg.gain_uncertainty),
            max_speed_rpm: model.max_speed_rpm,
        }
    }

    /// β ≥ 1 in use.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// b̂ for a direction, mm/s³ per rpm.
    pub fn b_hat(&self, dir: Direction) -> f64 {
        match dir {
            Direction::Extend => self.b_hat_extend,
            Direction::Retract => self.b_hat_retract,
        }
    }

    /// Eq. 27 on the estimated state and the reference of the same instant (finite inputs).
    pub fn control(&self, est: &RodEstimate, r: &Reference) -> SmcTerms {
        let lambda = self.cfg.lambda_per_s;
        let e = est.rod_mm - r.rod_mm;
        let e_d = est.rod_mm_s - r.rod_mm_s;
        let e_dd = est.rod_mm_s2 - r.rod_mm_s2;
        let s = e_dd + 2.0 * lambda * e_d + lambda * lambda * e;
        let driven_mm_s = if self.cfg.bias_compensation && est.bias_mm_s.is_finite() {
            est.rod_mm_s - est.bias_mm_s
        } else {
            est.rod_mm_s
        };
        let f_hat = -self.a1 * driven_mm_s - self.a2 * est.rod_mm_s2;
        let u_hat = -f_hat + r.rod_mm_s3 - 2.0 * lambda * e_dd - lambda * lambda * e_d;
        let f_bound = self.cfg.disturbance_mm_s3
            + self.cfg.a1_uncertainty * self.a1 * est.rod_mm_s.abs()
            + self.cfg.a2_uncertainty * self.a2 * est.rod_mm_s2.abs();
        let k = switching_gain(self.beta, f_bound, self.cfg.eta_mm_s3, u_hat);
        let v = u_hat - k * sat(s, self.cfg.boundary_layer_mm_s2);
        // b̂ of the direction the command will drive (b̂ > 0, so sign(u) = sign(v))
        let unsaturated_rpm = v / self.b_hat(Direction::of(v));
        let speed_rpm = unsaturated_rpm.clamp(-self.max_speed_rpm, self.max_speed_rpm);
        SmcTerms {
            s,
            u_hat,
            f_bound,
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

    fn at(rod_mm: f64, rod_mm_s: f64, rod_mm_s2: f64) -> RodEstimate {
        RodEstimate {
            rod_mm,
            rod_mm_s,
            rod_mm_s2,
            bias_mm_s: 0.0,
        }
    }

    fn reference(rod_mm: f64, rod_mm_s: f64) -> Reference {
        Reference {
            rod_mm,
            rod_mm_s,
            rod_mm_s2: 0.0,
            rod_mm_s3: 0.0,
            ..Reference::default()
        }
    }

    #[test]
    fn sat_is_linear_inside_and_sign_outside() {
        assert_eq!(sat(0.5, 2.0), 0.25);
        assert_eq!(sat(-1.0, 2.0), -0.5);
        assert_eq!(sat(5.0, 2.0), 1.0);
        assert_eq!(sat(-5.0, 2.0), -1.0);
        assert_eq!(sat(0.0, 2.0), 0.0);
    }

    #[test]
    fn switching_gain_follows_eq_25() {
        // β = 1 (exact b): k = F + η regardless of û
        assert_eq!(switching_gain(1.0, 10.0, 5.0, 1e6), 15.0);
        let beta = (1.8f64 / 1.4).sqrt();
        let k = switching_gain(beta, 100.0, 50.0, -2000.0);
        assert!((k - (beta * 150.0 + (beta - 1.0) * 2000.0)).abs() < 1e-9);
        let smc = Smc::new(&SmcConfig::default(), &ControlModel::default());
        assert!(smc.beta() >= 1.0);
    }

    #[test]
    fn s_and_u_hat_have_the_documented_units_and_signs() {
        let cfg = SmcConfig {
            lambda_per_s: 10.0,
            ..SmcConfig::default()
        };
        let model = ControlModel::default();
        let smc = Smc::new(&cfg, &model);
        // 1 mm above the reference, at rest: s = λ²e = 100 mm/s², û = 0
        let t = smc.control(&at(51.0, 0.0, 0.0), &reference(50.0, 0.0));
        assert!((t.s - 100.0).abs() < 1e-12);
        assert_eq!(t.u_hat, 0.0);
        assert!(
            t.speed_rpm < 0.0,
            "above the reference the rod must retract"
        );
        // moving at 7.07 mm/s on a reference moving the same: û = a1·ẋ, the speed that holds it
        let v = 1000.0 * model.gain_extend_mm_s_per_rpm;
        let t = smc.control(&at(50.0, v, 0.0), &reference(50.0, v));
        assert_eq!(t.s, 0.0);
        assert!((t.u_hat - model.a1_per_s2() * v).abs() < 1e-9);
        let b_hat = smc.b_hat(Direction::Extend);
        assert!((t.speed_rpm - t.u_hat / b_hat).abs() < 1e-9);
        // û/b̂ is the holding speed up to the mass-range geometric mean m_nom/m̂
        assert!((t.speed_rpm - 1000.0 * 1.587 / 1.6).abs() < 1.0);
        // x_d‴ enters û one to one (mm/s³)
        let r = Reference {
            rod_mm_s3: 7.0,
            ..reference(50.0, 0.0)
        };
        assert!((smc.control(&at(50.0, 0.0, 0.0), &r).u_hat - 7.0).abs() < 1e-12);
    }

    #[test]
    fn output_saturates_and_says_so() {
        let smc = Smc::new(&SmcConfig::default(), &ControlModel::default());
        // far below the reference and already extending at 35 mm/s (≈ 4950 rpm)
        let t = smc.control(&at(0.0, 35.0, 0.0), &reference(100.0, 0.0));
        assert!(t.saturated);
        assert_eq!(t.speed_rpm, 5000.0);
        assert!(t.unsaturated_rpm > 5000.0);
        let t = smc.control(&at(100.0, -45.0, 0.0), &reference(0.0, 0.0));
        assert!(t.saturated);
        assert_eq!(t.speed_rpm, -5000.0);
        // at rest, a large error asks for k/b̂ first (jerk-limited reaching, eq. 22)
        let t = smc.control(&at(0.0, 0.0, 0.0), &reference(100.0, 0.0));
        assert!((t.speed_rpm - t.k / smc.b_hat(Direction::Extend)).abs() < 1e-9);
        assert!(!t.saturated);
    }

    #[test]
    fn bias_compensation_removes_the_bias_from_f_hat() {
        let model = ControlModel::default();
        let smc = Smc::new(&SmcConfig::default(), &model);
        let literal = Smc::new(
            &SmcConfig {
                bias_compensation: false,
                ..SmcConfig::default()
            },
            &model,
        );
        let est = RodEstimate {
            rod_mm: 50.0,
            rod_mm_s: 10.0,
            rod_mm_s2: 0.0,
            bias_mm_s: -0.3,
        };
        let r = reference(50.0, 10.0);
        // û = a1·(ẋ − d̂): the motor must run for 10.3 mm/s of pump flow
        assert!((smc.control(&est, &r).u_hat - model.a1_per_s2() * 10.3).abs() < 1e-6);
        assert!((literal.control(&est, &r).u_hat - model.a1_per_s2() * 10.0).abs() < 1e-6);
    }

    #[test]
    fn retracting_uses_the_annulus_gain() {
        let model = ControlModel::default();
        let smc = Smc::new(&SmcConfig::default(), &model);
        let r = smc.b_hat(Direction::Extend) / smc.b_hat(Direction::Retract);
        assert!((r - 235.619 / 314.159).abs() < 1e-4);
    }

    #[test]
    fn validate_names_the_key() {
        let c = SmcConfig {
            lambda_per_s: -3.0,
            ..SmcConfig::default()
        };
        let e = c.validate("controller.smc").unwrap_err();
        assert_eq!(e.key, "controller.smc.lambda_per_s");
        assert_eq!(e.value, "-3 1/s");
    }
}
