//! The profile overlay `polyknee identify --out FILE` writes: the identified plant keys (with
//! their parts' switches) and their provenance (`[identified]`,
//! [`polyknee_common::profile::IdentifiedInfo`]). Keys it does not write take the code's
//! defaults, as a `polyknee tune` overlay's do; parameters the recording could not determine
//! are not written.

use polyknee_common::profile::{IdentifiedInfo, IdentifiedParameter};

use super::IdentifyReport;
use crate::tune::overlay::insert;

/// The provenance table of `r`.
pub fn provenance(r: &IdentifyReport) -> IdentifiedInfo {
    IdentifiedInfo {
        recording: r.recording.clone(),
        training_s: r.training_s,
        validation_s: r.validation_s,
        segments: (r.segments.0 + r.segments.1) as u64,
        validation_fit_knee_pct: r.validation.knee_pct.unwrap_or(0.0),
        validation_fit_speed_pct: r.validation.speed_pct.unwrap_or(0.0),
        validation_fit_torque_pct: r.validation.torque_pct.unwrap_or(0.0),
        parameters: r
            .parameters
            .iter()
            .filter(|p| p.identifiable)
            .map(|p| IdentifiedParameter {
                key: p.key.into(),
                value: p.value,
                sigma: p.sigma,
                prior: p.prior,
            })
            .collect(),
        not_identifiable: r
            .parameters
            .iter()
            .filter(|p| !p.identifiable)
            .map(|p| format!("{}: {}", p.key, p.reason))
            .collect(),
        optimiser: r.optimiser.clone(),
        polyknee_version: env!("CARGO_PKG_VERSION").into(),
    }
}

/// The overlay's text (the seal's breakaway force tied to its Coulomb force by the report's
/// `breakaway_ratio`).
pub fn render(r: &IdentifyReport, name: &str) -> Result<String, String> {
    let mut root = toml::Table::new();
    root.insert(
        "name".into(),
        toml::Value::String(format!("identified-{name}")),
    );
    root.insert(
        "description".into(),
        toml::Value::String(format!(
            "the default simulation with the plant identified from {} by polyknee identify",
            r.recording
        )),
    );
    for p in r.parameters.iter().filter(|p| p.identifiable) {
        insert(&mut root, p.key, toml::Value::Float(p.value));
        if let Some(param) = super::params::find(p.key) {
            for (k, v) in param.companions(p.value, r.breakaway_ratio) {
                insert(&mut root, k, v);
            }
        }
    }
    if r.parameters
        .iter()
        .any(|p| p.stage == "plant" && p.identifiable)
    {
        insert(
            &mut root,
            "disturbance.drive.transport_delay_periods",
            toml::Value::Integer(r.transport_delay_periods as i64),
        );
    }
    let info = toml::Value::try_from(provenance(r)).map_err(|e| e.to_string())?;
    root.insert("identified".into(), info);
    let body = toml::to_string(&root).map_err(|e| e.to_string())?;
    Ok(format!(
        "# Written by `polyknee identify {}`.\n\
         # Validation fit of the knee angle: {:.1} % (training {:.1} %).\n\
         # Use it as a profile (`polyknee run --profile FILE`, `polyknee batch --profile FILE`),\n\
         # or as the base of `polyknee tune` and `polyknee sweep`; keys not written take the defaults.\n{body}",
        r.recording,
        r.validation.knee_pct.unwrap_or(f64::NAN),
        r.training.knee_pct.unwrap_or(f64::NAN),
    ))
}
