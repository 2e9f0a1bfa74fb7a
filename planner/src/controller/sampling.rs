//! The sampling-controller base shared by CEM and Policy-guided CEM:
//! warm start, then K times sample -> roll out -> score -> update.
//!
//! Choices the paper leaves open, made here:
//! - Sigma is diagonal (see [`DiagonalGaussian`]).
//! - Samples are clipped before the rollout: raw controls to [-1, 1]; residuals to
//!   [-residual_limit, residual_limit] (default 2, so mu_pi + du can still reach
//!   any point of [-1, 1] from any prior action); the rollout clips the applied
//!   u = mu_pi(x_t) + du_t to [-1, 1]. The distribution is fitted to the clipped
//!   samples, i.e. to what was evaluated.
//! - Warm start between control steps: the mean is shifted by the number of
//!   control steps elapsed; the new tail holds the last control (raw) or is zero
//!   (residual: the prior alone). Sigma carries over (shifted, tail at
//!   sigma_start) unless `reset_sigma`, which restarts it at sigma_start.
//! - The last floor(explore_fraction N) samples are drawn at sigma_start around
//!   the mean, whatever the current sigma.
//! - Noise comes from an RNG keyed by (seed, step, iteration), the domains from
//!   another (see [`crate::randomization`]): a seed fixes the whole run.
//! - Diverged samples (J = +inf) never enter the fit: with fewer than n_elites
//!   finite samples the mean and sigma are fitted on the finite elites only, and
//!   if every sample of an iteration diverged the distribution is kept as it was.

use std::time::Instant;

use pgcem_protocol::{DomainParams, TaskParams, MAX_DOMAINS};
use pgcem_worker::stats::median;

use super::gaussian::DiagonalGaussian;
use super::search_space::SearchSpace;
use super::{
    missing_prior, Controller, DomainStats, EvaluatedBatch, NamedValues, PlanContext, PlanOutput, PlanStats,
    TaskSpec, WarmStart, WarmStartError,
};
use crate::backend::{BackendError, Batch, BatchResult, RolloutBackend};
use crate::config::{ControllerKind, PlannerConfig, RandomizationSection, TerminalCost, WorkerLossPolicy};
use crate::randomization::{stream_rng, DomainSampler, RngStream};
use crate::risk::RiskAggregator;
use crate::scoring::{aggregate_domains, is_feasible, select_elites, Scoring};

/// CEM (Algorithm 1) or Policy-guided CEM (Algorithm 2), by its [`SearchSpace`].
pub struct SamplingController {
    kind: ControllerKind,
    space: SearchSpace,
    scoring: Scoring,
    risk: RiskAggregator,
    n_samples: usize,
    n_elites: usize,
    n_explore: usize,
    iterations: u32,
    sigma_start: f64,
    sigma_min: f64,
    sigma_max: f64,
    reset_sigma: bool,
    action_dim: usize,
    task_params: TaskParams,
    kl_weight: f64,
    value_weight: f64,
    value_adds: bool,
    domain_names: Vec<&'static str>,
    on_worker_loss: WorkerLossPolicy,
    randomization: RandomizationSection,
    domain_sampler: DomainSampler,
    seed: u64,
    dist: DiagonalGaussian,
    last_step: Option<u64>,
    // Buffers reused every step.
    samples: Vec<f32>,
    domains: Vec<DomainParams>,
    j: Vec<f64>,
    c: Vec<f64>,
    scores: Vec<f64>,
    elites: Vec<usize>,
}

impl SamplingController {
    /// A controller of `kind` searching `space` for `task`, everything else from `cfg`.
    pub fn new(
        cfg: &PlannerConfig,
        task: &TaskSpec,
        kind: ControllerKind,
        space: SearchSpace,
        seed: u64,
    ) -> Self {
        let p = &cfg.planner;
        let horizon = cfg.horizon_steps();
        let n = p.n_samples;
        let scoring = if cfg.constraint_scoring() {
            Scoring::Feasibility { rho: cfg.constraints.rho }
        } else {
            Scoring::Cost
        };
        Self {
            kind,
            space,
            scoring,
            risk: cfg.risk_aggregator(),
            n_samples: n,
            n_elites: p.n_elites.min(n),
            n_explore: ((p.explore_fraction * n as f64).floor() as usize).min(n),
            iterations: p.iterations,
            sigma_start: p.sigma_start,
            sigma_min: p.sigma_min,
            sigma_max: p.sigma_max,
            reset_sigma: p.reset_sigma,
            action_dim: task.action_dim,
            task_params: task.params,
            kl_weight: cfg.cost.eta,
            value_weight: cfg.cost.value_weight(),
            value_adds: cfg.cost.terminal == TerminalCost::TaskPlusValue,
            domain_names: task.domain.names.clone(),
            on_worker_loss: cfg.runtime.on_worker_loss,
            randomization: cfg.randomization.clone(),
            domain_sampler: DomainSampler::new(&cfg.randomization, &task.domain, seed),
            seed,
            dist: DiagonalGaussian::new(horizon, task.action_dim, p.sigma_start),
            last_step: None,
            samples: vec![0.0; n * horizon * task.action_dim],
            domains: Vec::with_capacity(MAX_DOMAINS),
            j: vec![0.0; n],
            c: vec![0.0; n],
            scores: vec![0.0; n],
            elites: Vec::with_capacity(n),
        }
    }

