//! The profile overlay `polyknee tune --out FILE` writes: the controller, its tuned gains and
//! their provenance (`[tuned]`, [`polyknee_common::profile::TunedInfo`]).
//!
//! Keys it does not write take the code's defaults (those of `profiles/sim.toml`), so the file
//! is a profile of its own (`polyknee run --profile FILE`) and a base for scenarios
//! (`polyknee batch --profile FILE --scenarios DIR`). No clock, no host name: the same search
//! writes the same bytes.

use polyknee_common::control::Feedback;
use polyknee_common::profile::TunedInfo;

use super::TuneReport;

/// Inserts `value` at the dotted `key` of `root`, creating the tables on the way.
pub(crate) fn insert(root: &mut toml::Table, key: &str, value: toml::Value) {
    let mut parts: Vec<&str> = key.split('.').collect();
    let Some(leaf) = parts.pop() else { return };
    let mut t = root;
    for p in parts {
        let entry = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if !entry.is_table() {
            *entry = toml::Value::Table(toml::Table::new());
        }
        let toml::Value::Table(next) = entry else {
            return;
        };
        t = next;
    }
    t.insert(leaf.to_string(), value);
}

/// The provenance table of `r`.
pub fn provenance(r: &TuneReport) -> TunedInfo {
    TunedInfo {
        controller: r.options.controller.clone(),
        optimiser: r.optimiser.clone(),
        seed: r.options.seed,
        budget: r.options.budget as u64,
        evaluations: r.evaluations as u64,
        stopped_early: r.stopped_early,
        scenarios_dir: r.options.scenarios_dir.display().to_string(),
        scenarios: r.scenarios.clone(),
        overrides: r.options.overrides.clone(),
        reported_only: r.reported_only.clone(),
        rigs: r.options.rigs as u64,
        rig_seed: r.options.rig_seed,
        quantile: r.options.quantile,
        objective: r.best.objective,
        default_objective: r.defaults.objective,
        worst_rms_true_error_deg: r.tuning_set.tuned_deg.unwrap_or(f64::NAN),
        default_worst_rms_true_error_deg: r.tuning_set.default_deg.unwrap_or(f64::NAN),
        validation_dir: r
            .validation_dir
            .as_ref()
            .map(|d| d.display().to_string())
            .unwrap_or_default(),
        validation_scenarios: r.validation_scenarios.clone(),
        validation_worst_rms_true_error_deg: r.validation.tuned_deg.unwrap_or(0.0),
        default_validation_worst_rms_true_error_deg: r.validation.default_deg.unwrap_or(0.0),
        check_rigs: r.options.check_rigs as u64,
        check_rig_seed: r.options.check_rig_seed(),
        check_rigs_p90_rms_true_error_deg: r.check.tuned_deg.unwrap_or(0.0),
        default_check_rigs_p90_rms_true_error_deg: r.check.default_deg.unwrap_or(0.0),
        polyknee_version: env!("CARGO_PKG_VERSION").into(),
    }
}

/// The overlay's text.
pub fn render(r: &TuneReport) -> Result<String, String> {
    let c = &r.options.controller;
    let mut root = toml::Table::new();
    root.insert("name".into(), toml::Value::String(format!("tuned-{c}")));
    root.insert(
        "description".into(),
        toml::Value::String(format!(
            "the default simulation with {c} gains tuned by polyknee tune over {} (seed {}, budget {})",
            r.options.scenarios_dir.display(),
            r.options.seed,
            r.options.budget
        )),
    );
    insert(&mut root, "controller.kind", toml::Value::String(c.clone()));
    // the estimator's gains are searched only on fused feedback (space::feedback_gains): the
    // overlay runs them on it
    if r.gains
        .iter()
        .any(|(k, _)| k.starts_with("controller.fusion."))
    {
        insert(
            &mut root,
            "controller.feedback",
            toml::Value::String(Feedback::Fused.name().into()),
        );
    }
    for (k, v) in &r.gains {
        insert(&mut root, k, toml::Value::Float(*v));
    }
    let info = toml::Value::try_from(provenance(r)).map_err(|e| e.to_string())?;
    root.insert("tuned".into(), info);
    let body = toml::to_string(&root).map_err(|e| e.to_string())?;
    let rigs = if r.options.rigs == 0 {
        String::new()
    } else {
        format!(
            " --rigs {} --rig-seed {} --quantile {}",
            r.options.rigs, r.options.rig_seed, r.options.quantile
        )
    };
    Ok(format!(
        "# Written by `polyknee tune --controller {c} --scenarios {} --budget {} --seed {}{rigs}`.\n\
         # Worst-case true RMS error over the followable scenarios: {:.5} deg (default gains {:.5} deg).\n\
         # Use it as a profile (`polyknee run --profile FILE`) or under every scenario\n\
         # (`polyknee batch --profile FILE --scenarios DIR`); keys not written take the defaults.\n{body}",
        r.options.scenarios_dir.display(),
        r.options.budget,
        r.options.seed,
        r.tuning_set.tuned_deg.unwrap_or(f64::NAN),
        r.tuning_set.default_deg.unwrap_or(f64::NAN),
    ))
}
