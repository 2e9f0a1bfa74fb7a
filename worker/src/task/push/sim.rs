//! One simulated push: the planner's plant and the building block of the PPO environment.

use super::PushModel;

/// A push simulation ([`crate::task::plant::Sim`] of the push task).
pub type PushSim = crate::task::plant::Sim<PushModel>;
