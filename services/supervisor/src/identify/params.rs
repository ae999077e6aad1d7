//! The parameters `polyknee identify` can estimate: their profile keys, which stage fits them,
//! how the search moves them and how a value is written into a profile.

use polyknee_common::profile::Profile;

/// Which part of the recording determines a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The drive: applied command → measured motor speed.
    Motor,
    /// The EHA and leg: measured motor speed → knee angle (and motor torque).
    Plant,
}

/// How the search's coordinate θ maps to the value (θ = 0 is the start value).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scale {
    /// value = start · e^θ (a positive quantity, relative errors alike).
    Log,
    /// value = start + unit · θ (may be 0), clamped to the bounds.
    Linear { unit: f64 },
}

/// One identifiable parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    /// The profile key the overlay writes.
    pub key: &'static str,
    /// Unit, for the report.
    pub unit: &'static str,
    /// The stage that fits it.
    pub stage: Stage,
    /// What the recording must contain for it, for the messages.
    pub needs: &'static str,
    scale: Scale,
    /// Bounds of the value (inside the key's own range).
    pub min: f64,
    /// Bounds of the value.
    pub max: f64,
}

/// Every parameter, in the order of `--params` and of the report.
pub const ALL: [Param; 7] = [
    Param {
        key: "motor.max_speed_rpm",
        unit: "rpm",
        stage: Stage::Motor,
        needs: "commands above the speed limit (a fast move of planner.kind = \"excitation\")",
        scale: Scale::Log,
        min: 100.0,
        max: 20_000.0,
    },
    Param {
        key: "motor.max_accel_rpm_per_s",
        unit: "rpm/s",
        stage: Stage::Motor,
        needs: "command steps faster than the drive's ramp",
        scale: Scale::Log,
        min: 1000.0,
        max: 1.0e7,
    },
    Param {
        key: "motor.response_hz",
        unit: "Hz",
        stage: Stage::Motor,
        needs: "command changes within the speed loop's band",
        scale: Scale::Log,
        min: 0.5,
        max: 500.0,
    },
    Param {
        key: "disturbance.wear.leakage_factor",
        unit: "",
        stage: Stage::Plant,
        needs: "holds under load (the leg's weight at several angles)",
        scale: Scale::Log,
        min: 0.1,
        max: 100.0,
    },
    Param {
        key: "disturbance.seal_friction.coulomb_n",
        unit: "N",
        stage: Stage::Plant,
        needs: "steady motion in both directions with the drive's torque recorded",
        scale: Scale::Linear { unit: 20.0 },
        min: 0.0,
        max: 500.0,
    },
    Param {
        key: "disturbance.air.free_air_fraction",
        unit: "",
        stage: Stage::Plant,
        needs: "reversals and multisine moves (the oil's compliance)",
        scale: Scale::Linear { unit: 0.005 },
        min: 0.0,
        max: 0.2,
    },
    Param {
        key: "disturbance.gravity.mass_kg",
        unit: "kg",
        stage: Stage::Plant,
        needs: "holds at several knee angles with the drive's torque recorded",
        scale: Scale::Log,
        min: 0.05,
        max: 50.0,
    },
];

/// Whether `polyknee identify` estimates it when `--params` is not given (the drive's ramp
/// limit only acts on command steps a closed loop seldom makes: asked for by name).
pub fn by_default(p: &Param) -> bool {
    p.key != "motor.max_accel_rpm_per_s"
}

/// The parameter of `key`.
pub fn find(key: &str) -> Option<&'static Param> {
    ALL.iter().find(|p| p.key == key)
}

/// The keys of every parameter, comma-separated (for messages).
pub fn names() -> String {
    ALL.iter().map(|p| p.key).collect::<Vec<_>>().join(", ")
}

impl Param {
    /// The value at coordinate `theta` from `start`, inside the bounds.
    pub fn value(&self, start: f64, theta: f64) -> f64 {
        let v = match self.scale {
            Scale::Log => start * theta.clamp(-30.0, 30.0).exp(),
            Scale::Linear { unit } => start + unit * theta,
        };
        if v.is_finite() {
            v.clamp(self.min, self.max)
        } else {
            start
        }
    }

    /// d value / dθ at `theta` (for the standard deviation of the value).
    pub fn slope(&self, start: f64, theta: f64) -> f64 {
        match self.scale {
            Scale::Log => self.value(start, theta),
            Scale::Linear { unit } => unit,
        }
    }

