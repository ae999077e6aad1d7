//! # polyknee-runlog
//!
//! What a run leaves behind, shared by `polyknee run`, `polyknee batch` and the tools (plot,
//! sweep): one [`Row`] per control period, its CSV ([`write_csv`], or [`CsvWriter`] row by row)
//! and the run [`Summary`] (error figures, misses, restarts). A run of any length keeps neither
//! its rows nor its CSV in memory: [`SummaryStats`] takes the rows as they come and gives the
//! same figures, bit for bit, as [`Summary::new`] over all of them. The supervisor re-exports it
//! as `polyknee_supervisor::record`.
#![warn(missing_docs)]

pub mod join;
pub use join::Recorder;

use std::io::Write;
use std::path::Path;

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorState, PlantState, ReferenceSample, motor_sensing,
};
use serde::Serialize;

/// One control period of a run (one CSV row).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Row {
    /// Time, s.
    pub t_s: f64,
    /// Reference knee angle, degrees.
    pub ref_knee_deg: f64,
    /// Measured knee angle (encoder), degrees.
    pub knee_deg: f64,
    /// True knee angle (simulation), degrees; NaN without plant-sim.
    pub true_knee_deg: f64,
    /// Tracking error measured − reference, degrees.
    pub error_deg: f64,
    /// Reference rod length, mm.
    pub ref_rod_mm: f64,
    /// Measured rod length, mm.
    pub rod_mm: f64,
    /// True rod length, mm; NaN without plant-sim.
    pub true_rod_mm: f64,
    /// Motor speed at the sample instant, rpm.
    pub motor_rpm: f64,
    /// Speed command, rpm.
    pub cmd_rpm: f64,
    /// Cap-side pressure, bar.
    pub p1_bar: f64,
    /// Rod-side pressure, bar.
    pub p2_bar: f64,
    /// Sliding variable, mm/s².
    pub s_mm_s2: f64,
    /// 1 when the command saturated.
    pub saturated: u32,
    /// Controller flags (1 = reference clamped to the soft limits, 2 = encoder frozen).
    pub flags: u32,
    /// The drive's motor position actual at the period's start (`MotorState::position_inc`),
    /// increments (`sensing.motor_counts_per_turn` per motor turn, wrapping as INT32); 0 when
    /// the motor state carries none.
    pub motor_position_inc: i32,
    /// The drive's torque actual (`MotorState::torque_mnm`), mN·m; NaN when the motor state
    /// carries none.
    pub motor_torque_mnm: f64,
    /// The fused estimator's rod length (`ControllerStatus::fused_rod_mm`), mm; NaN on the
    /// encoder alone.
    pub fused_rod_mm: f64,
}

const HEADER: &str = "t_s,ref_knee_deg,knee_deg,true_knee_deg,error_deg,ref_rod_mm,rod_mm,true_rod_mm,motor_rpm,cmd_rpm,p1_bar,p2_bar,s_mm_s2,saturated,flags,motor_position_inc,motor_torque_mnm,fused_rod_mm";

impl Row {
    /// Builds the row of one tick from the samples of that tick.
    pub fn from_samples(
        t_s: f64,
        enc: &EncoderSample,
        r: &ReferenceSample,
        st: &ControllerStatus,
        motor: Option<&MotorState>,
        plant: Option<&PlantState>,
    ) -> Self {
        Self {
            t_s,
            ref_knee_deg: r.knee_deg,
            knee_deg: enc.knee_deg,
            true_knee_deg: plant.map_or(f64::NAN, |p| p.knee_deg),
            error_deg: enc.knee_deg - r.knee_deg,
            ref_rod_mm: r.rod_mm,
            rod_mm: enc.rod_mm,
            true_rod_mm: plant.map_or(f64::NAN, |p| p.rod_mm),
            motor_rpm: motor.map_or(f64::NAN, |m| m.speed_start_rpm),
            cmd_rpm: st.speed_cmd_rpm,
            p1_bar: plant.map_or(f64::NAN, |p| p.p1_bar),
            p2_bar: plant.map_or(f64::NAN, |p| p.p2_bar),
            s_mm_s2: st.s,
            saturated: st.saturated,
            flags: st.flags,
            motor_position_inc: motor
                .filter(|m| m.sensing & motor_sensing::POSITION != 0)
                .map_or(0, |m| m.position_inc),
            motor_torque_mnm: motor
                .filter(|m| m.sensing & motor_sensing::TORQUE != 0)
                .map_or(f64::NAN, |m| m.torque_mnm),
            fused_rod_mm: st.fused_rod_mm,
        }
    }
}

