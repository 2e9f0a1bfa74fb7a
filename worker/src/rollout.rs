//! The parallel rollout engine: N control sequences from one state x0 in one
//! physics domain, on a rayon pool, with one `mjData` per sample in flight sharing
//! the domain's read-only model (as in MuJoCo MPC), reused across batches.
//!
//! For each sample i it returns (Algorithm 1 line 8 / Algorithm 2 line 9)
//!
//! J = sum_{t=0}^{T-1} [ l(x_t) + eta du_t^T Sigma_pi^-1(x_t) du_t ] + phi(x_T)   (Eqs. 2, 12, 19)
//! C = sum_{t=1}^{T} max(0, c(x_t))                                              (Eq. 13)
//!
//! The constraint is evaluated on the states the controls lead to (x_1..x_T):
//! x_0 is common to every sample and would shift all scores equally. With a
//! prior, u_t = clip(mu_pi(x_t) + du_t, -1, 1) (Algorithm 2 line 6), where the
//! prior is evaluated in one batch per time step over the samples of a task.
//! A diverged sample gets J = C = +inf.
//!
//! Every sample's result depends only on x0, its own controls and the model, so
//! results are bit-identical for any thread count and any split into tasks.

use std::sync::Mutex;

use crate::mujoco::{Data, KINEMATICS_WRITES_QPOS};
use crate::policy::Prior;
use crate::task::control::control_step_after_step1;
use crate::task::cost::{constraint, kl_penalty, stage_cost, terminal_cost, PoseState};
use crate::task::observation::{observe, OBS_DIM};
use crate::task::{state, PushModel};
use pgcem_protocol::{CostParams, ACTION_DIM};

/// One batch of rollouts: `n` control sequences of `horizon` steps (`samples`: n x
/// horizon x 7, sample-major) from `x0`; with `prior`, the samples are residuals
/// added to mu_pi(x_t).
#[derive(Clone, Copy)]
pub struct Batch<'a> {
    pub x0: &'a [f64],
    pub samples: &'a [f32],
    pub n: usize,
    pub horizon: usize,
    pub prior: Option<&'a dyn Prior>,
    pub cost: &'a CostParams,
}

/// Result of one rollout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleOutcome {
    /// Accumulated cost J (+inf if diverged).
    pub cost: f64,
    /// Accumulated violation C (+inf if diverged).
    pub violation: f64,
    pub diverged: bool,
}

/// Errors of a batch request.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    #[error("batch shape mismatch: {0}")]
    Shape(String),
    #[error("cannot build the rollout thread pool: {0}")]
    Pool(String),
}

/// With a prior, a task steps this many samples in lockstep, so that the prior sees a
/// batch of this many rows per time step. Its cost per row hardly falls beyond about
/// 8 rows (`cargo run --release -p pgcem-worker --example mlp_speed -- --batch 8`); small
/// tasks let an idle thread take the rest of a batch whose rollouts differ in cost
/// (contacts), as MuJoCo's own `rollout` does with its small chunks, and each sample of a
/// task keeps its own `mjData` through the horizon, so a batch holds at most threads x
/// this many.
pub const SAMPLES_PER_TASK: usize = 8;

/// A rollout engine with its own thread pool and a pool of reusable `mjData`.
pub struct RolloutEngine {
    pool: rayon::ThreadPool,
    datas: Mutex<Vec<Data>>,
    samples_per_task: usize,
}

