//! The planner's link to a plant in another process or on another host: the
//! messages of [`pgcem_protocol::plant`] over Zenoh.
//!
//! | key expression | what | from -> to |
//! |---|---|---|
//! | `pgcem/<run>/plant/setup` | [`PlantSetup`](pgcem_protocol::plant::PlantSetup), repeated until the first state | planner -> plant |
//! | `pgcem/<run>/plant/plan` | [`PlantPlan`](pgcem_protocol::plant::PlantPlan) | planner -> plant |
//! | `pgcem/<run>/plant/state` | [`PlantState`](pgcem_protocol::plant::PlantState), every control step | plant -> planner |
//! | `pgcem/<run>/plant/alive/<pid>` | the plant's liveliness token | |
//! | `pgcem/<run>/alive/planner/<pid>` | the planner's liveliness token (the plant holds when it goes) | |

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use pgcem_protocol::ipc::RunId;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

use crate::{key, planner_token, ZenohError, ZenohOptions};

/// What the link has for the planner.
pub enum PlantEvent {
    /// A state message's bytes and when they arrived.
    State(Instant, Vec<u8>),
    /// Nothing came within the timeout.
    Silent,
    /// The plant's liveliness token went (it exited or its host stopped answering).
    Gone,
}

/// The planner's side of a plant over Zenoh.
pub struct ZenohPlantLink {
    setup: Publisher<'static>,
    plan: Publisher<'static>,
    states: Receiver<(Instant, Vec<u8>)>,
    gone: Arc<AtomicBool>,
    _state_sub: Subscriber<()>,
    _alive_sub: Subscriber<()>,
    _token: LivelinessToken,
    // Declared last: closed after every entity above is undeclared.
    _session: zenoh::Session,
}

impl ZenohPlantLink {
    /// Opens a session with `options` and joins `run` as the plant's planner.
    pub fn open(run: &RunId, options: &ZenohOptions) -> Result<Self, ZenohError> {
        let session = options.open()?;
        let publisher = |leaf: &str| {
            // Plans and setups are small and each supersedes the last: a plant that
            // stops reading must not stall the planner.
            session
                .declare_publisher(key(run, leaf))
                .congestion_control(CongestionControl::Drop)
                .express(true)
                .wait()
                .map_err(|e| ZenohError::zenoh(format!("declaring the {leaf} publisher"), e))
        };
        let (setup, plan) = (publisher("plant/setup")?, publisher("plant/plan")?);
        let (tx, states) = mpsc::channel();
        let state_sub = session
            .declare_subscriber(key(run, "plant/state"))
            .callback(move |sample: Sample| {
                let _ = tx.send((Instant::now(), sample.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(|e| ZenohError::zenoh("subscribing to the plant's state", e))?;
        let gone = Arc::new(AtomicBool::new(false));
        let gone2 = gone.clone();
        let alive_sub = session
            .liveliness()
            .declare_subscriber(key(run, "plant/alive/*"))
            .history(true)
            .callback(move |sample: Sample| {
                if sample.kind() == SampleKind::Delete {
                    gone2.store(true, Ordering::SeqCst);
                }
            })
            .wait()
            .map_err(|e| ZenohError::zenoh("subscribing to the plant's liveliness", e))?;
        let token = planner_token(&session, run)?;
        Ok(Self {
            setup,
            plan,
            states,
            gone,
            _state_sub: state_sub,
            _alive_sub: alive_sub,
            _token: token,
            _session: session,
        })
    }

    pub fn send_setup(&self, bytes: Vec<u8>) -> Result<(), ZenohError> {
        self.setup.put(bytes).wait().map_err(|e| ZenohError::zenoh("publishing the plant setup", e))
    }

    pub fn send_plan(&self, bytes: Vec<u8>) -> Result<(), ZenohError> {
        self.plan.put(bytes).wait().map_err(|e| ZenohError::zenoh("publishing a plan", e))
    }

    /// A state message already received, if any, and when it arrived.
    pub fn try_next(&self) -> Option<(Instant, Vec<u8>)> {
        self.states.try_recv().ok()
    }

    /// The next state message, waiting up to `timeout`; [`PlantEvent::Gone`] once the
    /// plant's token went and no message is left.
    pub fn next(&self, timeout: Duration) -> PlantEvent {
        match self.states.try_recv() {
            Ok((at, bytes)) => return PlantEvent::State(at, bytes),
            Err(_) if self.gone.load(Ordering::SeqCst) => return PlantEvent::Gone,
            Err(_) => {}
        }
        match self.states.recv_timeout(timeout) {
            Ok((at, bytes)) => PlantEvent::State(at, bytes),
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected)
                if self.gone.load(Ordering::SeqCst) =>
            {
                PlantEvent::Gone
            }
            Err(_) => PlantEvent::Silent,
        }
    }
}
