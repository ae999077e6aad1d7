//! The services' last heartbeats and what the summary reports from them.
//!
//! A dead instance's counters stay in the totals (carried over to its successor's); deadline
//! misses are taken when the run ends (holds during the shutdown are not misses) together with
//! the inputs' misses and slack of the same heartbeats (a service's misses are its readers'
//! misses, so the summary's total is the sum over `inputs`, dead instances aside), faults and
//! the inputs' samples and ages after the services left; the `inputs` list is sorted by
//! (service, topic), so two lockstep runs give the same list.

use std::collections::BTreeMap;

use polyknee_common::msg::{Health, ServiceId, service_state};

use crate::record::InputTiming;

/// Last heartbeat per service and the counters of dead instances.
#[derive(Debug, Clone, Default)]
pub struct Counters {
    latest: BTreeMap<u32, Health>,
    /// (deadline misses, faults) of dead instances, per service.
    carried: BTreeMap<u32, (u64, u64)>,
    misses_at_end: Option<BTreeMap<String, u64>>,
    inputs_at_end: Option<Vec<InputTiming>>,
}

impl Counters {
    /// Keeps `h` as its service's last heartbeat.
    pub fn seen(&mut self, h: Health) {
        self.latest.insert(h.service, h);
    }

    /// The last heartbeat of `id`.
    pub fn latest(&self, id: ServiceId) -> Option<&Health> {
        self.latest.get(&(id as u32))
    }

    /// `id` is up: its last heartbeat says READY, RUNNING or DONE.
    pub fn up(&self, id: ServiceId) -> bool {
        self.latest(id).is_some_and(|h| {
            matches!(
                h.state,
                service_state::READY | service_state::RUNNING | service_state::DONE
            )
        })
    }

    /// `id`'s process died: its counters are carried, its heartbeat forgotten (it is not up).
    pub fn died(&mut self, id: ServiceId) {
        if let Some(h) = self.latest.remove(&(id as u32)) {
            let c = self.carried.entry(id as u32).or_insert((0, 0));
            c.0 += h.deadline_misses;
            c.1 += h.faults;
        }
    }

    /// Takes the deadline misses per service as of now (the end of the run).
    pub fn take_misses(&mut self) {
        self.misses_at_end = Some(self.by_service(|h| h.deadline_misses, |c| c.0));
        self.inputs_at_end = Some(self.inputs_now());
    }

    /// Deadline misses per service as taken by [`Counters::take_misses`] (now, if not taken).
    pub fn misses_by_service(&self) -> BTreeMap<String, u64> {
        self.misses_at_end
            .clone()
            .unwrap_or_else(|| self.by_service(|h| h.deadline_misses, |c| c.0))
    }

    /// Faults per service, dead instances included.
    pub fn faults_by_service(&self) -> BTreeMap<String, u64> {
        self.by_service(|h| h.faults, |c| c.1)
    }

    /// Interventions of the motor guard (the motor's faults, this instance).
    pub fn rejected_commands(&self) -> u64 {
        self.latest(ServiceId::Motor).map_or(0, |h| h.faults)
    }

    /// Input timing of every service, sorted by (service, topic): samples and ages from the
    /// last heartbeats, misses and slack as taken with the misses by [`Counters::take_misses`]
    /// (the deadline figures of the run; all from the last heartbeats if not taken).
    pub fn inputs(&self) -> Vec<InputTiming> {
        let mut v = self.inputs_now();
        if let Some(end) = &self.inputs_at_end {
            for i in &mut v {
                let at_end = end
                    .iter()
                    .find(|e| (&e.service, &e.topic) == (&i.service, &i.topic));
                (i.misses, i.slack_min_us) =
                    at_end.map_or((0, None), |e| (e.misses, e.slack_min_us));
            }
        }
        v
    }

    fn inputs_now(&self) -> Vec<InputTiming> {
        let mut v: Vec<InputTiming> = self
            .latest
            .values()
            .filter_map(|h| ServiceId::from_u32(h.service).map(|id| (id, h)))
            .flat_map(|(id, h)| {
                h.inputs
                    .iter()
                    .filter_map(move |i| InputTiming::from_health(id.name(), i))
            })
            .collect();
        v.sort_by(|a, b| (&a.service, &a.topic).cmp(&(&b.service, &b.topic)));
        v
    }

    /// `pick` of each service's heartbeat plus `carry` of its dead instances, by name.
    fn by_service(
        &self,
        pick: fn(&Health) -> u64,
        carry: fn(&(u64, u64)) -> u64,
    ) -> BTreeMap<String, u64> {
        let ids = self.latest.keys().chain(self.carried.keys());
        ids.filter_map(|&s| {
            let id = ServiceId::from_u32(s)?;
            let now = self.latest.get(&s).map_or(0, pick);
            let dead = self.carried.get(&s).map_or(0, carry);
            Some((id.name().to_string(), now + dead))
        })
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::timing::{InputHealth, misses_of, topic_index};

    /// A motor heartbeat whose command reader counted `misses` (its `deadline_misses` theirs).
    fn beat(misses: u32) -> Health {
        let inputs = [
            InputHealth {
                topic: topic_index(polyknee_common::topics::MOTOR_COMMAND.name),
                misses,
                ..InputHealth::default()
            },
            InputHealth::default(),
        ];
        Health {
            service: ServiceId::Motor as u32,
            deadline_misses: misses_of(&inputs),
            inputs,
            ..Health::default()
        }
    }

    #[test]
    fn the_summary_misses_are_the_sum_over_the_inputs_taken_with_them() {
        let mut c = Counters::default();
        c.seen(beat(2));
        c.take_misses();
        // a later heartbeat (the shutdown) changes neither, but its samples count
        let mut last = beat(7);
        last.inputs[0].samples = 99;
        c.seen(last);
        let total: u64 = c.misses_by_service().values().sum();
        let inputs = c.inputs();
        let over_inputs: u64 = inputs.iter().map(|i| u64::from(i.misses)).sum();
        assert_eq!((total, over_inputs), (2, 2));
        assert_eq!(inputs[0].samples, 99);
    }
}
