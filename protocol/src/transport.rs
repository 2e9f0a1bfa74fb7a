//! The planner's view of a transport: what the distributed backend needs from the
//! wire, and nothing more. [`crate::ipc::IceoryxPlanner`] implements it over
//! iceoryx2 shared memory; another transport (sockets, a multi-host relay) only
//! has to implement [`PlannerTransport`] to reuse the planner-side logic
//! (deadlines, stale results, lost workers) unchanged.

use std::time::Duration;

use crate::wire::{PlanHeader, ResultHeader};

/// Whether a worker process is there, as far as the transport can tell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Presence {
    /// Its endpoint is alive.
    Alive { pid: u32 },
    /// Its process died without closing its endpoint (crash, SIGKILL).
    Dead { pid: u32 },
    /// No endpoint of this worker exists (never started, or exited cleanly).
    Absent,
}

/// Errors of a transport.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The peers cannot talk to each other (types, versions, sizes).
    #[error("incompatible peer: {0}")]
    Incompatible(String),
    /// Setting up or using the transport failed.
    #[error("transport failure: {0}")]
    Failed(String),
}

/// What the planner side needs from a transport.
pub trait PlannerTransport {
    /// Short name for logs ("iceoryx2", ...).
    fn name(&self) -> &'static str;

    /// Sends one plan message to every worker and wakes them up. `samples` is the
    /// payload (empty for control messages).
    fn publish(&mut self, header: &PlanHeader, samples: &[f32]) -> Result<(), TransportError>;

    /// Delivers every result message already received; if there was none, first
    /// blocks until one may have arrived or `timeout` passed. Returns the number
    /// of messages delivered (0 on timeout).
    fn wait_and_drain(
        &mut self,
        timeout: Duration,
        on_result: &mut dyn FnMut(&ResultHeader, &[f64]),
    ) -> Result<usize, TransportError>;

    /// Presence of the workers of domains `0..domains`, index = domain. Resources
    /// left behind by dead workers are cleaned up on the way.
    fn presence(&mut self, domains: usize) -> Result<Vec<Presence>, TransportError>;
}