    /// The value `profile` holds for this key.
    pub fn get(&self, p: &Profile) -> f64 {
        let d = &p.disturbance;
        match self.key {
            "motor.max_speed_rpm" => p.motor.max_speed_rpm,
            "motor.max_accel_rpm_per_s" => p.motor.max_accel_rpm_per_s,
            "motor.response_hz" => p.motor.response_hz,
            "disturbance.wear.leakage_factor" => d.wear.leakage_factor,
            "disturbance.seal_friction.coulomb_n" => d.seal_friction.coulomb_n,
            "disturbance.air.free_air_fraction" => d.air.free_air_fraction,
            "disturbance.gravity.mass_kg" => d.gravity.mass_kg,
            _ => f64::NAN,
        }
    }

    /// Writes `value` into `p`, with the switch of its part on (a rig has what it estimates);
    /// the speed limit is the one the motor reaches (`disturbance.drive.loaded_speed_limit_rpm`
    /// off).
    /// Seal friction keeps the prior's ratio of breakaway to Coulomb force (`ratio`).
    pub fn set(&self, p: &mut Profile, value: f64, breakaway_ratio: f64) {
        let d = &mut p.disturbance;
        match self.key {
            "motor.max_speed_rpm" => {
                let d = &mut d.drive;
                // the speed the motor reaches: no lower loaded limit beside it
                p.motor.max_speed_rpm = value;
                d.loaded_speed_limit_rpm = 0.0;
            }
            "motor.max_accel_rpm_per_s" => p.motor.max_accel_rpm_per_s = value,
            "motor.response_hz" => p.motor.response_hz = value,
            "disturbance.wear.leakage_factor" => {
                d.wear.enabled = true;
                d.wear.leakage_factor = value;
            }
            "disturbance.seal_friction.coulomb_n" => {
                d.seal_friction.enabled = true;
                d.seal_friction.coulomb_n = value;
                d.seal_friction.breakaway_n = value * breakaway_ratio.max(1.0);
            }
            "disturbance.air.free_air_fraction" => {
                d.air.enabled = true;
                d.air.free_air_fraction = value;
            }
            "disturbance.gravity.mass_kg" => {
                d.gravity.enabled = true;
                d.gravity.mass_kg = value;
            }
            _ => {}
        }
    }

    /// The keys the overlay writes beside this one (its part's switch, the tied breakaway).
    pub fn companions(&self, value: f64, breakaway_ratio: f64) -> Vec<(&'static str, toml::Value)> {
        let on = toml::Value::Boolean(true);
        match self.key {
            "disturbance.wear.leakage_factor" => vec![("disturbance.wear.enabled", on)],
            "disturbance.seal_friction.coulomb_n" => vec![
                ("disturbance.seal_friction.enabled", on),
                (
                    "disturbance.seal_friction.breakaway_n",
                    toml::Value::Float(value * breakaway_ratio.max(1.0)),
                ),
            ],
            "disturbance.air.free_air_fraction" => vec![("disturbance.air.enabled", on)],
            "disturbance.gravity.mass_kg" => vec![("disturbance.gravity.enabled", on)],
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_reads_back_what_it_wrote_and_the_profile_stays_valid() {
        for p in &ALL {
            let mut prof = Profile::default();
            let v = 0.5 * (p.min.max(0.2) + p.max.min(10.0));
            p.set(&mut prof, v, 1.5);
            assert_eq!(p.get(&prof), v, "{}", p.key);
            let text = toml::to_string(&prof).unwrap();
            assert!(Profile::from_toml_str(&text, "x", &[]).is_ok(), "{}", p.key);
        }
    }

    #[test]
    fn coordinates_map_to_values_inside_the_bounds() {
        let leak = find("disturbance.wear.leakage_factor").unwrap();
        assert_eq!(leak.value(2.0, 0.0), 2.0);
        assert!((leak.value(2.0, 2f64.ln()) - 4.0).abs() < 1e-12);
        assert_eq!(leak.value(2.0, 1e9), 100.0);
        let air = find("disturbance.air.free_air_fraction").unwrap();
        assert_eq!(air.value(0.005, -5.0), 0.0);
        assert!((air.value(0.005, 1.0) - 0.01).abs() < 1e-15);
        assert!(find("hydraulics.nope").is_none());
        assert!(names().contains("motor.max_speed_rpm"));
    }
}
