//! The vectorised environment interface PPO trains against.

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
