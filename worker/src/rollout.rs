//! The parallel rollout engine: N control sequences from one state x0 in one
//! physics domain of any [`Task`], on a rayon pool, with one `mjData` per sample in
//! flight sharing the domain's read-only model (as in MuJoCo MPC), reused across
//! batches. It reads the protocol's [`Batch`] in place.
//!
//! For each sample i it returns (Algorithm 1 line 8 / Algorithm 2 line 9)
//!
//! J = sum_{t=0}^{T-1} [ l(x_t) + eta du_t^T Sigma_pi^-1(x_t) du_t ] + phi(x_T)   (Eqs. 2, 12, 19)
//! C = sum_{t=1}^{T} max(0, c(x_t))                                              (Eq. 13)
//!
//! phi(x_T) is the task's terminal cost, or with a learned value and a batch's
//! `value_weight` w > 0, w V(x_T) ([`crate::value::value_terminal_cost`]).
//!
//! The constraint is evaluated on the states the controls lead to (x_1..x_T):
//! x_0 is common to every sample and would shift all scores equally. With a
//! prior, u_t = clip(mu_pi(x_t) + du_t, -1, 1) (Algorithm 2 line 6), where the
//! prior is evaluated in one batch per time step over the samples of a chunk.
//! A diverged sample gets J = C = +inf.
//!
//! Every sample's result depends only on x0, its own controls and the model, so
//! results are bit-identical for any thread count and any split into tasks.

use std::sync::Mutex;

use crate::mujoco::{Data, KINEMATICS_WRITES_QPOS};
use crate::policy::Prior;
use crate::task::Task;
use crate::value::{value_terminal_cost, TerminalValue};
use pgcem_protocol::Batch;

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

/// Eq. (12) KL term: eta * du^T Sigma_pi^-1(x_t) du for a diagonal Sigma_pi,
/// given the diagonal of Sigma_pi^-1. The algorithm's, not the task's.
pub fn kl_penalty(eta: f64, du: &[f64], inv_var: &[f32]) -> f64 {
    debug_assert_eq!(du.len(), inv_var.len());
    eta * du.iter().zip(inv_var).map(|(d, &iv)| d * d * iv as f64).sum::<f64>()
}

/// With a prior, a task steps this many samples in lockstep, so that the prior sees a
/// batch of this many rows per time step. Its cost per row hardly falls beyond about
/// 8 rows (`cargo run --release -p pgcem-worker --example mlp_speed -- --batch 8`); small
/// tasks let an idle thread take the rest of a batch whose rollouts differ in cost
/// (contacts), as MuJoCo's own `rollout` does with its small chunks, and each sample of a
/// task keeps its own `mjData` through the horizon, so a batch holds at most threads x
/// this many.
pub const SAMPLES_PER_TASK: usize = 8;

/// A rollout engine with its own thread pool and a pool of reusable scratch (one
/// `mjData` per sample of a task, and the task's buffers), so that a warm engine
/// allocates nothing per batch.
pub struct RolloutEngine {
    pool: rayon::ThreadPool,
    scratch: Mutex<Vec<ChunkScratch>>,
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
        Ok(RolloutEngine { pool, scratch: Mutex::new(Vec::new()), samples_per_task: SAMPLES_PER_TASK })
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

    /// Scratch for a task of `len` samples of `task` from the pool (new where it runs short).
    fn take_scratch<T: Task>(
        &self,
        task: &T,
        len: usize,
        with_prior: bool,
        with_value: bool,
    ) -> ChunkScratch {
        let popped = self.scratch.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut s = popped.unwrap_or_default();
        s.prepare(task, len, with_prior, with_value);
        s
    }

    fn give_scratch(&self, scratch: ChunkScratch) {
        self.scratch.lock().unwrap_or_else(|e| e.into_inner()).push(scratch);
    }

    /// Rolls out the batch's `n_samples` control sequences of `horizon` steps from its
    /// x0 in the domain `task`. With `prior` (a residual batch) the samples are
    /// residuals added to mu_pi(x_t); without, they are the controls.
    pub fn rollout<T: Task>(
        &self,
        task: &T,
        batch: &Batch<'_>,
        prior: Option<&dyn Prior>,
        out: &mut Vec<SampleOutcome>,
    ) -> Result<(), RolloutError> {
        self.run_batch(task, batch, Guides { prior, value: None }, out, None)
    }

