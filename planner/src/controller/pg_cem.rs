//! Algorithm 2: Policy-guided CEM, and its constrained variant PG-CCEM.
//!
//! The Gaussian lives on residuals du_t (`Batch::residual = true`): each rollout
//! applies u_t = mu_pi(x_t) + du_t (Eq. (10)) and adds the KL penalty of Eq. (12)
//! to its cost, both inside the worker. `pg-ccem` ranks by Eq. (14). The applied
//! action is u_0* = mu_pi(x0) + mean du_0 (line 16,
//! [`super::search_space::compose_action`]).

use super::sampling::SamplingController;
use super::search_space::SearchSpace;
use super::TaskSpec;
use crate::config::ControllerKind::{PgCcem, PgCem};
use crate::config::PlannerConfig;

/// A `pg-cem` or `pg-ccem` controller from `cfg` (the kind is `cfg.planner.controller`;
/// anything else is treated as `pg-cem`).
pub fn new(cfg: &PlannerConfig, task: &TaskSpec, seed: u64) -> SamplingController {
    let kind = if cfg.planner.controller == PgCcem { PgCcem } else { PgCem };
    SamplingController::new(
        cfg,
        task,
        kind,
        SearchSpace::Residual { limit: cfg.planner.residual_limit },
        seed,
    )
}