/// Writes rows as CSV with a header naming every column with its unit.
pub fn write_csv(path: &Path, rows: &[Row]) -> std::io::Result<()> {
    let mut w = CsvWriter::create(path)?;
    for r in rows {
        w.push(r)?;
    }
    w.finish()
}

/// A CSV file written one row at a time as a run produces them (what [`write_csv`] writes,
/// without holding the rows): the header at [`CsvWriter::create`], buffered rows, flushed by
/// [`CsvWriter::finish`] (and when dropped).
#[derive(Debug)]
pub struct CsvWriter {
    out: std::io::BufWriter<std::fs::File>,
    rows: usize,
}

impl CsvWriter {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(out, "{HEADER}")?;
        Ok(Self { out, rows: 0 })
    }

    /// Appends one row.
    pub fn push(&mut self, r: &Row) -> std::io::Result<()> {
        writeln!(
            self.out,
            "{:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.3},{:.3},{:.4},{:.4},{:.4},{},{},{},{:.3},{:.5}",
            r.t_s,
            r.ref_knee_deg,
            r.knee_deg,
            r.true_knee_deg,
            r.error_deg,
            r.ref_rod_mm,
            r.rod_mm,
            r.true_rod_mm,
            r.motor_rpm,
            r.cmd_rpm,
            r.p1_bar,
            r.p2_bar,
            r.s_mm_s2,
            r.saturated,
            r.flags,
            r.motor_position_inc,
            r.motor_torque_mnm,
            r.fused_rod_mm
        )?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Flushes what is buffered.
    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// The summary of a run (`--summary FILE` writes it as JSON).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Profile name.
    pub profile: String,
    /// `smc`, `pid`, `open-loop` or `eso-smc` ([`polyknee_common::control::ControllerKind::name`]).
    pub controller: String,
    /// `lockstep`, `real-time` or `batch`.
    pub mode: String,
    /// Control rate, Hz.
    pub rate_hz: u64,
    /// Simulated (or real) time covered, s.
    pub duration_s: f64,
    /// Rows recorded.
    pub samples: usize,
    /// Start of the error window, s.
    pub error_window_start_s: f64,
    /// Max |measured − reference| knee angle over t ≥ error_window_start_s, degrees.
    pub max_abs_error_deg: f64,
    /// RMS of the same, degrees.
    pub rms_error_deg: f64,
    /// Max |true − reference| knee angle (simulation), degrees.
    pub max_abs_true_error_deg: f64,
    /// RMS of the same, degrees.
    pub rms_true_error_deg: f64,
    /// Fraction of periods with a saturated command.
    pub saturated_fraction: f64,
    /// Deadline misses over all services: what their readers counted (the sum of the `inputs`'
    /// misses, plus those of dead instances of restarted services).
    pub deadline_misses: u64,
    /// Deadline misses per service: deadlines of its inputs that passed without a sample, one
    /// per deadline (controller: encoder and reference; motor: command older than
    /// `safety.command_deadline_periods`, and encoder; real time only).
    pub deadline_misses_by_service: std::collections::BTreeMap<String, u64>,
    /// Interventions of the motor guard (rejected commands, stale and range-of-motion holds).
    pub rejected_commands: u64,
    /// Faults counted by each service (encoder: failed or implausible readings; controller:
    /// frozen encoder; motor: guard interventions).
    pub faults_by_service: std::collections::BTreeMap<String, u64>,
    /// Restarts per service (supervisor restart policy).
    pub restarts_by_service: std::collections::BTreeMap<String, u64>,
    /// Periods whose reference was clamped to the soft limits.
    pub reference_clamped_periods: usize,
    /// Periods the controller held because the encoder was frozen.
    pub frozen_encoder_periods: usize,
    /// Largest true knee angle reached, degrees (NaN without plant-sim).
    pub max_true_knee_deg: f64,
    /// Per service and subscribed topic: sample age, deadline slack and misses (last heartbeat).
    pub inputs: Vec<InputTiming>,
    /// The motor service's last state after STOP was a commanded hold (or disabled drive).
    pub shutdown_hold_confirmed: bool,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub sim_speed: f64,
}

