//! The planner slot's decisions for `[services] planner = "zenoh"`, free of I/O: which remote
//! reference goes on `polyknee/reference`, and as what.
//!
//! A planner on another host gets the run's encoder samples on `polyknee/<domain>/planner/encoder`
//! (every tick, JSON with the recording's fields) and answers on `polyknee/<domain>/reference`
//! with a `ReferenceSample` in JSON (the recording's fields; `header.tick` the tick it is for).
//! [`ReferenceGate`] takes each answer and either forwards a reference rebuilt from its knee
//! values or drops it, counted by reason:
//! - **malformed**: not JSON of a `ReferenceSample`, or a knee value that is not finite;
//! - **late**: for a tick more than [`LATE_TICKS`] behind the newest encoder sample (the
//!   controller has held by then: its deadline is 3 periods);
//! - **ahead**: for a tick more than [`MAX_LEAD_TICKS`] ahead of it;
//! - **repeated**: for a tick already forwarded (or older than one forwarded).
//!
//! What goes on is rebuilt here, not passed through: the knee angle and its derivatives from the
//! sample, the rod length and its derivatives from them (eq. 10, the local planner's own
//! conversion), the trajectory time from the tick, so a sender cannot make the knee and rod
//! fields disagree. The knee angle's rate of change is bounded by `bridge.planner_max_deg_s`
//! (a faster step is slewed at that rate, counted) from the last reference forwarded, or from
//! the measured knee angle before the first. The controller's contract then applies unchanged:
//! a reference outside the soft limits is clamped there, and a missing one (late, malformed,
//! a planner gone) is a stale hold at the reference's deadline.

use polyknee_common::kinematics::rod::rod_derivatives;
use polyknee_common::msg::{EncoderSample, Header, ReferenceSample};

/// Ticks a reference may be behind the newest encoder sample and still be forwarded (the
/// controller's reference deadline, 3 periods).
pub const LATE_TICKS: u64 = 3;
/// Ticks a reference may be ahead of the newest encoder sample (the controller keeps 64).
pub const MAX_LEAD_TICKS: u64 = 32;

/// Why a remote reference was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// Not a `ReferenceSample` in JSON, or a knee value not finite.
    Malformed,
    /// For a tick the controller has held already.
    Late {
        /// Its tick.
        tick: u64,
        /// The newest encoder tick.
        newest: u64,
    },
    /// Too far ahead of the newest encoder tick.
    Ahead {
        /// Its tick.
        tick: u64,
        /// The newest encoder tick.
        newest: u64,
    },
    /// For a tick forwarded already.
    Repeated {
        /// Its tick.
        tick: u64,
    },
}

impl std::fmt::Display for Rejected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejected::Malformed => write!(
                f,
                "malformed (not a ReferenceSample in JSON with finite knee values)"
            ),
            Rejected::Late { tick, newest } => write!(
                f,
                "late: tick {tick}, the newest encoder tick is {newest} (more than {LATE_TICKS} behind)"
            ),
            Rejected::Ahead { tick, newest } => write!(
                f,
                "ahead: tick {tick}, the newest encoder tick is {newest} (more than {MAX_LEAD_TICKS} ahead)"
            ),
            Rejected::Repeated { tick } => write!(f, "repeated: tick {tick} was forwarded"),
        }
    }
}

/// What the gate counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounts {
    /// References forwarded.
    pub forwarded: u64,
    /// Of them, slewed at `planner_max_deg_s`.
    pub slewed: u64,
    /// Dropped as malformed.
    pub malformed: u64,
    /// Dropped as late.
    pub late: u64,
    /// Dropped as too far ahead.
    pub ahead: u64,
    /// Dropped as repeated.
    pub repeated: u64,
}

impl GateCounts {
    /// Every reference dropped.
    pub fn dropped(&self) -> u64 {
        self.malformed + self.late + self.ahead + self.repeated
    }
}

/// The gate between a remote planner and `polyknee/reference` (see the module).
#[derive(Debug, Clone)]
pub struct ReferenceGate {
    period_s: f64,
    max_deg_s: f64,
    newest: Option<(u64, f64)>,
    last: Option<(u64, f64)>,
    counts: GateCounts,
}

impl ReferenceGate {
    /// A gate for a run at `period_s` whose knee angle may change at most `max_deg_s`.
    pub fn new(period_s: f64, max_deg_s: f64) -> Self {
        Self {
            period_s,
            max_deg_s,
            newest: None,
            last: None,
            counts: GateCounts::default(),
        }
    }

    /// An encoder sample of the run (the newest tick and the measured knee angle).
    pub fn on_encoder(&mut self, s: &EncoderSample) {
        if self.newest.is_none_or(|(t, _)| s.header.tick > t) {
            self.newest = Some((s.header.tick, s.knee_deg));
        }
    }

    /// The newest encoder tick seen.
    pub fn newest_tick(&self) -> Option<u64> {
        self.newest.map(|(t, _)| t)
    }

