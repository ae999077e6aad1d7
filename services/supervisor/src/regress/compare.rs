//! Replayed outputs against recorded ones, tick by tick and field by field.

use std::collections::{BTreeMap, BTreeSet};

use serde::Serialize;
use serde_json::Value;

use super::decode::flatten;
use super::tape::Outputs;

/// Header fields left out of the comparison: the publish wall-clock stamp.
const IGNORED: [&str; 1] = ["header.stamp_ns"];

/// One field that differs.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldDiff {
    /// Field path (`speed_rpm`, `header.seq`).
    pub field: String,
    /// The recorded value as JSON text (`null`: NaN; `none`: no such sample).
    pub recorded: String,
    /// The replayed value as JSON text.
    pub replayed: String,
}

/// What differs on one topic at one tick.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Difference {
    /// The tick.
    pub tick: u64,
    /// The output topic (`polyknee/motor/command`).
    pub topic: String,
    /// The fields that differ (all of them when one side has no sample).
    pub fields: Vec<FieldDiff>,
}

/// Collects the comparison of every output of a replay.
#[derive(Debug, Default)]
pub struct Comparer {
    /// Every tick compared, with whether something differed there.
    ticks: BTreeMap<u64, bool>,
    /// Per tick, the differences found (topics in the order compared).
    differences: BTreeMap<u64, Vec<Difference>>,
    /// Per topic, the recorded ticks compared so far.
    seen: BTreeMap<String, BTreeSet<u64>>,
}

/// Same value: numbers bit for bit as `f64` when both are floats (so −0.0 ≠ 0.0), otherwise
/// equal JSON.
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) if x.is_f64() && y.is_f64() => {
            x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits)
        }
        _ => a == b,
    }
}

/// The fields in which `recorded` and `replayed` differ (`None`: no sample on that side).
fn field_diffs(recorded: Option<&Value>, replayed: Option<&Value>) -> Vec<FieldDiff> {
    fn fields(v: Option<&Value>) -> BTreeMap<String, &Value> {
        v.map(|v| flatten(v).into_iter().collect())
            .unwrap_or_default()
    }
    let (rec, rep) = (fields(recorded), fields(replayed));
    let names: BTreeSet<&String> = rec.keys().chain(rep.keys()).collect();
    let text = |v: Option<&&Value>| v.map_or_else(|| "none".to_string(), |v| v.to_string());
    names
        .into_iter()
        .filter(|n| !IGNORED.contains(&n.as_str()))
        .filter(|n| match (rec.get(*n), rep.get(*n)) {
            (Some(a), Some(b)) => !same(a, b),
            _ => true,
        })
        .map(|n| FieldDiff {
            field: n.clone(),
            recorded: text(rec.get(n)),
            replayed: text(rep.get(n)),
        })
        .collect()
}

impl Comparer {
    /// Compares the replayed output `replayed` of `tick` on `topic` with the recorded one.
    pub fn check(&mut self, topic: &str, tick: u64, recorded: &Outputs, replayed: &impl Serialize) {
        let replayed = serde_json::to_value(replayed).unwrap_or(Value::Null);
        self.seen.entry(topic.into()).or_default().insert(tick);
        let fields = field_diffs(recorded.get(&tick), Some(&replayed));
        self.record(topic, tick, fields);
    }

    /// Recorded outputs of `topic` that the replay did not produce: each one differs.
    pub fn unmatched(&mut self, topic: &str, recorded: &Outputs) {
        let seen = self.seen.get(topic).cloned().unwrap_or_default();
        for (tick, r) in recorded.range(..).filter(|(t, _)| !seen.contains(t)) {
            let fields = field_diffs(Some(r), None);
            self.record(topic, *tick, fields);
        }
    }

    fn record(&mut self, topic: &str, tick: u64, fields: Vec<FieldDiff>) {
        let differs = !fields.is_empty();
        *self.ticks.entry(tick).or_default() |= differs;
        if differs {
            self.differences.entry(tick).or_default().push(Difference {
                tick,
                topic: topic.into(),
                fields,
            });
        }
    }

    /// Ticks compared.
    pub fn ticks(&self) -> u64 {
        self.ticks.len() as u64
    }

    /// Ticks at which some output differed.
    pub fn differing(&self) -> u64 {
        self.ticks.values().filter(|d| **d).count() as u64
    }

    /// The differences at the first tick where something differed.
    pub fn first(&self) -> Option<&[Difference]> {
        self.differences.values().next().map(Vec::as_slice)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::MotorCommand;

    fn recorded(cmds: &[MotorCommand]) -> Outputs {
        cmds.iter()
            .map(|c| {
                let text = serde_json::to_string(c).unwrap_or_default();
                let v: Value = serde_json::from_str(&text).unwrap_or_default();
                (c.header.tick, v)
            })
            .collect()
    }

    #[test]
    fn only_values_count_not_wall_clock_stamps_and_the_first_tick_is_named() {
        let mut a = MotorCommand::run(1, 100.0);
        a.header.stamp_ns = 123;
        let b = MotorCommand::run(2, f64::NAN);
        let c = MotorCommand::run(3, -0.0);
        let rec = recorded(&[a, b, c, MotorCommand::hold(4)]);
        let mut cmp = Comparer::default();
        cmp.check("cmd", 1, &rec, &MotorCommand::run(1, 100.0)); // stamp differs only
        cmp.check("cmd", 2, &rec, &MotorCommand::run(2, f64::NAN)); // NaN = NaN (null)
        cmp.check("cmd", 3, &rec, &MotorCommand::run(3, 0.0)); // −0.0 ≠ 0.0
        cmp.check("cmd", 5, &rec, &MotorCommand::hold(5)); // not recorded
        cmp.unmatched("cmd", &rec); // tick 4 recorded, not replayed
        assert_eq!((cmp.ticks(), cmp.differing()), (5, 3));
        let first = cmp.first().expect("a difference");
        assert_eq!((first[0].tick, first[0].topic.as_str()), (3, "cmd"));
        assert_eq!(first[0].fields.len(), 1);
        assert_eq!(first[0].fields[0].field, "speed_rpm");
        assert_eq!(
            (
                first[0].fields[0].recorded.as_str(),
                first[0].fields[0].replayed.as_str()
            ),
            ("-0.0", "0.0")
        );
    }
}
