//! Rejoining the reference after tracking restarts (first sample, or after a hold longer than
//! the ride-through): the reference the law sees starts at the measured rod length and blends
//! onto the trajectory with a quintic smoothstep m(τ) = 10τ³ − 15τ⁴ + 6τ⁵ over `duration_s`,
//!
//!   y = x₀ + m·(r − x₀), ẏ = m·ṙ + ṁ·(r − x₀), ÿ = m·r̈ + 2ṁ·ṙ + m̈·(r − x₀),
//!   y⃛ = m·r⃛ + 3ṁ·r̈ + 3m̈·ṙ + m⃛·(r − x₀),
//!
//! so a leg that stood still while the trajectory went on is brought back at a bounded speed
//! instead of at the motor's limit. No I/O.

use super::Reference;

/// A blend from a rod length onto the reference; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejoin {
    from_mm: f64,
    start_s: f64,
    duration_s: f64,
}

impl Rejoin {
    /// A blend from `from_mm` starting at `start_s` and lasting `duration_s` (> 0), s.
    pub fn new(from_mm: f64, start_s: f64, duration_s: f64) -> Self {
        Self {
            from_mm,
            start_s,
            duration_s,
        }
    }

    /// The reference to track at `t_s` for the trajectory's `r`; `None` once the blend is over
    /// (then `r` itself), or for a non-finite input.
    pub fn blend(&self, t_s: f64, r: &Reference) -> Option<Reference> {
        let tau = (t_s - self.start_s) / self.duration_s;
        // (a NaN τ fails `tau < 1.0` and ends the blend too)
        let inside = tau < 1.0 && self.duration_s.is_finite() && self.duration_s > 0.0;
        if !inside {
            return None;
        }
        let tau = tau.max(0.0);
        let t = self.duration_s;
        let m = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        let m1 = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / t;
        let m2 = (60.0 * tau - 180.0 * tau * tau + 120.0 * tau * tau * tau) / (t * t);
        let m3 = (60.0 - 360.0 * tau + 360.0 * tau * tau) / (t * t * t);
        let d = r.rod_mm - self.from_mm;
        Some(Reference {
            rod_mm: self.from_mm + m * d,
            rod_mm_s: m * r.rod_mm_s + m1 * d,
            rod_mm_s2: m * r.rod_mm_s2 + 2.0 * m1 * r.rod_mm_s + m2 * d,
            rod_mm_s3: m * r.rod_mm_s3 + 3.0 * m1 * r.rod_mm_s2 + 3.0 * m2 * r.rod_mm_s + m3 * d,
            // the knee fields stay the trajectory's: the blend is on the rod the laws track
            ..*r
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reference moving as x = 100 + 5 sin(t) mm.
    fn sine(t: f64) -> Reference {
        Reference {
            rod_mm: 100.0 + 5.0 * t.sin(),
            rod_mm_s: 5.0 * t.cos(),
            rod_mm_s2: -5.0 * t.sin(),
            rod_mm_s3: -5.0 * t.cos(),
            ..Reference::default()
        }
    }

    #[test]
    fn starts_at_rest_at_the_measurement_and_ends_on_the_reference() {
        let j = Rejoin::new(90.0, 2.0, 1.0);
        let y = j.blend(2.0, &sine(2.0)).expect("inside the blend");
        assert_eq!(y.rod_mm, 90.0);
        assert_eq!(y.rod_mm_s, 0.0);
        assert_eq!(y.rod_mm_s2, 0.0);
        assert!(
            j.blend(3.0, &sine(3.0)).is_none(),
            "over at start + duration"
        );
        let near_end = j.blend(3.0 - 1e-9, &sine(3.0)).expect("just inside");
        assert!((near_end.rod_mm - sine(3.0).rod_mm).abs() < 1e-6);
        assert!(j.blend(f64::NAN, &sine(0.0)).is_none());
    }

    #[test]
    fn derivatives_are_those_of_the_blended_position() {
        let j = Rejoin::new(90.0, 0.0, 1.5);
        let h = 1e-4;
        let at = |t: f64| j.blend(t, &sine(t)).expect("inside");
        for t in [0.1, 0.4, 0.75, 1.2, 1.4] {
            let (a, b, c) = (at(t - h), at(t), at(t + h));
            let d1 = (c.rod_mm - a.rod_mm) / (2.0 * h);
            let d2 = (c.rod_mm_s - a.rod_mm_s) / (2.0 * h);
            let d3 = (c.rod_mm_s2 - a.rod_mm_s2) / (2.0 * h);
            assert!(
                (d1 - b.rod_mm_s).abs() < 1e-5,
                "t {t}: {d1} vs {}",
                b.rod_mm_s
            );
            assert!(
                (d2 - b.rod_mm_s2).abs() < 1e-4,
                "t {t}: {d2} vs {}",
                b.rod_mm_s2
            );
            assert!(
                (d3 - b.rod_mm_s3).abs() < 1e-3,
                "t {t}: {d3} vs {}",
                b.rod_mm_s3
            );
        }
    }

    #[test]
    fn the_blend_speed_is_bounded_by_the_offset_over_the_duration() {
        // standing 10 mm off a reference at rest: peak speed 1.875·10 mm / 1 s
        let j = Rejoin::new(90.0, 0.0, 1.0);
        let still = Reference {
            rod_mm: 100.0,
            ..Reference::default()
        };
        let peak = (0..1000)
            .filter_map(|i| j.blend(i as f64 * 1e-3, &still))
            .map(|y| y.rod_mm_s.abs())
            .fold(0.0, f64::max);
        assert!((peak - 18.75).abs() < 1e-3, "{peak}");
    }
}
