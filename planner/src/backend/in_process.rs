//! The in-process backend: the very computation a worker process runs
//! ([`DomainRollouts`]), called directly in the planner process, one domain
//! after the other.

use std::sync::Arc;
use std::time::Instant;

use pgcem_worker::ipc_worker::physics::DomainRollouts;
use pgcem_worker::ipc_worker::{BatchView, DomainOutput};
use pgcem_worker::policy::Prior;
use pgcem_worker::rollout::RolloutEngine;
use pgcem_worker::task::PushModel;

use super::{BackendError, Batch, BatchResult, DomainResult, RolloutBackend};

/// Rollouts in this process, on the engine's own thread pool.
pub struct InProcessBackend {
    rollouts: DomainRollouts,
    out: DomainOutput,
}

impl InProcessBackend {
    /// `threads` = 0 uses every core. `prior` is required for residual batches.
    pub fn new(
        nominal: Arc<PushModel>,
        prior: Option<Arc<dyn Prior>>,
        threads: usize,
    ) -> Result<Self, BackendError> {
        let engine = RolloutEngine::new(threads).map_err(|e| BackendError::Other(e.to_string()))?;
        Ok(InProcessBackend {
            rollouts: DomainRollouts::from_parts(nominal, prior, engine),
            out: DomainOutput::default(),
        })
    }
}

impl RolloutBackend for InProcessBackend {
    fn name(&self) -> &'static str {
        "in-process"
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        let mut result = BatchResult::default();
        for (d, params) in batch.domains.iter().enumerate() {
            let view = BatchView {
                step: batch.step,
                iteration: batch.iteration,
                x0: batch.x0,
                samples: batch.samples,
                n_samples: batch.n_samples,
                horizon: batch.horizon,
                residual: batch.residual,
                domain: *params,
                cost: batch.cost,
            };
            let t0 = Instant::now();
            self.rollouts.compute(&view, &mut self.out).map_err(|e| BackendError::Other(e.to_string()))?;
            result.domains.push(DomainResult {
                domain: d,
                costs: self.out.costs.clone(),
                violations: self.out.violations.clone(),
                diverged: self.out.diverged,
                compute_s: t0.elapsed().as_secs_f64(),
                worker_pid: std::process::id(),
            });
        }
        Ok(result)
    }
}
