//! A worker's Zenoh endpoint.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use pgcem_protocol::frame::{self, PlanFrame};
use pgcem_protocol::ipc::RunId;
use pgcem_protocol::transport::{PlanMessage, Presence, TransportError, Wake, WorkerTransport};
use pgcem_protocol::wire::{PlanHeader, ResultHeader};
use pgcem_protocol::MAX_DOMAINS;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

use crate::silence::lost_in_peer_silence;
use crate::slots::Slots;
use crate::{key, parse_planner_key, worker_name, ZenohError, ZenohOptions};

/// A plan received over Zenoh (decoded into owned memory).
pub struct ZenohPlan(PlanFrame);

impl PlanMessage for ZenohPlan {
    fn header(&self) -> &PlanHeader {
        &self.0.header
    }

    fn payload(&self) -> &[f32] {
        &self.0.samples
    }
}

/// How often a wait looks at the termination flag.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// The worker side of a run over Zenoh, for one worker slot.
pub struct ZenohWorker {
    run: RunId,
    slot: usize,
    plans: Subscriber<FifoChannelHandler<Sample>>,
    /// Plans taken off the channel by [`WorkerTransport::wait`], not yet handed out.
    pending: RefCell<VecDeque<Sample>>,
    result_publisher: Publisher<'static>,
    planner: Slots,
    _planner_liveliness: Subscriber<()>,
    token: Option<LivelinessToken>,
    terminate: Option<Arc<AtomicBool>>,
    bytes: RefCell<Vec<u8>>,
    warned_bad_frame: Cell<bool>,
    /// When the last plan arrived (or the session opened).
    last_heard: Cell<Instant>,
    // Declared last: closed after every entity above is undeclared.
    session: zenoh::Session,
}

impl ZenohWorker {
    /// Opens a session with `options` and joins `run` as the worker of `slot`.
    /// With `handle_termination`, SIGINT and SIGTERM end the next (or current) wait
    /// with [`Wake::Terminate`] instead of killing the process.
    pub fn open(
        run: &RunId,
        slot: usize,
        options: &ZenohOptions,
        handle_termination: bool,
    ) -> Result<Self, ZenohError> {
        if slot >= MAX_DOMAINS {
            return Err(ZenohError::Config(format!(
                "worker slot {slot} is out of range (at most {MAX_DOMAINS})"
            )));
        }
        let terminate = if handle_termination {
            let flag = Arc::new(AtomicBool::new(false));
            for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(signal, Arc::clone(&flag))
                    .map_err(|e| ZenohError::zenoh("installing the SIGINT/SIGTERM handlers", e))?;
            }
            Some(flag)
        } else {
            None
        };
        let session = options.open()?;
        let plans = session
            .declare_subscriber(key(run, "plan"))
            .wait()
            .map_err(|e| ZenohError::zenoh("declaring the plan subscriber", e))?;
        let result_publisher = session
            .declare_publisher(key(run, &format!("result/{slot}")))
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| ZenohError::zenoh("declaring the result publisher", e))?;
        let planner = Slots::default();
        let seen = planner.clone();
        let planner_liveliness = session
            .liveliness()
            .declare_subscriber(key(run, "alive/planner/*"))
            .history(true)
            .callback(move |sample: Sample| {
                if let Some(pid) = parse_planner_key(sample.key_expr().as_str()) {
                    match sample.kind() {
                        SampleKind::Put => seen.token_put(0, pid),
                        SampleKind::Delete => seen.token_deleted(0, pid),
                    }
                }
            })
            .wait()
            .map_err(|e| ZenohError::zenoh("subscribing to the planner's liveliness", e))?;
        let token = session
            .liveliness()
            .declare_token(key(run, &format!("alive/{}/{}", worker_name(slot), std::process::id())))
            .wait()
            .map_err(|e| ZenohError::zenoh("declaring the worker's liveliness token", e))?;
        Ok(Self {
            run: run.clone(),
            slot,
            plans,
            pending: RefCell::new(VecDeque::new()),
            result_publisher,
            planner,
            _planner_liveliness: planner_liveliness,
            token: Some(token),
            terminate,
            bytes: RefCell::new(Vec::new()),
            warned_bad_frame: Cell::new(false),
            last_heard: Cell::new(Instant::now()),
            session,
        })
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    fn terminated(&self) -> bool {
        self.terminate.as_ref().is_some_and(|f| f.load(Ordering::Relaxed))
    }
}

impl WorkerTransport for ZenohWorker {
    type Plan = ZenohPlan;

    fn name(&self) -> &'static str {
        "zenoh"
    }

    fn wait(&self, timeout: Duration) -> Result<Wake, TransportError> {
        let start = Instant::now();
        loop {
            if self.terminated() {
                return Ok(Wake::Terminate);
            }
            if !self.pending.borrow().is_empty() {
                return Ok(Wake::Notified);
            }
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Ok(Wake::Timeout);
            }
            let slice = if self.terminate.is_some() { left.min(SIGNAL_POLL) } else { left };
            if let Some(sample) =
                self.plans.recv_timeout(slice).map_err(|e| ZenohError::zenoh("waiting for plans", e))?
            {
                self.last_heard.set(Instant::now());
                self.pending.borrow_mut().push_back(sample);
            }
        }
    }

    fn receive_plan(&self) -> Result<Option<ZenohPlan>, TransportError> {
        loop {
            let next = match self.pending.borrow_mut().pop_front() {
                Some(sample) => Some(sample),
                None => self.plans.try_recv().map_err(|e| ZenohError::zenoh("receiving a plan", e))?,
            };
            let Some(sample) = next else { return Ok(None) };
            self.last_heard.set(Instant::now());
            match frame::decode_plan(&sample.payload().to_bytes()) {
                Ok(plan) => return Ok(Some(ZenohPlan(plan))),
                Err(e) => {
                    if !self.warned_bad_frame.replace(true) {
                        eprintln!(
                            "pgcem-worker: ignoring an unreadable message on {}: {e}",
                            sample.key_expr()
                        );
                    }
                }
            }
        }
    }

    fn publish(
        &self,
        header: &ResultHeader,
        costs: &[f64],
        violations: &[f64],
    ) -> Result<(), TransportError> {
        let mut bytes = self.bytes.borrow_mut();
        frame::encode_result(header, costs, violations, &mut bytes);
        self.result_publisher
            .put(bytes.as_slice())
            .wait()
            .map_err(|e| ZenohError::zenoh("publishing a result", e).into())
    }

    /// As the planner's token says, except that a token that went after the planner
    /// had been silent for a while (paused, not killed) is [`Presence::Rejoining`]
    /// for [`crate::REJOIN`].
    fn planner_presence(&self) -> Result<Presence, TransportError> {
        let now = Instant::now();
        Ok(match self.planner.presence(0) {
            Presence::Dead { pid }
                if self
                    .planner
                    .lost_without_bye(0)
                    .is_some_and(|at| lost_in_peer_silence(at, self.last_heard.get(), now)) =>
            {
                Presence::Rejoining { pid }
            }
            p => p,
        })
    }
}

impl Drop for ZenohWorker {
    /// A clean exit: say `bye`, then withdraw the token (the planner reads an exit,
    /// not a death).
    fn drop(&mut self) {
        let bye = key(&self.run, &format!("bye/{}/{}", worker_name(self.slot), std::process::id()));
        let _ = self.session.put(bye, Vec::<u8>::new()).wait();
        if let Some(token) = self.token.take() {
            let _ = token.undeclare().wait();
        }
        let _ = self.session.close().wait();
    }
}
