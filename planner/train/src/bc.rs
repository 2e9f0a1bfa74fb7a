//! Behaviour cloning of a task's scripted expert into the prior's Gaussian policy
//! (`task`: the push task's phase-based expert by default, any registered task with a
//! `PlantTask::expert`): a warm start for PPO (not part of the paper, whose prior is
//! trained by PPO alone for 1.8e9 steps on a GPU).
//!
//! DAgger-style data collection (Ross et al. 2011): round 0 executes the expert's
//! action plus Gaussian noise; later rounds execute, at each control step, the
//! learner's mean action with probability `beta[r]` and the noisy expert action
//! otherwise. Every visited state is labelled with the expert's action. After each
//! round the network is fitted on all data so far by Adam on `loss`
//! ([`crate::bc_loss`]): by default the mean head alone on
//! `L = mean (tanh(m(x)) - clip(a*, +-target_clip))^2`, with a constant log-std head
//! (zero kernel, bias for `init_log_std`) so PPO starts with that exploration; with
//! `loss = "gaussian-nll"` both heads by the Gaussian NLL of the labels under
//! `N(mu_pi(x), Sigma_pi(x))` (heteroscedastic cloning, the log-std head starting from
//! `init_log_std`). The observation normaliser is fitted on round 0's data and then frozen.
//! With `features` set the network sees the observation followed by fixed features
//! computed from it ([`Features`]); the normaliser covers both.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::features::Features;
use pgcem_worker::policy::gaussian::{GaussianPolicy, HeadConfig, ObsNormaliser, PolicyScratch};
use pgcem_worker::policy::io::{save_policy, TrainingInfo};
use pgcem_worker::policy::mlp::Mlp;

use crate::bc_loss::{loss_and_grad, BcLoss};
use pgcem_worker::task::plant::{Expert, PlantTask, Sim, TargetSampling};
use pgcem_worker::task::pose::{orientation_error, position_error};
use pgcem_worker::task::push::expert::{ExpertConfig, PushExpert};
use pgcem_worker::task::push::PushModel;
use pgcem_worker::task::Task;
use pgcem_worker::with_task;

use super::adam::Adam;
use super::checkpoint::layer_sizes;
use super::stats::RunningStats;

/// Settings of [`behaviour_clone`].
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// The registered task whose expert is cloned (default: push).
    #[serde(default = "push_task")]
    pub task: String,
    /// The task's object (default: the task's own, the prism for the push task).
    #[serde(default)]
    pub object: Option<String>,
    pub seed: u64,
    /// Control steps per episode (500 = the paper's 10 s at 50 Hz).
    pub episode_steps: usize,
    /// Episodes collected in each DAgger round; `beta[r]` is round r's probability
    /// of executing the learner's action (round 0 should be 0: the learner is untrained).
    pub episodes_per_round: usize,
    pub beta: Vec<f64>,
    /// Standard deviation of the noise added to executed expert actions.
    pub expert_noise: f64,
    /// Training epochs over all data after each round.
    pub epochs_per_round: usize,
    pub minibatch: usize,
    /// Adam's step size decays exponentially from `learning_rate` to
    /// `final_learning_rate` over all epochs.
    pub learning_rate: f32,
    pub final_learning_rate: f32,
    pub policy_hidden: Vec<usize>,
    /// Targets are clipped to +-target_clip before fitting tanh(m).
    pub target_clip: f32,
    /// Constant pre-squash log-std written into the head (exp(-1.2) ~ 0.3).
    pub init_log_std: f32,
    pub log_std_min: f32,
    pub log_std_max: f32,
    pub var_floor: f32,
    /// Held-out episodes on which the cloned policy (mean action) is evaluated.
    pub eval_episodes: usize,
    /// Changes to the expert (default: the phase-based expert with its own tolerances).
    #[serde(default)]
    pub expert: ExpertOverrides,
    /// Also write the policy fitted after each round r to `<out stem>.round<r>.safetensors`,
    /// so the rounds can be compared on held-out episodes.
    #[serde(default)]
    pub save_each_round: bool,
    /// Input features the policy computes from its observation
    /// ([`Features`]: `"none"` or `"push-relative-14"`; default none).
    #[serde(default)]
    pub features: Features,
    /// `"mse"` (default: the mean head, constant log-std), `"gaussian-nll"` (mean and
    /// log-std heads jointly: a state-dependent Sigma_pi(x)) or `"log-std-nll"` (the
    /// log-std head's own weights alone; meant with `init`).
    #[serde(default)]
    pub loss: BcLoss,
    /// Start from this policy (safetensors) instead of a fresh network: its weights,
    /// its observation normaliser (not refitted) and its head. Its features must be
    /// `features`; `policy_hidden` and `init_log_std` are then unused.
    #[serde(default)]
    pub init: Option<PathBuf>,
}

