//! The electro-hydraulic actuator (EHA) and the leg it moves: paper §3, eq. 12–17, Tables 2–3.
//!
//! A reversible pump (0.8 cc/rev, Table 3) driven by the Maxon motor through a 6:1 gear feeds a
//! single-rod cylinder (bore 20 mm, rod 10 mm, stroke 150 mm) that moves the shank
//! (m = 1.6 kg, Table 2). No I/O: time is an argument, the plant is advanced one control period
//! at a time by [`EhaPlant::advance`] with the motor speed from [`MotorModel`].
//!
//! # Circuit
//! ```text
//!                 x → (x↑: rod extends, chamber 1 fills)
//!      ┌─────────────────┬────────────────────┐
//!      │ 1: cap, A1      ║ 2: annulus, A2     ╞═══ rod ── shank (m, B, K, F_L)
//!      │ V1⁰ + A1·x      ║ V2⁰ + A2·(S − x)   │
//!      └──┬──────────────┴─────────────────┬──┘
//!  line 1 │ p1                          p2 │ line 2
//!         ├──────────── [ P ] ─────────────┤   P: pump 0.8 cc/rev ══ 6:1 ══ M (motor);
//!         │        case drain C_em → R     │      n > 0 moves oil from line 2 into line 1
//!         ├── RV1 ──▶ R          R ◀── RV2 ┤   RV: relief valve, 35 bar
//!         ├── CV1 ◀── R          R ──▶ CV2 ┤   CV: make-up check valve
//!         └── POCV1 ◀▶ R        R ◀▶ POCV2 ┘   POCV: pilot-operated check valve
//!              ▲ pilot: p2       ▲ pilot: p1
//! ```
//! - `P`: pump, eq. 12, with cross-port leakage `C_im` and case-drain leakage `C_em`.
//! - `R`: one low-pressure reservoir (accumulator) at `reservoir_bar`; it is large: its
//!   pressure is constant. Case drain and the cylinder's external leakage return to it.
//! - `CV1`, `CV2`: make-up (anti-cavitation) check valves, R → line when the line falls
//!   `makeup_crack_bar` below the reservoir.
//! - `POCV1`, `POCV2`: pilot-operated check valves, cross-piloted: the pressure of the *other*
//!   line opens them (`pilot_crack_bar` above the reservoir, fully open `pilot_band_bar`
//!   higher, spool lag `pilot_time_constant_ms`); open, they connect their line to R both
//!   ways. They are what lets the unequal-area cylinder work in a closed circuit: extending,
//!   line 1 is high, POCV2 opens and the pump's suction draws the missing (A1 − A2)·ẋ from R;
//!   retracting, line 2 is high, POCV1 opens and the surplus (A1 − A2)·|ẋ| the cap side
//!   expels goes back to R. Without them the cap side can only empty into the pump, the rod
//!   retracts at Q/A1 and line 2 spills the surplus (A1 − A2)/A1 of the pump flow over RV2:
//!   the actuator then always runs at the relief pressure (about 35 bar in line 2 and
//!   35·A2/A1 ≈ 26 bar in line 1, tested).
//! - `RV1`, `RV2`: 3.5 MPa relief valves (Table 3, maximum allowable pressure), line → R.
//!
//! All valves are smooth conductances ([`valves`]): C¹ in pressure, stiff but bounded so that
//! the fixed-step RK4 stays stable; [`HydraulicsConfig::validate`] checks the stability numbers.
//! Pressures are gauge, bar at the interface; the lowest possible pressure is absolute zero
//! (−1.01325 bar gauge): below 1 bar absolute the effective bulk modulus falls smoothly to
//! 0.1 % of β (released air and vapour; the line still refills when oil flows back), and the
//! state is clamped at the floor.
//!
//! Which chamber meters the motion depends on the load. Under a resistive load the driven
//! chamber is the pressurised one: `ẋ = Q/A1` extending, `ẋ = −Q/A2` retracting, less
//! leakage. With no external load the reservoir pressure on the rod area, `p_R·(A1 − A2)`
//! (15.7 N at 2 bar), pushes the rod out: extending, both lines then sit at suction, both
//! make-up checks pass oil, and the speed floats between `Q/A1` and `Q/A2` (43.7 mm/s at
//! 5000 rpm with the defaults, against 35.4 and 47.2); at rest the same force makes the rod
//! creep out by leakage (≈ 0.03 mm/s, tested).
//!
//! # Equations (SI inside, see [`units`])
//! - Eq. 12 (pump), `q = D·n_m/(60·i)`: `Q1 = q + C_im(p2 − p1) − C_em(p1 − p_R)` into line 1,
//!   `Q2 = q + C_im(p2 − p1) + C_em(p2 − p_R)` out of line 2 (the paper's `C_em·P` with the
//!   case at reservoir pressure).
//! - Eq. 14 with V2 and its flow signs corrected (docs/MODELS.md, where it departs from the printed text): `V1 = V1⁰ + A1·x`,
//!   `V2 = V2⁰ + A2·(S − x)`, `V1/β·ṗ1 = Q1 − A1ẋ − C_im'(p1 − p2) − C_em1'(p1 − p_R) + q_v1`,
//!   `V2/β·ṗ2 = −Q2 + A2ẋ + C_im'(p1 − p2) − C_em2'(p2 − p_R) + q_v2` (valve flows `q_v`).
//!   The paper also prints `−C_im'(p1 − p2)` in the second line: the leak across the piston
//!   leaves chamber 1 and *enters* chamber 2.
//! - Eq. 16: `m·ẍ = p1·A1 − p2·A2 − B·ẋ − K·x − F_L − F_c·tanh(ẋ/v_c) + F_stop` (the paper's
//!   `P_L·Ā` is the mean-area approximation of `p1·A1 − p2·A2`). End stops at 0 and S are a
//!   stiff spring + damper that only pushes.
//!
//! # Step
//! Two fixed-step integrators over (x, ẋ, p1, p2) and the two pilot spool openings, chosen by
//! `hydraulics.integrator` ([`Integrator`]):
//! - `"rosenbrock"` (default): the linearly implicit trapezoidal rule with the analytic
//!   Jacobian, `implicit_step_us` = 100 µs (20 steps per 2 ms period), A-stable, so the valve
//!   stiffness below does not bound it; accuracy against RK4 at 5 µs is tested in
//!   `tests_integrator.rs` (docs/MODELS.md "Integrator").
//! - `"rk4"`: the reference, classical RK4 at `step_us` = 20 µs, with the stability numbers
//!   below.
//!
//! RK4 at `step_us` = 20 µs:
//! With the default dead volumes (5 cm³ per side) the hydraulic natural frequency
//! `ω_h = √(β(A1²/V1 + A2²/V2)/m)` ([`HydraulicsConfig::hydraulic_natural_frequency_hz`]) is
//! 401 Hz at mid-stroke, 758 Hz at x = 0 and 595 Hz at x = 150 mm; with the end-stop spring
//! the stiffest mode is ≈ 1.5 kHz (ω·h ≈ 0.19). The valve stiffness `β·h·ΣG/V⁰` is ≈ 1.0
//! (RK4's real-axis limit is 2.79).

mod config;
pub mod motor;
mod plant;
pub mod units;
pub mod valves;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_integrator;
#[cfg(test)]
mod tests_plant;

pub use config::{HydraulicsConfig, Integrator};
pub use motor::{MotorConfig, MotorModel, quick_stop_ms};
pub use plant::{EhaPlant, PlantSnapshot};