    /// [`RolloutEngine::rollout`] with a learned terminal value, used when the batch's
    /// `value_weight` is above 0 (phi(x_T) = w V(x_T)).
    pub fn rollout_with_value<T: Task>(
        &self,
        task: &T,
        batch: &Batch<'_>,
        prior: Option<&dyn Prior>,
        value: Option<&dyn TerminalValue>,
        out: &mut Vec<SampleOutcome>,
    ) -> Result<(), RolloutError> {
        self.run_batch(task, batch, Guides { prior, value }, out, None)
    }

    /// [`RolloutEngine::rollout`] that also records the applied actions
    /// u_t = clip(mu_pi(x_t) + du_t, -1, 1) into `applied` (n x horizon x action,
    /// sample-major; a diverged sample's entries stay 0 from its diverging step on), e.g.
    /// for a peer engine to replay exactly the same physics steps.
    pub fn rollout_recorded<T: Task>(
        &self,
        task: &T,
        batch: &Batch<'_>,
        prior: Option<&dyn Prior>,
        out: &mut Vec<SampleOutcome>,
        applied: &mut Vec<f64>,
    ) -> Result<(), RolloutError> {
        applied.clear();
        applied.resize(batch.n_samples * batch.horizon * batch.action_dim, 0.0);
        self.run_batch(task, batch, Guides { prior, value: None }, out, Some(applied))
    }