/// Timing of one subscribed topic of one service, from its last heartbeat.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct InputTiming {
    /// The reading service.
    pub service: String,
    /// The topic.
    pub topic: String,
    /// Samples taken.
    pub samples: u64,
    /// Deadline of the topic, µs.
    pub deadline_us: u32,
    /// Deadlines passed without a sample (real time only).
    pub misses: u32,
    /// Age of the last sample when taken, µs.
    pub age_last_us: u32,
    /// Largest age, µs.
    pub age_max_us: u32,
    /// Smallest deadline slack (deadline − gap between samples), µs; `None` before two samples.
    pub slack_min_us: Option<i32>,
}

impl InputTiming {
    /// The figures of `h` for `service` (unused slots give nothing).
    pub fn from_health(
        service: &str,
        h: &polyknee_common::timing::InputHealth,
    ) -> Option<InputTiming> {
        let topic = polyknee_common::timing::TOPIC_NAMES.get(h.topic as usize)?;
        (h.topic != 0).then(|| InputTiming {
            service: service.to_string(),
            topic: topic.to_string(),
            samples: h.samples,
            deadline_us: h.deadline_us,
            misses: h.misses,
            age_last_us: h.age_last_us,
            age_max_us: h.age_max_us,
            slack_min_us: (h.slack_min_us != i32::MAX).then_some(h.slack_min_us),
        })
    }
}

/// Error statistics of `rows` over t ≥ `from_s`: (max |e|, RMS e) of measured and true error,
/// degrees, each over its finite values (a period without a reading or without plant-sim does
/// not hide in a NaN; NaN only when no period has a value).
pub fn error_stats(rows: &[Row], from_s: f64) -> (f64, f64, f64, f64) {
    /// Max and RMS of the finite values (NaN when there is none).
    fn max_rms(errors: impl Iterator<Item = f64>) -> (f64, f64) {
        let (mut n, mut max, mut sq) = (0usize, 0.0f64, 0.0f64);
        for e in errors.filter(|e| e.is_finite()) {
            n += 1;
            max = max.max(e.abs());
            sq += e * e;
        }
        if n == 0 {
            (f64::NAN, f64::NAN)
        } else {
            (max, (sq / n as f64).sqrt())
        }
    }
    let window = || rows.iter().filter(|r| r.t_s >= from_s - 1e-9);
    let (max, rms) = max_rms(window().map(|r| r.error_deg));
    let (tmax, trms) = max_rms(window().map(|r| r.true_knee_deg - r.ref_knee_deg));
    (max, rms, tmax, trms)
}

impl Summary {
    /// The summary table printed at the end of a run.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let mut line = |k: &str, v: String| s.push_str(&format!("  {k:<24} {v}\n"));
        line("profile", self.profile.clone());
        line("controller", self.controller.clone());
        line("mode", format!("{} at {} Hz", self.mode, self.rate_hz));
        line(
            "duration",
            format!("{:.2} s ({} samples)", self.duration_s, self.samples),
        );
        line(
            &format!("max |error| t≥{}s", self.error_window_start_s),
            format!(
                "{:.4} deg (true {:.4} deg)",
                self.max_abs_error_deg, self.max_abs_true_error_deg
            ),
        );
        line(
            "rms error",
            format!(
                "{:.4} deg (true {:.4} deg)",
                self.rms_error_deg, self.rms_true_error_deg
            ),
        );
        line(
            "saturated",
            format!("{:.1} % of periods", self.saturated_fraction * 100.0),
        );
        let by: Vec<String> = self
            .deadline_misses_by_service
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        let by = if by.is_empty() {
            String::new()
        } else {
            format!(" ({})", by.join(", "))
        };
        line("deadline misses", format!("{}{by}", self.deadline_misses));
        line("rejected commands", self.rejected_commands.to_string());
        let worst = self.inputs.iter().max_by_key(|i| i.age_max_us);
        if let Some(w) = worst {
            let slack = self
                .inputs
                .iter()
                .filter_map(|i| i.slack_min_us.map(|s| (s, i)))
                .min_by_key(|(s, _)| *s);
            let slack = slack.map_or(String::new(), |(s, i)| {
                format!(", min slack {s} us ({} <- {})", i.service, i.topic)
            });
            line(
                "sample age",
                format!(
                    "max {} us ({} <- {}){slack}",
                    w.age_max_us, w.service, w.topic
                ),
            );
        }
        if self.mode != "batch" {
            line(
                "shutdown",
                if self.shutdown_hold_confirmed {
                    "actuator left in hold".to_string()
                } else {
                    "hold NOT confirmed (see the event log)".to_string()
                },
            );
        }
        line(
            "wall time",
            format!("{:.2} s ({:.1}x real time)", self.wall_s, self.sim_speed),
        );
        s
    }
}

