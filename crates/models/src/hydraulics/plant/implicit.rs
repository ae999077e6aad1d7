//! The `rosenbrock` step: the linearly implicit trapezoidal rule (one-stage Rosenbrock method,
//! γ = ½) with the analytic Jacobian of eq. 12, 14 and 16 (docs/MODELS.md "Integrator").
//!
//! `(I − h/2·J)·k = h·f(y, n(t + h/2))`, `y ← y + k`: for a linear system with the motor speed
//! linear in t this is exactly the trapezoidal rule (A-stable, |R(iω)| = 1: no numerical
//! damping of the hydraulic mode, frequency error ≈ (ω·h)²/12); with the exact Jacobian it is
//! of order 2 on the nonlinear plant. The 6×6 system is solved by eliminating the pilot spools
//! and x first (their rows have one coupling each), then a 3×3 system in (v, p1, p2).

use super::{AERATION_KNEE_PA, ATMOSPHERE_PA, BETA_MIN_FRACTION, EhaPlant, Params, State};
use super::{P1, P2, S1, S2, V, X};

/// Nonzero entries of the Jacobian ∂f/∂y (SI; rows: ẋ = v, v̇, ṗ1, ṗ2, ṡ1, ṡ2).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Jacobian {
    /// ∂v̇/∂x, ∂v̇/∂v, ∂v̇/∂p1, ∂v̇/∂p2.
    pub(super) vx: f64,
    pub(super) vv: f64,
    pub(super) vp1: f64,
    pub(super) vp2: f64,
    /// ∂ṗ1/∂(x, v, p1, p2, s1).
    pub(super) p1x: f64,
    pub(super) p1v: f64,
    pub(super) p1p1: f64,
    pub(super) p1p2: f64,
    pub(super) p1s1: f64,
    /// ∂ṗ2/∂(x, v, p1, p2, s2).
    pub(super) p2x: f64,
    pub(super) p2v: f64,
    pub(super) p2p1: f64,
    pub(super) p2p2: f64,
    pub(super) p2s2: f64,
    /// ∂ṡ1/∂p2, ∂ṡ1/∂s1 (and the same for s2 on p1).
    pub(super) s1p2: f64,
    pub(super) s1s1: f64,
    pub(super) s2p1: f64,
    pub(super) s2s2: f64,
}

/// [`crate::hydraulics::valves::smooth_ramp`] at `u`, band `w`, and its slope.
fn ramp_and_slope(u: f64, w: f64) -> (f64, f64) {
    if u <= 0.0 {
        (0.0, 0.0)
    } else if u < w {
        (u * u / (2.0 * w), u / w)
    } else {
        (u - 0.5 * w, 1.0)
    }
}

/// [`crate::hydraulics::valves::smoothstep`] at `u` and its slope.
fn smoothstep_and_slope(u: f64) -> (f64, f64) {
    if u <= 0.0 {
        (0.0, 0.0)
    } else if u >= 1.0 {
        (1.0, 0.0)
    } else {
        (u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u))
    }
}

impl Params {
    /// β_eff(p) (see [`Params::beta_eff`]), Pa, and dβ_eff/dp, 1.
    fn beta_eff_and_slope(&self, p: f64) -> (f64, f64) {
        let raw = (p + ATMOSPHERE_PA) / AERATION_KNEE_PA;
        let s = raw.clamp(0.0, 1.0);
        let shape = s * (2.0 - s);
        let (beta, dbeta) = self.beta_at(p);
        let slope = if raw > 0.0 && raw < 1.0 && shape > BETA_MIN_FRACTION {
            beta * (2.0 - 2.0 * raw) / AERATION_KNEE_PA
        } else {
            0.0
        };
        let shaped = shape.max(BETA_MIN_FRACTION);
        (beta * shaped, slope + dbeta * shaped)
    }

    /// One line's valves at pressure `p` with its pilot-operated check at opening `s`:
    /// the net valve flow into the line (make-up + pilot path − relief), m³/s, and its
    /// derivative with respect to `p` less the leakage `leaks`, m³/(s·Pa).
    fn line_valves(&self, p: f64, s: f64, leaks: f64) -> (f64, f64) {
        let (m, dm) = ramp_and_slope(self.p_r - self.makeup_crack - p, self.band);
        let (r, dr) = ramp_and_slope(p - self.p_relief, self.band);
        let open = s.clamp(0.0, 1.0);
        let flow = self.g_makeup * m + self.g_pilot * open * (self.p_r - p) - self.g_relief * r;
        let slope = -leaks - self.g_makeup * dm - self.g_pilot * open - self.g_relief * dr;
        (flow, slope)
    }