    fn run_batch<T: Task>(
        &self,
        task: &T,
        batch: &Batch<'_>,
        guides: Guides<'_>,
        out: &mut Vec<SampleOutcome>,
        applied: Option<&mut [f64]>,
    ) -> Result<(), RolloutError> {
        let prior = guides.prior;
        check_shape(task, batch, prior)?;
        let value = check_value(task, batch, guides.value)?;
        let params = T::decode_params(&batch.task_params).map_err(RolloutError::Shape)?;
        let (n, horizon, adim) = (batch.n_samples, batch.horizon, batch.action_dim);
        out.clear();
        out.resize(n, SampleOutcome { cost: 0.0, violation: 0.0, diverged: false });
        if n == 0 {
            return Ok(());
        }
        // Without a network every sample runs start to finish on its own; with one,
        // a task steps a chunk of samples in lockstep so the network sees a batch.
        let chunk = if prior.is_some() || value.is_some() { self.samples_per_task } else { 1 };
        let step_len = horizon * adim;
        let run = ChunkRun {
            task,
            x0: batch.x0,
            horizon,
            prior,
            params: &params,
            eta: batch.kl_weight,
            value,
            value_weight: batch.value_weight,
            value_adds: batch.value_adds,
        };
        let work = |outs: &mut [SampleOutcome], ctrls: &[f32], applied: Option<&mut [f64]>| {
            let mut scratch = self.take_scratch(task, outs.len(), prior.is_some(), value.is_some());
            run.run(&mut scratch, ctrls, outs, applied);
            self.give_scratch(scratch);
        };
        self.pool.install(|| {
            use rayon::prelude::*;
            let tasks = out.par_chunks_mut(chunk).zip(batch.samples.par_chunks(chunk * step_len));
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

/// The networks that guide a batch: the prior (residual batches) and the terminal value.
#[derive(Clone, Copy)]
struct Guides<'a> {
    prior: Option<&'a dyn Prior>,
    value: Option<&'a dyn TerminalValue>,
}

/// The value to use: `Some` when the batch asks for it (`value_weight` > 0), which then
/// must be given and read the task's observation; `None` when the weight is 0.
fn check_value<'a, T: Task>(
    task: &T,
    batch: &Batch<'_>,
    value: Option<&'a dyn TerminalValue>,
) -> Result<Option<&'a dyn TerminalValue>, RolloutError> {
    let w = batch.value_weight;
    if w == 0.0 {
        return Ok(None);
    }
    if !(w.is_finite() && w > 0.0) {
        return Err(RolloutError::Shape(format!("value_weight must be finite and >= 0, got {w}")));
    }
    let v = value.ok_or_else(|| {
        RolloutError::Shape(format!(
            "the batch asks for the terminal value (value_weight {w}), but none is loaded"
        ))
    })?;
    if v.obs_dim() != task.obs_dim() {
        return Err(RolloutError::Shape(format!(
            "the terminal value expects {} observations, the task gives {}",
            v.obs_dim(),
            task.obs_dim()
        )));
    }
    Ok(Some(v))
}

/// Refuses a batch that does not fit the task or the prior.
fn check_shape<T: Task>(task: &T, batch: &Batch<'_>, prior: Option<&dyn Prior>) -> Result<(), RolloutError> {
    let shape = |m: String| Err(RolloutError::Shape(m));
    if batch.x0.len() != task.state_len() {
        return shape(format!(
            "x0 has {} values, the model's state has {}",
            batch.x0.len(),
            task.state_len()
        ));
    }
    if batch.action_dim != task.action_dim() {
        return shape(format!(
            "the batch's actions have {} values, the {} task's have {}",
            batch.action_dim,
            T::NAME,
            task.action_dim()
        ));
    }
    let (n, horizon, adim) = (batch.n_samples, batch.horizon, batch.action_dim);
    if batch.samples.len() != n * horizon * adim {
        return shape(format!(
            "{} control values for {n} samples x {horizon} steps x {adim}",
            batch.samples.len()
        ));
    }
    if batch.residual != prior.is_some() {
        return shape(if batch.residual {
            "a residual batch needs a prior".into()
        } else {
            "a batch of raw controls was given a prior".into()
        });
    }
    if let Some(p) = prior {
        if p.obs_dim() != task.obs_dim() {
            return shape(format!(
                "the prior expects {} observations, the task gives {}",
                p.obs_dim(),
                task.obs_dim()
            ));
        }
        if p.action_dim() != task.action_dim() {
            return shape(format!(
                "the prior gives {} actions, the task takes {}",
                p.action_dim(),
                task.action_dim()
            ));
        }
    }
    Ok(())
}

/// Scratch of one task: one `mjData` per sample in lockstep and the per-sample
/// buffers, kept in the engine's pool between batches.
#[derive(Default)]
struct ChunkScratch {
    datas: Vec<Data>,
    /// Last action of each sample (part of its state and observation), `len x action`.
    last: Vec<f64>,
    obs: Vec<f32>,
    mean: Vec<f32>,
    inv_var: Vec<f32>,
    /// V(x_T) of each sample, with a terminal value.
    value: Vec<f32>,
    alive: Vec<bool>,
    /// The action and residual of the sample being stepped.
    u: Vec<f64>,
    du: Vec<f64>,
}

impl ChunkScratch {
    /// Sizes the buffers for `len` samples of `task`; keeps the `mjData` that fit its model
    /// (more than `len` of them stay for a later, longer chunk).
    fn prepare<T: Task>(&mut self, task: &T, len: usize, with_prior: bool, with_value: bool) {
        let m = task.model();
        if self.datas.iter().any(|d| !d.fits(m)) {
            self.datas.clear();
        }
        while self.datas.len() < len {
            self.datas.push(Data::new(m));
        }
        let (adim, odim) = (task.action_dim(), task.obs_dim());
        let nprior = if with_prior { len } else { 0 };
        let nobs = if with_prior || with_value { len } else { 0 };
        resize(&mut self.last, len * adim);
        resize(&mut self.obs, nobs * odim);
        resize(&mut self.value, if with_value { len } else { 0 });
        resize(&mut self.mean, nprior * adim);
        resize(&mut self.inv_var, nprior * adim);
        self.alive.clear();
        self.alive.resize(len, true);
        resize(&mut self.u, adim);
        resize(&mut self.du, adim);
    }
}

/// `v` at length `len`, every entry zero (no allocation once it was that long).
fn resize<V: Copy + Default>(v: &mut Vec<V>, len: usize) {
    v.clear();
    v.resize(len, V::default());
}

/// What every chunk of a batch shares.
struct ChunkRun<'a, T: Task> {
    task: &'a T,
    x0: &'a [f64],
    horizon: usize,
    prior: Option<&'a dyn Prior>,
    params: &'a T::Params,
    eta: f64,
    /// The terminal value, when the batch asks for it, and its weight.
    value: Option<&'a dyn TerminalValue>,
    value_weight: f64,
    /// phi(x_T) = phi_task(x_T) + w V(x_T) (true) or w V(x_T) alone.
    value_adds: bool,
}

