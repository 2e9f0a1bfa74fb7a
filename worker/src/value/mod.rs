//! A learned terminal value V(x): the cost-to-go past the horizon, used as phi(x_T) of
//! Eqs. (2)/(19) (the paper's Section VI names it as its future work).
//!
//! The rollout adds `value_weight * V(x_T)` in place of the task's terminal cost, or
//! beside it ([`pgcem_protocol::Batch::value_adds`]), when a batch asks for it
//! ([`pgcem_protocol::Batch::value_weight`] > 0); the constraint of x_T still counts. V sees the observation the prior sees (the task's `observe`), so
//! one network serves any domain.

pub mod net;

pub use net::{load_value, save_value, ValueInfo, ValueNet};

/// A learned value over observations, evaluated on a batch.
///
/// Contract as for [`crate::policy::Prior`]: row `i` of the output depends only on row
/// `i` of `obs`, so rollouts are bit-identical however samples are split.
pub trait TerminalValue: Send + Sync {
    /// Length of one observation vector.
    fn obs_dim(&self) -> usize;
    /// For `batch` observations (row-major, `batch x obs_dim`) writes V into `out[..batch]`.
    fn value_batch(&self, obs: &[f32], batch: usize, out: &mut [f32]);
    /// A checksum of the weights, so planner and workers can check they share one V.
    fn checksum(&self) -> u64;
}

/// The learned value's part of phi(x_T): `value_weight * V(x_T)` (Eqs. 2 and 19, the
/// terminal term; the rollout leaves the task's terminal cost out unless the batch's
/// `value_adds`, and keeps its constraint either way).
pub fn value_terminal_cost(value_weight: f64, v: f32) -> f64 {
    value_weight * v as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_terminal_term_is_the_weighted_value() {
        assert_eq!(value_terminal_cost(2.5, 4.0), 10.0);
        assert_eq!(value_terminal_cost(0.5, -3.0), -1.5);
    }
}
