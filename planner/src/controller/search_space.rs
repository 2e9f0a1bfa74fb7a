//! What the sampling distribution is over, and how its mean becomes the applied
//! action: raw controls (CEM, Algorithm 1) or residuals on the prior
//! (Policy-guided CEM, Algorithm 2). The controller base
//! ([`super::SamplingController`]) is the same for both.

use super::clip_action;
use super::gaussian::TailFill;

/// What the Gaussian is over.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SearchSpace {
    /// Raw controls u_t (Algorithm 1).
    Raw,
    /// Residuals du_t on the prior, u_t = mu_pi(x_t) + du_t (Algorithm 2, Eq. (10)).
    Residual { limit: f64 },
}

impl SearchSpace {
    pub fn is_residual(self) -> bool {
        matches!(self, SearchSpace::Residual { .. })
    }

    /// Samples are clipped to [-limit, limit] before the rollout.
    pub fn sample_limit(self) -> f64 {
        match self {
            SearchSpace::Raw => 1.0,
            SearchSpace::Residual { limit } => limit,
        }
    }

    /// What the warm start puts in the new tail of the mean: the last control
    /// (raw), or zero, i.e. the prior alone (residual).
    pub fn tail(self) -> TailFill {
        match self {
            SearchSpace::Raw => TailFill::Hold,
            SearchSpace::Residual { .. } => TailFill::Zero,
        }
    }

    /// The applied action from the step-0 mean and, for residuals, the prior's
    /// action mu_pi(x0).
    pub fn action(self, mean_u0: &[f64], prior: Option<&[f32]>) -> Vec<f32> {
        match (self, prior) {
            (SearchSpace::Residual { .. }, Some(p)) => compose_action(p, mean_u0),
            _ => raw_action(mean_u0),
        }
    }
}

/// Algorithm 1 line 14: u_0* = mean u_0, clipped to [-1, 1].
pub fn raw_action(mean_u0: &[f64]) -> Vec<f32> {
    clip_action(mean_u0.iter().copied())
}

/// Eq. (10) at t = 0 (Algorithm 2 line 16): u_0* = mu_pi(x0) + du_0, clipped to [-1, 1].
pub fn compose_action(prior: &[f32], du0: &[f64]) -> Vec<f32> {
    assert_eq!(prior.len(), du0.len(), "the prior's action and the residual differ in length");
    clip_action(prior.iter().zip(du0).map(|(&p, &d)| f64::from(p) + d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn composes_and_clips() {
        let prior = [0.5, -0.5, 0.9, -0.9, 0.0, 1.0, -1.0];
        let du = [0.25, 0.25, 0.5, -0.5, -0.125, 0.0, 2.0];
        assert_eq!(compose_action(&prior, &du), [0.75, -0.25, 1.0, -1.0, -0.125, 1.0, 1.0]);
    }

    #[test]
    fn the_space_picks_the_composition() {
        let mean = [0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0];
        let prior = Some(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][..]);
        assert_eq!(SearchSpace::Raw.action(&mean, prior), [0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let residual = SearchSpace::Residual { limit: 2.0 };
        assert_eq!(residual.action(&mean, prior), [0.75, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    }
}