/// Optional changes to the expert. `reactive = true` clones the expert's reactive
/// (Markov) mode, whose labels are a function of the state
/// ([`pgcem_worker::task::push::expert::PushExpert::infer_from_state`]); `slow_down_pos`
/// (m) and `slow_down_yaw_deg` make its pushes fade out near the goal
/// ([`ExpertConfig::slow_down_pos`]).
///
/// The tolerances override the expert's stopping rule: it holds still once within
/// `pos_tol` (m) and `yaw_tol_deg`, and pushes again beyond `reengage_pos` /
/// `reengage_yaw_deg`. Meant to widen the holding basin beyond the expert's own
/// (0.02 m, 6 deg) so the clone's endgame is easier to imitate; measured in
/// `results/policy/bc-variants/` (tolA, tolB), it did not raise the clone's success.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertOverrides {
    pub pos_tol: Option<f64>,
    pub yaw_tol_deg: Option<f64>,
    pub reengage_pos: Option<f64>,
    pub reengage_yaw_deg: Option<f64>,
    pub reactive: Option<bool>,
    pub slow_down_pos: Option<f64>,
    pub slow_down_yaw_deg: Option<f64>,
    /// How hard translating pushes steer the yaw ([`ExpertConfig::yaw_gain`], m^2/rad)
    /// and the bound on their lateral offset ([`ExpertConfig::max_offset_frac`]).
    pub yaw_gain: Option<f64>,
    pub max_offset_frac: Option<f64>,
}

impl ExpertOverrides {
    /// `base` with these overrides applied.
    pub fn apply(&self, base: ExpertConfig) -> Result<ExpertConfig> {
        let mut c = base;
        c.pos_tol = self.pos_tol.unwrap_or(c.pos_tol);
        c.yaw_tol = self.yaw_tol_deg.map_or(c.yaw_tol, f64::to_radians);
        c.reengage_pos = self.reengage_pos.unwrap_or(c.reengage_pos);
        c.reengage_yaw = self.reengage_yaw_deg.map_or(c.reengage_yaw, f64::to_radians);
        c.reactive = self.reactive.unwrap_or(c.reactive);
        c.slow_down_pos = self.slow_down_pos.unwrap_or(c.slow_down_pos);
        c.slow_down_yaw = self.slow_down_yaw_deg.map_or(c.slow_down_yaw, f64::to_radians);
        c.yaw_gain = self.yaw_gain.unwrap_or(c.yaw_gain);
        c.max_offset_frac = self.max_offset_frac.unwrap_or(c.max_offset_frac);
        anyhow::ensure!(
            c.pos_tol > 0.0 && c.yaw_tol > 0.0 && c.reengage_pos >= c.pos_tol && c.reengage_yaw >= c.yaw_tol,
            "expert tolerances need 0 < pos_tol <= reengage_pos and 0 < yaw_tol <= reengage_yaw, got {self:?}"
        );
        anyhow::ensure!(
            c.slow_down_pos >= 0.0 && c.slow_down_yaw >= 0.0,
            "expert slow-down scales must be >= 0, got {self:?}"
        );
        anyhow::ensure!(
            c.yaw_gain >= 0.0 && (0.0..=1.0).contains(&c.max_offset_frac),
            "expert yaw_gain must be >= 0 and max_offset_frac in [0, 1], got {self:?}"
        );
        Ok(c)
    }
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            task: push_task(),
            object: Some("prism".into()),
            seed: 0,
            episode_steps: 500,
            episodes_per_round: 150,
            beta: vec![0.0, 0.3, 0.5, 0.7],
            expert_noise: 0.1,
            epochs_per_round: 16,
            minibatch: 512,
            learning_rate: 1e-3,
            final_learning_rate: 1e-4,
            policy_hidden: vec![64; 4],
            target_clip: 0.97,
            init_log_std: -1.2,
            log_std_min: -5.0,
            log_std_max: 1.0,
            var_floor: 1e-3,
            eval_episodes: 50,
            expert: ExpertOverrides::default(),
            save_each_round: false,
            features: Features::None,
            loss: BcLoss::Mse,
            init: None,
        }
    }
}

/// Result of one closed-loop evaluation.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct EvalSummary {
    pub episodes: usize,
    pub success_rate: f64,
    pub median_pos_err: f64,
    pub median_ori_err_deg: f64,
}

