//! The controllers: one entry point ([`Controller::plan`]) per control step.
//!
//! In the spirit of hydrax, one sampling-controller base ([`SamplingController`]:
//! sample, roll out, score, update, warm start) carries the algorithms; the
//! [`SearchSpace`] says what the Gaussian is over and how its step-0 mean becomes
//! the applied action, and each algorithm file only picks its space and ranking:
//!
//! | name      | file          | searches over             | ranking        |
//! |-----------|---------------|---------------------------|----------------|
//! | `policy`  | `policy.rs`   | nothing: u = mu_pi(x0)    | -              |
//! | `cem`     | `cem.rs`      | raw controls (Alg. 1)     | J (or Eq. 14)  |
//! | `pg-cem`  | `pg_cem.rs`   | residuals on mu_pi (Alg. 2) | J (or Eq. 14)|
//! | `pg-ccem` | `pg_cem.rs`   | residuals on mu_pi (Alg. 2) | Eq. (14)     |
//!
//! `[constraints] enabled = true` switches Eq. (14) on for `cem` and `pg-cem` too.

pub mod cem;
pub mod gaussian;
pub mod pg_cem;
pub mod policy;
pub mod sampling;
pub mod search_space;

pub use crate::task_spec::{DomainSpec, TaskSpec};
use serde::{Deserialize, Serialize};

use crate::backend::{BackendError, RolloutBackend};
use crate::config::{ControllerKind, PlannerConfig};

pub use gaussian::{DiagonalGaussian, LengthMismatch, TailFill};
pub use policy::PolicyController;
pub use sampling::SamplingController;
pub use search_space::SearchSpace;

/// What a controller sees at one control step.
#[derive(Clone, Copy, Debug)]
pub struct PlanContext<'a> {
    /// Control step index in the episode (0, 1, 2, ...).
    pub step: u64,
    /// Current simulation state; every rollout starts here.
    pub x0: &'a [f64],
    /// mu_pi(x0), the prior's action at x0; required by `policy`, `pg-cem`, `pg-ccem`.
    pub prior_action: Option<&'a [f32]>,
}

/// The action to apply now, and what a per-step log wants to know about it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanOutput {
    /// Normalised action in [-1, 1] (each entry).
    pub action: Vec<f32>,
    pub stats: PlanStats,
}

/// Diagnostics of one plan step. `iterations == 0` means no rollouts were made
/// (the `policy` controller): every cost field is then 0. Cost statistics are of
/// the aggregated J of the last iteration; times are summed over all iterations.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PlanStats {
    /// Step-0 mean of the distribution after the update: the control (`cem`) or
    /// the residual du_0 (`pg-cem`, `pg-ccem`).
    pub mean_u0: Vec<f32>,
    /// Average standard deviation of the distribution after the update.
    pub mean_sigma: f64,
    /// J of the best-ranked sample (the lowest J unless Eq. (14) ranks).
    pub best_cost: f64,
    /// Mean J of the elites.
    pub elite_mean_cost: f64,
    /// Median J of all N samples.
    pub median_cost: f64,
    /// Lowest score S.
    pub best_score: f64,
    /// Samples with aggregated C = 0 and finite J.
    pub feasible: usize,
    /// Feasible samples among the elites.
    pub elite_feasible: usize,
    pub n_samples: usize,
    pub n_elites: usize,
    /// Iterations run (K), 0 for `policy`.
    pub iterations: u32,
    /// One entry per domain that answered the last iteration.
    pub domains: Vec<DomainStats>,
    /// Domains without a result in some iteration of this step (a worker that was
    /// late or is gone), ascending.
    pub lost_domains: Vec<usize>,
    /// Wall time spent inside `RolloutBackend::evaluate` (s), all iterations.
    pub backend_s: f64,
}

/// Per-domain figures of one plan step, from the backend's raw `DomainResult`s.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DomainStats {
    pub domain: usize,
    /// theta_d of the last iteration, by name.
    pub params: NamedValues,
    /// Mean J over the samples that did not diverge (+inf if all did), last iteration.
    pub cost_mean: f64,
    /// Lowest J, last iteration.
    pub cost_min: f64,
    /// Diverged samples, last iteration.
    pub diverged: u32,
    /// Rollout seconds where the domain ran, summed over the iterations.
    pub compute_s: f64,
    pub worker_pid: u32,
}

/// What a sampling controller carries from one plan step to the next: its
/// distribution after the last update and the step of that update (the next plan
/// shifts it by the steps elapsed). With x0 and the seed it fixes a plan step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WarmStart {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub last_step: Option<u64>,
}