    /// The current sampling distribution (after the last update).
    pub fn distribution(&self) -> &DiagonalGaussian {
        &self.dist
    }

    fn horizon(&self) -> usize {
        self.dist.len() / self.action_dim
    }

    /// Shifts the distribution by the control steps elapsed since the last plan.
    fn warm_start(&mut self, step: u64) {
        if let Some(prev) = self.last_step {
            let elapsed = usize::try_from(step.saturating_sub(prev)).unwrap_or(usize::MAX);
            self.dist.shift(elapsed, self.space.tail(), self.sigma_start);
        }
        if self.reset_sigma {
            self.dist.set_std(self.sigma_start);
        }
        self.last_step = Some(step);
    }

    /// Algorithm 1/2 line 2: N candidates from N(mean, Sigma), the last
    /// `n_explore` at sigma_start.
    fn draw_samples(&mut self, step: u64, iteration: u32) {
        let mut rng = stream_rng(self.seed, step, iteration, RngStream::Samples);
        let len = self.dist.len();
        let limit = self.space.sample_limit();
        let first_explore = self.n_samples - self.n_explore;
        for (i, out) in self.samples.chunks_exact_mut(len.max(1)).enumerate() {
            let sigma = (i >= first_explore).then_some(self.sigma_start);
            self.dist.sample_into(&mut rng, sigma, limit, out);
        }
    }

    /// Records lost domains; under `on_worker_loss = "stop"` a loss is an error.
    fn check_result(
        &self,
        result: &BatchResult,
        step: u64,
        iteration: u32,
        lost: &mut Vec<usize>,
    ) -> Result<(), BackendError> {
        if let Some(&d) = result.lost.first() {
            if self.on_worker_loss == WorkerLossPolicy::Stop {
                return Err(BackendError::WorkerLost {
                    domain: d,
                    reason: "lost during a batch and runtime.on_worker_loss is \"stop\"".into(),
                });
            }
        }
        lost.extend(result.lost.iter().copied());
        if result.domains.is_empty() {
            return Err(BackendError::AllDomainsLost { step, iteration });
        }
        if let Some(r) = result.domains.iter().find(|r| r.domain >= self.domains.len()) {
            return Err(BackendError::Protocol(format!(
                "result for domain {} but the batch had {} domains",
                r.domain,
                self.domains.len()
            )));
        }
        Ok(())
    }

    /// Fills the cost statistics of the last iteration into `stats`.
    fn record(&mut self, result: &BatchResult, feasible: usize, stats: &mut PlanStats) {
        let best = self.elites.first().copied();
        stats.best_cost = best.map_or(f64::INFINITY, |b| self.j[b]);
        stats.best_score = best.map_or(f64::INFINITY, |b| self.scores[b]);
        stats.elite_mean_cost = mean(self.elites.iter().map(|&e| self.j[e]));
        stats.elite_feasible = self.elites.iter().filter(|&&e| is_feasible(self.j[e], self.c[e])).count();
        stats.median_cost = median(&self.j);
        stats.feasible = feasible;
        stats.domains = result
            .domains
            .iter()
            .map(|r| {
                let finite = || r.costs.iter().copied().filter(|v| v.is_finite());
                let n_finite = finite().count();
                DomainStats {
                    domain: r.domain,
                    params: NamedValues::new(&self.domain_names, self.domains[r.domain].values()),
                    cost_mean: if n_finite == 0 {
                        f64::INFINITY
                    } else {
                        finite().sum::<f64>() / n_finite as f64
                    },
                    cost_min: r.costs.iter().copied().filter(|v| !v.is_nan()).fold(f64::INFINITY, f64::min),
                    diverged: r.diverged,
                    compute_s: 0.0,
                    worker_pid: r.worker_pid,
                }
            })
            .collect();
    }
}

impl Controller for SamplingController {
    fn kind(&self) -> ControllerKind {
        self.kind
    }

    fn uses_prior(&self) -> bool {
        self.space.is_residual()
    }

