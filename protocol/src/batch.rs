//! One batch of rollouts and one domain's answer to it.
//!
//! The planner's algorithms build a [`Batch`]; a backend evaluates it in every
//! physics domain, in this process or in worker processes, and returns one
//! [`DomainResult`] per domain. The wire format ([`crate::wire::PlanHeader`])
//! carries exactly these fields, so a worker reads a `Batch` back in place.

use crate::{CostParams, DomainParams};

/// N control sequences to roll out from x0 in D physics domains.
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

/// What one domain returned for a batch: J and C of every sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DomainResult {
    /// Index into [`Batch::domains`].
    pub domain: usize,
    /// J of each sample (length N; +inf when diverged), including the KL term of Eq. (12).
    pub costs: Vec<f64>,
    /// C of each sample (length N; +inf when diverged), Eq. (13).
    pub violations: Vec<f64>,
    /// Number of samples that diverged.
    pub diverged: u32,
    /// Seconds the rollouts took where they ran.
    pub compute_s: f64,
    /// Process that computed it (the planner's own pid for in-process rollouts).
    pub worker_pid: u32,
}
