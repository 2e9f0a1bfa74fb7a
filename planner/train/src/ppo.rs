//! Proximal Policy Optimisation (Schulman et al. 2017) for the tanh-squashed
//! Gaussian prior, on any [`VecEnv`].
//!
//! One iteration:
//! 1. roll out `unroll_length` steps of every env with the current policy and the
//!    current frozen observation normaliser (storing raw observations, pre-squash
//!    actions `u` and their behaviour log-probs);
//! 2. merge the rollout's observations into the running statistics and refresh the
//!    normaliser (as Brax does: the networks are then trained on, and saved with, the
//!    statistics that include the latest data);
//! 3. value targets and advantages by GAE ([`gae`]) with the value net on the
//!    re-normalised observations; truncated episodes bootstrap from their final
//!    observation, terminated ones from 0;
//! 4. `num_epochs` passes of `num_minibatches` shuffled minibatches: loss and
//!    gradient ([`minibatch_grad`]), global gradient-norm clipping over both
//!    networks, one Adam step per network.
//!
//! The physics time (inside `VecEnv::step`), rollout inference time and update time
//! are measured separately and written to the learning curve.
//!
//! With [`PpoConfig::features`] set, the env's observations are extended by those
//! features ([`FeatureEnv`]) before anything else sees them: statistics, networks and
//! the saved policy's normaliser cover the observation followed by its features.

use super::adam::Adam;
use super::checkpoint::{layer_sizes, Progress, TrainerState, STATE_FILE};
use super::curve::{self, CurveRow};
use super::env::{Done, FeatureEnv, StepOut, VecEnv};
use super::gae::gae;
use super::loss::{
    clip_global_norm, minibatch_grad, AdvNorm, ChunkScratch, LossCoefs, LossStats, Nets, Samples,
};
pub use super::ppo_config::PpoConfig;
use super::stats::RunningStats;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pgcem_worker::policy::gaussian::{split_head, GaussianPolicy, HeadConfig, ObsNormaliser, PolicyScratch};
use pgcem_worker::policy::io::{self, TrainingInfo};
use pgcem_worker::policy::mlp::{Mlp, Workspace};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// What a training run produced.
#[derive(Debug, Clone)]
pub struct TrainReport {
    pub iterations: u64,
    pub env_steps: u64,
    /// Cumulative seconds over all invocations of the run.
    pub wall_s: f64,
    pub physics_s: f64,
    pub inference_s: f64,
    pub update_s: f64,
    /// Iteration the run resumed from, if it did.
    pub resumed_from: Option<u64>,
    /// The whole learning curve (earlier invocations included).
    pub curve: Vec<CurveRow>,
    /// `out_dir/policy.safetensors`: the final policy.
    pub policy_path: PathBuf,
    pub checkpoint_dir: PathBuf,
    pub curve_csv: PathBuf,
    /// `None` when plotting failed (the reason is in `plot_error`).
    pub curve_png: Option<PathBuf>,
    pub plot_error: Option<String>,
    /// True when the run ended early because `stop` was raised (Ctrl-C, SIGTERM);
    /// the checkpoint and the policy were still written.
    pub stopped: bool,
}

impl TrainReport {
    /// The curve's first mean return (episodes of the initial policy).
    pub fn first_mean_return(&self) -> Option<f64> {
        self.curve.iter().map(|r| r.mean_return).find(|v| v.is_finite())
    }
    /// The curve's last mean return (the last `stats_window` episodes).
    pub fn final_mean_return(&self) -> Option<f64> {
        self.curve.iter().rev().map(|r| r.mean_return).find(|v| v.is_finite())
    }
    /// The curve's last success rate.
    pub fn final_success_rate(&self) -> Option<f64> {
        self.curve.iter().rev().map(|r| r.success_rate).find(|v| v.is_finite())
    }
}

/// Files of a run under its output folder.
struct RunPaths {
    policy: PathBuf,
    checkpoint: PathBuf,
    csv: PathBuf,
    png: PathBuf,
}

impl RunPaths {
    fn new(out: &Path) -> Self {
        Self {
            policy: out.join("policy.safetensors"),
            checkpoint: out.join("checkpoint"),
            csv: out.join("learning_curve.csv"),
            png: out.join("learning_curve.png"),
        }
    }
}

