//! One batch of rollouts and one domain's answer to it.
//!
//! The planner's algorithms build a [`Batch`]; a backend evaluates it in every
//! physics domain, in this process or in worker processes, and returns one
//! [`DomainResult`] per domain. The wire format ([`crate::wire::PlanHeader`])
//! carries exactly these fields, so a worker reads a `Batch` back in place.

use std::ops::Range;

use crate::params::{DomainParams, TaskParams};

/// N control sequences to roll out from x0 in D physics domains.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    /// Control step of the episode (plan step index).
    pub step: u64,
    /// CEM iteration within the step (0..K).
    pub iteration: u32,
    /// Flat simulation state x0 every rollout starts from (layout owned by the task).
    pub x0: &'a [f64],
    /// `n_samples x horizon x action_dim` controls, sample-major then time.
    pub samples: &'a [f32],
    pub n_samples: usize,
    /// Control steps per rollout (T).
    pub horizon: usize,
    /// Length of one action (the task's).
    pub action_dim: usize,
    /// `true`: samples are residuals du_t added to mu_pi(x_t) inside each rollout
    /// (Algorithm 2, line 6). `false`: samples are the raw controls (Algorithm 1).
    pub residual: bool,
    /// theta_d of every domain; `domains.len()` is D.
    pub domains: &'a [DomainParams],
    /// The task's parameters (its cost weights, workspace, ...), shared by all domains.
    pub task_params: TaskParams,
    /// eta, the weight of the KL term of Eq. (12) (the algorithm's, not the task's);
    /// 0 disables it.
    pub kl_weight: f64,
    /// The weight w of a learned terminal value: w V(x_T) in place of the task's terminal
    /// cost, or beside it with [`Self::value_adds`] (Eqs. 2, 19; `pgcem_worker::value`).
    /// 0: the task's terminal cost alone (the default). The rollout must then be given
    /// the value.
    pub value_weight: f64,
    /// With a terminal value: true adds w V(x_T) to the task's terminal cost
    /// (phi(x_T) = phi_task(x_T) + w V(x_T)), false puts it in its place.
    pub value_adds: bool,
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

impl Batch<'static> {
    /// No samples, no state, no domains: a base for `Batch { x0, samples, .., ..Batch::EMPTY }`.
    pub const EMPTY: Batch<'static> = Batch {
        step: 0,
        iteration: 0,
        x0: &[],
        samples: &[],
        n_samples: 0,
        horizon: 0,
        action_dim: 0,
        residual: false,
        domains: &[],
        task_params: TaskParams::EMPTY,
        kl_weight: 0.0,
        value_weight: 0.0,
        value_adds: false,
    };
}

impl<'a> Batch<'a> {
    /// The same batch restricted to the samples `range` (their controls and count).
    pub fn shard(&self, range: Range<usize>) -> Batch<'a> {
        let per_sample = self.horizon * self.action_dim;
        Batch {
            samples: &self.samples[range.start * per_sample..range.end * per_sample],
            n_samples: range.len(),
            ..*self
        }
    }
}

/// The samples of shard `k` when N = `n` samples are split into `shards` contiguous
/// shards (sample sharding: several workers share one domain). The first `n % shards`
/// shards get one sample more; concatenated in shard order they are `0..n`.
pub fn shard_range(n: usize, shards: usize, k: usize) -> Range<usize> {
    let shards = shards.max(1);
    let (base, extra) = (n / shards, n % shards);
    let start = k * base + k.min(extra);
    start..start + base + usize::from(k < extra)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_samples_in_order_with_sizes_differing_by_at_most_one() {
        assert_eq!((0..3).map(|k| shard_range(10, 3, k)).collect::<Vec<_>>(), vec![0..4, 4..7, 7..10]);
        assert_eq!(shard_range(96, 1, 0), 0..96);
        assert_eq!((0..4).map(|k| shard_range(96, 4, k).len()).collect::<Vec<_>>(), vec![24; 4]);
        for n in 0..40 {
            for w in 1..8 {
                let ranges: Vec<_> = (0..w).map(|k| shard_range(n, w, k)).collect();
                assert_eq!(ranges[0].start, 0);
                assert_eq!(ranges[w - 1].end, n);
                assert!(ranges.windows(2).all(|r| r[0].end == r[1].start));
                let (min, max) = (ranges.iter().map(|r| r.len()).min(), ranges.iter().map(|r| r.len()).max());
                assert!(max.unwrap() - min.unwrap() <= 1);
            }
        }
    }

    #[test]
    fn a_shard_of_a_batch_holds_its_samples_controls() {
        let samples: Vec<f32> = (0..5 * 2 * 7).map(|v| v as f32).collect();
        let batch = Batch {
            step: 1,
            iteration: 0,
            x0: &[0.0],
            samples: &samples,
            n_samples: 5,
            horizon: 2,
            action_dim: 7,
            residual: false,
            domains: &[DomainParams::new(&[1.0]).unwrap()],
            task_params: TaskParams::EMPTY,
            kl_weight: 0.0,
            value_weight: 0.0,
            value_adds: false,
        };
        let s = batch.shard(3..5);
        assert_eq!((s.n_samples, s.horizon, s.step), (2, 2, 1));
        assert_eq!(s.samples, &samples[3 * 14..5 * 14]);
    }
}
