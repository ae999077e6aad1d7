//! Random rigs around a scenario (domain randomisation): `polyknee tune --rigs N` evaluates every
//! candidate on N rigs drawn around each scenario, `polyknee batch --scenarios DIR --rigs N`
//! reports a profile's figures on them.
//!
//! A rig is a list of `--set`-style overrides (`key=value`) applied on the scenario's profile.
//! Each part the scenario has on is perturbed within the ranges below; a part it has off stays
//! off (paper-ideal stays ideal). The draws are common random numbers: they depend on the rig
//! seed, the scenario's name and the rig's index only — never on the candidate gains — so every
//! candidate meets the same rigs and the search stays deterministic. Every draw is made whether
//! or not its part is on, in a fixed order, so turning one part on does not move the others.
//!
//! Ranges (docs/CONTROL.md "Random rigs"):
//! - leg mass `disturbance.gravity.mass_kg` × [`MASS_SCALE`] when gravity is on, else the
//!   lumped `hydraulics.load_force_n` × [`MASS_SCALE`];
//! - seal friction (`coulomb_n`, `breakaway_n`, `viscous_n_s_per_m` together) × [`FRICTION_SCALE`]
//!   (log-uniform);
//! - `disturbance.air.free_air_fraction` in [`FREE_AIR_FRACTION`] (log-uniform);
//! - `disturbance.wear.leakage_factor` × [`LEAKAGE_SCALE`] (log-uniform), kept in
//!   [`LEAKAGE_FACTOR`]; `oil_temperature_c` ± [`OIL_TEMPERATURE_SPREAD_C`], kept in
//!   [`OIL_TEMPERATURE_C`];
//! - `disturbance.drive.transport_delay_periods` in 0..=[`MAX_DELAY_PERIODS`] when the drive is
//!   not ideal;
//! - `encoder.noise_counts` in [`NOISE_COUNTS`] when the scenario has noise;
//! - `disturbance.encoder.read_latency_us` in [`READ_LATENCY_US`] when it has latency;
//! - `run.seed`: the rig's own noise realisation (encoder noise, the wearer's random torque).

use polyknee_common::disturbance::noise::Noise;
use polyknee_common::profile::Profile;

/// Leg mass (or lumped load) scale, uniform: ± 25 % (a 56–94 kg adult for the 75 kg scenarios'
/// shank and foot; the shank link's mass with its brackets and cables).
pub const MASS_SCALE: (f64, f64) = (0.75, 1.25);
/// Seal friction scale, log-uniform: half to twice the cited levels (the sources spread by
/// about that much between seal makes, wear-in and lubrication).
pub const FRICTION_SCALE: (f64, f64) = (0.5, 2.0);
/// Free air at atmospheric pressure, log-uniform: 0.1 % (well bled) to 3 % (unbled: "up to a
/// few %", docs/MODELS.md).
pub const FREE_AIR_FRACTION: (f64, f64) = (0.001, 0.03);
/// Leakage scale around the scenario's factor, log-uniform.
pub const LEAKAGE_SCALE: (f64, f64) = (0.5, 2.0);
/// The leakage factor stays in this range: never better than new, at most a clearance worn to
/// ≈ 2.15·h (leakage ∝ h³).
pub const LEAKAGE_FACTOR: (f64, f64) = (1.0, 10.0);
/// Oil temperature spread around the scenario's, uniform, °C (a cold start to a long session).
pub const OIL_TEMPERATURE_SPREAD_C: f64 = 15.0;
/// The oil temperature stays in this range, °C (a room to the oil's continuous rating).
pub const OIL_TEMPERATURE_C: (f64, f64) = (20.0, 70.0);
/// Most whole control periods of bus delay (uniform 0..=2: the RPDO on this, the next or the
/// one after SYNC).
pub const MAX_DELAY_PERIODS: u64 = 2;
/// Encoder noise, uniform, counts (0.5: the AMT203-V's ±1-count flicker; up to a count RMS on a
/// noisy cable).
pub const NOISE_COUNTS: (f64, f64) = (0.3, 1.0);
/// Encoder read latency, uniform, µs (one SPI read at 50 µs to a few WAIT polls).
pub const READ_LATENCY_US: (f64, f64) = (50.0, 500.0);

/// Most rigs per scenario `--rigs` and `--check-rigs` take.
pub const MAX_RIGS: usize = 1000;

