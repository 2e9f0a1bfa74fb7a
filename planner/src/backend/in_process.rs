//! The in-process backend: the same rollout engine the workers run, called
//! directly in the planner process, one domain after the other.

use std::sync::Arc;
use std::time::Instant;

use pgcem_worker::domain::DomainCache;
use pgcem_worker::policy::Prior;
use pgcem_worker::rollout::{RolloutEngine, SampleOutcome};
use pgcem_worker::task::PushModel;

use super::{Batch, BackendError, BatchResult, DomainResult, RolloutBackend};

/// Rollouts in this process, on the engine's own thread pool.
pub struct InProcessBackend {
    cache: DomainCache,
    engine: RolloutEngine,
    prior: Option<Arc<dyn Prior>>,
    outcomes: Vec<SampleOutcome>,
}

impl InProcessBackend {
    /// `threads` = 0 uses every core. `prior` is required for residual batches.
    pub fn new(nominal: Arc<PushModel>, prior: Option<Arc<dyn Prior>>, threads: usize) -> Result<Self, BackendError> {
        let engine = RolloutEngine::new(threads).map_err(|e| BackendError::Other(e.to_string()))?;
        Ok(InProcessBackend { cache: DomainCache::new(nominal, 2 * pgcem_protocol::MAX_DOMAINS), engine, prior, outcomes: Vec::new() })
    }
}

/// Runs one domain of a batch on `engine` and packs the result.
pub fn evaluate_domain(
    engine: &RolloutEngine,
    model: &PushModel,
    prior: Option<&dyn Prior>,
    batch: &Batch<'_>,
    domain: usize,
    outcomes: &mut Vec<SampleOutcome>,
) -> Result<DomainResult, BackendError> {
    if batch.residual && prior.is_none() {
        return Err(BackendError::Other("a residual (policy-guided) batch needs a policy prior".into()));
    }
    let prior = if batch.residual { prior } else { None };
    let t0 = Instant::now();
    engine
        .rollout(model, batch.x0, batch.samples, batch.n_samples, batch.horizon, prior, &batch.cost, outcomes)
        .map_err(|e| BackendError::Other(e.to_string()))?;
    Ok(DomainResult {
        domain,
        costs: outcomes.iter().map(|o| o.cost).collect(),
        violations: outcomes.iter().map(|o| o.violation).collect(),
        diverged: outcomes.iter().filter(|o| o.diverged).count() as u32,
        compute_s: t0.elapsed().as_secs_f64(),
        worker_pid: std::process::id(),
    })
}

impl RolloutBackend for InProcessBackend {
    fn name(&self) -> &'static str {
        "in-process"
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        let mut result = BatchResult::default();
        for (d, params) in batch.domains.iter().enumerate() {
            let model = self.cache.get(params).map_err(|e| BackendError::Other(e.to_string()))?;
            let r = evaluate_domain(&self.engine, &model, self.prior.as_deref(), batch, d, &mut self.outcomes)?;
            result.domains.push(r);
        }
        Ok(result)
    }
}