    /// Decides on one remote reference's payload: the reference to publish, or why not.
    pub fn on_reference(&mut self, payload: &[u8]) -> Result<ReferenceSample, Rejected> {
        let out = self.decide(payload);
        match out {
            Ok(_) => self.counts.forwarded += 1,
            Err(Rejected::Malformed) => self.counts.malformed += 1,
            Err(Rejected::Late { .. }) => self.counts.late += 1,
            Err(Rejected::Ahead { .. }) => self.counts.ahead += 1,
            Err(Rejected::Repeated { .. }) => self.counts.repeated += 1,
        }
        out
    }

    fn decide(&mut self, payload: &[u8]) -> Result<ReferenceSample, Rejected> {
        let r: ReferenceSample =
            serde_json::from_slice(payload).map_err(|_| Rejected::Malformed)?;
        let knee = [r.knee_deg, r.knee_deg_s, r.knee_deg_s2, r.knee_deg_s3];
        if !knee.iter().all(|v| v.is_finite()) {
            return Err(Rejected::Malformed);
        }
        let tick = r.header.tick;
        if let Some((newest, _)) = self.newest {
            if tick.saturating_add(LATE_TICKS) < newest {
                return Err(Rejected::Late { tick, newest });
            }
            if tick > newest.saturating_add(MAX_LEAD_TICKS) {
                return Err(Rejected::Ahead { tick, newest });
            }
        }
        if self.last.is_some_and(|(t, _)| tick <= t) {
            return Err(Rejected::Repeated { tick });
        }
        let knee = self.slew(tick, knee);
        self.last = Some((tick, knee[0]));
        let [x, x1, x2, x3] = rod_derivatives(knee);
        Ok(ReferenceSample {
            header: Header {
                tick,
                ..Header::default()
            },
            t_s: tick as f64 * self.period_s,
            knee_deg: knee[0],
            knee_deg_s: knee[1],
            knee_deg_s2: knee[2],
            knee_deg_s3: knee[3],
            rod_mm: x,
            rod_mm_s: x1,
            rod_mm_s2: x2,
            rod_mm_s3: x3,
        })
    }

    /// `knee` at `tick`, its angle moved at most `max_deg_s` from the last reference (or the
    /// measured angle before the first).
    fn slew(&mut self, tick: u64, knee: [f64; 4]) -> [f64; 4] {
        let from = self.last.or(self.newest);
        let Some((t0, k0)) = from.filter(|(_, k)| k.is_finite()) else {
            return knee;
        };
        let ticks = tick.saturating_sub(t0).max(1) as f64;
        let step = self.max_deg_s * self.period_s * ticks;
        let d = knee[0] - k0;
        if d.abs() <= step {
            return knee;
        }
        self.counts.slewed += 1;
        [k0 + step.copysign(d), self.max_deg_s.copysign(d), 0.0, 0.0]
    }

    /// The counters so far.
    pub fn counts(&self) -> GateCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::profile::Profile;
    use polyknee_common::trajectory::Trajectory;

    const PERIOD: f64 = 0.002;

    fn enc(tick: u64, knee_deg: f64) -> EncoderSample {
        EncoderSample {
            header: Header {
                tick,
                ..Header::default()
            },
            knee_deg,
            ..EncoderSample::default()
        }
    }

    /// What a remote planner sends: the local planner's reference of `tick`, as JSON.
    fn remote(traj: &Trajectory, tick: u64) -> Vec<u8> {
        let t_s = tick as f64 * PERIOD;
        let header = Header {
            tick,
            seq: 99,
            stamp_ns: 12345,
        };
        serde_json::to_vec(&ReferenceSample::new(header, t_s, &traj.sample(t_s))).unwrap()
    }

    #[test]
    fn the_papers_sine_passes_as_the_local_planner_makes_it() {
        let traj = Trajectory::new(&Profile::default().planner).unwrap();
        let mut g = ReferenceGate::new(PERIOD, 200.0);
        for tick in 0..5000 {
            g.on_encoder(&enc(tick, 10.0));
            let r = g.on_reference(&remote(&traj, tick)).unwrap();
            let local = ReferenceSample::new(
                Header {
                    tick,
                    ..Header::default()
                },
                tick as f64 * PERIOD,
                &traj.sample(tick as f64 * PERIOD),
            );
            // serde_json reads a float to within an ulp (no `float_roundtrip`)
            assert_eq!((r.header, r.t_s), (local.header, local.t_s));
            let pairs = [
                (r.knee_deg, local.knee_deg),
                (r.knee_deg_s, local.knee_deg_s),
                (r.knee_deg_s2, local.knee_deg_s2),
                (r.knee_deg_s3, local.knee_deg_s3),
                (r.rod_mm, local.rod_mm),
                (r.rod_mm_s, local.rod_mm_s),
                (r.rod_mm_s2, local.rod_mm_s2),
                (r.rod_mm_s3, local.rod_mm_s3),
            ];
            for (a, b) in pairs {
                assert!(
                    (a - b).abs() <= 1e-12 * b.abs().max(1.0),
                    "tick {tick}: {a} vs {b}"
                );
            }
        }
        assert_eq!(
            g.counts(),
            GateCounts {
                forwarded: 5000,
                ..GateCounts::default()
            }
        );
    }

