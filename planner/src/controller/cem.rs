//! Algorithm 1: the Cross-Entropy Method over raw control sequences.
//!
//! The Gaussian lives directly on u_0..u_{T-1} (zero-initialised mean, samples
//! clipped to [-1, 1], `Batch::residual = false`); the applied action is the
//! updated mean's first step, u_0* = mean u_0 (line 14,
//! [`super::search_space::raw_action`]).

use super::sampling::SamplingController;
use super::search_space::SearchSpace;
use super::TaskSpec;
use crate::config::{ControllerKind, PlannerConfig};

/// A CEM controller from `cfg` (ranked by J, or by Eq. (14) when
/// `[constraints] enabled`).
pub fn new(cfg: &PlannerConfig, task: &TaskSpec, seed: u64) -> SamplingController {
    SamplingController::new(cfg, task, ControllerKind::Cem, SearchSpace::Raw, seed)
}