/// Inputs of [`Summary::new`] that do not come from the rows.
#[derive(Debug, Clone, Default)]
pub struct RunFacts {
    /// `lockstep`, `real-time` or `batch`.
    pub mode: String,
    /// Deadline misses per service.
    pub deadline_misses_by_service: std::collections::BTreeMap<String, u64>,
    /// Interventions of the motor guard.
    pub rejected_commands: u64,
    /// Faults per service.
    pub faults_by_service: std::collections::BTreeMap<String, u64>,
    /// Restarts per service.
    pub restarts_by_service: std::collections::BTreeMap<String, u64>,
    /// Per-topic timing from the last heartbeats.
    pub inputs: Vec<InputTiming>,
    /// The motor's last state after STOP was a commanded hold.
    pub shutdown_hold_confirmed: bool,
    /// Wall-clock time, s.
    pub wall_s: f64,
}

impl Summary {
    /// Summarises `rows` of a run of `profile` (the rows fed to a [`SummaryStats`] in order).
    pub fn new(profile: &polyknee_common::profile::Profile, rows: &[Row], facts: RunFacts) -> Self {
        let mut stats = SummaryStats::new(profile.run.settle_s);
        for r in rows {
            stats.push(r);
        }
        Self::from_stats(profile, &stats, facts)
    }

    /// The summary of a run of `profile` whose rows were fed to `stats` as they came.
    pub fn from_stats(
        profile: &polyknee_common::profile::Profile,
        stats: &SummaryStats,
        facts: RunFacts,
    ) -> Self {
        let (max, rms, tmax, trms) = stats.error_stats();
        let duration_s = stats.duration_s();
        Self {
            profile: profile.name.clone(),
            controller: profile.controller.kind.name().into(),
            mode: facts.mode,
            rate_hz: profile.run.rate_hz,
            duration_s,
            samples: stats.samples,
            error_window_start_s: stats.from_s,
            max_abs_error_deg: max,
            rms_error_deg: rms,
            max_abs_true_error_deg: tmax,
            rms_true_error_deg: trms,
            saturated_fraction: stats.saturated_fraction(),
            deadline_misses: facts.deadline_misses_by_service.values().sum(),
            deadline_misses_by_service: facts.deadline_misses_by_service,
            rejected_commands: facts.rejected_commands,
            faults_by_service: facts.faults_by_service,
            restarts_by_service: facts.restarts_by_service,
            reference_clamped_periods: stats.reference_clamped,
            frozen_encoder_periods: stats.frozen_encoder,
            max_true_knee_deg: stats.max_true_knee_deg,
            inputs: facts.inputs,
            shutdown_hold_confirmed: facts.shutdown_hold_confirmed,
            wall_s: facts.wall_s,
            sim_speed: if facts.wall_s > 0.0 {
                duration_s / facts.wall_s
            } else {
                0.0
            },
        }
    }
}

/// Max and RMS of the finite values fed to it, in the order fed (NaN when there is none).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct MaxRms {
    n: usize,
    max: f64,
    sq: f64,
}

impl MaxRms {
    fn push(&mut self, e: f64) {
        if e.is_finite() {
            self.n += 1;
            self.max = self.max.max(e.abs());
            self.sq += e * e;
        }
    }

    fn get(&self) -> (f64, f64) {
        if self.n == 0 {
            (f64::NAN, f64::NAN)
        } else {
            (self.max, (self.sq / self.n as f64).sqrt())
        }
    }
}