    #[test]
    fn a_remote_tick_at_the_end_of_u64_is_ahead_not_an_overflow() {
        let traj = Trajectory::new(&Profile::default().planner).unwrap();
        let mut g = ReferenceGate::new(PERIOD, 200.0);
        g.on_encoder(&enc(100, 10.0));
        let mut r: ReferenceSample = serde_json::from_slice(&remote(&traj, 100)).unwrap();
        r.header.tick = u64::MAX;
        assert!(matches!(
            g.on_reference(&serde_json::to_vec(&r).unwrap()),
            Err(Rejected::Ahead { .. })
        ));
        assert_eq!(g.counts().forwarded, 0);
    }

    #[test]
    fn malformed_late_ahead_and_repeated_references_are_dropped_and_counted() {
        let traj = Trajectory::new(&Profile::default().planner).unwrap();
        let mut g = ReferenceGate::new(PERIOD, 200.0);
        g.on_encoder(&enc(100, 10.0));
        for bad in [
            &b""[..],
            b"{\"arm\":1}",
            b"[1,2,3]",
            b"\xff",
            br#"{"header":{"seq":0,"tick":100,"stamp_ns":0},"t_s":0,"knee_deg":"NaN"}"#,
        ] {
            assert_eq!(g.on_reference(bad), Err(Rejected::Malformed), "{bad:?}");
        }
        let mut nan = ReferenceSample {
            knee_deg: f64::NAN,
            ..ReferenceSample::default()
        };
        nan.header.tick = 100;
        // serde_json writes NaN as null, which does not parse as a number
        assert_eq!(
            g.on_reference(&serde_json::to_vec(&nan).unwrap()),
            Err(Rejected::Malformed)
        );
        assert!(matches!(
            g.on_reference(&remote(&traj, 96)),
            Err(Rejected::Late {
                tick: 96,
                newest: 100
            })
        ));
        assert!(g.on_reference(&remote(&traj, 97)).is_ok());
        assert!(matches!(
            g.on_reference(&remote(&traj, 100 + MAX_LEAD_TICKS + 1)),
            Err(Rejected::Ahead { .. })
        ));
        assert!(g.on_reference(&remote(&traj, 100 + MAX_LEAD_TICKS)).is_ok());
        assert_eq!(
            g.on_reference(&remote(&traj, 120)),
            Err(Rejected::Repeated { tick: 120 })
        );
        let c = g.counts();
        assert_eq!(
            (c.forwarded, c.malformed, c.late, c.ahead, c.repeated),
            (2, 6, 1, 1, 1)
        );
        assert_eq!(c.dropped(), 9);
    }

    #[test]
    fn a_jump_is_slewed_from_the_measured_angle_and_the_last_reference() {
        let mut g = ReferenceGate::new(PERIOD, 100.0); // 0.2 deg per tick
        g.on_encoder(&enc(10, 20.0));
        let jump = |tick: u64, knee: f64| {
            let mut r = ReferenceSample {
                knee_deg: knee,
                knee_deg_s: 3.0,
                knee_deg_s2: 4.0,
                ..ReferenceSample::default()
            };
            r.header.tick = tick;
            serde_json::to_vec(&r).unwrap()
        };
        let r = g.on_reference(&jump(11, 70.0)).unwrap();
        assert!((r.knee_deg - 20.2).abs() < 1e-12, "{}", r.knee_deg);
        assert_eq!((r.knee_deg_s, r.knee_deg_s2), (100.0, 0.0));
        let [x, ..] = rod_derivatives([20.2, 0.0, 0.0, 0.0]);
        assert_eq!(r.rod_mm, x);
        // 3 ticks later: 0.6 deg more at most; downwards alike
        let r = g.on_reference(&jump(14, 0.0)).unwrap();
        assert!((r.knee_deg - 19.6).abs() < 1e-12, "{}", r.knee_deg);
        assert_eq!(r.knee_deg_s, -100.0);
        // within the bound: as sent
        let r = g.on_reference(&jump(15, 19.5)).unwrap();
        assert_eq!((r.knee_deg, r.knee_deg_s, r.knee_deg_s2), (19.5, 3.0, 4.0));
        assert_eq!(r.t_s, 15.0 * PERIOD);
        assert_eq!(g.counts().slewed, 2);
    }

    #[test]
    fn the_rod_fields_are_rebuilt_from_the_knee_not_taken_from_the_sender() {
        let mut g = ReferenceGate::new(PERIOD, 200.0);
        let mut r = ReferenceSample {
            knee_deg: 30.0,
            rod_mm: 1.0e6,
            rod_mm_s: -5.0e5,
            t_s: 1.0e9,
            ..ReferenceSample::default()
        };
        r.header.tick = 7;
        r.header.stamp_ns = 42;
        let out = g.on_reference(&serde_json::to_vec(&r).unwrap()).unwrap();
        let [x, x1, ..] = rod_derivatives([30.0, 0.0, 0.0, 0.0]);
        assert_eq!((out.rod_mm, out.rod_mm_s), (x, x1));
        assert_eq!(out.t_s, 7.0 * PERIOD);
        assert_eq!(out.header.stamp_ns, 0, "stamped on publishing, here");
    }
}