    /// A pilot spool's target opening for the pilot pressure `p_pilot` (see
    /// [`crate::hydraulics::valves::pilot_target`]) and d(ṡ)/d(p_pilot), 1/(s·Pa).
    fn pilot_target_and_slope(&self, p_pilot: f64) -> (f64, f64) {
        let (t, dt) =
            smoothstep_and_slope((p_pilot - self.p_r - self.pilot_crack) / self.pilot_band);
        (t, dt / (self.pilot_band * self.tau_pilot))
    }
}

impl Params {
    /// The end stops' force on the rod at position `x` (mm), speed `v` (mm/s): a spring and a
    /// damper that only push; their slopes are added to `fx`, `fv` while they push.
    fn end_stop_force(&self, x: f64, v: f64, fx: &mut f64, fv: &mut f64) -> f64 {
        if x < 0.0 {
            let f = self.k_stop * (-x) - self.c_stop * v;
            if f > 0.0 {
                *fx -= self.k_stop;
                *fv -= self.c_stop;
            }
            f.max(0.0)
        } else if x > self.stroke {
            let f = -self.k_stop * (x - self.stroke) - self.c_stop * v;
            if f < 0.0 {
                *fx -= self.k_stop;
                *fv -= self.c_stop;
            }
            f.min(0.0)
        } else {
            0.0
        }
    }

    /// The smoothed Coulomb friction and the seal's Stribeck friction at rod speed `v`
    /// (mm/s); their slopes are taken from `fv` (Coulomb first, then the seal).
    fn friction_force(&self, v: f64, fv: &mut f64) -> f64 {
        let mut friction = if self.f_coulomb > 0.0 {
            let t = (v / self.v_coulomb).tanh();
            *fv -= self.f_coulomb / self.v_coulomb * (1.0 - t * t);
            self.f_coulomb * t
        } else {
            0.0
        };
        if let Some(seal) = &self.seal {
            *fv -= seal.slope(v);
            friction += seal.force(v);
        }
        friction
    }
}

impl EhaPlant {
    /// The right-hand side of [`EhaPlant::rhs`] (without its flows) and its Jacobian at `y`,
    /// in one pass over the valves.
    pub(super) fn rhs_and_jacobian(&self, y: &State, motor_rpm: f64) -> (State, Jacobian) {
        let p = &self.p;
        let [x, v, p1, p2, s1, s2] = y.0;
        // eq. 12 (pump, case drain at reservoir pressure) and the leakage of eq. 14
        let q = p.flow_per_rpm * motor_rpm;
        let q1 = q + p.c_pi * (p2 - p1) - p.c_pe * (p1 - p.p_r);
        let q2 = q + p.c_pi * (p2 - p1) + p.c_pe * (p2 - p.p_r);
        let q_ci = p.c_ci * (p1 - p2);
        let (q_e1, q_e2) = (p.c_ce * (p1 - p.p_r), p.c_ce * (p2 - p.p_r));
        let leaks = p.c_pi + p.c_pe + p.c_ci + p.c_ce;
        let (valves1, dn11) = p.line_valves(p1, s1, leaks);
        let (valves2, dn22) = p.line_valves(p2, s2, leaks);
        // eq. 14 with the volume floors: ṗ = β_eff(p)/V(x)·n
        let raw1 = p.v10 + p.a1 * x;
        let raw2 = p.v20 + p.a2 * (p.stroke - x);
        let (v1, dv1) = if raw1 > 0.5 * p.v10 {
            (raw1, p.a1)
        } else {
            (0.5 * p.v10, 0.0)
        };
        let (v2, dv2) = if raw2 > 0.5 * p.v20 {
            (raw2, -p.a2)
        } else {
            (0.5 * p.v20, 0.0)
        };
        let n1 = q1 - p.a1 * v - q_ci - q_e1 + valves1;
        let n2 = -q2 + p.a2 * v + q_ci - q_e2 + valves2;
        let ((b1, db1), (b2, db2)) = (p.beta_eff_and_slope(p1), p.beta_eff_and_slope(p2));
        let (k1, k2) = (b1 / v1, b2 / v2);
        let (dp1, dp2) = (k1 * n1, k2 * n2);
        // pilot spools: first-order lag towards the opening set by the other line
        let (t1, dt1) = p.pilot_target_and_slope(p2);
        let (t2, dt2) = p.pilot_target_and_slope(p1);
        let ds1 = (t1 - s1) / p.tau_pilot;
        let ds2 = (t2 - s2) / p.tau_pilot;
        // eq. 16 with end stops (spring + damper that only pushes) and smoothed friction
        let (mut fx, mut fv) = (-p.k, -p.b);
        let f_stop = p.end_stop_force(x, v, &mut fx, &mut fv);
        let friction = p.friction_force(v, &mut fv);
        let force = p1 * p.a1 - p2 * p.a2 - p.b * v - p.k * x - p.f_load - friction + f_stop;
        let accel = force / p.mass;
        let cross = p.c_pi + p.c_ci;
        let pilot = |s: f64, line: f64| {
            if (0.0..=1.0).contains(&s) {
                p.g_pilot * (p.p_r - line)
            } else {
                0.0
            }
        };
        let j = Jacobian {
            vx: fx / p.mass,
            vv: fv / p.mass,
            vp1: p.a1 / p.mass,
            vp2: -p.a2 / p.mass,
            p1x: -dp1 / v1 * dv1,
            p1v: -k1 * p.a1,
            p1p1: db1 / v1 * n1 + k1 * dn11,
            p1p2: k1 * cross,
            p1s1: k1 * pilot(s1, p1),
            p2x: -dp2 / v2 * dv2,
            p2v: k2 * p.a2,
            p2p1: k2 * cross,
            p2p2: db2 / v2 * n2 + k2 * dn22,
            p2s2: k2 * pilot(s2, p2),
            s1p2: dt1,
            s1s1: -1.0 / p.tau_pilot,
            s2p1: dt2,
            s2s2: -1.0 / p.tau_pilot,
        };
        (State([v, accel, dp1, dp2, ds1, ds2]), j)
    }