/// A controller: called once per control step.
pub trait Controller: Send {
    fn kind(&self) -> ControllerKind;

    /// Whether [`Controller::plan`] needs `PlanContext::prior_action`.
    fn uses_prior(&self) -> bool;

    /// Chooses the action for `ctx`, running its rollouts on `backend`.
    /// Fails when the backend fails, when a worker is lost under
    /// `on_worker_loss = "stop"`, or when a needed prior action is missing.
    fn plan(
        &mut self,
        ctx: &PlanContext<'_>,
        backend: &mut dyn RolloutBackend,
    ) -> Result<PlanOutput, BackendError>;

    /// Forgets everything learnt (mean, sigma, warm start) and reseeds: call it
    /// at the start of each episode.
    fn reset(&mut self, seed: u64);

    /// The state the next plan step starts from besides x0; `None` for a
    /// controller without one (`policy`).
    fn warm_start(&self) -> Option<WarmStart> {
        None
    }

    /// Sets the state captured by [`Controller::warm_start`] (replay of a logged
    /// step); fails if it does not fit this controller.
    fn restore_warm_start(&mut self, warm: &WarmStart) -> Result<(), WarmStartError> {
        let _ = warm;
        Err(WarmStartError::NoWarmStart(self.kind()))
    }

    /// The last iteration's batch of the last [`Controller::plan`], for logging;
    /// `None` for a controller that samples nothing.
    fn last_batch(&self) -> Option<EvaluatedBatch<'_>> {
        None
    }
}

/// Why [`Controller::restore_warm_start`] refused a warm start.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WarmStartError {
    #[error("controller `{0}` keeps no warm start")]
    NoWarmStart(ControllerKind),
    #[error(transparent)]
    Length(#[from] LengthMismatch),
}

/// What a sampling controller evaluated in its last iteration: its samples and
/// their aggregated costs, violations and the mean it fit to them.
#[derive(Clone, Copy, Debug)]
pub struct EvaluatedBatch<'a> {
    pub iteration: u32,
    pub n_samples: usize,
    pub horizon: usize,
    /// `true`: residuals du around the prior (PG-CEM); `false`: raw controls (CEM).
    pub residual: bool,
    /// `n_samples x horizon x action`, sample-major.
    pub samples: &'a [f32],
    /// Risk-aggregated J of each sample (Eqs. (15)-(18)).
    pub costs: &'a [f64],
    /// Aggregated constraint violation C of each sample (Eq. (13)).
    pub violations: &'a [f64],
    /// The sampling mean after the update (`horizon x action`): step 0 gave the action.
    pub mean: &'a [f64],
}

/// The controller named by `cfg.planner.controller` for `task`, seeded with `seed`.
/// `cfg` should have passed [`PlannerConfig::validate`].
pub fn build_controller(cfg: &PlannerConfig, task: &TaskSpec, seed: u64) -> Box<dyn Controller> {
    match cfg.planner.controller {
        ControllerKind::Policy => Box::new(PolicyController),
        ControllerKind::Cem => Box::new(cem::new(cfg, task, seed)),
        ControllerKind::PgCem | ControllerKind::PgCcem => Box::new(pg_cem::new(cfg, task, seed)),
    }
}

/// Clips every coordinate to the actuator range [-1, 1]; a NaN (a broken prior)
/// becomes 0 so it never reaches the simulation.
pub(crate) fn clip_action(u: impl IntoIterator<Item = f64>) -> Vec<f32> {
    u.into_iter().map(|v| if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) as f32 }).collect()
}

/// Values with the names the task declares for them, serialized as a map in that order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NamedValues(pub Vec<(&'static str, f64)>);

impl NamedValues {
    /// `values` named by `names` (the shorter decides).
    pub fn new(names: &[&'static str], values: &[f64]) -> NamedValues {
        NamedValues(names.iter().copied().zip(values.iter().copied()).collect())
    }

    /// The value named `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|(n, _)| *n == name).map(|&(_, v)| v)
    }
}

impl Serialize for NamedValues {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (name, value) in &self.0 {
            map.serialize_entry(name, value)?;
        }
        map.end()
    }
}

/// The missing-prior error of the prior-guided controllers.
pub(crate) fn missing_prior(kind: ControllerKind) -> BackendError {
    BackendError::Other(format!("controller `{kind}` needs the prior action mu_pi(x0), none was given"))
}