/// What [`behaviour_clone`] did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BcReport {
    /// The settings this run used.
    pub config: BcConfig,
    pub policy_path: PathBuf,
    pub samples: usize,
    pub env_steps: u64,
    /// Observations the normaliser was fitted on (round 0).
    pub normaliser_count: f64,
    /// Mean training loss over the last epoch of each round.
    pub round_losses: Vec<f64>,
    /// Success of the executed (mixed) behaviour in each round's collection.
    pub round_success: Vec<f64>,
    /// The cloned policy's mean action, and the expert, on the held-out episodes.
    pub policy_eval: EvalSummary,
    pub expert_eval: EvalSummary,
    pub collect_s: f64,
    pub train_s: f64,
    pub wall_s: f64,
}

fn push_task() -> String {
    PushModel::NAME.into()
}

/// Aggregated (observation, expert action) pairs, observations raw.
struct Dataset {
    obs: Vec<f32>,
    act: Vec<f32>,
    act_dim: usize,
}

impl Dataset {
    fn len(&self) -> usize {
        self.act.len() / self.act_dim
    }
}

/// Makes a fresh expert for each episode.
type ExpertFactory<'a, T> = dyn Fn() -> Box<dyn Expert<T>> + Sync + 'a;

/// Who acts in a rollout.
#[derive(Clone, Copy)]
struct Mixing<'a> {
    learner: Option<&'a GaussianPolicy>,
    /// Probability of executing the learner's action at a step.
    beta: f64,
    noise: f64,
    /// Record (obs, expert action) pairs (needs the expert at every step).
    record: bool,
}

struct Rollout {
    obs: Vec<f32>,
    act: Vec<f32>,
    success: bool,
    pos_err: f64,
    ori_err_deg: f64,
}

/// Behaviour-clones the task's expert and writes the policy to `out` (loadable by
/// `pgcem_worker::task::prior::load_task_prior` for that task; for the push task by
/// `pgcem_worker::policy::load_prior`). `expert` overrides apply to the push expert only.
pub fn behaviour_clone(cfg: &BcConfig, out: &Path) -> Result<BcReport> {
    let start = Instant::now();
    anyhow::ensure!(!cfg.beta.is_empty(), "BcConfig.beta needs at least one round");
    anyhow::ensure!(
        cfg.minibatch > 0 && cfg.episode_steps > 0,
        "minibatch and episode_steps must be positive"
    );
    anyhow::ensure!(
        cfg.learning_rate > 0.0 && cfg.final_learning_rate > 0.0,
        "learning rates must be positive, got {} and {}",
        cfg.learning_rate,
        cfg.final_learning_rate
    );
    if cfg.task == PushModel::NAME {
        let object: ObjectSpec = cfg.object.as_deref().unwrap_or("prism").parse().expect("infallible");
        let pm = Arc::new(PushModel::load(&object).with_context(|| format!("loading the {object} scene"))?);
        let expert = cfg.expert.apply(ExpertConfig::for_object(&object))?;
        return clone_task(cfg, pm, &move || Box::new(PushExpert::new(expert)), out, start);
    }
    anyhow::ensure!(
        format!("{:?}", cfg.expert) == format!("{:?}", ExpertOverrides::default()),
        "`expert` overrides are the push expert's; the {} task's expert takes none",
        cfg.task
    );
    with_task!(&cfg.task, T => {
        let object = match &cfg.object {
            Some(o) => o.parse().expect("infallible"),
            None => T::DEFAULT_OBJECT,
        };
        let pm = Arc::new(T::load(&object).with_context(|| format!("loading the {object} scene"))?);
        anyhow::ensure!(pm.expert().is_some(), "the {} task has no scripted expert to clone", T::NAME);
        let model = pm.clone();
        clone_task(cfg, pm, &move || model.expert().expect("checked above"), out, start)
    })?
}

