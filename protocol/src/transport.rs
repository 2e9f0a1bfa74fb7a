//! Each side's view of a transport: what the distributed backend and the worker
//! loop need from the wire, and nothing more. [`crate::ipc`] implements both over
//! iceoryx2 shared memory (one host); the `pgcem-zenoh` crate over Zenoh (any
//! hosts). A transport only has to implement [`PlannerTransport`] and
//! [`WorkerTransport`] to reuse the planner-side logic (handshake, deadlines, stale
//! results, lost workers) and the worker loop unchanged.

use std::time::{Duration, Instant};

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
    /// Its endpoint went while the asking process itself was paused (SIGSTOP, a
    /// debugger, a swapping host), so the peer's session lease ran out during our
    /// silence, not its own: it is given time to come back before it counts as dead.
    Rejoining { pid: u32 },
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

    /// Whether the worker of `slot` (re)joined after `t`, its link coming up again
    /// (after a pause of the planner longer than the session lease): a batch
    /// published before `t` may never have reached it. Transports whose workers
    /// cannot miss a published batch this way answer `false`.
    fn rejoined_since(&self, _slot: usize, _t: Instant) -> bool {
        false
    }
}

impl<T: PlannerTransport + ?Sized> PlannerTransport for Box<T> {
    fn name(&self) -> &'static str {
        (**self).name()
    }

    fn publish(&mut self, header: &PlanHeader, samples: &[f32]) -> Result<(), TransportError> {
        (**self).publish(header, samples)
    }

    fn wait_and_drain(
        &mut self,
        timeout: Duration,
        on_result: &mut dyn FnMut(&ResultHeader, &[f64]),
    ) -> Result<usize, TransportError> {
        (**self).wait_and_drain(timeout, on_result)
    }

    fn presence(&mut self, domains: usize) -> Result<Vec<Presence>, TransportError> {
        (**self).presence(domains)
    }

    fn rejoined_since(&self, slot: usize, t: Instant) -> bool {
        (**self).rejoined_since(slot, t)
    }
}

/// Why [`WorkerTransport::wait`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// The planner sent something: call [`WorkerTransport::receive_plan`].
    Notified,
    /// Nothing arrived within the timeout.
    Timeout,
    /// SIGINT or SIGTERM was received (when the endpoint handles termination
    /// requests). Other signals that interrupt the wait read as [`Wake::Timeout`].
    Terminate,
}

/// A received plan message: its header and its payload (controls or residuals).
pub trait PlanMessage {
    fn header(&self) -> &PlanHeader;
    fn payload(&self) -> &[f32];
}

/// What the worker loop needs from a transport (one endpoint per worker slot).
pub trait WorkerTransport {
    /// A received plan (in shared memory for iceoryx2, owned bytes for Zenoh).
    type Plan: PlanMessage;

    /// Short name for logs ("iceoryx2", ...).
    fn name(&self) -> &'static str;

    /// Blocks until the planner sends something, `timeout` passes or a termination
    /// signal arrives.
    fn wait(&self, timeout: Duration) -> Result<Wake, TransportError>;

    /// The next queued plan message, if any.
    fn receive_plan(&self) -> Result<Option<Self::Plan>, TransportError>;

    /// Publishes a result message with payload `costs ++ violations` and wakes the planner.
    fn publish(&self, header: &ResultHeader, costs: &[f64], violations: &[f64])
        -> Result<(), TransportError>;

    /// Whether the planner of the run is there.
    fn planner_presence(&self) -> Result<Presence, TransportError>;
}
