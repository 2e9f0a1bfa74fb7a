//! One simulated push: the planner's plant and the building block of the PPO environment.

use super::PushModel;

/// A push simulation ([`crate::task::Sim`] of the push task).
pub type PushSim = crate::task::Sim<PushModel>;
