//! Algorithm 2: Policy-guided CEM, and its constrained variant PG-CCEM.
//!
//! The Gaussian lives on residuals du_t (`Batch::residual = true`): each rollout
//! applies u_t = mu_pi(x_t) + du_t (Eq. (10)) and adds the KL penalty of Eq. (12)
//! to its cost, both inside the worker. `pg-ccem` ranks by Eq. (14). The applied
//! action is u_0* = mu_pi(x0) + mean du_0 (line 16).

use pgcem_protocol::ACTION_DIM;

use super::clip_action;
use super::sampling::{SamplingController, SearchSpace};
use crate::config::PlannerConfig;

/// A `pg-cem` or `pg-ccem` controller from `cfg` (the kind is `cfg.planner.controller`;
/// anything else is treated as `pg-cem`).
pub fn new(cfg: &PlannerConfig, seed: u64) -> SamplingController {
    use crate::config::ControllerKind::{PgCcem, PgCem};
    let kind = if cfg.planner.controller == PgCcem { PgCcem } else { PgCem };
    SamplingController::new(cfg, kind, SearchSpace::Residual { limit: cfg.planner.residual_limit }, seed)
}

/// Eq. (10) at t = 0 (Algorithm 2 line 16): u_0* = mu_pi(x0) + du_0, clipped to [-1, 1].
pub fn compose_action(prior: [f32; ACTION_DIM], du0: [f64; ACTION_DIM]) -> [f32; ACTION_DIM] {
    let mut u = [0.0; ACTION_DIM];
    for ((u, p), d) in u.iter_mut().zip(prior).zip(du0) {
        *u = f64::from(p) + d;
    }
    clip_action(u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn composes_and_clips() {
        let prior = [0.5, -0.5, 0.9, -0.9, 0.0, 1.0, -1.0];
        let du = [0.25, 0.25, 0.5, -0.5, -0.125, 0.0, 2.0];
        assert_eq!(compose_action(prior, du), [0.75, -0.25, 1.0, -1.0, -0.125, 1.0, 1.0]);
    }
}
