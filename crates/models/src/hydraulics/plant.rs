//! [`EhaPlant`]: the EHA and leg integrated with a fixed step (SI inside): the linearly
//! implicit `rosenbrock` step of [`implicit`] or the reference RK4.

mod implicit;

use super::config::{HydraulicsConfig, Integrator};
use super::units::{
    ATMOSPHERE_PA, bar_to_pa, cc_to_m3, m_to_mm, m3_to_mm3, mm_to_m, mm2_to_m2, mm3_s_bar_to_si,
    mm3_to_m3, ms_to_s, n_per_mm_to_n_per_m, pa_to_bar, rpm_to_rev_s, us_to_s,
};
use super::valves::{check_flow, pilot_flow, pilot_target, relief_flow};
use crate::validate::{ConfigError, check_range};

/// Below this absolute pressure the effective bulk modulus falls smoothly to zero (released
/// air and vapour), Pa absolute (1 bar).
const AERATION_KNEE_PA: f64 = 1.0e5;
/// Lowest effective bulk modulus, as a fraction of β: at the cavitation floor the chamber is
/// compliant but still refills (a vapour cavity collapses when oil flows back in).
const BETA_MIN_FRACTION: f64 = 1.0e-3;
/// One call to [`EhaPlant::advance`] covers at most this long, s (a guard against hangs).
const MAX_ADVANCE_S: f64 = 10.0;
/// Spool openings below this are taken as shut (0). A closing spool decays exponentially
/// towards 0 and, left alone, ends in subnormal numbers (a trapezoidal step of a few
/// subnormal units rounds to no change, so it stays there), with which every multiply costs
/// about a hundred times more; an opening of 1e-100 passes nothing any sum in the
/// right-hand side can resolve (its terms are 1e-75 of the others at most).
const SPOOL_SHUT: f64 = 1.0e-100;

/// What the plant is doing at one instant, in the interface units. Flows are evaluated at
/// the state with the motor speed of the end of the last [`EhaPlant::advance`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantSnapshot {
    /// Rod position x, mm (0 = retracted stop, stroke = extended stop).
    pub rod_mm: f64,
    /// Rod velocity ẋ, mm/s (positive extending).
    pub rod_mm_s: f64,
    /// Rod acceleration ẍ, mm/s² (eq. 16).
    pub rod_mm_s2: f64,
    /// Chamber 1 (cap side, line 1) pressure, bar gauge.
    pub p1_bar: f64,
    /// Chamber 2 (rod side, line 2) pressure, bar gauge.
    pub p2_bar: f64,
    /// Ideal pump flow D·θ̇ of eq. 12, mm³/s (positive from line 2 into line 1).
    pub pump_flow_mm3_s: f64,
    /// Pump delivery into line 1, Q1 of eq. 12, mm³/s.
    pub q1_mm3_s: f64,
    /// Pump intake from line 2, Q2 of eq. 12, mm³/s.
    pub q2_mm3_s: f64,
    /// External leakage to the reservoir (pump case drain + cylinder), mm³/s.
    pub leakage_mm3_s: f64,
    /// Internal (cross-port pump + across-piston) leakage from line 1 to line 2, mm³/s.
    pub internal_leak_mm3_s: f64,
    /// Flow from the reservoir into the lines through make-up and pilot-operated checks, mm³/s.
    pub makeup_mm3_s: f64,
    /// Flow from the lines back to the reservoir through open pilot-operated checks, mm³/s.
    pub vent_mm3_s: f64,
    /// Flow through the relief valves to the reservoir, mm³/s.
    pub relief_mm3_s: f64,
    /// Opening of the pilot-operated check on line 1 (piloted by p2), 0..=1.
    pub pilot_open_1: f64,
    /// Opening of the pilot-operated check on line 2 (piloted by p1), 0..=1.
    pub pilot_open_2: f64,
    /// End-stop contact: −1 at x ≤ 0 (retracted), +1 at x ≥ stroke (extended), 0 free.
    pub end_stop: i8,
}

/// The EHA plant state and its SI parameters. Calling contract: [`EhaPlant::advance`] once per
/// control period with the motor speed at the start and end of the period; read
/// [`EhaPlant::snapshot`] in between. No I/O, no clock.
#[derive(Debug, Clone)]
pub struct EhaPlant {
    cfg: HydraulicsConfig,
    p: Params,
    st: State,
    last_rpm: f64,
}