    /// One linearly implicit trapezoidal step of length `h` with the motor speed `r_mid` at
    /// its middle (see the module doc), then the cavitation floor and the spool limits
    /// ([`State::limited`]).
    pub(super) fn rosenbrock_step(&self, y: &State, h: f64, r_mid: f64) -> State {
        let (f, j) = self.rhs_and_jacobian(y, r_mid);
        let g = 0.5 * h;
        // right-hand side h·f; unknown k; rows of (I − g·J)·k = r
        let r = f.0.map(|fi| h * fi);
        // spools: (1 − g·J_ss)·k_s − g·J_sp·k_p = r_s → k_s = a_s + b_s·k_p(other line)
        let (d1, d2) = (1.0 - g * j.s1s1, 1.0 - g * j.s2s2);
        let (a_s1, b_s1) = (r[S1] / d1, g * j.s1p2 / d1);
        let (a_s2, b_s2) = (r[S2] / d2, g * j.s2p1 / d2);
        // x: k_x − g·k_v = r_x → k_x = r_x + g·k_v
        // 3×3 in (k_v, k_p1, k_p2): M·k = c
        let m = [
            [1.0 - g * j.vv - g * g * j.vx, -g * j.vp1, -g * j.vp2],
            [
                -g * j.p1v - g * g * j.p1x,
                1.0 - g * j.p1p1,
                -g * j.p1p2 - g * j.p1s1 * b_s1,
            ],
            [
                -g * j.p2v - g * g * j.p2x,
                -g * j.p2p1 - g * j.p2s2 * b_s2,
                1.0 - g * j.p2p2,
            ],
        ];
        let c = [
            r[V] + g * j.vx * r[X],
            r[P1] + g * j.p1x * r[X] + g * j.p1s1 * a_s1,
            r[P2] + g * j.p2x * r[X] + g * j.p2s2 * a_s2,
        ];
        let [kv, kp1, kp2] = solve3(&m, &c);
        let mut out = *y;
        out.0[X] += r[X] + g * kv;
        out.0[V] += kv;
        out.0[P1] += kp1;
        out.0[P2] += kp2;
        out.0[S1] += a_s1 + b_s1 * kp2;
        out.0[S2] += a_s2 + b_s2 * kp1;
        out.limited()
    }
}

/// Solves the 3×3 system `m·k = c` by Cramer's rule (the matrix is I − h/2·J of an A-stable
/// step: its determinant is far from 0).
fn solve3(m: &[[f64; 3]; 3], c: &[f64; 3]) -> [f64; 3] {
    let det3 = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let det = det3(*m);
    let mut k = [0.0; 3];
    for (col, ki) in k.iter_mut().enumerate() {
        let mut a = *m;
        for row in 0..3 {
            a[row][col] = c[row];
        }
        *ki = det3(a) / det;
    }
    k
}

