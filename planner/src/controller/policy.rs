//! The RL policy alone: u = mu_pi(x0), no rollouts (the paper's "Policy" baseline).

use super::{clip_action, missing_prior, Controller, PlanContext, PlanOutput, PlanStats};
use crate::backend::{BackendError, RolloutBackend};
use crate::config::ControllerKind;

/// Applies the prior's mean action; never calls the backend.
#[derive(Clone, Copy, Debug, Default)]
pub struct PolicyController;

impl Controller for PolicyController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Policy
    }

    fn uses_prior(&self) -> bool {
        true
    }

    fn plan(
        &mut self,
        ctx: &PlanContext<'_>,
        _backend: &mut dyn RolloutBackend,
    ) -> Result<PlanOutput, BackendError> {
        let prior = ctx.prior_action.ok_or_else(|| missing_prior(ControllerKind::Policy))?;
        Ok(PlanOutput {
            action: clip_action(prior.iter().map(|&p| f64::from(p))),
            stats: PlanStats::default(),
        })
    }

    fn reset(&mut self, _seed: u64) {}
}
