//! Time-indexed plans on the plant's side: which action the plant applies at a
//! control step, and whether it is fresh, from an older plan, or a hold.

pub use crate::mcap_log::{ActionSource, Applied};

/// A plan's open-loop actions, indexed by the control step each applies at.
#[derive(Clone, Debug, PartialEq)]
pub struct TimedPlan {
    /// Sequence number of the plan in the episode (0, 1, ...).
    pub id: u64,
    /// Control step the first action applies at.
    pub first_step: u64,
    pub action_dim: usize,
    /// `len x action_dim` normalised actions, in [-1, 1].
    pub actions: Vec<f64>,
}

impl TimedPlan {
    /// Number of control steps the plan covers.
    pub fn len(&self) -> usize {
        self.actions.len() / self.action_dim.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The action for control step `step` and its index in the plan, where the plan
    /// covers that step.
    pub fn action_at(&self, step: u64) -> Option<(usize, &[f64])> {
        let index = usize::try_from(step.checked_sub(self.first_step)?).ok()?;
        let a = self.action_dim;
        (index < self.len()).then(|| (index, &self.actions[index * a..(index + 1) * a]))
    }
}

/// The plans a plant holds, oldest first: the one being played and newer ones
/// waiting for their first steps. At each step the newest plan whose first step has
/// come is played (older ones are dropped); a plan supersedes the waiting plans that
/// would start at or after its own first step.
#[derive(Debug, Default)]
pub struct PlanQueue {
    plans: Vec<TimedPlan>,
}

impl PlanQueue {
    /// Takes a plan from the planner; one not newer than the plans held is ignored.
    pub fn receive(&mut self, plan: TimedPlan) {
        if self.plans.last().is_some_and(|p| plan.id <= p.id) {
            return;
        }
        self.plans.retain(|p| p.first_step < plan.first_step);
        self.plans.push(plan);
    }

    /// Index of the plan played at `step`: the newest one started by then.
    fn played_at(&self, step: u64) -> Option<usize> {
        self.plans.iter().rposition(|p| p.first_step <= step)
    }

    /// The action for control step `step` into `out` and where it came from.
    pub fn action(&mut self, step: u64, out: &mut [f64]) -> Applied {
        if let Some(k) = self.played_at(step) {
            self.plans.drain(..k);
        }
        let playing = self.played_at(step).map(|k| &self.plans[k]);
        match playing.and_then(|p| p.action_at(step).map(|(i, u)| (p.id, i, u))) {
            Some((id, index, u)) => {
                out.copy_from_slice(u);
                let source = if index == 0 { ActionSource::Fresh } else { ActionSource::Older };
                Applied { step, source, plan: Some(id), index: Some(index) }
            }
            None => {
                out.fill(0.0);
                Applied { step, source: ActionSource::Hold, plan: None, index: None }
            }
        }
    }

    /// The actions the plant will apply at steps `from..to` if no other plan arrives
    /// (what is already committed), `(to - from) x action_dim`.
    pub fn committed(&self, from: u64, to: u64, action_dim: usize) -> Vec<f64> {
        let mut out = vec![0.0; (to.saturating_sub(from) as usize) * action_dim];
        for (k, step) in (from..to).enumerate() {
            let plan = self.played_at(step).map(|i| &self.plans[i]);
            if let Some((_, u)) = plan.and_then(|p| p.action_at(step)) {
                out[k * action_dim..(k + 1) * action_dim].copy_from_slice(u);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(id: u64, first_step: u64, values: &[f64]) -> TimedPlan {
        TimedPlan { id, first_step, action_dim: 1, actions: values.to_vec() }
    }

    fn play(q: &mut PlanQueue, step: u64) -> (f64, ActionSource) {
        let mut u = [f64::NAN];
        let applied = q.action(step, &mut u);
        assert_eq!(applied.step, step);
        (u[0], applied.source)
    }

    #[test]
    fn a_plan_is_played_from_its_first_step_and_the_older_one_until_then() {
        let mut q = PlanQueue::default();
        assert_eq!(play(&mut q, 0), (0.0, ActionSource::Hold), "nothing yet: hold");
        q.receive(plan(0, 1, &[0.1, 0.2, 0.3]));
        assert_eq!(play(&mut q, 1), (0.1, ActionSource::Fresh));
        q.receive(plan(1, 4, &[0.5, 0.6]));
        assert_eq!(play(&mut q, 2), (0.2, ActionSource::Older), "plan 1 waits for step 4");
        assert_eq!(play(&mut q, 3), (0.3, ActionSource::Older));
        assert_eq!(play(&mut q, 4), (0.5, ActionSource::Fresh));
        assert_eq!(play(&mut q, 5), (0.6, ActionSource::Older));
        assert_eq!(play(&mut q, 6), (0.0, ActionSource::Hold), "past the plan's end");
    }

    #[test]
    fn a_late_plan_starts_past_its_first_action_and_an_old_one_is_ignored() {
        let mut q = PlanQueue::default();
        q.receive(plan(3, 2, &[1.0, 0.9, 0.8]));
        assert_eq!(play(&mut q, 3), (0.9, ActionSource::Older), "step 2 went by before it came");
        q.receive(plan(2, 4, &[-1.0]));
        assert_eq!(play(&mut q, 4), (0.8, ActionSource::Older), "plan 2 is older than plan 3");
        q.receive(plan(5, 9, &[0.4]));
        q.receive(plan(6, 8, &[0.3, 0.2]));
        assert_eq!(
            play(&mut q, 8),
            (0.3, ActionSource::Fresh),
            "plan 6 supersedes plan 5, waiting for a later step"
        );
        assert_eq!(play(&mut q, 9), (0.2, ActionSource::Older));
    }

    #[test]
    fn committed_actions_are_those_the_queue_would_apply() {
        let mut q = PlanQueue::default();
        q.receive(plan(0, 1, &[0.1, 0.2, 0.3]));
        q.receive(plan(1, 3, &[0.7, 0.8]));
        let committed = q.committed(0, 6, 1);
        assert_eq!(committed, vec![0.0, 0.1, 0.2, 0.7, 0.8, 0.0]);
        let applied: Vec<f64> = (0..6).map(|k| play(&mut q, k).0).collect();
        assert_eq!(applied, committed);
    }
}