/// The figures of a [`Summary`] that come from the rows, kept as the rows arrive (constant
/// memory, whatever the run's length): [`SummaryStats::push`] each row in order, then
/// [`Summary::from_stats`]. The same operations in the same order as over a slice of the rows,
/// so the figures are bit for bit those of [`Summary::new`] and [`error_stats`].
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryStats {
    /// Start of the error window, s.
    from_s: f64,
    error: MaxRms,
    true_error: MaxRms,
    samples: usize,
    last_t_s: Option<f64>,
    saturated: usize,
    reference_clamped: usize,
    frozen_encoder: usize,
    max_true_knee_deg: f64,
}

impl SummaryStats {
    /// No rows yet; the error figures cover t ≥ `from_s` (s, the profile's `run.settle_s`).
    pub fn new(from_s: f64) -> Self {
        Self {
            from_s,
            error: MaxRms::default(),
            true_error: MaxRms::default(),
            samples: 0,
            last_t_s: None,
            saturated: 0,
            reference_clamped: 0,
            frozen_encoder: 0,
            max_true_knee_deg: f64::NAN,
        }
    }

    /// Takes the next row of the run.
    pub fn push(&mut self, r: &Row) {
        if r.t_s >= self.from_s - 1e-9 {
            self.error.push(r.error_deg);
            self.true_error.push(r.true_knee_deg - r.ref_knee_deg);
        }
        self.samples += 1;
        self.last_t_s = Some(r.t_s);
        self.saturated += usize::from(r.saturated != 0);
        self.reference_clamped += usize::from(r.flags & 1 != 0);
        self.frozen_encoder += usize::from(r.flags & 2 != 0);
        if r.true_knee_deg.is_finite() {
            self.max_true_knee_deg = self.max_true_knee_deg.max(r.true_knee_deg);
        }
    }

    /// Rows taken.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Time of the last row, s (0 before the first).
    pub fn duration_s(&self) -> f64 {
        self.last_t_s.unwrap_or(0.0)
    }

    /// (max |e|, RMS e) of the measured and of the true error over the window, degrees, as
    /// [`error_stats`] gives them.
    pub fn error_stats(&self) -> (f64, f64, f64, f64) {
        let (max, rms) = self.error.get();
        let (tmax, trms) = self.true_error.get();
        (max, rms, tmax, trms)
    }

    /// Fraction of the rows with a saturated command (0 without rows).
    pub fn saturated_fraction(&self) -> f64 {
        if self.samples == 0 {
            0.0
        } else {
            self.saturated as f64 / self.samples as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_s: f64, error_deg: f64, true_knee_deg: f64) -> Row {
        Row {
            t_s,
            error_deg,
            true_knee_deg,
            ..Row::default()
        }
    }

    #[test]
    fn error_statistics_skip_non_finite_periods_and_the_settling_window() {
        let rows = [
            row(5.0, 9.0, 9.0), // before the window
            row(10.0, 0.3, 0.1),
            row(11.0, f64::NAN, f64::NAN),
            row(12.0, -0.4, -0.2),
        ];
        let (max, rms, tmax, trms) = error_stats(&rows, 10.0);
        assert_eq!(max, 0.4);
        assert!((rms - (0.125f64).sqrt()).abs() < 1e-12, "{rms}");
        assert_eq!(tmax, 0.2);
        assert!((trms - (0.025f64).sqrt()).abs() < 1e-12, "{trms}");
        let (max, rms, _, _) = error_stats(&[row(10.0, f64::NAN, f64::NAN)], 10.0);
        assert!(max.is_nan() && rms.is_nan());
    }

    /// The summary as it was computed before [`SummaryStats`]: over the whole slice at once
    /// (the batch reference the streaming summary must equal).
    fn batch_summary(
        profile: &polyknee_common::profile::Profile,
        rows: &[Row],
        facts: RunFacts,
    ) -> Summary {
        let from = profile.run.settle_s;
        let (max, rms, tmax, trms) = error_stats(rows, from);
        let duration_s = rows.last().map_or(0.0, |r| r.t_s);
        let sat = rows.iter().filter(|r| r.saturated != 0).count();
        let mut s = Summary::from_stats(profile, &SummaryStats::new(from), facts);
        s.duration_s = duration_s;
        s.samples = rows.len();
        s.max_abs_error_deg = max;
        s.rms_error_deg = rms;
        s.max_abs_true_error_deg = tmax;
        s.rms_true_error_deg = trms;
        s.saturated_fraction = if rows.is_empty() {
            0.0
        } else {
            sat as f64 / rows.len() as f64
        };
        s.reference_clamped_periods = rows.iter().filter(|r| r.flags & 1 != 0).count();
        s.frozen_encoder_periods = rows.iter().filter(|r| r.flags & 2 != 0).count();
        s.max_true_knee_deg = rows
            .iter()
            .map(|r| r.true_knee_deg)
            .filter(|k| k.is_finite())
            .fold(f64::NAN, f64::max);
        s.sim_speed = if s.wall_s > 0.0 {
            duration_s / s.wall_s
        } else {
            0.0
        };
        s
    }

    /// Rows like a run's: a tracking error of a few tenths of a degree, NaN readings, periods
    /// without plant-sim, saturations and flags, from a seeded xorshift.
    fn run_like_rows(n: usize, seed: u64) -> Vec<Row> {
        let mut x = seed;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|k| {
                let t_s = k as f64 * 0.002;
                let r = next();
                let ref_knee_deg = 40.0 + 30.0 * (t_s * 6.0).sin();
                let error_deg = if r < 0.01 {
                    f64::NAN
                } else {
                    (next() - 0.5) * 0.6
                };
                Row {
                    t_s,
                    ref_knee_deg,
                    knee_deg: ref_knee_deg + error_deg,
                    true_knee_deg: if r > 0.995 {
                        f64::NAN
                    } else {
                        ref_knee_deg + (next() - 0.5) * 0.4
                    },
                    error_deg,
                    saturated: u32::from(next() < 0.05),
                    flags: u32::from(next() < 0.02) | (u32::from(next() < 0.01) << 1),
                    ..Row::default()
                }
            })
            .collect()
    }