/// SI parameters (m, m², m³, Pa, m³/(s·Pa), kg, N, s).
#[derive(Debug, Clone)]
struct Params {
    a1: f64,
    a2: f64,
    stroke: f64,
    v10: f64,
    v20: f64,
    beta: f64,
    flow_per_rpm: f64,
    c_pi: f64,
    c_pe: f64,
    c_ci: f64,
    c_ce: f64,
    p_r: f64,
    p_relief: f64,
    g_relief: f64,
    makeup_crack: f64,
    g_makeup: f64,
    pilot_crack: f64,
    pilot_band: f64,
    g_pilot: f64,
    tau_pilot: f64,
    band: f64,
    mass: f64,
    b: f64,
    k: f64,
    f_load: f64,
    f_coulomb: f64,
    v_coulomb: f64,
    /// Seal friction of `disturbance.seal_friction` on top of the Coulomb term (None: off).
    seal: Option<crate::disturbance::friction::SealFriction>,
    /// Entrained air of `disturbance.air`: β_eff(p) of the mixture (None: the oil's β).
    air: Option<crate::disturbance::air::EntrainedAir>,
    k_stop: f64,
    c_stop: f64,
    h: f64,
    rpm_clamp: f64,
}

impl Params {
    fn new(c: &HydraulicsConfig) -> Self {
        let k_stop = n_per_mm_to_n_per_m(c.end_stop_stiffness_n_per_mm);
        Self {
            a1: mm2_to_m2(c.cap_area_mm2()),
            a2: mm2_to_m2(c.annulus_area_mm2()),
            stroke: mm_to_m(c.stroke_mm),
            v10: mm3_to_m3(c.dead_volume_cap_mm3),
            v20: mm3_to_m3(c.dead_volume_rod_mm3),
            beta: bar_to_pa(c.bulk_modulus_bar),
            flow_per_rpm: cc_to_m3(c.displacement_cc_per_rev) * rpm_to_rev_s(1.0) / c.gear_ratio,
            c_pi: mm3_s_bar_to_si(c.pump_internal_leak_mm3_s_bar),
            c_pe: mm3_s_bar_to_si(c.pump_external_leak_mm3_s_bar),
            c_ci: mm3_s_bar_to_si(c.cylinder_internal_leak_mm3_s_bar),
            c_ce: mm3_s_bar_to_si(c.cylinder_external_leak_mm3_s_bar),
            p_r: bar_to_pa(c.reservoir_bar),
            p_relief: bar_to_pa(c.relief_bar),
            g_relief: mm3_s_bar_to_si(c.relief_conductance_mm3_s_bar),
            makeup_crack: bar_to_pa(c.makeup_crack_bar),
            g_makeup: mm3_s_bar_to_si(c.makeup_conductance_mm3_s_bar),
            pilot_crack: bar_to_pa(c.pilot_crack_bar),
            pilot_band: bar_to_pa(c.pilot_band_bar),
            g_pilot: mm3_s_bar_to_si(c.pilot_conductance_mm3_s_bar),
            tau_pilot: ms_to_s(c.pilot_time_constant_ms),
            band: bar_to_pa(c.valve_smoothing_bar),
            mass: c.mass_kg,
            b: c.damping_n_s_per_m,
            k: c.spring_n_per_m,
            f_load: c.load_force_n,
            f_coulomb: c.coulomb_friction_n,
            v_coulomb: mm_to_m(c.friction_smoothing_mm_s),
            seal: None,
            air: None,
            k_stop,
            c_stop: 2.0 * c.end_stop_damping_ratio * (k_stop * c.mass_kg).sqrt(),
            h: match c.integrator {
                Integrator::Rk4 => us_to_s(c.step_us),
                Integrator::Rosenbrock => us_to_s(c.implicit_step_us),
            },
            rpm_clamp: c.motor_speed_clamp_rpm,
        }
    }