/// Preallocated rollout storage, time-major (`t * num_envs + e`).
struct Rollout {
    n: usize,
    t_len: usize,
    d: usize,
    a: usize,
    /// `(T + 1) x N x D` raw observations; row block `T` is the bootstrap observation.
    raw_obs: Vec<f32>,
    /// `T x N x D` raw last observations of episodes that ended at `(t, e)`.
    raw_final: Vec<f32>,
    /// `(T + 1) x N x D` normalised observations (filled after the rollout).
    obs: Vec<f32>,
    u: Vec<f32>,
    logp: Vec<f32>,
    rewards: Vec<f32>,
    done: Vec<Done>,
    /// `(T + 1) x N`.
    values: Vec<f32>,
    next_values: Vec<f32>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    // Per-step scratch.
    step_norm: Vec<f32>,
    actions: Vec<f32>,
    m: Vec<f32>,
    log_std: Vec<f32>,
    step_rewards: Vec<f32>,
    step_done: Vec<Done>,
    step_success: Vec<bool>,
    ws: Workspace,
    // Episode bookkeeping (unscaled rewards).
    ep_return: Vec<f64>,
    finished_returns: Vec<f64>,
    finished_success: Vec<bool>,
}

impl Rollout {
    fn new(n: usize, t_len: usize, d: usize, a: usize) -> Self {
        let z = |k: usize| vec![0.0f32; k];
        Self {
            n,
            t_len,
            d,
            a,
            raw_obs: z((t_len + 1) * n * d),
            raw_final: z(t_len * n * d),
            obs: z((t_len + 1) * n * d),
            u: z(t_len * n * a),
            logp: z(t_len * n),
            rewards: z(t_len * n),
            done: vec![Done::Running; t_len * n],
            values: z((t_len + 1) * n),
            next_values: z(t_len * n),
            adv: z(t_len * n),
            ret: z(t_len * n),
            step_norm: z(n * d),
            actions: z(n * a),
            m: z(n * a),
            log_std: z(n * a),
            step_rewards: z(n),
            step_done: vec![Done::Running; n],
            step_success: vec![false; n],
            ws: Workspace::new(),
            ep_return: vec![0.0; n],
            finished_returns: Vec::new(),
            finished_success: Vec::new(),
        }
    }

    /// Samples per rollout (`T x N`).
    fn samples(&self) -> usize {
        self.t_len * self.n
    }

    /// The rollout's raw observations without the bootstrap block.
    fn batch_raw_obs(&self) -> &[f32] {
        &self.raw_obs[..self.samples() * self.d]
    }

    /// Moves the bootstrap observations to block 0, where the next rollout starts.
    fn carry_bootstrap_obs(&mut self) {
        let bootstrap = self.samples() * self.d..self.raw_obs.len();
        self.raw_obs.copy_within(bootstrap, 0);
    }

    /// Step 1: collect `T` steps. `raw_obs` block 0 must hold the current observations.
    /// Returns (physics seconds, inference seconds).
    fn collect<E: VecEnv>(
        &mut self,
        env: &mut E,
        policy: &Mlp,
        head: &HeadConfig,
        norm: &ObsNormaliser,
        reward_scaling: f32,
        rng: &mut ChaCha8Rng,
    ) -> (f64, f64) {
        let (n, d, a) = (self.n, self.d, self.a);
        let (mut physics, mut inference) = (0.0, 0.0);
        self.finished_returns.clear();
        self.finished_success.clear();
        for t in 0..self.t_len {
            let t0 = Instant::now();
            let (cur, rest) = self.raw_obs[t * n * d..].split_at_mut(n * d);
            norm.normalise(cur, &mut self.step_norm);
            let out = policy.forward(&self.step_norm, n, &mut self.ws);
            for e in 0..n {
                let (m, ls) = (&mut self.m[e * a..(e + 1) * a], &mut self.log_std[e * a..(e + 1) * a]);
                split_head(head, &out[e * 2 * a..(e + 1) * 2 * a], m, ls);
                let u = &mut self.u[(t * n + e) * a..(t * n + e + 1) * a];
                for i in 0..a {
                    let eps: f32 = rng.sample(StandardNormal);
                    u[i] = m[i] + ls[i].exp() * eps;
                    self.actions[e * a + i] = u[i].tanh();
                }
                self.logp[t * n + e] = super::loss::gaussian_log_prob(u, m, ls);
            }
            inference += t0.elapsed().as_secs_f64();

            let t1 = Instant::now();
            env.step(
                &self.actions,
                StepOut {
                    obs: &mut rest[..n * d],
                    final_obs: &mut self.raw_final[t * n * d..(t + 1) * n * d],
                    rewards: &mut self.step_rewards,
                    done: &mut self.step_done,
                    success: &mut self.step_success,
                },
            );
            physics += t1.elapsed().as_secs_f64();

            for e in 0..n {
                let r = self.step_rewards[e];
                self.rewards[t * n + e] = r * reward_scaling;
                self.done[t * n + e] = self.step_done[e];
                self.ep_return[e] += r as f64;
                if self.step_done[e].is_done() {
                    self.finished_returns.push(self.ep_return[e]);
                    self.finished_success.push(self.step_success[e]);
                    self.ep_return[e] = 0.0;
                }
            }
        }
        (physics, inference)
    }

