//! The rollout backend: the only thing the planning algorithms know about physics.
//!
//! A backend evaluates one batch of N control sequences from the state x0 in each
//! of D physics domains and returns, per domain and per sample, the accumulated
//! cost J (including the KL term of Eq. (12) for residual batches) and the
//! accumulated constraint violation C of Eq. (13). Diverged samples come back
//! with J = C = +inf, never NaN.

use pgcem_protocol::{CostParams, DomainParams};

/// One batch to evaluate.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    /// Control step of the episode (plan step index).
    pub step: u64,
    /// CEM iteration within the step (0..K).
    pub iteration: u32,
    /// Flat simulation state x0 every rollout starts from (layout owned by the task).
    pub x0: &'a [f64],
    /// `n_samples x horizon x ACTION_DIM` controls, sample-major then time.
    pub samples: &'a [f32],
    pub n_samples: usize,
    /// Control steps per rollout (T).
    pub horizon: usize,
    /// `true`: samples are residuals du_t added to mu_pi(x_t) inside each rollout
    /// (Algorithm 2, line 6). `false`: samples are the raw controls (Algorithm 1).
    pub residual: bool,
    /// theta_d of every domain; `domains.len()` is D.
    pub domains: &'a [DomainParams],
    /// Cost weights, KL weight and workspace, shared by all domains.
    pub cost: CostParams,
}

/// What one domain returned for a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct DomainResult {
    /// Index into `Batch::domains`.
    pub domain: usize,
    /// J of each sample (length N).
    pub costs: Vec<f64>,
    /// C of each sample (length N), Eq. (13).
    pub violations: Vec<f64>,
    /// Number of samples that diverged.
    pub diverged: u32,
    /// Seconds the rollouts took where they ran.
    pub compute_s: f64,
    /// Process that computed it (the planner's own pid for in-process rollouts).
    pub worker_pid: u32,
}

/// Results of every domain that answered. Domains whose worker died are listed
/// in `lost`; the planner scores the survivors (or stops, by configuration).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BatchResult {
    pub domains: Vec<DomainResult>,
    pub lost: Vec<usize>,
}

/// Why a batch could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("no domain answered batch {step}/{iteration} (all workers lost)")]
    AllDomainsLost { step: u64, iteration: u32 },
    #[error("worker of domain {domain} is gone: {reason}")]
    WorkerLost { domain: usize, reason: String },
    #[error("protocol error: {0}")]
    Protocol(String),
    #[error("{0}")]
    Other(String),
}

/// Evaluates batches of rollouts; implemented in-process and over iceoryx2.
pub trait RolloutBackend {
    /// Short name for logs ("in-process", "iceoryx2", "toy", ...).
    fn name(&self) -> &'static str;
    /// Evaluates `batch` in all of its domains.
    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError>;
    /// Whether the domains of a batch are computed concurrently (one process each).
    /// Decides how the transport overhead is measured: backend wall time minus the
    /// longest domain's compute time if concurrent, minus their sum if not.
    fn concurrent_domains(&self) -> bool {
        false
    }
}

pub mod in_process;
pub mod ipc;