#[cfg(test)]
mod tests {
    use super::super::super::tests::cfg;
    use super::*;

    /// The analytic Jacobian against central differences at states covering the valves,
    /// the cavitation knee and an end stop.
    const BAR: f64 = 1.0e5;
    const STATES: [[f64; 6]; 5] = [
        [0.075, 0.02, 20.0 * BAR, 3.0 * BAR, 0.05, 0.5],
        [0.075, -0.03, 1.6 * BAR, 8.0 * BAR, 0.7, 0.02],
        [0.010, 0.01, 35.1 * BAR, 36.0 * BAR, 0.2, 0.9],
        [0.100, 0.00, -0.5 * BAR, 5.0 * BAR, 0.95, 0.3],
        [-0.00001, -0.04, 3.0 * BAR, 30.0 * BAR, 0.1, 0.02],
    ];

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let plant = EhaPlant::new(&cfg(), 75.0).unwrap();
        check_jacobian(&plant, &STATES);
    }

    /// The same with the seal friction of `disturbance.seal_friction` (states on its Stribeck
    /// branch and inside its smoothing band too) and entrained air (β depends on p).
    #[test]
    fn analytic_jacobian_matches_with_seal_friction_and_air() {
        use crate::disturbance::{air::AirConfig, friction::SealFrictionConfig};
        let mut plant = EhaPlant::new(&cfg(), 75.0).unwrap();
        let seal = SealFrictionConfig {
            enabled: true,
            ..SealFrictionConfig::default()
        };
        plant.set_seal_friction(Some(seal.model()));
        let air = AirConfig {
            enabled: true,
            free_air_fraction: 0.02,
            ..AirConfig::default()
        };
        plant.set_entrained_air(air.model());
        let mut states = STATES.to_vec();
        states.push([0.075, 0.004, 5.0 * BAR, 2.5 * BAR, 0.02, 0.4]);
        states.push([0.075, -0.0003, 2.5 * BAR, 4.5 * BAR, 0.3, 0.02]);
        check_jacobian(&plant, &states);
    }

    fn check_jacobian(plant: &EhaPlant, states: &[[f64; 6]]) {
        let bar = BAR;
        for &y in states {
            let y = State(y);
            let (f, _) = plant.rhs(&y, 2500.0);
            let (f_one_pass, j) = plant.rhs_and_jacobian(&y, 2500.0);
            for (a, b) in f.0.iter().zip(f_one_pass.0.iter()) {
                assert!(
                    (a - b).abs() <= 1e-12 * a.abs().max(1e-300),
                    "state {:?}: rhs {a:e}, one pass {b:e}",
                    y.0
                );
            }
            let scale = [1e-3, 1e-2, bar, bar, 0.1, 0.1];
            let mut fd = [[0.0; 6]; 6];
            for c in 0..6 {
                let e = 1e-6 * scale[c];
                let (mut a, mut b) = (y, y);
                a.0[c] += e;
                b.0[c] -= e;
                let (fa, _) = plant.rhs(&a, 2500.0);
                let (fb, _) = plant.rhs(&b, 2500.0);
                for (row, (a, b)) in fd.iter_mut().zip(fa.0.iter().zip(fb.0.iter())) {
                    row[c] = (a - b) / (2.0 * e);
                }
            }
            let an = [
                [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                [j.vx, j.vv, j.vp1, j.vp2, 0.0, 0.0],
                [j.p1x, j.p1v, j.p1p1, j.p1p2, j.p1s1, 0.0],
                [j.p2x, j.p2v, j.p2p1, j.p2p2, 0.0, j.p2s2],
                [0.0, 0.0, 0.0, j.s1p2, j.s1s1, 0.0],
                [0.0, 0.0, j.s2p1, 0.0, 0.0, j.s2s2],
            ];
            for r in 0..6 {
                for c in 0..6 {
                    let (a, n) = (an[r][c], fd[r][c]);
                    let tol = 1e-5 * (a.abs().max(n.abs())) + 1e-9 * (f.0[r].abs() / scale[c]);
                    assert!(
                        (a - n).abs() <= tol,
                        "state {:?}: J[{r}][{c}] analytic {a:e}, finite difference {n:e}",
                        y.0
                    );
                }
            }
        }
    }
}