    /// Steps 2-3 (after the statistics update): normalise, value targets, GAE.
    fn targets(&mut self, value: &Mlp, norm: &ObsNormaliser, discount: f32, lambda: f32) {
        let (n, d, t_len) = (self.n, self.d, self.t_len);
        norm.normalise(&self.raw_obs, &mut self.obs);
        forward_rows(value, &self.obs, d, &mut self.values);
        // Truncated episodes: value of their final observation.
        let truncated: Vec<usize> = (0..t_len * n).filter(|&i| self.done[i] == Done::Truncated).collect();
        let mut fin = vec![0.0f32; truncated.len() * d];
        for (k, &i) in truncated.iter().enumerate() {
            norm.normalise(&self.raw_final[i * d..(i + 1) * d], &mut fin[k * d..(k + 1) * d]);
        }
        let mut fin_v = vec![0.0f32; truncated.len()];
        forward_rows(value, &fin, d, &mut fin_v);
        for i in 0..t_len * n {
            self.next_values[i] = match self.done[i] {
                Done::Running => self.values[i + n],
                Done::Terminated => 0.0,
                Done::Truncated => 0.0, // filled below
            };
        }
        for (k, &i) in truncated.iter().enumerate() {
            self.next_values[i] = fin_v[k];
        }
        gae(
            &self.rewards,
            &self.values[..t_len * n],
            &self.next_values,
            &self.done,
            n,
            discount,
            lambda,
            &mut self.adv,
            &mut self.ret,
        );
    }
}

/// Single-output network over many rows, in parallel chunks (row-independent, so
/// deterministic whatever the thread count).
fn forward_rows(net: &Mlp, x: &[f32], d: usize, out: &mut [f32]) {
    const ROWS: usize = 256;
    x.par_chunks(ROWS * d).zip(out.par_chunks_mut(ROWS)).for_each_init(Workspace::new, |ws, (xc, oc)| {
        oc.copy_from_slice(net.forward(xc, oc.len(), ws));
    });
}

/// A fresh state: LeCun-uniform networks (policy output layer scaled by 0.01 so the
/// initial mean is near 0), log-std head bias set to `ln(init_std)`.
fn fresh_state(cfg: &PpoConfig, obs_dim: usize, act_dim: usize) -> Result<TrainerState> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let head = cfg.head(act_dim);
    head.validate()?;
    let features = cfg.features;
    let mut policy = Mlp::init(&layer_sizes(obs_dim, &cfg.policy_hidden, 2 * act_dim), 0.01, &mut rng)?;
    set_log_std_bias(&mut policy, &head, cfg.init_std, act_dim);
    let value = Mlp::init(&layer_sizes(obs_dim, &cfg.value_hidden, 1), 1.0, &mut rng)?;
    let mut stats = RunningStats::new(obs_dim);
    if let Some(path) = &cfg.init_policy {
        let (init, _meta) = io::load_policy(path)?;
        if !init.log_std_shift().is_empty() {
            bail!(
                "warm-start policy {} has a per-joint log_std_shift, which training would not keep: \
                 warm-start from the file it was shifted from",
                path.display()
            );
        }
        if init.features() != features {
            bail!(
                "warm-start policy {} computes input features '{}', this run is configured for '{features}' \
                 (set `features = \"{}\"` in the config)",
                path.display(),
                init.features(),
                init.features()
            );
        }
        if init.mlp().sizes() != policy.sizes() {
            bail!(
                "warm-start policy {} has layers {:?}, the trainer is configured for {:?}",
                path.display(),
                init.mlp().sizes(),
                policy.sizes()
            );
        }
        policy.params_mut().copy_from_slice(init.mlp().params());
        if let Some(std) = cfg.warm_start_std {
            set_log_std_bias(&mut policy, &head, std, act_dim);
        }
        // Seed the running statistics with the file's normaliser, weighted as a large sample.
        let n = init.normaliser();
        let weight = 1e5;
        stats.count = weight;
        stats.mean = n.mean().iter().map(|&m| m as f64).collect();
        stats.m2 = n.var().iter().map(|&v| v as f64 * weight).collect();
    }
    Ok(TrainerState {
        policy_adam: Adam::new(policy.num_params(), cfg.learning_rate),
        value_adam: Adam::new(value.num_params(), cfg.learning_rate),
        policy,
        value,
        head,
        features,
        stats,
        rng,
        progress: Progress::default(),
    })
}