/// [`behaviour_clone`] of task `T`'s expert, made by `expert` for each episode.
fn clone_task<T: PlantTask>(
    cfg: &BcConfig,
    pm: Arc<T>,
    expert: &ExpertFactory<'_, T>,
    out: &Path,
    start: Instant,
) -> Result<BcReport> {
    let (obs_dim, act_dim) = (T::OBS_DIM, T::ACTION_DIM);
    let head = HeadConfig {
        act_dim,
        log_std_min: cfg.log_std_min,
        log_std_max: cfg.log_std_max,
        var_floor: cfg.var_floor,
    };
    head.validate()?;
    let features = cfg.features;
    anyhow::ensure!(
        features == Features::None || T::NAME == PushModel::NAME,
        "features {features:?} are computed from the push task's observation; the {} task has none",
        T::NAME
    );
    let n_in = obs_dim + features.extra_dim();
    let assemble = |mlp: &Mlp, normaliser: &ObsNormaliser| {
        GaussianPolicy::with_features(mlp.clone(), normaliser.clone(), head, features)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (mut mlp, mut normaliser) = match &cfg.init {
        Some(path) => initial_policy(path, features, &head)?,
        None => {
            let mut mlp = Mlp::init(&layer_sizes(n_in, &cfg.policy_hidden, 2 * act_dim), 1.0, &mut rng)?;
            set_constant_log_std(&mut mlp, act_dim, head.raw_for_log_std(cfg.init_log_std));
            (mlp, ObsNormaliser::identity(n_in))
        }
    };
    let mut adam = Adam::new(mlp.num_params(), cfg.learning_rate);
    let mut data = Dataset { obs: Vec::new(), act: Vec::new(), act_dim };
    let mut stats = RunningStats::new(n_in);
    let (mut collect_s, mut train_s) = (0.0, 0.0);
    let (mut round_losses, mut round_success) = (Vec::new(), Vec::new());
    let total_epochs = cfg.beta.len() * cfg.epochs_per_round;
    for (round, &beta) in cfg.beta.iter().enumerate() {
        let t0 = Instant::now();
        let learner = assemble(&mlp, &normaliser)?;
        let mix =
            Mixing { learner: (beta > 0.0).then_some(&learner), beta, noise: cfg.expert_noise, record: true };
        let seeds: Vec<u64> =
            (0..cfg.episodes_per_round).map(|i| episode_seed(cfg.seed, round as u64 + 1, i as u64)).collect();
        let rollouts = run_episodes(&pm, expert, &seeds, cfg.episode_steps, mix);
        round_success
            .push(rollouts.iter().filter(|r| r.success).count() as f64 / rollouts.len().max(1) as f64);
        for r in rollouts {
            data.obs.extend_from_slice(&r.obs);
            data.act.extend(r.act.iter().map(|a| a.clamp(-cfg.target_clip, cfg.target_clip)));
        }
        let inputs = with_features(features, obs_dim, &data.obs);
        if round == 0 && cfg.init.is_none() {
            stats.update(&inputs);
            normaliser = stats.normaliser();
        }
        collect_s += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let x = normalise_all(&normaliser, &inputs);
        drop(inputs);
        let mut loss = f64::NAN;
        for e in 0..cfg.epochs_per_round {
            let progress = (round * cfg.epochs_per_round + e) as f32 / total_epochs.max(1) as f32;
            adam.lr = cfg.learning_rate * (cfg.final_learning_rate / cfg.learning_rate).powf(progress);
            loss = train_epoch(&mut mlp, &mut adam, cfg.loss, &head, &x, &data.act, cfg.minibatch, &mut rng);
        }
        round_losses.push(loss);
        train_s += t1.elapsed().as_secs_f64();
        tracing::info!(round, beta, samples = data.len(), loss, success = round_success[round], "bc round");
        if cfg.save_each_round {
            let path = round_path(out, round);
            let info = training_info::<T>(cfg, (round + 1) * cfg.episodes_per_round);
            save_policy(&assemble(&mlp, &normaliser)?, &info, &path)
                .with_context(|| format!("writing round {round}'s policy to {}", path.display()))?;
        }
    }
    let policy = assemble(&mlp, &normaliser)?;
    let eval_seeds: Vec<u64> = (0..cfg.eval_episodes).map(|i| episode_seed(cfg.seed, 0, i as u64)).collect();
    let policy_eval = summarise(&run_episodes(
        &pm,
        expert,
        &eval_seeds,
        cfg.episode_steps,
        Mixing { learner: Some(&policy), beta: 1.0, noise: 0.0, record: false },
    ));
    let expert_eval = summarise(&run_episodes(
        &pm,
        expert,
        &eval_seeds,
        cfg.episode_steps,
        Mixing { learner: None, beta: 0.0, noise: 0.0, record: false },
    ));
    let info = training_info::<T>(cfg, cfg.beta.len() * cfg.episodes_per_round);
    let env_steps = info.env_steps;
    save_policy(&policy, &info, out)
        .with_context(|| format!("writing the cloned policy to {}", out.display()))?;
    Ok(BcReport {
        config: cfg.clone(),
        policy_path: out.to_path_buf(),
        samples: data.len(),
        env_steps,
        normaliser_count: stats.count,
        round_losses,
        round_success,
        policy_eval,
        expert_eval,
        collect_s,
        train_s,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Metadata of a clone of task `T`'s expert fitted on `episodes` collected episodes.
fn training_info<T: PlantTask>(cfg: &BcConfig, episodes: usize) -> TrainingInfo {
    TrainingInfo {
        observation_layout: T::OBS_LAYOUT.into(),
        training_revision: format!(
            "pgcem-planner {} behaviour cloning of the scripted expert, git {}",
            env!("CARGO_PKG_VERSION"),
            pgcem_planner::provenance::git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into())
        ),
        seed: cfg.seed,
        env_steps: (episodes * cfg.episode_steps) as u64,
    }
}

/// Where [`BcConfig::save_each_round`] writes round `round`'s policy: `dir/stem.round<r>.safetensors`.
pub fn round_path(out: &Path, round: usize) -> PathBuf {
    let stem = out.file_stem().map_or_else(|| "policy".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.round{round}.safetensors"))
}

/// Running statistics that reproduce a saved policy's normaliser, for a trainer that
/// warm-starts from a BC file and keeps updating its statistics: mean and variance
/// as stored, weighted as `count` observations (e.g. the BC report's `normaliser_count`).
pub fn stats_from_normaliser(n: &ObsNormaliser, count: f64) -> RunningStats {
    RunningStats {
        count,
        mean: n.mean().iter().map(|&m| m as f64).collect(),
        m2: n.var().iter().map(|&v| v as f64 * count).collect(),
    }
}

/// The network and normaliser of the policy at `path`, which must compute `features`
/// and have the head `head` (its log-std range and variance floor).
fn initial_policy(path: &Path, features: Features, head: &HeadConfig) -> Result<(Mlp, ObsNormaliser)> {
    let (policy, _) = pgcem_worker::policy::load_policy(path)
        .with_context(|| format!("loading the initial policy {}", path.display()))?;
    anyhow::ensure!(
        policy.features() == features,
        "the initial policy {} computes the features {:?}, the config names {:?}",
        path.display(),
        policy.features(),
        features
    );
    anyhow::ensure!(
        policy.log_std_shift().is_empty(),
        "the initial policy {} has a per-joint log_std_shift, which training would not keep: \
         start from the file it was shifted from",
        path.display()
    );
    anyhow::ensure!(
        policy.head() == head,
        "the initial policy {} has the head {:?}, the config {:?}",
        path.display(),
        policy.head(),
        head
    );
    Ok((policy.mlp().clone(), policy.normaliser().clone()))
}

/// Zeroes the log-std half of the last layer's kernel and sets its bias to `raw`,
/// so the pre-squash log-std is the same for every observation. The BC loss never
/// touches these parameters (their gradient is zero, so Adam leaves them alone).
fn set_constant_log_std(mlp: &mut Mlp, act_dim: usize, raw: f32) {
    let last = mlp.num_layers() - 1;
    let (n_in, n_out) = mlp.layer_dims(last);
    let (kr, br) = (mlp.kernel_range(last), mlp.bias_range(last));
    let p = mlp.params_mut();
    for k in 0..n_in {
        p[kr.start + k * n_out + act_dim..kr.start + (k + 1) * n_out].fill(0.0);
    }
    p[br.start + act_dim..br.end].fill(raw);
}

/// A seed for episode `i` of stream `stream` (0: evaluation, r + 1: DAgger round r).
fn episode_seed(seed: u64, stream: u64, i: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ stream.wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ i.wrapping_mul(0x1656_67B1_9E37_79F9)
}

fn run_episodes<T: PlantTask>(
    pm: &Arc<T>,
    expert: &ExpertFactory<'_, T>,
    seeds: &[u64],
    steps: usize,
    mix: Mixing,
) -> Vec<Rollout> {
    seeds.par_iter().map(|&s| rollout(pm, expert(), s, steps, mix)).collect()
}

/// One seeded episode under `mix`.
fn rollout<T: PlantTask>(
    pm: &Arc<T>,
    mut expert: Box<dyn Expert<T>>,
    seed: u64,
    steps: usize,
    mix: Mixing,
) -> Rollout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let init = T::sample_episode(&mut rng, &TargetSampling::Standard);
    let mut sim = Sim::new(pm.clone());
    sim.reset(&init);
    let (od, ad) = (T::OBS_DIM, T::ACTION_DIM);
    let noise = Normal::new(0.0, mix.noise.max(0.0)).expect("finite noise");
    let cap = if mix.record { steps } else { 0 };
    let (mut obs_log, mut act_log) = (Vec::with_capacity(cap * od), Vec::with_capacity(cap * ad));
    let mut scratch = PolicyScratch::new();
    let (mut obs, mut m, mut log_std) = (vec![0f32; od], vec![0f32; ad], vec![0f32; ad]);
    let (mut label, mut a) = (vec![0.0; ad], vec![0.0; ad]);
    for _ in 0..steps {
        sim.observe(&mut obs);
        let use_learner = mix.learner.is_some() && rng.random::<f64>() < mix.beta;
        let need_expert = mix.record || !use_learner;
        if need_expert {
            expert.action(&mut sim, &mut label);
        } else {
            label.fill(0.0);
        }
        if use_learner {
            let policy = mix.learner.expect("checked above");
            policy.pre_squash_with(&obs, 1, &mut scratch, &mut m, &mut log_std);
            for k in 0..ad {
                a[k] = m[k].tanh() as f64;
            }
        } else {
            for k in 0..ad {
                a[k] = label[k] + noise.sample(&mut rng);
            }
        }
        if mix.record {
            obs_log.extend_from_slice(&obs);
            act_log.extend(label.iter().map(|&v| v as f32));
        }
        if !sim.step(&a) {
            break;
        }
    }
    let p = sim.poses();
    Rollout {
        obs: obs_log,
        act: act_log,
        success: T::TOLERANCE.met_by(&p) && !sim.has_diverged(),
        pos_err: position_error(&p),
        ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
    }
}

fn summarise(rollouts: &[Rollout]) -> EvalSummary {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    EvalSummary {
        episodes: rollouts.len(),
        success_rate: rollouts.iter().filter(|r| r.success).count() as f64 / rollouts.len().max(1) as f64,
        median_pos_err: median(rollouts.iter().map(|r| r.pos_err).collect()),
        median_ori_err_deg: median(rollouts.iter().map(|r| r.ori_err_deg).collect()),
    }
}

/// The network inputs of raw observations (`obs_dim` each): each row followed by its `features`.
fn with_features(features: Features, obs_dim: usize, obs: &[f32]) -> Vec<f32> {
    let mut x = vec![0.0; obs.len() / obs_dim * (obs_dim + features.extra_dim())];
    features.expand(obs, obs_dim, &mut x);
    x
}

fn normalise_all(n: &ObsNormaliser, obs: &[f32]) -> Vec<f32> {
    let mut x = vec![0.0; obs.len()];
    n.normalise(obs, &mut x);
    x
}

/// One epoch of Adam over shuffled minibatches; returns the mean loss.
#[allow(clippy::too_many_arguments)]
fn train_epoch(
    mlp: &mut Mlp,
    adam: &mut Adam,
    loss: BcLoss,
    head: &HeadConfig,
    x: &[f32],
    y: &[f32],
    minibatch: usize,
    rng: &mut ChaCha8Rng,
) -> f64 {
    let a = head.act_dim;
    let n = y.len() / a;
    let w = mlp.in_dim();
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let (mut xb, mut yb) = (Vec::with_capacity(minibatch * w), Vec::with_capacity(minibatch * a));
    let mut total = 0.0;
    for idx in order.chunks(minibatch) {
        xb.clear();
        yb.clear();
        for &i in idx {
            xb.extend_from_slice(&x[i * w..(i + 1) * w]);
            yb.extend_from_slice(&y[i * a..(i + 1) * a]);
        }
        let (l, grad) = loss_and_grad(mlp, loss, head, &xb, &yb);
        adam.step(mlp.params_mut(), &grad);
        total += l * idx.len() as f64;
    }
    total / n.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use pgcem_worker::policy::{load_prior, Prior};
    use pgcem_worker::task::push::observation::OBS_DIM;
    use pgcem_worker::task::push::ACTION_DIM;

    #[test]
    fn stats_from_a_normaliser_give_back_that_normaliser() {
        let n = ObsNormaliser::new(vec![0.5, -1.0], vec![4.0, 0.25], 1e-3, 10.0).unwrap();
        let s = stats_from_normaliser(&n, 1000.0);
        assert_eq!(s.var(), vec![4.0, 0.25]);
        let back = s.normaliser();
        let mut out = [0.0f32; 2];
        back.normalise(&[2.5, 0.0], &mut out);
        // (2.5 - 0.5) / 2 = 1, (0 + 1) / 0.5 = 2
        assert!((out[0] - 1.0).abs() < 1e-6 && (out[1] - 2.0).abs() < 1e-6, "{out:?}");
    }

    #[test]
    fn expert_overrides_change_only_what_they_name_and_refuse_inverted_bounds() {
        let base = ExpertConfig::for_object(&ObjectSpec::Prism);
        let t = ExpertOverrides { pos_tol: Some(0.03), yaw_tol_deg: Some(10.0), ..Default::default() };
        let c = t.apply(base).unwrap();
        assert_eq!(c.pos_tol, 0.03);
        assert!((c.yaw_tol - 10f64.to_radians()).abs() < 1e-15);
        assert_eq!(
            (c.reengage_pos, c.reengage_yaw, c.reactive),
            (base.reengage_pos, base.reengage_yaw, false)
        );
        let r: ExpertOverrides = toml::from_str("reactive = true").unwrap();
        assert!(r.apply(base).unwrap().reactive);
        let slow: ExpertOverrides = toml::from_str("slow_down_pos = 0.05\nslow_down_yaw_deg = 15.0").unwrap();
        let c = slow.apply(base).unwrap();
        assert_eq!(c.slow_down_pos, 0.05);
        assert!((c.slow_down_yaw - 15f64.to_radians()).abs() < 1e-15);
        let steer: ExpertOverrides = toml::from_str("yaw_gain = 0.03\nmax_offset_frac = 0.8").unwrap();
        let c = steer.apply(base).unwrap();
        assert_eq!((c.yaw_gain, c.max_offset_frac, c.pos_tol), (0.03, 0.8, base.pos_tol));
        let e = format!(
            "{:#}",
            ExpertOverrides { max_offset_frac: Some(1.5), ..Default::default() }.apply(base).unwrap_err()
        );
        assert!(e.contains("max_offset_frac in [0, 1]"), "{e}");
        // holding basin wider than the re-engage distance: refused
        let bad = ExpertOverrides { pos_tol: Some(0.05), ..Default::default() };
        let e = format!("{:#}", bad.apply(base).unwrap_err());
        assert!(e.contains("pos_tol <= reengage_pos"), "{e}");
        // a misspelt field in a config file is refused, not ignored
        let e = toml::from_str::<ExpertOverrides>("pos_tolerance = 0.03").unwrap_err().to_string();
        assert!(e.contains("pos_tolerance"), "{e}");
    }

    #[test]
    fn config_files_name_the_features_and_unknown_names_are_refused() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../results/policy/bc-v3/config.toml"
        ))
        .unwrap();
        let cfg: BcConfig = toml::from_str(&text).unwrap();
        assert_eq!(cfg.features, Features::PushRelative);
        let bad = text.replace("push-relative-14", "push-relative-15");
        let e = toml::from_str::<BcConfig>(&bad).unwrap_err().to_string();
        assert!(e.contains("unknown policy features 'push-relative-15'"), "{e}");
    }

    #[test]
    fn constant_log_std_head_gives_the_requested_std() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let head = HeadConfig::new(ACTION_DIM);
        let mut mlp = Mlp::init(&[OBS_DIM, 16, 2 * ACTION_DIM], 1.0, &mut rng).unwrap();
        set_constant_log_std(&mut mlp, ACTION_DIM, head.raw_for_log_std(-1.2));
        let policy = GaussianPolicy::new(mlp, ObsNormaliser::identity(OBS_DIM), head).unwrap();
        let obs: Vec<f32> = (0..3 * OBS_DIM).map(|_| rng.random_range(-3.0f32..3.0)).collect();
        let (mut m, mut ls) = (vec![0.0; 21], vec![0.0; 21]);
        policy.pre_squash_with(&obs, 3, &mut PolicyScratch::new(), &mut m, &mut ls);
        assert!(ls.iter().all(|&l| (l - -1.2).abs() < 1e-3), "{ls:?}");
    }

    /// A tiny run: the file loads as the prior and the clone's actions on unseen expert
    /// episodes are much closer to the expert's than a zero policy's.
    #[test]
    fn a_log_std_fit_from_a_prior_keeps_every_other_weight_and_the_normaliser() {
        // A tiny first prior, then its log-std head fitted by the NLL.
        let first = BcConfig {
            episode_steps: 60,
            episodes_per_round: 4,
            beta: vec![0.0],
            epochs_per_round: 2,
            minibatch: 64,
            policy_hidden: vec![16, 16],
            eval_episodes: 1,
            features: Features::PushRelative,
            ..BcConfig::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.safetensors"), dir.path().join("b.safetensors"));
        behaviour_clone(&first, &a).unwrap();
        let second = BcConfig {
            beta: vec![0.5],
            epochs_per_round: 3,
            seed: 9,
            loss: BcLoss::LogStdNll,
            init: Some(a.clone()),
            ..first.clone()
        };
        behaviour_clone(&second, &b).unwrap();
        let (pa, pb) = (load_prior(&a).unwrap(), load_prior(&b).unwrap());
        assert_eq!(pa.normaliser(), pb.normaliser(), "the normaliser is kept");
        let mlp = pa.mlp();
        let last = mlp.num_layers() - 1;
        let (n_out, kr, br) = (mlp.layer_dims(last).1, mlp.kernel_range(last), mlp.bias_range(last));
        let in_log_std_head = |i: usize| {
            (br.start + ACTION_DIM..br.end).contains(&i)
                || (kr.contains(&i) && (i - kr.start) % n_out >= ACTION_DIM)
        };
        let (wa, wb) = (mlp.params(), pb.mlp().params());
        assert!((0..wa.len()).filter(|&i| !in_log_std_head(i)).all(|i| wa[i].to_bits() == wb[i].to_bits()));
        assert!((0..wa.len()).filter(|&i| in_log_std_head(i)).any(|i| wa[i] != wb[i]), "the head learned");
        // A prior with other features is refused.
        let other = BcConfig { features: Features::None, ..second };
        let err = behaviour_clone(&other, &dir.path().join("c.safetensors")).unwrap_err();
        assert!(format!("{err:#}").contains("computes the features"), "{err:#}");
    }

    #[test]
    fn bc_small_run_fits_the_expert_and_writes_a_prior() {
        let cfg = BcConfig {
            episode_steps: 150,
            episodes_per_round: 12,
            beta: vec![0.0, 0.5],
            epochs_per_round: 60,
            minibatch: 128,
            policy_hidden: vec![32, 32],
            eval_episodes: 2,
            save_each_round: true,
            features: Features::PushRelative,
            ..BcConfig::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bc.safetensors");
        let report = behaviour_clone(&cfg, &path).unwrap();
        let prior = load_prior(&path).unwrap();
        // each round's policy is written next to it; the last round's is the final policy
        assert_eq!(round_path(&path, 1), dir.path().join("bc.round1.safetensors"));
        let last = load_prior(&round_path(&path, 1)).unwrap();
        assert!(load_prior(&round_path(&path, 0)).is_ok());
        assert_eq!(last.checksum(), prior.checksum());
        assert_eq!(prior.features(), Features::PushRelative);
        assert_eq!(report.samples, 2 * 12 * 150);
        // fresh expert data from other seeds
        let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
        let ex = ExpertConfig::for_object(&ObjectSpec::Prism);
        let seeds = [901, 902];
        let roll = run_episodes(
            &pm,
            &move || Box::new(PushExpert::new(ex)),
            &seeds,
            150,
            Mixing { learner: None, beta: 0.0, noise: 0.0, record: true },
        );
        let obs: Vec<f32> = roll.iter().flat_map(|r| r.obs.iter().copied()).collect();
        let act: Vec<f32> = roll.iter().flat_map(|r| r.act.iter().map(|a| a.clamp(-0.97, 0.97))).collect();
        let n = act.len() / ACTION_DIM;
        let (mut mean, mut iv) = (vec![0.0; n * ACTION_DIM], vec![0.0; n * ACTION_DIM]);
        prior.eval_batch(&obs, n, &mut mean, &mut iv);
        let mse = |pred: &[f32]| {
            pred.iter().zip(&act).map(|(p, a)| ((p - a) * (p - a)) as f64).sum::<f64>() / act.len() as f64
        };
        let clone_mse = mse(&mean);
        let zero_mse = mse(&vec![0.0; act.len()]);
        eprintln!("{report:?}\nheld-out mse clone {clone_mse:.4} zero {zero_mse:.4}");
        assert!(clone_mse < 0.6 * zero_mse, "held-out mse {clone_mse} vs zero policy {zero_mse}");
        assert!(report.round_losses.iter().all(|l| l.is_finite()));
    }

    /// The default warm start: `PGCEM_BC_OUT=path cargo test --release -p pgcem-train bc_default -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn bc_default_warm_start() {
        let default = concat!(env!("CARGO_MANIFEST_DIR"), "/../../results/bc_prior_prism.safetensors");
        let out = std::env::var("PGCEM_BC_OUT").unwrap_or_else(|_| default.into());
        let out = PathBuf::from(out);
        if let Some(dir) = out.parent() {
            std::fs::create_dir_all(dir).unwrap();
        }
        let report = behaviour_clone(&BcConfig::default(), &out).unwrap();
        eprintln!("{}", serde_json::to_string_pretty(&report).unwrap());
    }

    #[test]
    fn another_tasks_expert_is_cloned_into_a_prior_of_that_tasks_observation_and_action() {
        use pgcem_worker::task::pusht::PushTModel;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pusht.safetensors");
        let cfg = BcConfig {
            task: PushTModel::NAME.into(),
            object: None,
            episode_steps: 60,
            episodes_per_round: 3,
            beta: vec![0.0, 0.5],
            epochs_per_round: 2,
            minibatch: 64,
            policy_hidden: vec![16],
            eval_episodes: 2,
            ..BcConfig::default()
        };
        let report = behaviour_clone(&cfg, &path).unwrap();
        assert_eq!(report.samples, 2 * 3 * 60);
        let prior = pgcem_worker::task::prior::load_task_prior::<PushTModel>(&path).unwrap();
        assert_eq!((prior.obs_dim(), prior.action_dim()), (15, 2));
        assert!(load_prior(&path).is_err(), "not a push prior");
        // The push expert's overrides do not apply to another task's expert.
        let bad = BcConfig { expert: ExpertOverrides { reactive: Some(true), ..Default::default() }, ..cfg };
        let e = behaviour_clone(&bad, &dir.path().join("x.safetensors")).unwrap_err().to_string();
        assert!(e.contains("push expert"), "{e}");
    }
}
