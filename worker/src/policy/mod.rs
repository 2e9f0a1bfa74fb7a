//! The RL prior pi_theta(x) = N(mu_pi(x), Sigma_pi(x)) (Section III-A).
//!
//! Residuals, `mu_pi` and `Sigma_pi` all live in the task's normalised action space
//! a in [-1, 1]^A (after the tanh squashing of the network's Gaussian).

pub mod features;
pub mod gaussian;
pub mod io;
pub mod mlp;

pub use gaussian::GaussianPolicy;
pub use io::{load_policy, load_prior, save_policy};

/// A Gaussian prior over normalised actions, evaluated on a batch of observations.
///
/// Contract: row `i` of the outputs depends only on row `i` of `obs` (never on the
/// batch size, the other rows or the thread count), so rollouts are bit-identical
/// however samples are split across threads or processes.
pub trait Prior: Send + Sync {
    /// Length of one observation vector.
    fn obs_dim(&self) -> usize;
    /// Length of one action, A.
    fn action_dim(&self) -> usize;
    /// For `batch` observations (row-major, `batch x obs_dim`) writes the mean
    /// action mu_pi(x) (`batch x A`, in [-1, 1]) and the diagonal of
    /// Sigma_pi(x)^-1 (`batch x A`) in the same normalised action space.
    fn eval_batch(&self, obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]);
    /// A checksum of the weights, so planner and workers can check they share one policy.
    fn checksum(&self) -> u64;
    /// For `batch` observations writes the standard deviation of the Gaussian before
    /// the tanh squashing (`batch x A`) and returns true; a prior that is not a
    /// squashed Gaussian returns false (the default). For logs, not for planning.
    fn pre_squash_std(&self, _obs: &[f32], _batch: usize, _std: &mut [f32]) -> bool {
        false
    }
}
