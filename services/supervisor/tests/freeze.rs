//! The frozen-encoder study of issue #23: with `controller.feedback = "fused"` the freeze is
//! caught from the motor's encoder within 1° of knee travel (freeze to detection) at the
//! reference's fastest phase,
//! and over every scenario of the library and the validation set, at its full duration, the
//! cross-check never fires on a live encoder (standstill, slow gait, the flicker). The
//! encoder-only figure (the command-predicted 3 mm) is printed beside it.
//!
//! `cargo test -p polyknee-supervisor --test freeze -- --nocapture` prints the table.

use std::path::{Path, PathBuf};

use polyknee_common::msg::controller_flags;
use polyknee_common::profile::Scenario;
use polyknee_supervisor::batch::run_batch;
use polyknee_supervisor::record::Row;

/// The bound on the knee's travel from a freeze to its detection, fused feedback, deg.
const FUSED_BOUND_DEG: f64 = 1.0;

fn dirs() -> [PathBuf; 2] {
    let lib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    [lib.join("validation"), lib]
}

fn rows(s: &Scenario, sets: &[String]) -> Vec<Row> {
    let again = Scenario::load_on(&s.path, s.default_base.as_deref(), sets).expect("scenario");
    run_batch(&again.profile).expect("batch")
}

/// The time of the reference's fastest knee motion after the settling time, s.
fn fastest_phase_s(rows: &[Row], settle_s: f64) -> f64 {
    rows.windows(2)
        .filter(|w| w[0].t_s >= settle_s)
        .map(|w| {
            let rate = (w[1].ref_knee_deg - w[0].ref_knee_deg) / (w[1].t_s - w[0].t_s);
            (rate.abs(), w[0].t_s)
        })
        .fold((0.0, settle_s), |a, b| if b.0 > a.0 { b } else { a })
        .1
}

/// What a freeze at `at_s` cost: the true knee's travel from the freeze to the period it was
/// flagged (the detection), and the largest within 1 s of the freeze (with the stop), deg;
/// NaN detection when it never was.
fn freeze_travel(s: &Scenario, feedback: &str, at_s: f64) -> (f64, f64) {
    let sets = vec![
        format!("controller.feedback={feedback}"),
        format!("inject.faults=[\"encoder:freeze@{at_s:.3}\"]"),
    ];
    let r = rows(s, &sets);
    let Some(i) = r.iter().position(|row| row.t_s >= at_s) else {
        return (f64::NAN, f64::NAN);
    };
    let at = r[i].true_knee_deg;
    let detection = r[i..]
        .iter()
        .find(|row| row.flags & controller_flags::ENCODER_FROZEN != 0)
        .map_or(f64::NAN, |row| (row.true_knee_deg - at).abs());
    let with_stop = r[i..]
        .iter()
        .take_while(|row| row.t_s <= at_s + 1.0)
        .map(|row| (row.true_knee_deg - at).abs())
        .fold(0.0, f64::max);
    (detection, with_stop)
}

#[test]
fn fused_feedback_catches_a_freeze_within_a_degree_and_never_fires_on_a_live_encoder() {
    let mut table = vec![
        "| scenario | fastest phase [s] | knee rate [°/s] | fused: to detection / in 1 s [°] | encoder alone: to detection / in 1 s [°] |"
            .to_string(),
        "|---|---|---|---|---|".to_string(),
    ];
    let mut failures = Vec::new();
    for dir in dirs() {
        for s in Scenario::load_dir(&dir, &[]).expect("scenarios") {
            // no false detection over the whole run, followable or not
            let nominal = rows(&s, &["controller.feedback=fused".into()]);
            let false_hits = nominal
                .iter()
                .filter(|r| {
                    r.flags & (controller_flags::ENCODER_FROZEN | controller_flags::FUSION_LOST)
                        != 0
                })
                .count();
            if false_hits > 0 {
                failures.push(format!(
                    "{}: {false_hits} periods flagged frozen or lost on a live encoder",
                    s.name
                ));
            }
            if !s.expect_follow {
                continue;
            }
            let at = fastest_phase_s(&nominal, s.profile.run.settle_s);
            let rate = nominal
                .windows(2)
                .find(|w| w[0].t_s >= at)
                .map_or(f64::NAN, |w| {
                    (w[1].ref_knee_deg - w[0].ref_knee_deg) / (w[1].t_s - w[0].t_s)
                });
            let (fused, fused_stop) = freeze_travel(&s, "fused", at);
            let (encoder, encoder_stop) = freeze_travel(&s, "encoder", at);
            table.push(format!(
                "| {} | {at:.2} | {rate:.1} | {fused:.2} / {fused_stop:.2} | {encoder:.2} / {encoder_stop:.2} |",
                s.name
            ));
            if fused.is_nan() || fused > FUSED_BOUND_DEG {
                failures.push(format!(
                    "{}: frozen at {at:.2} s ({rate:.1} °/s), the knee travelled {fused:.2}° before the freeze was caught, against {FUSED_BOUND_DEG}° (NaN: never caught)",
                    s.name
                ));
            }
        }
    }
    eprintln!("{}", table.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