/// Sets the log-std head's biases so that, with a zero or small kernel, the
/// pre-squash standard deviation is `std`.
fn set_log_std_bias(policy: &mut Mlp, head: &HeadConfig, std: f32, act_dim: usize) {
    let bias = policy.bias_range(policy.num_layers() - 1);
    let raw = head.raw_for_log_std(std.ln());
    for b in &mut policy.params_mut()[bias.start + act_dim..bias.end] {
        *b = raw;
    }
}

/// Env reset seed for a (re)start at `iteration`.
fn reset_seed(seed: u64, iteration: u64) -> u64 {
    seed ^ iteration.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// Trains the prior with PPO on `env`, writing under `out_dir`:
/// `policy.safetensors` (final policy), `checkpoint/` (every `checkpoint_minutes` and
/// at the end), `learning_curve.csv` and `learning_curve.png`. With `resume` the run
/// continues from `out_dir/checkpoint` (networks, optimiser, normaliser statistics,
/// RNG position and counters); the envs are reset with a seed derived from the
/// config seed and the iteration, so a resumed run is reproducible but not
/// bit-identical to an uninterrupted one (the episode-statistics window also starts
/// empty). A fresh run refuses an `out_dir` that already holds a checkpoint.
pub fn train<E: VecEnv>(env: &mut E, cfg: &PpoConfig, out_dir: &Path, resume: bool) -> Result<TrainReport> {
    train_until(env, cfg, out_dir, resume, &AtomicBool::new(false))
}

/// [`train`] that also ends, after the iteration in progress, once `stop` is set
/// (the CLI sets it on Ctrl-C / SIGTERM): the checkpoint, curve and policy are
/// written as at a normal end, so `--resume` loses nothing.
pub fn train_until<E: VecEnv>(
    env: &mut E,
    cfg: &PpoConfig,
    out_dir: &Path,
    resume: bool,
    stop: &AtomicBool,
) -> Result<TrainReport> {
    // From here on observations carry the policy's input features (none: a copy).
    let mut with_features = FeatureEnv::new(env, cfg.features)?;
    let env = &mut with_features;
    let (n, d, a) = (env.num_envs(), env.obs_dim(), env.act_dim());
    cfg.validate(n)?;
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("creating output folder {}", out_dir.display()))?;
    let paths = RunPaths::new(out_dir);
    let mut st = starting_state(cfg, out_dir, &paths, resume, d, a)?;
    let resumed_from = resume.then_some(st.progress.iteration);
    let rows = starting_curve(&paths.csv, resume, st.progress.iteration)?;

    let mut ro = Rollout::new(n, cfg.unroll_length, d, a);
    env.reset(reset_seed(cfg.seed, st.progress.iteration), &mut ro.raw_obs[..n * d]);
    let bar = progress_bar(cfg, st.progress.env_steps);
    let mut updater = Updater::new(cfg, &st, ro.samples())?;
    let mut log = RunLog::new(paths, rows, bar, cfg.stats_window, st.progress.wall_s);
    let mut normaliser = st.stats.normaliser();

    let mut stopped = false;
    while st.progress.env_steps < cfg.total_env_steps {
        if cfg.max_wall_s.is_some_and(|w| log.elapsed_s() >= w) {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            stopped = true;
            break;
        }
        // 1. Rollout.
        let (physics, inference) =
            ro.collect(env, &st.policy, &st.head, &normaliser, cfg.reward_scaling, &mut st.rng);

        // 2.-4. Update, with the normaliser the rollout used (so the probability
        // ratio compares the same function of the raw observation); the statistics
        // take in this batch for the next rollout afterwards.
        let t_up = Instant::now();
        ro.targets(&st.value, &normaliser, cfg.discount, cfg.gae_lambda);
        let sums = updater.update(cfg, &mut st, &ro);
        st.stats.update(ro.batch_raw_obs());
        normaliser = st.stats.normaliser();
        let update = t_up.elapsed().as_secs_f64();
        ro.carry_bootstrap_obs();

        log.record(cfg, &mut st, &ro, IterationSeconds { physics, inference, update }, &sums)?;
    }
    log.finish(cfg, st, resumed_from, stopped)
}

