//! Loading a profile: TOML text, `--set` overrides, unknown keys and values blamed on their line, validation.

use super::*;

impl Profile {
    /// Loads `path` (or the built-in default profile when `None`), applies `overrides`
    /// (`a.b=value`, TOML literals; bare words are strings) and validates everything.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ProfileError> {
        let (text, source_name) = match path {
            Some(p) => (
                std::fs::read_to_string(p).map_err(|e| ProfileError::Read {
                    path: p.display().to_string(),
                    reason: e.to_string(),
                })?,
                p.display().to_string(),
            ),
            None => (
                DEFAULT_PROFILE_TOML.to_string(),
                "profiles/sim.toml (built in)".into(),
            ),
        };
        Self::from_toml_str(&text, &source_name, overrides)
    }

    /// As [`Profile::load`], from TOML text; `source_name` is used in error messages.
    pub fn from_toml_str(
        text: &str,
        source_name: &str,
        overrides: &[String],
    ) -> Result<Self, ProfileError> {
        let mut value: toml::Value = toml::from_str(text).map_err(|e| ProfileError::Syntax {
            source_name: source_name.into(),
            reason: e.to_string(),
        })?;
        let schema =
            toml::Value::try_from(Profile::default()).map_err(|e| ProfileError::Other {
                source_name: "built-in schema".into(),
                reason: e.to_string(),
            })?;
        check_keys(&value, &schema, "", source_name).map_err(|e| e.at_line(text))?;
        let file_value = value.clone();
        for o in overrides {
            apply_override(&mut value, o)?;
            check_keys(&value, &schema, "", &format!("--set {o}"))?;
        }
        let blame = Blame {
            text,
            source_name,
            file_value: &file_value,
            overrides,
        };
        let profile: Profile = value
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| blame.rejected_value(&value, &schema, &e))?;
        profile.validate().map_err(|error| ProfileError::Invalid {
            source_name: blame.range_error(&error),
            error,
        })?;
        Ok(profile)
    }

    /// Checks every section's ranges and that the linkage closes.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.run.validate("run")?;
        self.encoder.validate("encoder")?;
        self.safety.validate("safety")?;
        self.kinematics.validate("kinematics")?;
        self.hydraulics.validate("hydraulics")?;
        self.motor.validate("motor")?;
        self.sensing.validate("sensing")?;
        self.controller.validate("controller")?;
        self.planner.validate("planner")?;
        self.can.validate("can")?;
        self.drive.validate("drive")?;
        self.sim_drive.validate("sim_drive")?;
        self.sim_encoder.validate("sim_encoder")?;
        self.inject
            .validate(self.services.motor, self.run.lockstep)?;
        self.supervisor.validate("supervisor")?;
        self.recorder.validate("recorder")?;
        self.rt.validate("rt")?;
        self.bridge.validate("bridge")?;
        self.disturbance.validate("disturbance")?;
        if self.run.lockstep && !self.services.plant_sim {
            return Err(crate::validate::relation_error(
                "run",
                "lockstep",
                "true".into(),
                "false when `services.plant_sim = false` (the simulated plant heads the lockstep chain)",
            ));
        }
        if (self.services.sim_epos4 || self.services.sim_amt203) && !self.services.plant_sim {
            return Err(crate::validate::relation_error(
                "services",
                "plant_sim",
                "false".into(),
                "true when `services.sim_epos4` or `services.sim_amt203` is on (plant-sim hosts the simulated devices)",
            ));
        }
        if self.services.encoder == EncoderBackend::Amt203
            && self.encoder.link == SpiLink::Virtual
            && !self.services.sim_amt203
        {
            return Err(crate::validate::relation_error(
                "services",
                "sim_amt203",
                "false".into(),
                "true when the encoder reads the virtual link (`encoder.link = \"virtual\"`), or use `encoder.link = \"spidev\"`",
            ));
        }
        if self.services.sim_epos4 && self.sim_drive.node_id != self.drive.node_id {
            return Err(crate::validate::relation_error(
                "sim_drive",
                "node_id",
                self.sim_drive.node_id.to_string(),
                &format!(
                    "the node id the motor service drives (`drive.node_id` = {})",
                    self.drive.node_id
                ),
            ));
        }
        if self.controller.feedback == crate::control::Feedback::Fused
            && self.services.motor == MotorBackend::Epos4
            && !self.drive.map_tpdo2
        {
            return Err(crate::validate::relation_error(
                "controller",
                "feedback",
                "\"fused\"".into(),
                "\"encoder\" when `drive.map_tpdo2 = false` (fused feedback needs the drive's position actual 0x6064 from TPDO2): map TPDO2 or use the encoder alone",
            ));
        }
        self.control_model()
            .validate("controller (model from hydraulics and motor)")?;
        FourBar::new(&self.kinematics).map_err(|e| ConfigError {
            key: "kinematics".into(),
            value: format!("{e}"),
            allowed: "a closed Grashof double-rocker over the knee range 0..=90 deg".into(),
            rule: true,
        })?;
        Ok(())
    }

    /// The controller's nominal model, from the hardware this profile describes: rod-speed gains
    /// from the pump displacement, gear and cylinder areas, the drive's speed response, the speed
    /// limit (the smaller of the motor's and the guard's) and the nominal mass and mass range of
    /// `controller.smc` (not the simulated leg's `hydraulics.mass_kg`).
    pub fn control_model(&self) -> ControlModel {
        let h = &self.hydraulics;
        let disp_mm3 = h.displacement_cc_per_rev * 1000.0;
        ControlModel {
            gain_extend_mm_s_per_rpm: rod_gain_mm_s_per_rpm(
                disp_mm3,
                h.gear_ratio,
                h.cap_area_mm2(),
            ),
            gain_retract_mm_s_per_rpm: rod_gain_mm_s_per_rpm(
                disp_mm3,
                h.gear_ratio,
                h.annulus_area_mm2(),
            ),
            motor_response_hz: self.motor.response_hz,
            motor_damping: self.motor.damping,
            max_speed_rpm: self.motor.max_speed_rpm.min(self.safety.max_command_rpm),
            max_accel_rpm_s: self.motor.max_accel_rpm_per_s,
            mass_nominal_kg: self.controller.smc.mass_nominal_kg,
            mass_min_kg: self.controller.smc.mass_min_kg,
            mass_max_kg: self.controller.smc.mass_max_kg,
        }
    }

    /// The profile as TOML (what the supervisor hands to its services).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Writes the resolved profile to `path`.
    pub fn write(&self, path: &Path) -> std::io::Result<PathBuf> {
        std::fs::write(path, self.to_toml())?;
        Ok(path.to_path_buf())
    }
}