/// How many rigs, which seed and which quantile of the true RMS: `count = 0` is the scenarios
/// themselves (the worst case).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigSpec {
    /// Rigs per scenario (0: none, the scenario as written).
    pub count: usize,
    /// The draws' seed.
    pub seed: u64,
    /// The quantile of the true RMS over every scenario × rig, in (0, 1].
    pub quantile: f64,
}

impl RigSpec {
    /// No rigs: the scenarios as written, the worst case.
    pub const NONE: Self = Self {
        count: 0,
        seed: 0,
        quantile: 1.0,
    };
}

/// FNV-1a of `s`: the scenario's part of a rig's stream.
fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// Uniform in `[lo, hi)` from `u` ∈ (0, 1].
fn lin(u: f64, (lo, hi): (f64, f64)) -> f64 {
    lo + (hi - lo) * (1.0 - u)
}

/// Log-uniform in `[lo, hi)` from `u` ∈ (0, 1].
fn log(u: f64, (lo, hi): (f64, f64)) -> f64 {
    lo * (hi / lo).powf(1.0 - u)
}

/// Rig `index` around `profile` (the scenario `scenario`'s, with its overrides) for `seed`: the
/// overrides that make it.
pub fn draw(profile: &Profile, scenario: &str, seed: u64, index: usize) -> Vec<String> {
    let stream = fnv1a(scenario) ^ (index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut n = Noise::new(seed, stream);
    // every number drawn, in this order, whatever is on
    let [mass, friction, air, leak, temp, delay, noise, latency] =
        std::array::from_fn(|_| n.uniform());
    let run_seed = n.next_u64() >> 12; // fits a TOML integer
    let d = &profile.disturbance;
    let mut sets = Vec::new();
    if d.gravity.enabled {
        let m = d.gravity.mass_kg * lin(mass, MASS_SCALE);
        sets.push(format!("disturbance.gravity.mass_kg={m:?}"));
    } else if profile.hydraulics.load_force_n != 0.0 {
        let f = profile.hydraulics.load_force_n * lin(mass, MASS_SCALE);
        sets.push(format!("hydraulics.load_force_n={f:?}"));
    }
    if d.seal_friction.enabled {
        let k = log(friction, FRICTION_SCALE);
        let f = &d.seal_friction;
        sets.push(format!(
            "disturbance.seal_friction.coulomb_n={:?}",
            f.coulomb_n * k
        ));
        sets.push(format!(
            "disturbance.seal_friction.breakaway_n={:?}",
            f.breakaway_n * k
        ));
        sets.push(format!(
            "disturbance.seal_friction.viscous_n_s_per_m={:?}",
            f.viscous_n_s_per_m * k
        ));
    }
    if d.air.enabled {
        let a = log(air, FREE_AIR_FRACTION);
        sets.push(format!("disturbance.air.free_air_fraction={a:?}"));
    }
    if d.wear.enabled {
        let l = (d.wear.leakage_factor * log(leak, LEAKAGE_SCALE))
            .clamp(LEAKAGE_FACTOR.0, LEAKAGE_FACTOR.1);
        let s = OIL_TEMPERATURE_SPREAD_C;
        let t = (d.wear.oil_temperature_c + lin(temp, (-s, s)))
            .clamp(OIL_TEMPERATURE_C.0, OIL_TEMPERATURE_C.1);
        sets.push(format!("disturbance.wear.leakage_factor={l:?}"));
        sets.push(format!("disturbance.wear.oil_temperature_c={t:?}"));
    }
    if !d.drive.is_ideal() {
        let k = ((1.0 - delay) * (MAX_DELAY_PERIODS + 1) as f64) as u64;
        let k = k.min(MAX_DELAY_PERIODS);
        sets.push(format!("disturbance.drive.transport_delay_periods={k}"));
    }
    if profile.encoder.noise_counts > 0.0 {
        let c = lin(noise, NOISE_COUNTS);
        sets.push(format!("encoder.noise_counts={c:?}"));
    }
    if d.encoder.read_latency_us > 0.0 {
        let l = lin(latency, READ_LATENCY_US);
        sets.push(format!("disturbance.encoder.read_latency_us={l:?}"));
    }
    sets.push(format!("run.seed={run_seed}"));
    sets
}

/// The first `count` rigs around `profile` ([`draw`]), in index order.
pub fn draws(profile: &Profile, scenario: &str, seed: u64, count: usize) -> Vec<Vec<String>> {
    (0..count)
        .map(|i| draw(profile, scenario, seed, i))
        .collect()
}

/// The `q`-quantile of `values` by nearest rank: the smallest value with at least `q·n` values
/// at or below it (`q = 1`: the maximum). Infinite when a value is not finite, NaN when empty.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    if values.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = (q * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile with every part on, as paper-hardware has them.
    fn everything_on() -> Profile {
        let sets: Vec<String> = [
            "hydraulics.load_force_n=0.0",
            "encoder.noise_counts=0.5",
            "disturbance.gravity.enabled=true",
            "disturbance.gravity.mass_kg=6.18",
            "disturbance.seal_friction.enabled=true",
            "disturbance.air.enabled=true",
            "disturbance.drive.transport_delay_periods=1",
            "disturbance.encoder.read_latency_us=100.0",
            "disturbance.wear.enabled=true",
            "disturbance.wear.leakage_factor=5.0",
            "disturbance.wear.oil_temperature_c=60.0",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        Profile::load(None, &sets).expect("profile")
    }

    #[test]
    fn draws_are_deterministic_per_seed_scenario_and_index() {
        let p = everything_on();
        assert_eq!(draws(&p, "heavy-leg", 7, 5), draws(&p, "heavy-leg", 7, 5));
        assert_ne!(draw(&p, "heavy-leg", 7, 0), draw(&p, "heavy-leg", 7, 1));
        assert_ne!(draw(&p, "heavy-leg", 7, 0), draw(&p, "heavy-leg", 8, 0));
        assert_ne!(draw(&p, "heavy-leg", 7, 0), draw(&p, "worn-seals", 7, 0));
        // the first rigs do not depend on how many are drawn
        assert_eq!(draws(&p, "s", 1, 3)[..], draws(&p, "s", 1, 10)[..3]);
    }

    #[test]
    fn every_draw_is_a_valid_profile_within_the_documented_ranges() {
        let base = everything_on();
        let mut delays = [0usize; 3];
        for i in 0..300 {
            let sets = draw(&base, "paper-hardware", 11, i);
            let mut all: Vec<String> = [
                "hydraulics.load_force_n=0.0",
                "disturbance.gravity.enabled=true",
                "disturbance.seal_friction.enabled=true",
                "disturbance.air.enabled=true",
                "disturbance.wear.enabled=true",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            all.extend(sets);
            let p = Profile::load(None, &all).expect("a drawn rig is a valid profile");
            let d = &p.disturbance;
            let within = |v: f64, (lo, hi): (f64, f64)| lo <= v && v <= hi;
            assert!(within(d.gravity.mass_kg / 6.18, MASS_SCALE));
            let k = d.seal_friction.coulomb_n / 20.0;
            assert!(within(k, FRICTION_SCALE));
            assert!((d.seal_friction.breakaway_n / 30.0 - k).abs() < 1e-12);
            assert!((d.seal_friction.viscous_n_s_per_m / 800.0 - k).abs() < 1e-12);
            assert!(within(d.air.free_air_fraction, FREE_AIR_FRACTION));
            assert!(within(d.wear.leakage_factor, (2.5, 10.0)));
            assert!(within(d.wear.oil_temperature_c, (45.0, 70.0)));
            assert!(within(p.encoder.noise_counts, NOISE_COUNTS));
            assert!(within(d.encoder.read_latency_us, READ_LATENCY_US));
            delays[d.drive.transport_delay_periods as usize] += 1;
        }
        // 0, 1 and 2 periods all drawn, each about a third of the time
        assert!(delays.iter().all(|&n| n > 70), "{delays:?}");
    }

    #[test]
    fn a_part_that_is_off_stays_off() {
        let ideal = Profile::load(None, &[]).expect("profile");
        let sets = draw(&ideal, "paper-ideal", 3, 0);
        // only the lumped load (50 N) and the noise realisation
        assert_eq!(sets.len(), 2, "{sets:?}");
        assert!(sets[0].starts_with("hydraulics.load_force_n="));
        assert!(sets[1].starts_with("run.seed="));
    }

    #[test]
    fn the_quantile_of_a_known_list() {
        let v = [5.0, 1.0, 4.0, 2.0, 3.0, 10.0, 9.0, 8.0, 7.0, 6.0];
        assert_eq!(quantile(&v, 0.9), 9.0);
        assert_eq!(quantile(&v, 0.5), 5.0);
        assert_eq!(quantile(&v, 1.0), 10.0);
        assert_eq!(quantile(&v, 0.01), 1.0);
        assert_eq!(quantile(&v, 0.91), 10.0);
        assert_eq!(quantile(&[0.3], 0.9), 0.3);
        assert_eq!(quantile(&[1.0, f64::NAN], 0.5), f64::INFINITY);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
