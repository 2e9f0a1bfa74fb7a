//! The rollout backend: the only thing the planning algorithms know about physics.
//!
//! A backend evaluates one batch of N control sequences from the state x0 in each
//! of D physics domains and returns, per domain and per sample, the accumulated
//! cost J (including the KL term of Eq. (12) for residual batches) and the
//! accumulated constraint violation C of Eq. (13). Diverged samples come back
//! with J = C = +inf, never NaN.

pub use pgcem_protocol::{Batch, DomainResult};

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