/// `name:line` where the file writes `key`, else `name`.
pub(super) fn located(source_name: &str, text: &str, key: &str) -> String {
    match crate::validate::toml_line_of(text, key) {
        Some(line) => format!("{source_name}:{line}"),
        None => source_name.to_string(),
    }
}

/// The key of a `--set KEY=VALUE` argument.
pub(super) fn override_key(o: &str) -> &str {
    o.split_once('=').map_or(o, |(k, _)| k).trim()
}

/// `a` is `b`, inside it or contains it (dotted keys).
pub(super) fn keys_overlap(a: &str, b: &str) -> bool {
    a == b || a.starts_with(&format!("{b}.")) || b.starts_with(&format!("{a}."))
}

/// Who is to blame for an error: the file (with its line) or one `--set` argument.
struct Blame<'a> {
    text: &'a str,
    source_name: &'a str,
    file_value: &'a toml::Value,
    overrides: &'a [String],
}

impl Blame<'_> {
    /// The file and line, or the last `--set` that wrote `key` (or a key inside or around it).
    pub(super) fn source_of_key(&self, key: &str) -> String {
        match self
            .overrides
            .iter()
            .rev()
            .find(|o| keys_overlap(override_key(o), key))
        {
            Some(o) => format!("--set {o}"),
            None => located(self.source_name, self.text, key),
        }
    }

    /// A value serde rejected: finds the key (each value of the profile alone on the defaults),
    /// names it, its value and what it takes, and who wrote it.
    pub(super) fn rejected_value(
        &self,
        value: &toml::Value,
        schema: &toml::Value,
        e: &toml::de::Error,
    ) -> ProfileError {
        let mut leaves = Vec::new();
        collect_leaves(value, "", &mut leaves);
        for (key, leaf) in leaves {
            let mut probe = schema.clone();
            if set_dotted(&mut probe, &key, leaf.clone()).is_none() {
                continue;
            }
            if let Err(e) = probe.try_into::<Profile>() {
                return ProfileError::BadValue {
                    source_name: self.source_of_key(&key),
                    allowed: crate::validate::serde_expected(e.message()),
                    key,
                    value: leaf.to_string(),
                };
            }
        }
        ProfileError::Other {
            source_name: self.source_name.into(),
            reason: e.to_string().trim().to_string(),
        }
    }

    /// A range error: blamed on the file if the file alone already gives it, else on the first
    /// `--set` after which it appears (`--duration`/`--lockstep` arrive as `--set run.…`).
    pub(super) fn range_error(&self, error: &ConfigError) -> String {
        let fails_here = |v: &toml::Value| {
            v.clone()
                .try_into::<Profile>()
                .ok()
                .and_then(|p| p.validate().err())
                .is_some_and(|e| e.key == error.key)
        };
        let mut v = self.file_value.clone();
        if fails_here(&v) {
            return located(self.source_name, self.text, &error.key);
        }
        for o in self.overrides {
            if apply_override(&mut v, o).is_err() {
                break;
            }
            if fails_here(&v) {
                return format!("--set {o}");
            }
        }
        self.source_of_key(&error.key)
    }
}

