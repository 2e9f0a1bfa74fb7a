//! Algorithm 1: the Cross-Entropy Method over raw control sequences.
//!
//! The Gaussian lives directly on u_0..u_{T-1} (zero-initialised mean, samples
//! clipped to [-1, 1], `Batch::residual = false`); the applied action is the
//! updated mean's first step, u_0* = mean u_0 (line 14).

use pgcem_protocol::ACTION_DIM;

use super::clip_action;
use super::sampling::{SamplingController, SearchSpace};
use crate::config::{ControllerKind, PlannerConfig};

/// A CEM controller from `cfg` (ranked by J, or by Eq. (14) when
/// `[constraints] enabled`).
pub fn new(cfg: &PlannerConfig, seed: u64) -> SamplingController {
    SamplingController::new(cfg, ControllerKind::Cem, SearchSpace::Raw, seed)
}

/// Algorithm 1 line 14: u_0* = mean u_0, clipped to [-1, 1].
pub fn raw_action(mean_u0: [f64; ACTION_DIM]) -> [f32; ACTION_DIM] {
    clip_action(mean_u0)
}
