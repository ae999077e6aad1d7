//! The gains `polyknee tune` searches per controller: profile key, bounds, scale.
//!
//! The optimiser works in the unit box: coordinate z ∈ [0, 1] maps to `lo + (hi − lo)·z`, or on
//! a log scale to `lo·(hi/lo)^z` for gains that span decades. Every bound lies inside the
//! key's validated range (`SmcConfig::validate`, `PidConfig::validate`, …).
//!
//! The space of a search is [`space`]: the law's gains ([`gains`], per controller word) then
//! the gains of the feedback the profile runs ([`feedback_gains`]: none on the encoder, the
//! fused estimator's process noises with `controller.feedback = "fused"`).

use polyknee_common::control::Feedback;
use polyknee_common::profile::Profile;

/// One searched gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gain {
    /// Dotted profile key, e.g. `controller.smc.lambda_per_s`.
    pub key: &'static str,
    /// Lower bound, in the key's unit.
    pub lo: f64,
    /// Upper bound, in the key's unit.
    pub hi: f64,
    /// Search on a log scale (the gain spans decades).
    pub log: bool,
}

impl Gain {
    /// The gain at unit coordinate `z` (clamped to [0, 1]).
    pub fn value(&self, z: f64) -> f64 {
        let z = z.clamp(0.0, 1.0);
        if self.log {
            self.lo * (self.hi / self.lo).powf(z)
        } else {
            self.lo + (self.hi - self.lo) * z
        }
    }

    /// The unit coordinate of `value` (clamped to the bounds).
    pub fn unit(&self, value: f64) -> f64 {
        let v = value.clamp(self.lo, self.hi);
        if self.log {
            (v / self.lo).ln() / (self.hi / self.lo).ln()
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }
}

const SMC: &[Gain] = &[
    Gain {
        key: "controller.smc.lambda_per_s",
        lo: 5.0,
        hi: 120.0,
        log: true,
    },
    Gain {
        key: "controller.smc.boundary_layer_mm_s2",
        lo: 30.0,
        hi: 3000.0,
        log: true,
    },
    Gain {
        key: "controller.smc.eta_mm_s3",
        lo: 1000.0,
        hi: 200_000.0,
        log: true,
    },
    Gain {
        key: "controller.smc.disturbance_mm_s3",
        lo: 500.0,
        hi: 100_000.0,
        log: true,
    },
    Gain {
        key: "controller.observer.bandwidth_hz",
        lo: 0.5,
        hi: 20.0,
        log: true,
    },
];

const PID: &[Gain] = &[
    Gain {
        key: "controller.pid.kp_rpm_per_mm",
        lo: 100.0,
        hi: 10_000.0,
        log: true,
    },
    Gain {
        key: "controller.pid.ki_rpm_per_mm_s",
        lo: 10.0,
        hi: 30_000.0,
        log: true,
    },
    Gain {
        key: "controller.pid.kd_rpm_per_mm_s",
        lo: 0.05,
        hi: 50.0,
        log: true,
    },
    Gain {
        key: "controller.pid.derivative_filter_hz",
        lo: 2.0,
        hi: 100.0,
        log: true,
    },
];

/// The extended-state-observer SMC (`eso-smc`); `eso_ramp` stays on (without the ramp state
/// the same gains track 2× worse).
const ESO_SMC: &[Gain] = &[
    Gain {
        key: "controller.eso_smc.lambda_per_s",
        lo: 10.0,
        hi: 100.0,
        log: true,
    },
    Gain {
        key: "controller.eso_smc.boundary_layer_mm_s2",
        lo: 50.0,
        hi: 3000.0,
        log: true,
    },
    Gain {
        key: "controller.eso_smc.eta_mm_s3",
        lo: 1000.0,
        hi: 100_000.0,
        log: true,
    },
    Gain {
        key: "controller.eso_smc.disturbance_mm_s3",
        lo: 100.0,
        hi: 50_000.0,
        log: true,
    },
    Gain {
        key: "controller.eso_smc.eso_bandwidth_hz",
        lo: 0.3,
        hi: 5.0,
        log: true,
    },
    Gain {
        key: "controller.eso_smc.gain_adaptation_per_s",
        lo: 0.1,
        hi: 30.0,
        log: true,
    },
];

/// The fused estimator's process noises (`controller.feedback = "fused"`). Its measurement
/// noise `encoder_sigma_mm` stays fixed: the filter's gains depend on the process noises
/// relative to it, so searching all four would search one direction twice.
const FUSED: &[Gain] = &[
    Gain {
        key: "controller.fusion.travel_sigma_mm",
        lo: 1e-4,
        hi: 0.02,
        log: true,
    },
    Gain {
        key: "controller.fusion.drift_rate_sigma",
        lo: 0.01,
        hi: 10.0,
        log: true,
    },
    Gain {
        key: "controller.fusion.gain_rate_sigma",
        lo: 1e-3,
        hi: 0.5,
        log: true,
    },
];

/// The controllers `polyknee tune` knows, in the order `--help` lists them.
pub const TUNABLE: &[&str] = &["smc", "pid", "eso-smc"];

/// The gains searched for `controller` (`smc`, `pid`, …), or `None` for one it cannot tune.
pub fn gains(controller: &str) -> Option<&'static [Gain]> {
    match controller {
        "smc" => Some(SMC),
        "pid" => Some(PID),
        "eso-smc" => Some(ESO_SMC),
        _ => None,
    }
}