/// Every non-table value of `v` with its dotted key.
pub(super) fn collect_leaves<'a>(
    v: &'a toml::Value,
    path: &str,
    out: &mut Vec<(String, &'a toml::Value)>,
) {
    match v {
        toml::Value::Table(t) => {
            for (k, sub) in t {
                collect_leaves(sub, &crate::validate::key(path, k), out);
            }
        }
        leaf => out.push((path.to_string(), leaf)),
    }
}

/// Sets the dotted `key` in `root`, creating tables on the way; `None` if a non-table is in
/// the way.
pub(super) fn set_dotted(root: &mut toml::Value, key: &str, value: toml::Value) -> Option<()> {
    let mut cur = root;
    let parts: Vec<&str> = key.split('.').collect();
    let (last, inner) = parts.split_last()?;
    for p in inner {
        cur = cur
            .as_table_mut()?
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    cur.as_table_mut()?.insert(last.to_string(), value);
    Some(())
}

pub(super) fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// Walks the user's tree against the defaults' tree: unknown keys and wrong types are errors.
pub(super) fn check_keys(
    v: &toml::Value,
    schema: &toml::Value,
    path: &str,
    source_name: &str,
) -> Result<(), ProfileError> {
    match (v, schema) {
        (toml::Value::Table(t), toml::Value::Table(s)) => {
            for (k, sub) in t {
                let key = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match s.get(k) {
                    Some(ss) => check_keys(sub, ss, &key, source_name)?,
                    None => {
                        let allowed: Vec<&str> = s.keys().map(|k| k.as_str()).collect();
                        return Err(ProfileError::UnknownKey {
                            source_name: source_name.into(),
                            key,
                            allowed: allowed.join(", "),
                        });
                    }
                }
            }
            Ok(())
        }
        (toml::Value::String(_), toml::Value::Float(_)) if NUMBER_OR_WORD_KEYS.contains(&path) => {
            Ok(())
        }
        (toml::Value::Integer(_), toml::Value::Float(_))
        | (toml::Value::Float(_), toml::Value::Float(_))
        | (toml::Value::Integer(_), toml::Value::Integer(_))
        | (toml::Value::String(_), toml::Value::String(_))
        | (toml::Value::Boolean(_), toml::Value::Boolean(_))
        | (toml::Value::Array(_), toml::Value::Array(_)) => Ok(()),
        (other, s) => Err(ProfileError::WrongType {
            source_name: source_name.into(),
            key: path.to_string(),
            value: other.to_string(),
            expected: match s {
                toml::Value::String(d) => format!("a string such as {d:?}"),
                _ => format!("{} such as {s}", type_name(s)),
            },
        }),
    }
}

pub(super) fn apply_override(root: &mut toml::Value, o: &str) -> Result<(), ProfileError> {
    let (key, raw) = o
        .split_once('=')
        .ok_or_else(|| ProfileError::BadOverride(o.to_string()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|p| p.is_empty()) {
        return Err(ProfileError::BadOverride(o.to_string()));
    }
    let raw = raw.trim();
    let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let mut cur = root;
    let parts: Vec<&str> = key.split('.').collect();
    for p in &parts[..parts.len() - 1] {
        let table = cur
            .as_table_mut()
            .ok_or_else(|| ProfileError::BadOverride(o.to_string()))?;
        cur = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    let table = cur
        .as_table_mut()
        .ok_or_else(|| ProfileError::BadOverride(o.to_string()))?;
    let last = parts[parts.len() - 1];
    // A float field given as an integer (`lambda_per_s=20`) stays a number.
    table.insert(last.to_string(), value);
    Ok(())
}