/// The state a run starts from: with `resume` the checkpoint under `paths`,
/// otherwise a fresh one, refusing an `out_dir` that already holds a checkpoint.
/// Either way the optimisers take the config's learning rate.
fn starting_state(
    cfg: &PpoConfig,
    out_dir: &Path,
    paths: &RunPaths,
    resume: bool,
    obs_dim: usize,
    act_dim: usize,
) -> Result<TrainerState> {
    let mut st = if resume {
        TrainerState::load(&paths.checkpoint, cfg, obs_dim, act_dim)?
    } else if paths.checkpoint.join(STATE_FILE).exists() {
        bail!(
            "{} already holds a training checkpoint: resume it, or train into another folder",
            out_dir.display()
        );
    } else {
        fresh_state(cfg, obs_dim, act_dim)?
    };
    for adam in [&mut st.policy_adam, &mut st.value_adam] {
        adam.lr = cfg.learning_rate;
    }
    Ok(st)
}

/// The learning curve a run continues, written back to `csv`: on resume the rows up
/// to the checkpoint's `iteration` (the CSV may hold later ones), otherwise none.
fn starting_curve(csv: &Path, resume: bool, iteration: u64) -> Result<Vec<CurveRow>> {
    let rows = if resume && csv.exists() {
        let mut rows = curve::read_csv(csv)?;
        rows.retain(|r| r.iteration <= iteration);
        rows
    } else {
        Vec::new()
    };
    curve::write_csv(csv, &rows)?;
    Ok(rows)
}