impl RolloutEngine {
    /// An engine on `threads` threads (0: all cores).
    pub fn new(threads: usize) -> Result<RolloutEngine, RolloutError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("pgcem-rollout-{i}"))
            .build()
            .map_err(|e| RolloutError::Pool(e.to_string()))?;
        Ok(RolloutEngine { pool, datas: Mutex::new(Vec::new()), samples_per_task: SAMPLES_PER_TASK })
    }

    /// Sets how many samples a task steps in lockstep when there is a prior (at least 1;
    /// default [`SAMPLES_PER_TASK`]). Results do not depend on it.
    pub fn with_samples_per_task(mut self, samples: usize) -> RolloutEngine {
        self.samples_per_task = samples.max(1);
        self
    }

    /// Number of rollout threads.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// `len` `mjData` for `pm` from the pool (new ones where it runs short).
    fn take_datas(&self, pm: &PushModel, len: usize) -> Vec<Data> {
        let mut pool = self.datas.lock().unwrap_or_else(|e| e.into_inner());
        (0..len)
            .map(|_| match pool.pop() {
                Some(d) if d.fits(&pm.model) => d,
                _ => Data::new(&pm.model),
            })
            .collect()
    }

    fn give_datas(&self, datas: Vec<Data>) {
        self.datas.lock().unwrap_or_else(|e| e.into_inner()).extend(datas);
    }

    /// Rolls out `n` control sequences of `horizon` steps (`samples`: n x horizon x 7,
    /// sample-major) from `x0` in the domain `pm`. With `prior`, samples are
    /// residuals added to mu_pi(x_t); without, they are the controls.
    #[allow(clippy::too_many_arguments)]
    pub fn rollout(
        &self,
        pm: &PushModel,
        x0: &[f64],
        samples: &[f32],
        n: usize,
        horizon: usize,
        prior: Option<&dyn Prior>,
        cost: &CostParams,
        out: &mut Vec<SampleOutcome>,
    ) -> Result<(), RolloutError> {
        self.run_batch(pm, &Batch { x0, samples, n, horizon, prior, cost }, out, None)
    }

    /// [`RolloutEngine::rollout`] of `batch` that also records the applied actions
    /// u_t = clip(mu_pi(x_t) + du_t, -1, 1) into `applied` (n x horizon x 7,
    /// sample-major; a diverged sample's entries stay 0 from its diverging step on), e.g.
    /// for a peer engine to replay exactly the same physics steps.
    pub fn rollout_recorded(
        &self,
        pm: &PushModel,
        batch: &Batch,
        out: &mut Vec<SampleOutcome>,
        applied: &mut Vec<f64>,
    ) -> Result<(), RolloutError> {
        applied.clear();
        applied.resize(batch.n * batch.horizon * ACTION_DIM, 0.0);
        self.run_batch(pm, batch, out, Some(applied))
    }

    fn run_batch(
        &self,
        pm: &PushModel,
        batch: &Batch,
        out: &mut Vec<SampleOutcome>,
        applied: Option<&mut [f64]>,
    ) -> Result<(), RolloutError> {
        let Batch { x0, samples, n, horizon, prior, cost } = *batch;
        if x0.len() != pm.state_len() {
            return Err(RolloutError::Shape(format!(
                "x0 has {} values, the model's state has {}",
                x0.len(),
                pm.state_len()
            )));
        }
        if samples.len() != n * horizon * ACTION_DIM {
            return Err(RolloutError::Shape(format!(
                "{} control values for {n} samples x {horizon} steps x {ACTION_DIM}",
                samples.len()
            )));
        }
        if let Some(p) = prior.filter(|p| p.obs_dim() != OBS_DIM) {
            return Err(RolloutError::Shape(format!(
                "the prior expects {} observations, the task gives {OBS_DIM}",
                p.obs_dim()
            )));
        }
        out.clear();
        out.resize(n, SampleOutcome { cost: 0.0, violation: 0.0, diverged: false });
        if n == 0 {
            return Ok(());
        }
        // Without a prior every sample runs start to finish on its own; with one,
        // a task steps a chunk of samples in lockstep so the prior sees a batch.
        let chunk = if prior.is_some() { self.samples_per_task } else { 1 };
        let step_len = horizon * ACTION_DIM;
        let work = |outs: &mut [SampleOutcome], ctrls: &[f32], applied: Option<&mut [f64]>| {
            let mut datas = self.take_datas(pm, outs.len());
            let mut task = ChunkRollout::new(outs.len(), prior.is_some());
            task.run(pm, &mut datas, x0, ctrls, horizon, prior, cost, outs, applied);
            self.give_datas(datas);
        };
        self.pool.install(|| {
            use rayon::prelude::*;
            let tasks = out.par_chunks_mut(chunk).zip(samples.par_chunks(chunk * step_len));
            match applied {
                Some(a) => {
                    tasks.zip(a.par_chunks_mut(chunk * step_len)).for_each(|((o, c), a)| work(o, c, Some(a)))
                }
                None => tasks.for_each(|(o, c)| work(o, c, None)),
            }
        });
        Ok(())
    }
}

/// Per-task scratch for stepping a chunk of samples in lockstep, one `mjData` each.
///
/// A sample's `mjData` is never restored between its control steps: after each one,
/// `mj_step1` at the state reached gives the body poses for its costs and observation
/// and is also the first half of its next physics step (no separate `mj_kinematics`,
/// no state copies).
struct ChunkRollout {
    /// Last action of each sample (part of its state and observation).
    last: Vec<[f64; ACTION_DIM]>,
    obs: Vec<f32>,
    mean: Vec<f32>,
    inv_var: Vec<f32>,
    alive: Vec<bool>,
}

impl ChunkRollout {
    fn new(len: usize, with_prior: bool) -> ChunkRollout {
        let nprior = if with_prior { len } else { 0 };
        ChunkRollout {
            last: vec![[0.0; ACTION_DIM]; len],
            obs: vec![0.0; nprior * OBS_DIM],
            mean: vec![0.0; nprior * ACTION_DIM],
            inv_var: vec![0.0; nprior * ACTION_DIM],
            alive: vec![true; len],
        }
    }