    /// Effective bulk modulus, Pa: β above 1 bar absolute, falling smoothly (C¹) towards 0 at
    /// absolute zero (released air and vapour), so a line is not sucked below the cavitation
    /// floor; never below `BETA_MIN_FRACTION·β`, so a cavitated line refills.
    /// With entrained air, β is the mixture's at that pressure
    /// ([`crate::disturbance::air::EntrainedAir::bulk_modulus`]) before the knee.
    fn beta_eff(&self, p: f64) -> f64 {
        let s = ((p + ATMOSPHERE_PA) / AERATION_KNEE_PA).clamp(0.0, 1.0);
        self.beta_at(p).0 * (s * (2.0 - s)).max(BETA_MIN_FRACTION)
    }

    /// β of the oil, or of the oil with its entrained air, at gauge pressure `p`, Pa, and its
    /// slope dβ/dp (0 without air).
    fn beta_at(&self, p: f64) -> (f64, f64) {
        match &self.air {
            Some(air) => air.bulk_modulus(self.beta, p + ATMOSPHERE_PA),
            None => (self.beta, 0.0),
        }
    }
}

/// The integrated state: x (m), v (m/s), p1, p2 (Pa gauge), s1, s2 (pilot spool openings).
#[derive(Debug, Clone, Copy, PartialEq)]
struct State([f64; 6]);

const X: usize = 0;
const V: usize = 1;
const P1: usize = 2;
const P2: usize = 3;
const S1: usize = 4;
const S2: usize = 5;

impl State {
    /// The cavitation floor (absolute zero) on the pressures; spool openings kept in [0, 1],
    /// below [`SPOOL_SHUT`] shut.
    fn limited(mut self) -> State {
        self.0[P1] = self.0[P1].max(-ATMOSPHERE_PA);
        self.0[P2] = self.0[P2].max(-ATMOSPHERE_PA);
        for s in [S1, S2] {
            let o = self.0[s].clamp(0.0, 1.0);
            self.0[s] = if o < SPOOL_SHUT { 0.0 } else { o };
        }
        self
    }

    fn plus(&self, d: &State, h: f64) -> State {
        let mut out = *self;
        for (o, di) in out.0.iter_mut().zip(d.0.iter()) {
            *o += h * di;
        }
        out
    }
}

/// Flows and forces at one state (SI), for the snapshot.
#[derive(Debug, Clone, Copy, Default)]
struct Flows {
    pump: f64,
    q1: f64,
    q2: f64,
    external: f64,
    internal: f64,
    makeup: f64,
    vent: f64,
    relief: f64,
    accel: f64,
}

impl EhaPlant {
    /// A plant at rest at `initial_rod_mm`, pressures in static equilibrium with the spring
    /// and load: the lower chamber at the reservoir pressure, the other one balancing
    /// `K·x + F_L` (clamped to the relief setting). Errors: an invalid `cfg`, or
    /// `initial_rod_mm` outside `0..=stroke_mm` (key `hydraulics.initial_rod_mm`).
    pub fn new(cfg: &HydraulicsConfig, initial_rod_mm: f64) -> Result<Self, ConfigError> {
        cfg.validate("hydraulics")?;
        check_range(
            "hydraulics",
            "initial_rod_mm",
            initial_rod_mm,
            0.0,
            cfg.stroke_mm,
            "mm",
        )?;
        let p = Params::new(cfg);
        let x = mm_to_m(initial_rod_mm);
        let force = p.k * x + p.f_load;
        let (p1, p2) = if force >= p.p_r * (p.a1 - p.a2) {
            ((force + p.p_r * p.a2) / p.a1, p.p_r)
        } else {
            (p.p_r, (p.p_r * p.a1 - force) / p.a2)
        };
        let (p1, p2) = (p1.min(p.p_relief), p2.min(p.p_relief));
        let s1 = pilot_target(p2, p.p_r, p.pilot_crack, p.pilot_band);
        let s2 = pilot_target(p1, p.p_r, p.pilot_crack, p.pilot_band);
        Ok(Self {
            cfg: cfg.clone(),
            p,
            st: State([x, 0.0, p1, p2, s1, s2]),
            last_rpm: 0.0,
        })
    }

    /// The configuration the plant was built with.
    pub fn config(&self) -> &HydraulicsConfig {
        &self.cfg
    }

