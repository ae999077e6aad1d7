//! Unit conversions at the edge of the hydraulic model.
//!
//! Configuration and snapshots use the paper's units (mm, mm², mm³, bar, mm³/s/bar, rpm);
//! the integrator works in SI (m, m², m³, Pa, m³/(s·Pa), rev/s). Every conversion between the
//! two lives here, so a factor of 10⁵ (bar/Pa) or 10⁹ (mm³/m³) appears exactly once.

/// Pascal per bar.
pub const PA_PER_BAR: f64 = 1.0e5;
/// Standard atmosphere, Pa (gauge 0 bar = 1.01325 bar absolute).
pub const ATMOSPHERE_PA: f64 = 101_325.0;

/// mm → m.
pub fn mm_to_m(v: f64) -> f64 {
    v * 1.0e-3
}
/// m → mm.
pub fn m_to_mm(v: f64) -> f64 {
    v * 1.0e3
}
/// mm² → m².
pub fn mm2_to_m2(v: f64) -> f64 {
    v * 1.0e-6
}
/// mm³ → m³.
pub fn mm3_to_m3(v: f64) -> f64 {
    v * 1.0e-9
}
/// m³ → mm³ (also m³/s → mm³/s).
pub fn m3_to_mm3(v: f64) -> f64 {
    v * 1.0e9
}
/// cc (cm³) → m³.
pub fn cc_to_m3(v: f64) -> f64 {
    v * 1.0e-6
}
/// bar → Pa.
pub fn bar_to_pa(v: f64) -> f64 {
    v * PA_PER_BAR
}
/// Pa → bar.
pub fn pa_to_bar(v: f64) -> f64 {
    v / PA_PER_BAR
}
/// Flow-pressure coefficient mm³/(s·bar) → m³/(s·Pa).
pub fn mm3_s_bar_to_si(v: f64) -> f64 {
    v * 1.0e-9 / PA_PER_BAR
}
/// rpm → rev/s.
pub fn rpm_to_rev_s(v: f64) -> f64 {
    v / 60.0
}
/// N/mm → N/m.
pub fn n_per_mm_to_n_per_m(v: f64) -> f64 {
    v * 1.0e3
}
/// µs → s.
pub fn us_to_s(v: f64) -> f64 {
    v * 1.0e-6
}
/// ms → s.
pub fn ms_to_s(v: f64) -> f64 {
    v * 1.0e-3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_round_trip_and_scale() {
        assert_eq!(bar_to_pa(35.0), 3.5e6); // 3.5 MPa relief, Table 3
        assert!((pa_to_bar(bar_to_pa(17_200.0)) - 17_200.0).abs() < 1e-9);
        assert!((m3_to_mm3(mm3_to_m3(41_233.0)) - 41_233.0).abs() < 1e-9);
        assert!((m_to_mm(mm_to_m(150.0)) - 150.0).abs() < 1e-12);
        // 1 mm³/s per bar = 1e-9 m³/s per 1e5 Pa
        assert!((mm3_s_bar_to_si(1.0) - 1.0e-14).abs() < 1e-28);
        assert!((cc_to_m3(0.8) - 0.8e-6).abs() < 1e-20);
        assert!((rpm_to_rev_s(6000.0) - 100.0).abs() < 1e-12);
    }
}