    fn plan(
        &mut self,
        ctx: &PlanContext<'_>,
        backend: &mut dyn RolloutBackend,
    ) -> Result<PlanOutput, BackendError> {
        let prior = match self.space {
            SearchSpace::Residual { .. } => Some(ctx.prior_action.ok_or_else(|| missing_prior(self.kind))?),
            SearchSpace::Raw => None,
        };
        self.warm_start(ctx.step);
        let mut stats =
            PlanStats { n_samples: self.n_samples, n_elites: self.n_elites, ..PlanStats::default() };
        let mut compute_s = [0.0f64; MAX_DOMAINS];
        for iteration in 0..self.iterations {
            self.draw_samples(ctx.step, iteration);
            self.domain_sampler.sample_into(ctx.step, iteration, &mut self.domains);
            let batch = Batch {
                step: ctx.step,
                iteration,
                x0: ctx.x0,
                samples: &self.samples,
                n_samples: self.n_samples,
                horizon: self.horizon(),
                action_dim: self.action_dim,
                residual: self.space.is_residual(),
                domains: &self.domains,
                task_params: self.task_params,
                kl_weight: self.kl_weight,
                value_weight: self.value_weight,
                value_adds: self.value_adds,
            };
            let started = Instant::now();
            let result = backend.evaluate(&batch)?;
            stats.backend_s += started.elapsed().as_secs_f64();
            self.check_result(&result, ctx.step, iteration, &mut stats.lost_domains)?;
            for r in &result.domains {
                if let Some(slot) = compute_s.get_mut(r.domain) {
                    *slot += r.compute_s;
                }
            }

            // Algorithm 2 lines 9-12: aggregate over domains, score, pick elites.
            aggregate_domains(&result.domains, self.n_samples, self.risk, &mut self.j, &mut self.c)?;
            let feasible = self.scoring.score(&self.j, &self.c, &mut self.scores);
            select_elites(&self.scores, &self.j, self.n_elites, &mut self.elites);
            // Lines 13-14 on the elites with a finite score only.
            let usable = finite_elites(&self.scores, &self.elites);
            self.dist.fit_elites(&self.samples, usable, self.sigma_min, self.sigma_max);
            stats.iterations = iteration + 1;
            if iteration + 1 == self.iterations {
                self.record(&result, feasible, &mut stats);
            }
        }
        for d in &mut stats.domains {
            d.compute_s = compute_s.get(d.domain).copied().unwrap_or(0.0);
        }
        stats.lost_domains.sort_unstable();
        stats.lost_domains.dedup();
        stats.mean_sigma = self.dist.mean_std();
        let mean_u0 = self.dist.mean_step(0);
        stats.mean_u0 = mean_u0.iter().map(|&m| m as f32).collect();
        Ok(PlanOutput { action: self.space.action(mean_u0, prior), stats })
    }

    fn warm_start(&self) -> Option<WarmStart> {
        Some(WarmStart {
            mean: self.dist.mean().to_vec(),
            std: self.dist.std().to_vec(),
            last_step: self.last_step,
        })
    }

    fn restore_warm_start(&mut self, warm: &WarmStart) -> Result<(), WarmStartError> {
        self.dist.restore(&warm.mean, &warm.std)?;
        self.last_step = warm.last_step;
        Ok(())
    }

    fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.domain_sampler = self.domain_sampler.reseeded(&self.randomization, seed);
        self.dist.reset(self.sigma_start);
        self.last_step = None;
    }

    fn last_batch(&self) -> Option<EvaluatedBatch<'_>> {
        self.last_step?;
        Some(EvaluatedBatch {
            iteration: self.iterations.saturating_sub(1),
            n_samples: self.n_samples,
            horizon: self.horizon(),
            residual: self.space.is_residual(),
            samples: &self.samples,
            costs: &self.j,
            violations: &self.c,
            mean: self.dist.mean(),
        })
    }
}

/// The leading elites whose score is finite (`elites` is sorted by score, so they
/// form a prefix). A score of +inf marks a diverged rollout: with fewer than
/// `n_elites` finite samples such samples still fill the elite set, but their
/// controls must not enter the mean and sigma. None finite: an empty slice, and
/// the distribution is kept as it was.
fn finite_elites<'a>(scores: &[f64], elites: &'a [usize]) -> &'a [usize] {
    &elites[..elites.partition_point(|&e| scores[e].is_finite())]
}

/// Arithmetic mean; +inf if any value is +inf; 0 for no values.
fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values {
        sum += v;
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_finite_elites_are_fitted() {
        let scores = [2.0, f64::INFINITY, 1.0, f64::INFINITY];
        assert_eq!(finite_elites(&scores, &[2, 0, 1, 3]), &[2, 0]);
        assert!(finite_elites(&scores, &[1, 3]).is_empty());
        assert!(finite_elites(&scores, &[]).is_empty());
    }

    #[test]
    fn mean_of_elites() {
        assert_eq!(mean([1.0, 2.0, 6.0].into_iter()), 3.0);
        assert_eq!(mean([1.0, f64::INFINITY].into_iter()), f64::INFINITY);
    }
}