    /// The f64 figures of `s` as bits, and the rest as text.
    fn exact(s: &Summary) -> (Vec<u64>, String) {
        let f = [
            s.duration_s,
            s.max_abs_error_deg,
            s.rms_error_deg,
            s.max_abs_true_error_deg,
            s.rms_true_error_deg,
            s.saturated_fraction,
            s.max_true_knee_deg,
            s.sim_speed,
        ];
        (f.iter().map(|v| v.to_bits()).collect(), format!("{s:?}"))
    }

    #[test]
    fn the_streaming_summary_equals_the_batch_summary_bit_for_bit() {
        let profile = polyknee_common::profile::Profile::default();
        let facts = RunFacts {
            mode: "lockstep".into(),
            wall_s: 3.25,
            ..RunFacts::default()
        };
        // an empty run, one shorter than the settling window, one around its start, a long one
        for (n, seed) in [(0, 1), (2000, 7), (5001, 11), (150_001, 3)] {
            let rows = run_like_rows(n, seed);
            let mut stats = SummaryStats::new(profile.run.settle_s);
            for r in &rows {
                stats.push(r);
            }
            let streamed = Summary::from_stats(&profile, &stats, facts.clone());
            let batch = batch_summary(&profile, &rows, facts.clone());
            assert_eq!(exact(&streamed), exact(&batch), "{n} rows");
            assert_eq!(
                exact(&Summary::new(&profile, &rows, facts.clone())),
                exact(&batch)
            );
            assert_eq!(
                stats.error_stats().0.to_bits(),
                error_stats(&rows, 10.0).0.to_bits()
            );
        }
        let rows = run_like_rows(150_001, 3);
        let s = Summary::new(&profile, &rows, facts);
        assert!(s.max_abs_error_deg > 0.2 && s.rms_error_deg > 0.1, "{s:?}");
        assert!(
            s.reference_clamped_periods > 0 && s.frozen_encoder_periods > 0,
            "{s:?}"
        );
    }

    #[test]
    fn the_streaming_csv_writes_what_write_csv_wrote() {
        let rows = run_like_rows(300, 5);
        let dir = std::env::temp_dir().join(format!("polyknee-runlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
        write_csv(&a, &rows).expect("write_csv");
        let mut w = CsvWriter::create(&b).expect("create");
        for r in &rows {
            w.push(r).expect("push");
        }
        assert_eq!(w.rows(), 300);
        w.finish().expect("finish");
        let (ta, tb) = (
            std::fs::read_to_string(&a).expect("a"),
            std::fs::read_to_string(&b).expect("b"),
        );
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(ta, tb);
        assert_eq!(ta.lines().count(), 301);
        assert!(ta.starts_with("t_s,ref_knee_deg,"), "{}", &ta[..40]);
    }
}