    /// Rolls out the chunk's samples from `x0`, sample `i` in `datas[i]`.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        pm: &PushModel,
        datas: &mut [Data],
        x0: &[f64],
        ctrls: &[f32],
        horizon: usize,
        prior: Option<&dyn Prior>,
        cost: &CostParams,
        outs: &mut [SampleOutcome],
        mut applied: Option<&mut [f64]>,
    ) {
        let m = &pm.model;
        let len = outs.len();
        for (d, last) in datas.iter_mut().zip(self.last.iter_mut()) {
            *last = state::restore(m, d, x0);
            d.step1(m);
        }
        // x_0: identical for all samples; its cost and observation once.
        let p0 = PoseState::read(pm, &datas[0]);
        let l0 = stage_cost(&p0, cost);
        for o in outs.iter_mut() {
            o.cost = l0;
        }
        if prior.is_some() {
            let mut ob = [0f32; OBS_DIM];
            observe(pm, &datas[0], &self.last[0], &mut ob);
            for i in 0..len {
                self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&ob);
            }
        }
        for t in 0..horizon {
            if let Some(p) = prior {
                p.eval_batch(&self.obs, len, &mut self.mean, &mut self.inv_var);
            }
            for (i, d) in datas.iter_mut().enumerate() {
                if !self.alive[i] {
                    continue;
                }
                let c = &ctrls[(i * horizon + t) * ACTION_DIM..(i * horizon + t + 1) * ACTION_DIM];
                let mut u = [0.0; ACTION_DIM];
                let mut du = [0.0; ACTION_DIM];
                for k in 0..ACTION_DIM {
                    du[k] = c[k] as f64;
                    let base = if prior.is_some() { self.mean[i * ACTION_DIM + k] as f64 } else { 0.0 };
                    u[k] = (base + du[k]).clamp(-1.0, 1.0);
                }
                if prior.is_some() {
                    outs[i].cost +=
                        kl_penalty(cost.eta, &du, &self.inv_var[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
                }
                if !control_step_after_step1(pm, d, &u) {
                    self.alive[i] = false;
                    outs[i] = SampleOutcome { cost: f64::INFINITY, violation: f64::INFINITY, diverged: true };
                    continue;
                }
                self.last[i] = u;
                if let Some(a) = applied.as_deref_mut() {
                    a[(i * horizon + t) * ACTION_DIM..(i * horizon + t + 1) * ACTION_DIM].copy_from_slice(&u);
                }
                // The poses of x_{t+1}: from the next physics step's first half, or
                // after the last control step from the kinematics alone. Where the
                // kinematics writes into qpos (2.2.2), it also runs before `mj_step1`
                // as in the plant, which computes its poses after each control step.
                let terminal = t + 1 == horizon;
                if terminal || KINEMATICS_WRITES_QPOS {
                    d.kinematics(m);
                }
                if !terminal {
                    d.step1(m);
                }
                let p = PoseState::read(pm, d);
                outs[i].violation += constraint(&p, &cost.workspace).max(0.0);
                outs[i].cost += if terminal { terminal_cost(&p, cost) } else { stage_cost(&p, cost) };
                // (After the last step it is unused; it is kept unconditional so the
                // loop has no branch that only saves time.)
                if prior.is_some() {
                    observe(pm, d, &self.last[i], &mut self.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
                }
            }
        }
        for o in outs.iter_mut() {
            if !o.cost.is_finite() || !o.violation.is_finite() {
                *o = SampleOutcome { cost: f64::INFINITY, violation: f64::INFINITY, diverged: true };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::ObjectSpec;

    fn addresses(datas: &[Data]) -> Vec<*const crate::mujoco::ffi::mjData> {
        let mut a: Vec<_> = datas.iter().map(|d| d.raw() as *const _).collect();
        a.sort();
        a
    }

    #[test]
    fn the_engine_runs_on_the_threads_it_was_given() {
        for threads in [1, 3] {
            assert_eq!(RolloutEngine::new(threads).unwrap().threads(), threads);
        }
    }

    #[test]
    fn the_data_pool_reuses_its_data_for_the_same_model_and_never_for_another() {
        let prism = PushModel::load(&ObjectSpec::Prism).unwrap();
        let tblock = PushModel::load(&ObjectSpec::TBlock).unwrap();
        assert!(!Data::new(&prism.model).fits(&tblock.model), "the test needs models of other sizes");
        let engine = RolloutEngine::new(1).unwrap();
        let first = engine.take_datas(&prism, 2);
        let seen = addresses(&first);
        engine.give_datas(first);
        let again = engine.take_datas(&prism, 2);
        assert_eq!(addresses(&again), seen, "a second batch reuses the pooled mjData");
        engine.give_datas(again);
        let other = engine.take_datas(&tblock, 3);
        assert!(other.iter().all(|d| d.fits(&tblock.model)), "data of another model's sizes was handed out");
    }
}
