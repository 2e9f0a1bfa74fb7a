//! The in-process backend: the very computation a worker process runs
//! ([`DomainRollouts`]), called directly in the planner process, one domain
//! after the other.

use std::sync::Arc;
use std::time::Instant;

use pgcem_worker::domain_rollouts::DomainRollouts;
use pgcem_worker::policy::Prior;
use pgcem_worker::rollout::RolloutEngine;
use pgcem_worker::task::Task;
use pgcem_worker::value::TerminalValue;

use super::{BackendError, Batch, BatchResult, DomainResult, RolloutBackend};

/// Rollouts in this process, on the engine's own thread pool.
pub struct InProcessBackend<T: Task> {
    rollouts: DomainRollouts<T>,
}

impl<T: Task> InProcessBackend<T> {
    /// `threads` = 0 uses every core. `prior` is required for residual batches.
    pub fn new(nominal: Arc<T>, prior: Option<Arc<dyn Prior>>, threads: usize) -> Result<Self, BackendError> {
        let engine = RolloutEngine::new(threads).map_err(|e| BackendError::Other(e.to_string()))?;
        Ok(InProcessBackend { rollouts: DomainRollouts::from_parts(nominal, prior, engine) })
    }

    /// With a learned terminal value, for batches whose `value_weight` is above 0.
    pub fn with_value(self, value: Option<Arc<dyn TerminalValue>>) -> Self {
        InProcessBackend { rollouts: self.rollouts.with_value(value) }
    }
}

impl<T: Task> RolloutBackend for InProcessBackend<T> {
    fn name(&self) -> &'static str {
        "in-process"
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        let mut result = BatchResult::default();
        for d in 0..batch.domains.len() {
            let mut out = DomainResult { worker_pid: std::process::id(), ..DomainResult::default() };
            let t0 = Instant::now();
            self.rollouts.compute(batch, d, &mut out).map_err(|e| BackendError::Other(e.to_string()))?;
            out.compute_s = t0.elapsed().as_secs_f64();
            result.domains.push(out);
        }
        Ok(result)
    }
}
