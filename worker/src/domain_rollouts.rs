//! What a worker computes, free of any transport: the rollouts of a whole batch
//! in one physics domain, with the domain model cached between batches (see
//! [`DomainCache`]). Worker processes serve it over a transport
//! ([`crate::ipc_worker::serve`]); the planner's in-process backend calls it directly.

use std::sync::Arc;

use pgcem_protocol::{Batch, DomainResult};

use crate::policy::Prior;
use crate::rollout::{RolloutEngine, RolloutError, SampleOutcome};
use crate::task::domain_cache::DomainCache;
use crate::task::Task;
use crate::value::TerminalValue;

/// Errors while setting a worker up.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("cannot load the scene for object {object}: {source}")]
    Scene { object: String, source: crate::mujoco::MjError },
    #[error("cannot load the policy: {0}")]
    Policy(#[from] crate::policy::io::PolicyIoError),
    #[error(transparent)]
    Engine(#[from] RolloutError),
    #[error("{0}")]
    Task(String),
}

/// Why a computation could not produce a result.
#[derive(Debug, thiserror::Error)]
pub enum ComputeError {
    /// The batch does not fit this worker (shape, policy).
    #[error("{0}")]
    Protocol(String),
    /// The rollouts failed.
    #[error("{0}")]
    Compute(String),
}

/// Domain models kept by a worker: its domain's theta_d changes only when the
/// planner re-randomizes, so a few suffice.
const CACHED_DOMAIN_MODELS: usize = 4;

/// Rollouts of whole batches of task `T` in one physics domain.
pub struct DomainRollouts<T: Task> {
    /// Domain models, rebuilt only when theta_d changes.
    models: DomainCache<T>,
    policy: Option<Arc<dyn Prior>>,
    value: Option<Arc<dyn TerminalValue>>,
    engine: RolloutEngine,
    outcomes: Vec<SampleOutcome>,
}

impl<T: Task> DomainRollouts<T> {
    /// From loaded parts: the nominal model, the prior (if any) and an engine.
    pub fn from_parts(nominal: Arc<T>, policy: Option<Arc<dyn Prior>>, engine: RolloutEngine) -> Self {
        Self {
            models: DomainCache::new(nominal, CACHED_DOMAIN_MODELS),
            policy,
            value: None,
            engine,
            outcomes: Vec::new(),
        }
    }

    /// With a learned terminal value, used by batches whose `value_weight` is above 0.
    pub fn with_value(mut self, value: Option<Arc<dyn TerminalValue>>) -> Self {
        self.value = value;
        self
    }

    /// Evaluates `batch` in its domain `domain` into `out` (J, C and the divergence
    /// count; the caller times it and names the process).
    pub fn compute(
        &mut self,
        batch: &Batch<'_>,
        domain: usize,
        out: &mut DomainResult,
    ) -> Result<(), ComputeError> {
        let params = batch.domains.get(domain).ok_or_else(|| {
            ComputeError::Protocol(format!(
                "the batch has no domain {domain} ({} domains)",
                batch.domains.len()
            ))
        })?;
        let model = self
            .models
            .get(params)
            .map_err(|e| ComputeError::Protocol(format!("invalid domain parameters {params:?}: {e}")))?;
        let prior: Option<&dyn Prior> = if batch.residual {
            let policy = self
                .policy
                .as_ref()
                .ok_or_else(|| ComputeError::Protocol("residual batch, but no policy is loaded".into()))?;
            Some(policy.as_ref())
        } else {
            None
        };
        let value = self.value.as_deref();
        self.engine.rollout_with_value(&*model, batch, prior, value, &mut self.outcomes).map_err(
            |e| match e {
                RolloutError::Shape(m) => ComputeError::Protocol(m),
                other => ComputeError::Compute(other.to_string()),
            },
        )?;
        out.domain = domain;
        out.costs.clear();
        out.violations.clear();
        out.costs.extend(self.outcomes.iter().map(|o| o.cost));
        out.violations.extend(self.outcomes.iter().map(|o| o.violation));
        out.diverged = self.outcomes.iter().filter(|o| o.diverged).count() as u32;
        Ok(())
    }
}
