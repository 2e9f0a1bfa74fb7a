//! The vectorised environment interface PPO trains against.

use anyhow::{ensure, Result};
use pgcem_worker::policy::features::Features;

/// How a transition ended its episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Done {
    /// The episode goes on.
    #[default]
    Running,
    /// A terminal state (failure, success or leaving the workspace): no value is
    /// bootstrapped after it.
    Terminated,
    /// Cut by the time limit: the return is bootstrapped with the value of the
    /// episode's last observation (`StepOut::final_obs`).
    Truncated,
}

impl Done {
    pub fn is_done(self) -> bool {
        self != Done::Running
    }
}

/// Buffers one [`VecEnv::step`] fills, all with `num_envs` rows.
pub struct StepOut<'a> {
    /// `num_envs x obs_dim`: the next observation. For an env whose episode just
    /// ended this is already the first observation of its next episode (auto-reset).
    pub obs: &'a mut [f32],
    /// `num_envs x obs_dim`: for an env whose episode just ended, the episode's last
    /// observation (before the reset); other rows are left unspecified.
    pub final_obs: &'a mut [f32],
    /// `num_envs`: the reward of this transition.
    pub rewards: &'a mut [f32],
    /// `num_envs`: whether and how this transition ended its episode.
    pub done: &'a mut [Done],
    /// `num_envs`: for an env whose episode just ended, whether the episode
    /// succeeded; other rows are left unspecified.
    pub success: &'a mut [bool],
}

/// A batch of `num_envs` independent environments stepped together.
///
/// Actions are in the normalised action space [-1, 1]^act_dim (the policy's tanh
/// squashing); the implementation maps them to torques. Implementations may step
/// their envs in parallel (rayon) but must be deterministic given the reset seed and
/// the actions.
pub trait VecEnv {
    fn num_envs(&self) -> usize;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Resets every env (env `i` from a seed derived from `seed` and `i`) and writes
    /// the first observations (`num_envs x obs_dim`).
    fn reset(&mut self, seed: u64, obs: &mut [f32]);
    /// Applies `actions` (`num_envs x act_dim`), advances every env by one control
    /// step, resets envs whose episode ended, and fills `out`.
    fn step(&mut self, actions: &[f32], out: StepOut<'_>);
}

/// An env whose observations are `inner`'s followed by fixed [`Features`] of them
/// (the inputs a policy with those features feeds its network), so PPO trains on
/// and normalises exactly what the saved policy will compute from the plain
/// observation.
pub struct FeatureEnv<'a, E: VecEnv> {
    inner: &'a mut E,
    features: Features,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
}

impl<'a, E: VecEnv> FeatureEnv<'a, E> {
    /// Refuses features that need another observation size than `inner`'s.
    pub fn new(inner: &'a mut E, features: Features) -> Result<Self> {
        if let Some(need) = features.obs_dim() {
            ensure!(
                inner.obs_dim() == need,
                "policy features '{features}' need a {need}-D observation, the environment gives {}",
                inner.obs_dim()
            );
        }
        let len = inner.num_envs() * inner.obs_dim();
        Ok(Self { inner, features, obs: vec![0.0; len], final_obs: vec![0.0; len] })
    }
}

impl<E: VecEnv> VecEnv for FeatureEnv<'_, E> {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim() + self.features.extra_dim()
    }
    fn act_dim(&self) -> usize {
        self.inner.act_dim()
    }
    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.inner.reset(seed, &mut self.obs);
        self.features.expand(&self.obs, self.inner.obs_dim(), obs);
    }
    fn step(&mut self, actions: &[f32], out: StepOut<'_>) {
        let StepOut { obs, final_obs, rewards, done, success } = out;
        self.inner.step(
            actions,
            StepOut { obs: &mut self.obs, final_obs: &mut self.final_obs, rewards, done, success },
        );
        let d = self.inner.obs_dim();
        self.features.expand(&self.obs, d, obs);
        self.features.expand(&self.final_obs, d, final_obs);
    }
}
