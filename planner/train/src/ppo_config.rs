//! [`PpoConfig`]: the PPO hyperparameters, their defaults and their checks.

use anyhow::{bail, Result};
use pgcem_worker::policy::features::Features;
use pgcem_worker::policy::gaussian::HeadConfig;
use serde::{Deserialize, Serialize};

use crate::loss::LossCoefs;

/// PPO hyperparameters. Defaults follow MuJoCo Playground's Brax PPO for
/// `PandaRobotiqPushCube` where that fits a 2-core CPU (policy 4 x 64 swish,
/// tanh-normal head, discount 0.994, entropy 1e-2, observation normalisation), and are
/// scaled down where it does not: a 4 x 64 value net instead of 5 x 256, 4 epochs
/// instead of 8, 8 minibatches instead of 32, and lr 3e-4 for the much smaller batches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Stop after this many environment steps (all envs together).
    pub total_env_steps: u64,
    /// Steps per env per iteration.
    pub unroll_length: usize,
    pub num_minibatches: usize,
    pub num_epochs: usize,
    pub discount: f32,
    pub gae_lambda: f32,
    /// PPO clip range epsilon.
    pub clip_eps: f32,
    pub entropy_coef: f32,
    pub value_coef: f32,
    pub learning_rate: f32,
    /// Global L2 norm bound of the joint (policy + value) gradient.
    pub max_grad_norm: f32,
    /// Rewards are multiplied by this before GAE.
    pub reward_scaling: f32,
    pub normalize_advantage: bool,
    pub policy_hidden: Vec<usize>,
    pub value_hidden: Vec<usize>,
    /// Initial pre-squash standard deviation of the policy.
    pub init_std: f32,
    pub log_std_min: f32,
    pub log_std_max: f32,
    /// `Sigma_pi` variance floor stored with the policy (see `squashed_moments`).
    pub var_floor: f32,
    pub seed: u64,
    /// Wall-clock minutes between checkpoints (one is always written at the end).
    pub checkpoint_minutes: f64,
    /// Optional wall-clock budget in seconds for this invocation.
    pub max_wall_s: Option<f64>,
    /// Rows per parallel gradient chunk (fixed, so results do not depend on threads).
    pub update_chunk: usize,
    /// The learning curve's return and success rate are over the last this many
    /// finished episodes.
    pub stats_window: usize,
    pub show_progress: bool,
    /// Written into the policy file's metadata.
    pub observation_layout: String,
    /// Written into the policy file's metadata (e.g. a git revision).
    pub training_revision: String,
    /// Warm start: initial policy weights and observation normaliser from this
    /// policy file (e.g. a behaviour-cloned one) instead of a random network.
    #[serde(default)]
    pub init_policy: Option<std::path::PathBuf>,
    /// With a warm start: write this pre-squash standard deviation into the policy's
    /// log-std head instead of keeping the file's (less exploration noise around a
    /// good mean keeps the stochastic rollouts close to the deterministic prior).
    #[serde(default)]
    pub warm_start_std: Option<f32>,
    /// The first this many iterations update the value network only (the policy is
    /// frozen), so a warm-started policy is not moved by advantages from an
    /// untrained critic.
    #[serde(default)]
    pub value_warmup_iterations: u64,
    /// With a warm start: weight of `0.5 |m(x) - m0(x)|^2`, which keeps the policy's
    /// pre-squash mean near the warm-start file's `m0` (0: off).
    #[serde(default)]
    pub anchor_coef: f32,
    /// Input features the policy computes from its observation
    /// ([`Features`]: `"none"` or `"push-relative-14"`); a warm start must have the same.
    #[serde(default)]
    pub features: Features,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            total_env_steps: 20_000_000,
            unroll_length: 64,
            num_minibatches: 8,
            num_epochs: 4,
            discount: 0.994,
            gae_lambda: 0.95,
            clip_eps: 0.3,
            entropy_coef: 1e-2,
            value_coef: 0.5,
            learning_rate: 3e-4,
            max_grad_norm: 1.0,
            reward_scaling: 1.0,
            normalize_advantage: true,
            policy_hidden: vec![64; 4],
            value_hidden: vec![64; 4],
            init_std: 0.6,
            log_std_min: -5.0,
            log_std_max: 1.0,
            var_floor: 1e-3,
            seed: 0,
            checkpoint_minutes: 10.0,
            max_wall_s: None,
            update_chunk: 64,
            stats_window: 100,
            show_progress: true,
            observation_layout: pgcem_worker::policy::io::PLAYGROUND_PUSH_48.into(),
            training_revision: concat!("pgcem-planner ", env!("CARGO_PKG_VERSION")).into(),
            init_policy: None,
            warm_start_std: None,
            value_warmup_iterations: 0,
            anchor_coef: 0.0,
            features: Features::None,
        }
    }
}