    /// Adds the seal friction `seal` (Coulomb + Stribeck + viscous, smooth in v) to eq. 16, on
    /// top of `coulomb_friction_n` and the damping; `None` or a zero law removes it.
    pub fn set_seal_friction(&mut self, seal: Option<crate::disturbance::friction::SealFriction>) {
        self.p.seal = seal.filter(|s| !s.is_zero());
    }

    /// Makes β pressure-dependent with entrained air (`None`: the oil's β).
    pub fn set_entrained_air(&mut self, air: Option<crate::disturbance::air::EntrainedAir>) {
        self.p.air = air;
    }

    /// Changes the external force F_L of eq. 16, N (positive opposes extension); a
    /// non-finite value is taken as 0 N.
    pub fn set_load_force_n(&mut self, force_n: f64) {
        self.p.f_load = if force_n.is_finite() { force_n } else { 0.0 };
    }

    /// Advances by `dt_s` seconds in steps of the configured integrator (RK4 steps of at most
    /// `step_us`, or `rosenbrock` steps of at most `implicit_step_us`), with the motor speed
    /// interpolated linearly from `motor_rpm_start` to `motor_rpm_end` over the interval.
    /// A non-finite motor speed counts as 0 rpm; speeds are clamped to
    /// `±motor_speed_clamp_rpm`. `dt_s` non-finite or ≤ 0 does nothing; more than 10 s is
    /// clamped to 10 s.
    pub fn advance(&mut self, dt_s: f64, motor_rpm_start: f64, motor_rpm_end: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let dt = dt_s.min(MAX_ADVANCE_S);
        let clean = |r: f64| {
            if r.is_finite() {
                r.clamp(-self.p.rpm_clamp, self.p.rpm_clamp)
            } else {
                0.0
            }
        };
        let (r0, r1) = (clean(motor_rpm_start), clean(motor_rpm_end));
        let n = ((dt / self.p.h) - 1e-9).ceil().max(1.0) as u64;
        let h = dt / n as f64;
        let rpm_at = |t: f64| r0 + (r1 - r0) * (t / dt);
        match self.cfg.integrator {
            Integrator::Rk4 => {
                for i in 0..n {
                    let t0 = i as f64 * h;
                    let (ra, rb, rc) = (rpm_at(t0), rpm_at(t0 + 0.5 * h), rpm_at(t0 + h));
                    self.st = self.rk4(&self.st, h, ra, rb, rc);
                }
            }
            Integrator::Rosenbrock => {
                for i in 0..n {
                    let r_mid = rpm_at((i as f64 + 0.5) * h);
                    self.st = self.rosenbrock_step(&self.st, h, r_mid);
                }
            }
        }
        self.last_rpm = r1;
    }

    /// The current state and flows in interface units.
    pub fn snapshot(&self) -> PlantSnapshot {
        let (_, f) = self.rhs(&self.st, self.last_rpm);
        let s = &self.st.0;
        let x = s[X];
        let end_stop = if x <= 0.0 {
            -1
        } else if x >= self.p.stroke {
            1
        } else {
            0
        };
        PlantSnapshot {
            rod_mm: m_to_mm(x),
            rod_mm_s: m_to_mm(s[V]),
            rod_mm_s2: m_to_mm(f.accel),
            p1_bar: pa_to_bar(s[P1]),
            p2_bar: pa_to_bar(s[P2]),
            pump_flow_mm3_s: m3_to_mm3(f.pump),
            q1_mm3_s: m3_to_mm3(f.q1),
            q2_mm3_s: m3_to_mm3(f.q2),
            leakage_mm3_s: m3_to_mm3(f.external),
            internal_leak_mm3_s: m3_to_mm3(f.internal),
            makeup_mm3_s: m3_to_mm3(f.makeup),
            vent_mm3_s: m3_to_mm3(f.vent),
            relief_mm3_s: m3_to_mm3(f.relief),
            pilot_open_1: s[S1],
            pilot_open_2: s[S2],
            end_stop,
        }
    }

