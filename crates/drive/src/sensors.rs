//! The simulated drive's own measurements: the motor encoder's position actual (0x6064) and
//! the torque actual (0x6077) as the EPOS4 would report them for a plant state. One model for
//! the model-level motor ([`crate::backend::SimMotor`]) and the simulated EPOS4 on a CAN link
//! (plant-sim's devices, `polyknee batch`'s), so sim and sim-wire read the same numbers.

use polyknee_common::disturbance::noise::Noise;
use polyknee_common::msg::PlantState;
use polyknee_common::sensing::SensingConfig;

/// The noise stream of the simulated torque reading ([`Noise::new`]; a constant of its own).
pub const TORQUE_NOISE_STREAM: u64 = 0x7a_6064_6077;

/// What the simulated drive reads for one plant state, in the drive's own units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimReading {
    /// Position actual 0x6064, increments (wraps as INT32).
    pub position_inc: i32,
    /// Torque actual 0x6077, per mille of the rated torque.
    pub torque_permille: i16,
}

/// The simulated motor encoder and torque reading of `[sensing]`, seeded by `run.seed`.
///
/// The torque noise of a plant state is drawn from a generator keyed by the state's tick, not
/// from one running stream: a reading depends on the state alone, so a device shown the same
/// state twice (the state published before START, then at START) reads the same, and a batch
/// run and a multi-process run read alike however often their devices are updated.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSensors {
    cfg: SensingConfig,
    seed: u64,
}

impl SimSensors {
    /// The sensors of `cfg` with noise seed `seed` (`run.seed`).
    pub fn new(cfg: &SensingConfig, seed: u64) -> Self {
        Self {
            cfg: cfg.clone(),
            seed,
        }
    }

    /// The sensing configuration (scale, rated torque).
    pub fn config(&self) -> &SensingConfig {
        &self.cfg
    }

    /// The drive's reading of `plant`: its motor turns quantised to increments from
    /// `sensing.sim_start_inc` (wrapped), its true torque plus Gaussian noise of
    /// `sensing.sim_torque_noise_mnm`, quantised to ‰ of `sensing.rated_torque_mnm` like the
    /// real drive (a non-finite torque reads 0 ‰).
    pub fn read(&self, plant: &PlantState) -> SimReading {
        let noise_mnm = if self.cfg.sim_torque_noise_mnm > 0.0 {
            let stream = TORQUE_NOISE_STREAM.wrapping_add(plant.header.tick);
            self.cfg.sim_torque_noise_mnm * Noise::new(self.seed, stream).gaussian()
        } else {
            0.0
        };
        SimReading {
            position_inc: self.cfg.sim_position_inc(plant.motor_turns),
            torque_permille: self.cfg.permille_of_mnm(plant.motor_torque_mnm + noise_mnm),
        }
    }

    /// The reading's torque, mN·m (0x6077 ‰ × rated torque / 1000).
    pub fn torque_mnm(&self, reading: &SimReading) -> f64 {
        self.cfg.mnm_of_permille(reading.torque_permille)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A plant state at `tick` with the pump shaft at `turns` and the motor torque.
    pub(crate) fn plant(tick: u64, turns: f64, torque_mnm: f64) -> PlantState {
        let mut p = PlantState {
            motor_turns: turns,
            motor_torque_mnm: torque_mnm,
            ..PlantState::default()
        };
        p.header.tick = tick;
        p
    }

    #[test]
    fn a_reading_depends_on_the_state_alone_and_the_noise_on_its_tick() {
        let cfg = SensingConfig {
            sim_torque_noise_mnm: 1.0,
            ..SensingConfig::default()
        };
        let s = SimSensors::new(&cfg, 7);
        let a = s.read(&plant(3, 0.5, 20.0));
        assert_eq!(a, s.read(&plant(3, 0.5, 20.0)), "same state, same reading");
        assert_eq!(a.position_inc, 1024);
        // 20 mN·m ± noise of 1 mN·m, in ‰ of 95 mN·m (0.095 mN·m per ‰)
        let t = s.torque_mnm(&a);
        assert!((t - 20.0).abs() < 6.0 && t != 20.0, "{t}");
        let others: Vec<i16> = (0..8)
            .map(|k| s.read(&plant(k, 0.5, 20.0)).torque_permille)
            .collect();
        assert!(others.windows(2).any(|w| w[0] != w[1]), "{others:?}");
        assert_ne!(
            SimSensors::new(&cfg, 8).read(&plant(3, 0.5, 20.0)),
            a,
            "another seed"
        );
        let quiet = SimSensors::new(
            &SensingConfig {
                sim_torque_noise_mnm: 0.0,
                ..cfg
            },
            7,
        );
        // 19.0 mN·m = 200 ‰ exactly
        assert_eq!(quiet.read(&plant(3, 0.0, 19.0)).torque_permille, 200);
        assert_eq!(quiet.read(&plant(3, 0.0, f64::NAN)).torque_permille, 0);
    }
}