/// The env-step progress bar on stderr (hidden without `show_progress`), placed at
/// `env_steps`.
fn progress_bar(cfg: &PpoConfig, env_steps: u64) -> ProgressBar {
    let bar = if cfg.show_progress {
        ProgressBar::with_draw_target(Some(cfg.total_env_steps), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {human_pos}/{human_len} steps ({per_sec}) {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_position(env_steps.min(cfg.total_env_steps));
    bar
}

/// The provenance saved with the checkpoint and the policy.
fn training_info(cfg: &PpoConfig, st: &TrainerState) -> TrainingInfo {
    TrainingInfo {
        observation_layout: cfg.observation_layout.clone(),
        training_revision: cfg.training_revision.clone(),
        seed: cfg.seed,
        env_steps: st.progress.env_steps,
    }
}

/// What step 4 keeps across iterations: the loss coefficients, the anchor policy,
/// the sample order and the gradient buffers.
struct Updater {
    coefs: LossCoefs,
    anchor: Option<GaussianPolicy>,
    /// The anchor's pre-squash means on the rollout's observations (empty without
    /// an anchor).
    anchor_m: Vec<f32>,
    anchor_scratch: PolicyScratch,
    mb_size: usize,
    order: Vec<usize>,
    chunks: Vec<ChunkScratch>,
    gp: Vec<f32>,
    gv: Vec<f32>,
}

impl Updater {
    /// Loads the anchor when the config has one and sizes the buffers for `samples`
    /// samples per iteration.
    fn new(cfg: &PpoConfig, st: &TrainerState, samples: usize) -> Result<Self> {
        let coefs = cfg.coefs();
        // The anchor: the warm-start policy as loaded (its own normaliser), re-read on
        // resume. Its network is applied to the trainer's observations, which already
        // carry the features (see `FeatureEnv`).
        let anchor = match (&cfg.init_policy, cfg.anchor_coef > 0.0) {
            (Some(path), true) => {
                let p = io::load_policy(path)?.0;
                Some(GaussianPolicy::new(p.mlp().clone(), p.normaliser().clone(), *p.head())?)
            }
            _ => None,
        };
        Ok(Self {
            coefs,
            anchor,
            anchor_m: Vec::new(),
            anchor_scratch: PolicyScratch::new(),
            mb_size: samples / cfg.num_minibatches,
            order: (0..samples).collect(),
            chunks: Vec::new(),
            gp: vec![0.0f32; st.policy.num_params()],
            gv: vec![0.0f32; st.value.num_params()],
        })
    }

    /// Step 4 on a rollout whose targets are computed: the anchor's means, then
    /// `num_epochs` passes of shuffled minibatches, each a clipped gradient and one
    /// Adam step per network (the policy's only after the value warm-up). Returns
    /// the minibatches' summed statistics.
    fn update(&mut self, cfg: &PpoConfig, st: &mut TrainerState, ro: &Rollout) -> UpdateSums {
        let samples_per_iter = ro.samples();
        if let Some(anchor) = &self.anchor {
            self.anchor_m.resize(samples_per_iter * ro.a, 0.0);
            let mut ls = vec![0.0f32; samples_per_iter * ro.a];
            let raw = ro.batch_raw_obs();
            anchor.pre_squash_with(
                raw,
                samples_per_iter,
                &mut self.anchor_scratch,
                &mut self.anchor_m,
                &mut ls,
            );
        }
        let mut sums = UpdateSums::default();
        for _ in 0..cfg.num_epochs {
            self.order.shuffle(&mut st.rng);
            for mb in self.order.chunks_exact(self.mb_size) {
                let norm = if cfg.normalize_advantage { AdvNorm::of(&ro.adv, mb) } else { AdvNorm::IDENTITY };
                let nets = Nets { policy: &st.policy, value: &st.value, head: &st.head };
                let samples = Samples {
                    obs: &ro.obs,
                    u: &ro.u,
                    logp: &ro.logp,
                    adv: &ro.adv,
                    ret: &ro.ret,
                    anchor: &self.anchor_m,
                };
                let s = minibatch_grad(
                    nets,
                    samples,
                    mb,
                    norm,
                    &self.coefs,
                    cfg.update_chunk,
                    &mut self.chunks,
                    &mut self.gp,
                    &mut self.gv,
                );
                let gn = clip_global_norm(&mut [&mut self.gp, &mut self.gv], cfg.max_grad_norm);
                if st.progress.iteration >= cfg.value_warmup_iterations {
                    st.policy_adam.step(st.policy.params_mut(), &self.gp);
                }
                st.value_adam.step(st.value.params_mut(), &self.gv);
                sums.add(&s, gn);
            }
        }
        sums
    }
}

/// One iteration's minibatch statistics, summed, and the number of minibatches.
#[derive(Default)]
struct UpdateSums {
    losses: LossStats,
    grad_norm: f64,
    steps: usize,
}

impl UpdateSums {
    /// Adds one minibatch's statistics and gradient norm (before clipping).
    fn add(&mut self, s: &LossStats, grad_norm: f32) {
        self.losses.add(s);
        self.grad_norm += grad_norm as f64;
        self.steps += 1;
    }
}

/// Seconds one iteration spent in each phase.
struct IterationSeconds {
    physics: f64,
    inference: f64,
    update: f64,
}

/// The curve row of the iteration just counted into `p`: the window's mean return
/// and success rate, the iteration's finished episodes and its mean update
/// statistics.
fn curve_row(
    p: &Progress,
    (mean_return, success_rate): (f64, f64),
    episodes: usize,
    upd: &UpdateSums,
) -> CurveRow {
    let k = 1.0 / upd.steps.max(1) as f64;
    let l = &upd.losses;
    CurveRow {
        iteration: p.iteration,
        env_steps: p.env_steps,
        wall_s: p.wall_s,
        mean_return,
        success_rate,
        episodes: episodes as u64,
        physics_s: p.physics_s,
        inference_s: p.inference_s,
        update_s: p.update_s,
        policy_loss: l.policy_loss as f64 * k,
        value_loss: l.value_loss as f64 * k,
        entropy: l.entropy as f64 * k,
        approx_kl: l.approx_kl as f64 * k,
        clip_frac: l.clip_frac as f64 * k,
        grad_norm: upd.grad_norm * k,
    }
}

/// A run's outputs as it goes: the learning curve (CSV and in memory), the
/// episode-statistics window, the progress bar, the wall clock and the periodic
/// checkpoint.
struct RunLog {
    paths: RunPaths,
    rows: Vec<CurveRow>,
    window: VecDeque<(f64, bool)>,
    bar: ProgressBar,
    start: Instant,
    /// Wall seconds of the earlier invocations.
    wall0: f64,
    last_ckpt: Instant,
}

impl RunLog {
    /// Starts this invocation's clock and checkpoint timer.
    fn new(paths: RunPaths, rows: Vec<CurveRow>, bar: ProgressBar, stats_window: usize, wall0: f64) -> Self {
        Self {
            paths,
            rows,
            window: VecDeque::with_capacity(stats_window),
            bar,
            start: Instant::now(),
            wall0,
            last_ckpt: Instant::now(),
        }
    }

    /// Seconds since this invocation's clock started.
    fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The run's wall seconds, earlier invocations included.
    fn wall_s(&self) -> f64 {
        self.wall0 + self.elapsed_s()
    }

    /// Counts a finished iteration into `st.progress`, appends its curve row, moves
    /// the progress bar and, once `checkpoint_minutes` have passed since the last
    /// one, writes the checkpoint and the plot.
    fn record(
        &mut self,
        cfg: &PpoConfig,
        st: &mut TrainerState,
        ro: &Rollout,
        secs: IterationSeconds,
        upd: &UpdateSums,
    ) -> Result<()> {
        let p = &mut st.progress;
        p.iteration += 1;
        p.env_steps += ro.samples() as u64;
        p.physics_s += secs.physics;
        p.inference_s += secs.inference;
        p.update_s += secs.update;
        p.wall_s = self.wall_s();
        for (&r, &s) in ro.finished_returns.iter().zip(&ro.finished_success) {
            if self.window.len() == cfg.stats_window {
                self.window.pop_front();
            }
            self.window.push_back((r, s));
        }
        let row = curve_row(p, window_means(&self.window), ro.finished_returns.len(), upd);
        curve::append_csv(&self.paths.csv, &row)?;
        self.rows.push(row);
        self.bar.set_position(p.env_steps.min(cfg.total_env_steps));
        self.bar.set_message(format!(
            "it {} return {:.3} success {:.1}% (physics {:.0}s, update {:.0}s)",
            p.iteration,
            row.mean_return,
            100.0 * row.success_rate,
            p.physics_s,
            p.update_s
        ));
        if self.last_ckpt.elapsed().as_secs_f64() >= cfg.checkpoint_minutes * 60.0 {
            st.save(&self.paths.checkpoint, cfg, &training_info(cfg, st))?;
            let _ = curve::plot_png(&self.rows, &self.paths.png);
            self.last_ckpt = Instant::now();
        }
        Ok(())
    }

    /// Ends the run: writes the final checkpoint, the policy and the plot, and
    /// reports.
    fn finish(
        self,
        cfg: &PpoConfig,
        mut st: TrainerState,
        resumed_from: Option<u64>,
        stopped: bool,
    ) -> Result<TrainReport> {
        self.bar.finish();
        st.progress.wall_s = self.wall_s();
        st.save(&self.paths.checkpoint, cfg, &training_info(cfg, &st))?;
        io::save_policy(&st.gaussian_policy()?, &training_info(cfg, &st), &self.paths.policy)?;
        let plot_error = curve::plot_png(&self.rows, &self.paths.png).err().map(|e| format!("{e:#}"));
        let p = st.progress;
        Ok(TrainReport {
            iterations: p.iteration,
            env_steps: p.env_steps,
            wall_s: p.wall_s,
            physics_s: p.physics_s,
            inference_s: p.inference_s,
            update_s: p.update_s,
            resumed_from,
            curve: self.rows,
            policy_path: self.paths.policy,
            checkpoint_dir: self.paths.checkpoint,
            curve_csv: self.paths.csv,
            curve_png: plot_error.is_none().then_some(self.paths.png),
            plot_error,
            stopped,
        })
    }
}

/// Mean return and success fraction of the window (NaN when empty).
fn window_means(w: &VecDeque<(f64, bool)>) -> (f64, f64) {
    if w.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = w.len() as f64;
    (w.iter().map(|e| e.0).sum::<f64>() / n, w.iter().filter(|e| e.1).count() as f64 / n)
}