    /// One classical RK4 step of length `h` with the motor speed at its start, middle, end.
    fn rk4(&self, y: &State, h: f64, ra: f64, rb: f64, rc: f64) -> State {
        let (k1, _) = self.rhs(y, ra);
        let (k2, _) = self.rhs(&y.plus(&k1, 0.5 * h), rb);
        let (k3, _) = self.rhs(&y.plus(&k2, 0.5 * h), rb);
        let (k4, _) = self.rhs(&y.plus(&k3, h), rc);
        let mut out = *y;
        for i in 0..6 {
            out.0[i] += h / 6.0 * (k1.0[i] + 2.0 * k2.0[i] + 2.0 * k3.0[i] + k4.0[i]);
        }
        out.limited()
    }

    /// Right-hand side of eq. 12, 14 (corrected) and 16 with valves and end stops.
    fn rhs(&self, y: &State, motor_rpm: f64) -> (State, Flows) {
        let p = &self.p;
        let [x, v, p1, p2, s1, s2] = y.0;
        // eq. 12: pump, case drain at reservoir pressure
        let q = p.flow_per_rpm * motor_rpm;
        let q1 = q + p.c_pi * (p2 - p1) - p.c_pe * (p1 - p.p_r);
        let q2 = q + p.c_pi * (p2 - p1) + p.c_pe * (p2 - p.p_r);
        // eq. 14 leakage terms
        let q_ci = p.c_ci * (p1 - p2);
        let (q_e1, q_e2) = (p.c_ce * (p1 - p.p_r), p.c_ce * (p2 - p.p_r));
        // valves
        let m1 = check_flow(p.g_makeup, p.p_r, p1, p.makeup_crack, p.band);
        let m2 = check_flow(p.g_makeup, p.p_r, p2, p.makeup_crack, p.band);
        let o1 = pilot_flow(p.g_pilot, s1, p.p_r, p1);
        let o2 = pilot_flow(p.g_pilot, s2, p.p_r, p2);
        let r1 = relief_flow(p.g_relief, p1, p.p_relief, p.band);
        let r2 = relief_flow(p.g_relief, p2, p.p_relief, p.band);
        // eq. 14, V2 = V2⁰ + A2·(S − x) (docs/MODELS.md, where it departs from the printed text); floors keep volumes positive in a stop
        let v1 = (p.v10 + p.a1 * x).max(0.5 * p.v10);
        let v2 = (p.v20 + p.a2 * (p.stroke - x)).max(0.5 * p.v20);
        let n1 = q1 - p.a1 * v - q_ci - q_e1 + m1 + o1 - r1;
        let n2 = -q2 + p.a2 * v + q_ci - q_e2 + m2 + o2 - r2;
        let dp1 = p.beta_eff(p1) / v1 * n1;
        let dp2 = p.beta_eff(p2) / v2 * n2;
        // pilot spools: first-order lag towards the opening set by the other line
        let ds1 = (pilot_target(p2, p.p_r, p.pilot_crack, p.pilot_band) - s1) / p.tau_pilot;
        let ds2 = (pilot_target(p1, p.p_r, p.pilot_crack, p.pilot_band) - s2) / p.tau_pilot;
        // eq. 16 with end stops (spring + damper that only pushes)
        let f_stop = if x < 0.0 {
            (p.k_stop * (-x) - p.c_stop * v).max(0.0)
        } else if x > p.stroke {
            (-p.k_stop * (x - p.stroke) - p.c_stop * v).min(0.0)
        } else {
            0.0
        };
        let mut friction = if p.f_coulomb > 0.0 {
            p.f_coulomb * (v / p.v_coulomb).tanh()
        } else {
            0.0
        };
        if let Some(seal) = &p.seal {
            friction += seal.force(v);
        }
        let force = p1 * p.a1 - p2 * p.a2 - p.b * v - p.k * x - p.f_load - friction + f_stop;
        let accel = force / p.mass;
        let flows = Flows {
            pump: q,
            q1,
            q2,
            external: p.c_pe * (p1 - p.p_r) + p.c_pe * (p2 - p.p_r) + q_e1 + q_e2,
            internal: p.c_pi * (p1 - p2) + q_ci,
            makeup: m1 + m2 + o1.max(0.0) + o2.max(0.0),
            vent: (-o1).max(0.0) + (-o2).max(0.0),
            relief: r1 + r2,
            accel,
        };
        (State([v, accel, dp1, dp2, ds1, ds2]), flows)
    }
}