impl<T: Task> ChunkRun<'_, T> {
    /// Rolls out a chunk of samples from x0 in lockstep, sample `i` in `s.datas[i]`.
    ///
    /// A sample's `mjData` is never restored between its control steps: after each one,
    /// `mj_step1` at the state reached gives the body poses for its costs and observation
    /// and is also the first half of its next physics step (no separate `mj_kinematics`,
    /// no state copies).
    fn run(
        &self,
        s: &mut ChunkScratch,
        ctrls: &[f32],
        outs: &mut [SampleOutcome],
        mut applied: Option<&mut [f64]>,
    ) {
        let (task, horizon, prior) = (self.task, self.horizon, self.prior);
        let m = task.model();
        let (adim, odim) = (task.action_dim(), task.obs_dim());
        let len = outs.len();
        let datas = &mut s.datas[..len];
        for (d, last) in datas.iter_mut().zip(s.last.chunks_exact_mut(adim)) {
            task.restore(d, self.x0, last);
            d.step1(m);
        }
        // x_0: identical for all samples; its cost and observation once.
        let l0 = task.running(&datas[0], self.params).cost;
        for o in outs.iter_mut() {
            o.cost = l0;
        }
        if prior.is_some() {
            task.observe(&datas[0], &s.last[..adim], &mut s.obs[..odim]);
            for i in 1..len {
                s.obs.copy_within(..odim, i * odim);
            }
        }
        for t in 0..horizon {
            if let Some(p) = prior {
                p.eval_batch(&s.obs, len, &mut s.mean, &mut s.inv_var);
            }
            for (i, d) in datas.iter_mut().enumerate() {
                if !s.alive[i] {
                    continue;
                }
                let at = (i * horizon + t) * adim;
                let c = &ctrls[at..at + adim];
                let mean = &s.mean[if prior.is_some() { i * adim..(i + 1) * adim } else { 0..0 }];
                for (k, ((u, du), &ck)) in s.u.iter_mut().zip(s.du.iter_mut()).zip(c).enumerate() {
                    *du = ck as f64;
                    let base = mean.get(k).map_or(0.0, |&m| m as f64);
                    *u = (base + *du).clamp(-1.0, 1.0);
                }
                if prior.is_some() {
                    outs[i].cost += kl_penalty(self.eta, &s.du, &s.inv_var[i * adim..(i + 1) * adim]);
                }
                if !task.control_step_after_step1(d, &s.u) {
                    s.alive[i] = false;
                    outs[i] = SampleOutcome { cost: f64::INFINITY, violation: f64::INFINITY, diverged: true };
                    continue;
                }
                s.last[i * adim..(i + 1) * adim].copy_from_slice(&s.u);
                if let Some(a) = applied.as_deref_mut() {
                    a[at..at + adim].copy_from_slice(&s.u);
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
                let terms =
                    if terminal { task.terminal(d, self.params) } else { task.running(d, self.params) };
                outs[i].violation += terms.violation.max(0.0);
                // With a terminal value, w V(x_T) is added below, in place of the task's
                // terminal cost or (value_adds) beside it.
                if !(terminal && self.value.is_some() && !self.value_adds) {
                    outs[i].cost += terms.cost;
                }
                // (After the last step the prior does not use it; it is kept unconditional
                // so the loop has no branch that only saves time. The value reads it.)
                if prior.is_some() || (terminal && self.value.is_some()) {
                    task.observe(d, &s.last[i * adim..(i + 1) * adim], &mut s.obs[i * odim..(i + 1) * odim]);
                }
            }
        }
        if let Some(v) = self.value {
            v.value_batch(&s.obs[..len * odim], len, &mut s.value[..len]);
            for (i, o) in outs.iter_mut().enumerate() {
                if s.alive[i] {
                    o.cost += value_terminal_cost(self.value_weight, s.value[i]);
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
    use crate::task::plant::PlantTask;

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
    fn the_scratch_pool_reuses_its_data_for_the_same_model_and_never_for_another() {
        // The scenes of the first two registered tasks, whose models differ in size.
        let names = crate::task::registry::task_names();
        let engine = RolloutEngine::new(1).unwrap();
        let first_sizes = crate::with_task!(names[0], T => {
            let m = T::load(&T::DEFAULT_OBJECT).unwrap();
            let first = engine.take_scratch(&m, 2, true, false);
            let seen = addresses(&first.datas);
            engine.give_scratch(first);
            let again = engine.take_scratch(&m, 2, false, false);
            assert_eq!(addresses(&again.datas), seen, "a second batch reuses the pooled mjData");
            engine.give_scratch(again);
            Data::new(m.model())
        })
        .unwrap();
        crate::with_task!(names[1], T => {
            let m = T::load(&T::DEFAULT_OBJECT).unwrap();
            assert!(!first_sizes.fits(m.model()), "the test needs models of other sizes");
            let other = engine.take_scratch(&m, 3, true, false);
            assert!(other.datas.len() >= 3);
            assert!(other.datas.iter().all(|d| d.fits(m.model())), "data of another model's sizes was handed out");
            let (a, o) = (m.action_dim(), m.obs_dim());
            assert_eq!((other.last.len(), other.obs.len(), other.mean.len()), (3 * a, 3 * o, 3 * a));
        })
        .unwrap();
    }
}
