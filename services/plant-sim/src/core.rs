//! The plant for one control period. No I/O.

use polyknee_common::disturbance::drive::DriveLine;
use polyknee_common::disturbance::encoder::Latency;
use polyknee_common::disturbance::gravity::GravityConfig;
use polyknee_common::disturbance::rod_force_n_from_knee_torque;
use polyknee_common::disturbance::wearer::Wearer;
use polyknee_common::hydraulics::{EhaPlant, MotorModel};
use polyknee_common::kinematics::{
    FourBar, knee_deg_from_rod_mm, knee_rate_from_rod_rate, rod_mm_from_knee_deg,
};
use polyknee_common::msg::{Header, PlantState};
use polyknee_common::profile::Profile;
use polyknee_common::sensing::SensingConfig;
use polyknee_common::trajectory::Trajectory;
use polyknee_common::validate::ConfigError;

/// A profile the plant cannot be built from (the section named first).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantSimError {
    /// `[kinematics]` is invalid.
    #[error("kinematics: {0}")]
    Kinematics(#[from] polyknee_common::kinematics::KinematicsError),
    /// `[planner]` is invalid (the start angle comes from it).
    #[error("planner: {0}")]
    Planner(#[source] ConfigError),
    /// `[hydraulics]` is invalid.
    #[error("hydraulics: {0}")]
    Hydraulics(#[source] ConfigError),
}

/// EHA + leg + linkage: what the simulated encoder sees. With `[disturbance]` parts on, the
/// knee-angle-dependent loads (gravity, the wearer) are evaluated once per period and handed
/// to the plant as its load force; the drive's delay, dead band and quantum shape the speed
/// the pump sees; the encoder angle is the linkage's of `read_latency_us` ago.
#[derive(Debug, Clone)]
pub struct PlantSimCore {
    plant: EhaPlant,
    fourbar: FourBar,
    last_encoder_deg: f64,
    motor_rpm: f64,
    motor: MotorModel,
    substep_s: f64,
    drive_state: u32,
    loads: ExternalLoads,
    drive_line: DriveLine,
    encoder_latency: Latency,
    latency_tick: Option<u64>,
    shaft: PumpShaft,
}

/// The pump's shaft as the motor's encoder and torque sensor see it: its turns (the integral
/// of the speed the pump saw) and the torque the pressures ask of the motor.
#[derive(Debug, Clone)]
struct PumpShaft {
    turns: f64,
    sensing: SensingConfig,
    displacement_mm3_per_rev: f64,
    gear_ratio: f64,
    rpm_clamp: f64,
}

impl PumpShaft {
    /// The pump's speeds over a period of `dt_s` (after the drive line), rpm: the turns of
    /// their trapezoid, each speed cleaned as the plant cleans it (non-finite → 0, clamped to
    /// `hydraulics.motor_speed_clamp_rpm`).
    fn turn(&mut self, dt_s: f64, start_rpm: f64, end_rpm: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let clean = |r: f64| {
            if r.is_finite() {
                r.clamp(-self.rpm_clamp, self.rpm_clamp)
            } else {
                0.0
            }
        };
        self.turns += 0.5 * (clean(start_rpm) + clean(end_rpm)) * dt_s / 60.0;
    }

    /// The motor's torque at `rpm` with chamber pressures `p1_bar` (cap side, pushed by
    /// positive speed) and `p2_bar`, mN·m.
    fn torque_mnm(&self, p1_bar: f64, p2_bar: f64, rpm: f64) -> f64 {
        self.sensing.sim_torque_mnm(
            p1_bar - p2_bar,
            rpm,
            self.displacement_mm3_per_rev,
            self.gear_ratio,
        )
    }
}

/// The knee loads of `[disturbance]` (gravity, the wearer) on top of `hydraulics.load_force_n`.
#[derive(Debug, Clone)]
struct ExternalLoads {
    active: bool,
    base_n: f64,
    gravity: GravityConfig,
    wearer: Wearer,
    t_s: f64,
}

impl ExternalLoads {
    /// The rod force for the period starting now at the plant's knee angle and rate, N
    /// (positive opposing extension); advances the wearer's clock by `dt_s`.
    fn rod_force_n(&mut self, rod_mm: f64, rod_mm_s: f64, dt_s: f64) -> f64 {
        let knee = knee_deg_from_rod_mm(rod_mm);
        let knee_rate = knee_rate_from_rod_rate(knee, rod_mm_s);
        let tau =
            self.gravity.knee_torque_nm(knee) + self.wearer.torque_nm(self.t_s, knee, knee_rate);
        self.t_s += dt_s;
        self.base_n + rod_force_n_from_knee_torque(tau, knee)
    }
}

impl PlantSimCore {
    /// The plant of the profile, at rest at the reference's start angle (no initial error,
    /// as in the paper's experiment), kept inside the soft limits of the range of motion.
    pub fn new(profile: &Profile) -> Result<Self, PlantSimError> {
        Self::resumed(profile, None)
    }

    /// Like [`PlantSimCore::new`], but at rest at `rod_mm` when given (a restarted plant-sim
    /// resumes the leg where its predecessor left it: the world does not jump back to the
    /// start). A non-finite `rod_mm` is ignored; the angle is kept inside the soft limits.
    pub fn resumed(profile: &Profile, rod_mm: Option<f64>) -> Result<Self, PlantSimError> {
        let fourbar = FourBar::new(&profile.kinematics)?;
        let start_knee = match rod_mm.filter(|r| r.is_finite()) {
            Some(r) => knee_deg_from_rod_mm(r),
            None => Trajectory::new(&profile.planner)
                .map_err(PlantSimError::Planner)?
                .start_knee_deg(),
        }
        .clamp(
            profile.safety.soft_min_knee_deg,
            profile.safety.soft_max_knee_deg,
        );
        let d = &profile.disturbance;
        let mut hydraulics = d.wear.apply(&profile.hydraulics);
        // start in equilibrium with the leg's weight too (the wearer's torque comes with time)
        hydraulics.load_force_n +=
            rod_force_n_from_knee_torque(d.gravity.knee_torque_nm(start_knee), start_knee);
        let mut plant = EhaPlant::new(&hydraulics, rod_mm_from_knee_deg(start_knee))
            .map_err(PlantSimError::Hydraulics)?;
        // seal friction inside the integrator (its viscous part thins with the oil, as B)
        let mut seal = d.seal_friction.model();
        seal.viscous *= d.wear.viscosity_ratio();
        plant.set_seal_friction(Some(seal));
        plant.set_entrained_air(d.air.model());
        let period_s = profile.run.period_s();
        let loads = ExternalLoads {
            active: d.gravity.enabled || d.wearer.enabled,
            base_n: profile.hydraulics.load_force_n,
            gravity: d.gravity.clone(),
            wearer: Wearer::new(
                &d.wearer,
                profile.planner.gait_period_s,
                period_s,
                profile.run.seed,
            ),
            t_s: 0.0,
        };
        let last_encoder_deg = fourbar.encoder_deg_from_knee_deg(start_knee).unwrap_or(0.0);
        Ok(Self {
            plant,
            fourbar,
            last_encoder_deg,
            motor_rpm: 0.0,
            motor: MotorModel::new(&d.drive.loaded_motor(&profile.motor)),
            substep_s: profile.hydraulics.step_us * 1e-6,
            drive_state: polyknee_common::msg::sim_drive::NONE,
            loads,
            drive_line: DriveLine::new(&d.drive),
            encoder_latency: Latency::new(d.encoder.read_latency_us * 1e-6, period_s),
            latency_tick: None,
            shaft: PumpShaft {
                turns: 0.0,
                sensing: profile.sensing.clone(),
                displacement_mm3_per_rev: profile.hydraulics.displacement_cc_per_rev * 1000.0,
                gear_ratio: profile.hydraulics.gear_ratio,
                rpm_clamp: profile.hydraulics.motor_speed_clamp_rpm,
            },
        })
    }

    /// Integrates `dt_s` with the motor speed going linearly from `speed_start_rpm` to
    /// `speed_end_rpm`.
    /// The `[disturbance]` loads are set for the period from the state at its start.
    pub fn advance(&mut self, dt_s: f64, speed_start_rpm: f64, speed_end_rpm: f64) {
        if self.loads.active {
            let s = self.plant.snapshot();
            let force = self.loads.rod_force_n(s.rod_mm, s.rod_mm_s, dt_s);
            self.plant.set_load_force_n(force);
        }
        let (start, end) = self.drive_line.period(speed_start_rpm, speed_end_rpm);
        self.plant.advance(dt_s, start, end);
        self.shaft.turn(dt_s, start, end);
        self.motor_rpm = end;
    }

    /// Integrates `dt_s` with plant-sim's own motor model following `command_rpm` (the
    /// simulated drive's velocity set point); returns the motor speed at the end, rpm.
    pub fn advance_with_motor(&mut self, dt_s: f64, command_rpm: f64) -> f64 {
        let start = self.motor.speed_rpm();
        self.motor.advance(command_rpm, dt_s, self.substep_s);
        let end = self.motor.speed_rpm();
        self.advance(dt_s, start, end);
        end
    }

    /// Records the simulated drive's state (a `sim_drive` code) for the published state.
    pub fn set_drive_state(&mut self, code: u32) {
        self.drive_state = code;
    }

    /// The true state, stamped with `tick` (its `encoder_deg` is the linkage's angle of
    /// `disturbance.encoder.read_latency_us` ago; one sample per tick enters that delay).
    pub fn state(&mut self, tick: u64) -> PlantState {
        let s = self.plant.snapshot();
        let knee_deg = knee_deg_from_rod_mm(s.rod_mm);
        let read_knee_deg = if self.latency_tick.is_none_or(|t| t != tick) {
            self.latency_tick = Some(tick);
            self.encoder_latency.push(knee_deg)
        } else {
            self.encoder_latency.push_again(knee_deg)
        };
        if let Ok(e) = self.fourbar.encoder_deg_from_knee_deg(read_knee_deg) {
            self.last_encoder_deg = e;
        }
        PlantState {
            header: Header {
                tick,
                ..Header::default()
            },
            rod_mm: s.rod_mm,
            rod_mm_s: s.rod_mm_s,
            knee_deg,
            encoder_deg: self.last_encoder_deg,
            p1_bar: s.p1_bar,
            p2_bar: s.p2_bar,
            pump_flow_mm3_s: s.pump_flow_mm3_s,
            leakage_mm3_s: s.leakage_mm3_s,
            makeup_mm3_s: s.makeup_mm3_s,
            relief_mm3_s: s.relief_mm3_s,
            end_stop: i32::from(s.end_stop),
            drive_state: self.drive_state,
            motor_rpm: self.motor_rpm,
            motor_turns: self.shaft.turns,
            motor_torque_mnm: self.shaft.torque_mnm(s.p1_bar, s.p2_bar, self.motor_rpm),
        }
    }
}

/// The model-level drive's watchdog, as the real drive's heartbeat consumer: while motor
/// states come, the motor turns at their speed; with none for `timeout_ns` (the motor service is
/// dead) the drive ramps the speed to a stop at `accel_rpm_per_s`. No I/O: times are arguments
/// (ns of CLOCK_MONOTONIC).
#[derive(Debug, Clone)]
pub struct DriveWatchdog {
    timeout_ns: u64,
    accel_rpm_per_s: f64,
    last_state_ns: u64,
    speed_rpm: f64,
}

impl DriveWatchdog {
    /// A watchdog of `timeout_ns` (`drive.consumer_heartbeat_ms`) ramping at
    /// `accel_rpm_per_s` (`motor.max_accel_rpm_per_s`), at rest, its timer started at `now_ns`.
    pub fn new(timeout_ns: u64, accel_rpm_per_s: f64, now_ns: u64) -> Self {
        Self {
            timeout_ns,
            accel_rpm_per_s,
            last_state_ns: now_ns,
            speed_rpm: 0.0,
        }
    }

    /// The period of `dt_s` ending at `now_ns`, with the speed of the newest motor state taken
    /// in it (`None`: none came): the motor speed at its start and at its end, rpm.
    pub fn period(&mut self, state_rpm: Option<f64>, now_ns: u64, dt_s: f64) -> (f64, f64) {
        let start = self.speed_rpm;
        let end = match state_rpm {
            Some(rpm) => {
                self.last_state_ns = now_ns;
                rpm
            }
            None if now_ns.saturating_sub(self.last_state_ns) > self.timeout_ns => {
                let step = self.accel_rpm_per_s * dt_s;
                start - (start.abs().min(step)).copysign(start)
            }
            None => start,
        };
        self.speed_rpm = end;
        (start, end)
    }

    /// Restarts the timer at `now_ns`, at rest (the start of a run).
    pub fn restart(&mut self, now_ns: u64) {
        self.last_state_ns = now_ns;
        self.speed_rpm = 0.0;
    }

    /// Whether the watchdog has fired at `now_ns` (no motor state for longer than its timeout).
    pub fn expired(&self, now_ns: u64) -> bool {
        now_ns.saturating_sub(self.last_state_ns) > self.timeout_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_rest_at_the_reference_start_and_holds_at_zero_speed() {
        let p = Profile::default();
        let mut core = PlantSimCore::new(&p).unwrap();
        let s0 = core.state(0);
        assert!((s0.knee_deg - 10.0).abs() < 1e-6, "{}", s0.knee_deg);
        assert!((s0.rod_mm - 139.05).abs() < 0.01, "{}", s0.rod_mm);
        for _ in 0..500 {
            core.advance(0.002, 0.0, 0.0);
        }
        let s1 = core.state(500);
        assert!(
            (s1.rod_mm - s0.rod_mm).abs() < 0.1,
            "hydraulic lock: {} → {}",
            s0.rod_mm,
            s1.rod_mm
        );
        assert_eq!(s1.header.tick, 500);
    }

    #[test]
    fn positive_motor_speed_extends_the_rod_and_flexion_falls() {
        let p = Profile::default();
        let mut core = PlantSimCore::new(&p).unwrap();
        let s0 = core.state(0);
        for _ in 0..250 {
            core.advance(0.002, 2000.0, 2000.0);
        }
        let s1 = core.state(250);
        assert!(
            s1.rod_mm < s0.rod_mm + 15.0 && s1.rod_mm > s0.rod_mm + 5.0,
            "{}",
            s1.rod_mm
        );
        assert!(s1.knee_deg < s0.knee_deg);
        assert!(s1.p1_bar > s1.p2_bar);
    }

    #[test]
    fn motor_turns_integrate_the_speed_the_pump_saw_and_torque_follows_the_pressures() {
        let mut delayed = Profile::default();
        delayed.disturbance.drive.transport_delay_periods = 1;
        let mut core = PlantSimCore::new(&delayed).unwrap();
        assert_eq!(core.state(0).motor_turns, 0.0);
        // the bus delay: the pump saw 0 rpm in the first period, then 0 → 600 rpm (a ramp),
        // then 600 → 1200: turns = (0 + 0.5 · 600 + 0.5 · (600 + 1200)) rpm · 2 ms / 60 s
        core.advance(0.002, 0.0, 600.0);
        assert_eq!(core.state(1).motor_turns, 0.0);
        core.advance(0.002, 600.0, 1200.0);
        let s2 = core.state(2);
        assert!(
            (s2.motor_turns - 300.0 * 0.002 / 60.0).abs() < 1e-12,
            "{}",
            s2.motor_turns
        );
        core.advance(0.002, 1200.0, 1200.0);
        let s3 = core.state(3);
        let want = (300.0 + 900.0) * 0.002 / 60.0;
        assert!((s3.motor_turns - want).abs() < 1e-12, "{}", s3.motor_turns);
        // torque by hand from the state's own pressures: Δp · D / 2π / gear / η + friction
        let (h, sn) = (&delayed.hydraulics, &delayed.sensing);
        let dp_pa = (s3.p1_bar - s3.p2_bar) * 1e5;
        let ideal_nm =
            dp_pa * h.displacement_cc_per_rev * 1e-6 / (2.0 * std::f64::consts::PI) / h.gear_ratio;
        let eta = if ideal_nm >= 0.0 {
            1.0 / sn.sim_pump_efficiency
        } else {
            sn.sim_pump_efficiency
        };
        let want_mnm = ideal_nm * eta * 1e3 + sn.sim_friction_torque_mnm;
        assert!(
            (s3.motor_torque_mnm - want_mnm).abs() < 1e-9,
            "{} vs {want_mnm}",
            s3.motor_torque_mnm
        );
        assert!(s3.p1_bar > s3.p2_bar && s3.motor_torque_mnm > 0.0);
    }

    #[test]
    fn the_bus_delay_holds_the_pump_for_a_period_and_gravity_starts_in_equilibrium() {
        let mut delayed = Profile::default();
        delayed.disturbance.drive.transport_delay_periods = 1;
        let (mut a, mut b) = (
            PlantSimCore::new(&Profile::default()).unwrap(),
            PlantSimCore::new(&delayed).unwrap(),
        );
        let x0 = a.state(0).rod_mm;
        a.advance(0.002, 2000.0, 2000.0);
        b.advance(0.002, 2000.0, 2000.0);
        assert!(a.state(1).rod_mm > x0 + 0.01, "{}", a.state(1).rod_mm);
        assert!((b.state(1).rod_mm - x0).abs() < 0.002, "the pump saw 0 rpm");
        b.advance(0.002, 2000.0, 2000.0);
        assert!(b.state(2).rod_mm > x0 + 0.01);
        // Winter's leg, seated, instead of the 50 N: at rest it holds still
        let mut leg = Profile::default();
        leg.hydraulics.load_force_n = 0.0;
        leg.disturbance.gravity.enabled = true;
        let mut c = PlantSimCore::new(&leg).unwrap();
        let s0 = c.state(0);
        c.advance(0.002, 0.0, 0.0);
        let first = c.state(1);
        assert!(
            (first.rod_mm - s0.rod_mm).abs() < 0.005,
            "no jump: {}",
            first.rod_mm
        );
        for k in 1..250 {
            c.advance(0.002, 0.0, 0.0);
            c.state(k + 1);
        }
        // then only the leakage under the leg's ≈ 5 bar lets it sink (≈ 0.25 mm/s)
        let s1 = c.state(250);
        assert!(
            (s1.rod_mm - s0.rod_mm).abs() < 0.3,
            "{} → {}",
            s0.rod_mm,
            s1.rod_mm
        );
        assert!(
            s1.p1_bar > s0.p2_bar + 3.0,
            "the leg's weight is on the cap side"
        );
    }

    #[test]
    fn the_model_drive_stops_at_the_acceleration_limit_once_the_motor_is_silent_too_long() {
        const MS: u64 = 1_000_000;
        // 100 ms watchdog, 60,000 rpm/s: 120 rpm per 2 ms period
        let mut w = DriveWatchdog::new(100 * MS, 60_000.0, 0);
        let mut t = 0;
        for _ in 0..10 {
            t += 2 * MS;
            w.period(Some(1000.0), t, 0.002);
        }
        let last = t;
        assert_eq!(w.period(None, t + 2 * MS, 0.002), (1000.0, 1000.0));
        // silent up to the timeout: the drive goes on at the last speed
        t += 2 * MS;
        while t + 2 * MS - last <= 100 * MS {
            t += 2 * MS;
            assert_eq!(w.period(None, t, 0.002).1, 1000.0, "{} ms", (t - last) / MS);
            assert!(!w.expired(t));
        }
        // past it: down by 120 rpm per period to 0, and no further
        let mut speeds = Vec::new();
        for _ in 0..10 {
            t += 2 * MS;
            speeds.push(w.period(None, t, 0.002).1);
        }
        assert!(w.expired(t));
        let want = [
            880.0, 760.0, 640.0, 520.0, 400.0, 280.0, 160.0, 40.0, 0.0, 0.0,
        ];
        for (got, want) in speeds.iter().zip(want) {
            assert!((got - want).abs() < 1e-9, "{speeds:?}");
        }
        // reversing: the ramp keeps the sign
        let mut r = DriveWatchdog::new(100 * MS, 60_000.0, 0);
        r.period(Some(-50.0), 2 * MS, 0.002);
        assert_eq!(r.period(None, 200 * MS, 0.002), (-50.0, 0.0));
        // a motor state again: followed at once
        assert_eq!(w.period(Some(300.0), t + 2 * MS, 0.002), (0.0, 300.0));
        assert!(!w.expired(t + 2 * MS));
    }
}