/// The gains searched for the feedback `profile` runs (the controller's position signal): none
/// for the encoder, the estimator's process noises for fused feedback. Their keys must be in
/// [`current`].
pub fn feedback_gains(profile: &Profile) -> &'static [Gain] {
    match profile.controller.feedback {
        Feedback::Encoder => &[],
        Feedback::Fused => FUSED,
    }
}

/// The whole space of a search of `controller` on `profile` (the scenarios' profile with the
/// `--set` overrides): the law's gains, then the feedback's; `None` for a controller it cannot
/// tune.
pub fn space(controller: &str, profile: &Profile) -> Option<Vec<Gain>> {
    let mut all = gains(controller)?.to_vec();
    all.extend_from_slice(feedback_gains(profile));
    Some(all)
}

/// The value of `key` in `profile` (the keys of [`space`]).
pub fn current(profile: &Profile, key: &str) -> Option<f64> {
    let c = &profile.controller;
    Some(match key {
        "controller.smc.lambda_per_s" => c.smc.lambda_per_s,
        "controller.smc.boundary_layer_mm_s2" => c.smc.boundary_layer_mm_s2,
        "controller.smc.eta_mm_s3" => c.smc.eta_mm_s3,
        "controller.smc.disturbance_mm_s3" => c.smc.disturbance_mm_s3,
        "controller.observer.bandwidth_hz" => c.observer.bandwidth_hz,
        "controller.pid.kp_rpm_per_mm" => c.pid.kp_rpm_per_mm,
        "controller.pid.ki_rpm_per_mm_s" => c.pid.ki_rpm_per_mm_s,
        "controller.pid.kd_rpm_per_mm_s" => c.pid.kd_rpm_per_mm_s,
        "controller.pid.derivative_filter_hz" => c.pid.derivative_filter_hz,
        "controller.eso_smc.lambda_per_s" => c.eso_smc.lambda_per_s,
        "controller.eso_smc.boundary_layer_mm_s2" => c.eso_smc.boundary_layer_mm_s2,
        "controller.eso_smc.eta_mm_s3" => c.eso_smc.eta_mm_s3,
        "controller.eso_smc.disturbance_mm_s3" => c.eso_smc.disturbance_mm_s3,
        "controller.eso_smc.eso_bandwidth_hz" => c.eso_smc.eso_bandwidth_hz,
        "controller.eso_smc.gain_adaptation_per_s" => c.eso_smc.gain_adaptation_per_s,
        "controller.fusion.travel_sigma_mm" => c.fusion.travel_sigma_mm,
        "controller.fusion.drift_rate_sigma" => c.fusion.drift_rate_sigma,
        "controller.fusion.gain_rate_sigma" => c.fusion.gain_rate_sigma,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_and_value_are_inverse_inside_the_bounds_and_clamp_outside() {
        for g in SMC.iter().chain(PID).chain(ESO_SMC).chain(FUSED) {
            for z in [0.0, 0.25, 0.5, 1.0] {
                let v = g.value(z);
                assert!((g.unit(v) - z).abs() < 1e-12, "{} at {z}", g.key);
            }
            assert_eq!(g.value(-3.0), g.lo);
            assert_eq!(g.value(7.0), g.hi);
        }
        let g = SMC[0];
        // log scale: the middle of 5..120 is the geometric mean √600
        assert!((g.value(0.5) - 600f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn every_key_is_a_profile_key_and_the_defaults_lie_inside_the_bounds() {
        let p = Profile::load(None, &[]).unwrap();
        for c in TUNABLE {
            for g in gains(c).unwrap() {
                let v = current(&p, g.key).unwrap_or_else(|| panic!("{}", g.key));
                assert!(g.lo <= v && v <= g.hi, "{} = {v}", g.key);
                // the bounds are valid values of the key
                for b in [g.lo, g.hi] {
                    Profile::load(None, &[format!("{}={b:?}", g.key)])
                        .unwrap_or_else(|e| panic!("{} = {b}: {e}", g.key));
                }
            }
        }
        assert!(gains("open-loop").is_none());
        assert!(space("open-loop", &p).is_none());
        assert_eq!(space("smc", &p).as_deref(), gains("smc"));
        // fused feedback adds the estimator's process noises, inside their bounds too
        let fused = Profile::load(None, &["controller.feedback=fused".into()]).unwrap();
        let all = space("eso-smc", &fused).unwrap();
        assert_eq!(all.len(), ESO_SMC.len() + FUSED.len());
        for g in FUSED {
            let v = current(&fused, g.key).unwrap_or_else(|| panic!("{}", g.key));
            assert!(g.lo <= v && v <= g.hi, "{} = {v}", g.key);
            for b in [g.lo, g.hi] {
                Profile::load(None, &[format!("{}={b:?}", g.key)])
                    .unwrap_or_else(|e| panic!("{} = {b}: {e}", g.key));
            }
        }
    }
}