impl PpoConfig {
    /// Checks the values and their fit to an env with `num_envs` envs.
    pub fn validate(&self, num_envs: usize) -> Result<()> {
        let samples = self.unroll_length * num_envs;
        let std_ok = |s: f32| s > 0.0 && s.ln() > self.log_std_min && s.ln() < self.log_std_max;
        let checks: [(bool, String); 11] = [
            (num_envs > 0, "the environment has no envs".into()),
            (
                self.unroll_length > 0 && self.num_epochs > 0 && self.num_minibatches > 0,
                "unroll_length, num_epochs and num_minibatches must be positive".into(),
            ),
            (
                samples >= self.num_minibatches,
                format!(
                    "unroll_length * num_envs = {samples} is smaller than num_minibatches = {}",
                    self.num_minibatches
                ),
            ),
            (self.discount > 0.0 && self.discount <= 1.0, format!("discount {} is not in (0, 1]", self.discount)),
            ((0.0..=1.0).contains(&self.gae_lambda), format!("gae_lambda {} is not in [0, 1]", self.gae_lambda)),
            (
                self.clip_eps > 0.0 && self.learning_rate > 0.0 && self.max_grad_norm > 0.0,
                "clip_eps, learning_rate and max_grad_norm must be positive".into(),
            ),
 (
                self.anchor_coef >= 0.0 && (self.anchor_coef == 0.0 || self.init_policy.is_some()),
                format!("anchor_coef {} must be >= 0, and > 0 only with a warm start (init_policy)", self.anchor_coef),
            ),
            (std_ok(self.init_std), format!("init_std {} is not inside exp([log_std_min, log_std_max])", self.init_std)),
            (
                self.warm_start_std.is_none_or(|s| std_ok(s) && self.init_policy.is_some()),
                format!(
                    "warm_start_std {:?} needs a warm start (init_policy) and a value inside exp([log_std_min, log_std_max])",
                    self.warm_start_std
                ),
            ),
            (
                !self.policy_hidden.contains(&0) && !self.value_hidden.contains(&0),
                "hidden layer sizes must be positive".into(),
            ),
            (
                self.update_chunk > 0 && self.checkpoint_minutes > 0.0 && self.stats_window > 0,
                "update_chunk, checkpoint_minutes and stats_window must be positive".into(),
            ),
        ];
        for (ok, msg) in checks {
            if !ok {
                bail!("invalid PPO config: {msg}");
            }
        }
        Ok(())
    }

    pub(crate) fn head(&self, act_dim: usize) -> HeadConfig {
        HeadConfig {
            act_dim,
            log_std_min: self.log_std_min,
            log_std_max: self.log_std_max,
            var_floor: self.var_floor,
        }
    }

    pub(crate) fn coefs(&self) -> LossCoefs {
        LossCoefs {
            clip_eps: self.clip_eps,
            entropy_coef: self.entropy_coef,
            value_coef: self.value_coef,
            anchor_coef: self.anchor_coef,
        }
    }
}
