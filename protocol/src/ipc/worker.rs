//! A worker's iceoryx2 endpoint.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::waitset::WaitSetRunResult;

use super::{
    create_listener, create_node, create_notifier, open_event_service, open_plan_service,
    open_result_service, run_presence, worker_node_name, IpcError, LastOneOut, RunId,
};
use crate::dims::MAX_DOMAINS;
use crate::transport::{PlanMessage, Presence, TransportError, Wake, WorkerTransport};
use crate::wire::{PlanHeader, ResultHeader};

/// A received plan, still in shared memory: read the header with
/// `sample.user_header()` and the controls with `sample.payload()` (zero copy).
pub type PlanSample = Sample<ipc::Service, [f32], PlanHeader>;

/// The worker side of a run for one domain.
pub struct IceoryxWorker {
    run: RunId,
    domain: usize,
    plan_subscriber: Subscriber<ipc::Service, [f32], PlanHeader>,
    plan_listener: Listener<ipc::Service>,
    result_publisher: Publisher<ipc::Service, [f64], ResultHeader>,
    result_notifier: Notifier<ipc::Service>,
    waitset: WaitSet<ipc::Service>,
    // Declared after the ports: ports are dropped before their node.
    node: Node<ipc::Service>,
    // Declared last: removes the run's files once the node is gone, if no one is left.
    _last_one_out: LastOneOut,
}

/// Initial result slice length (2 N values); grows if a batch is larger.
const INITIAL_RESULT_LEN: usize = 2 * 512;

impl IceoryxWorker {
    /// Joins (or creates) the services of `run` as the worker of `domain`.
    ///
    /// With [`SignalHandlingMode::HandleTerminationRequests`] (what the worker
    /// binary uses) iceoryx2's SIGINT/SIGTERM handlers are installed right here, so
    /// a signal that arrives while a batch is computed is seen by the next
    /// [`IceoryxWorker::wait`]; in-process tests use `Disabled`.
    pub fn open(run: &RunId, domain: usize, signals: SignalHandlingMode) -> Result<Self, IpcError> {
        if domain >= MAX_DOMAINS {
            return Err(IpcError::InvalidDomain(domain));
        }
        // Declared first: dropped last, after the node, on every error path too.
        let last_one_out = LastOneOut { run: run.clone() };
        let node = create_node(run, &worker_node_name(domain), signals)?;
        let plan = open_plan_service(&node, run)?;
        let result = open_result_service(&node, run)?;
        let plan_event = open_event_service(&node, run, "plan-event")?;
        let result_event = open_event_service(&node, run, "result-event")?;
        let plan_subscriber = plan
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the plan subscriber", e))?;
        let result_publisher = result
            .publisher_builder()
            .initial_max_slice_len(INITIAL_RESULT_LEN)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IpcError::iceoryx("creating the result publisher", e))?;
        let plan_listener = create_listener(&plan_event, "plan")?;
        let result_notifier = create_notifier(&result_event, "result")?;
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(signals)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::iceoryx("creating the worker wait set", e))?;
        let worker = Self {
            run: run.clone(),
            domain,
            plan_subscriber,
            plan_listener,
            result_publisher,
            result_notifier,
            waitset,
            node,
            _last_one_out: last_one_out,
        };
        // A zero-length wait installs the signal handlers now rather than at the first real wait.
        worker.wait(Duration::ZERO)?;
        Ok(worker)
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    pub fn domain(&self) -> usize {
        self.domain
    }

    /// Blocks until the planner sends something, `timeout` passes or a
    /// termination signal arrives. Consumes the wake-up.
    pub fn wait(&self, timeout: Duration) -> Result<Wake, IpcError> {
        let guard = self
            .waitset
            .attach_notification(&self.plan_listener)
            .map_err(|e| IpcError::iceoryx("attaching the plan listener", e))?;
        let mut notified = false;
        let mut outcome = self
            .waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    notified |= id.has_event_from(&guard);
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| IpcError::iceoryx("waiting for plans", e))?;
        if outcome == WaitSetRunResult::Interrupt {
            // Any signal cuts the wait short, e.g. the SIGCONT that resumes a stopped
            // worker. Only SIGINT and SIGTERM end the worker: a wait that returns at
            // once says whether one of them was the cause.
            outcome = self
                .waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::ZERO)
                .map_err(|e| IpcError::iceoryx("waiting for plans", e))?;
        }
        drop(guard);
        self.plan_listener.try_wait(|_| {}).map_err(|e| IpcError::iceoryx("reading plan wake-ups", e))?;
        Ok(match outcome {
            WaitSetRunResult::TerminationRequest => Wake::Terminate,
            _ if notified => Wake::Notified,
            _ => Wake::Timeout,
        })
    }

    /// The next queued plan message, if any.
    pub fn receive_plan(&self) -> Result<Option<PlanSample>, IpcError> {
        self.plan_subscriber.receive().map_err(|e| IpcError::iceoryx("receiving a plan", e))
    }

    /// Publishes a result message with payload `costs ++ violations` and wakes the planner.
    pub fn publish(&self, header: &ResultHeader, costs: &[f64], violations: &[f64]) -> Result<(), IpcError> {
        let n_costs = costs.len();
        let mut sample = self
            .result_publisher
            .loan_slice_uninit(n_costs + violations.len())
            .map_err(|e| IpcError::iceoryx("loaning a result", e))?;
        *sample.user_header_mut() = *header;
        let sample = sample.write_from_fn(|i| if i < n_costs { costs[i] } else { violations[i - n_costs] });
        sample.send().map_err(|e| IpcError::iceoryx("sending a result", e))?;
        self.result_notifier.notify().map_err(|e| IpcError::iceoryx("waking the planner", e))?;
        Ok(())
    }

    /// Whether the planner of the run is there (dead planners are cleaned up).
    pub fn planner_presence(&self) -> Result<Presence, IpcError> {
        Ok(run_presence(&self.node, 0)?.planner)
    }
}

impl PlanMessage for PlanSample {
    fn header(&self) -> &PlanHeader {
        self.user_header()
    }

    fn payload(&self) -> &[f32] {
        // the inherent method (inherent methods win over this trait method)
        Sample::<ipc::Service, [f32], PlanHeader>::payload(self)
    }
}

impl WorkerTransport for IceoryxWorker {
    type Plan = PlanSample;

    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn wait(&self, timeout: Duration) -> Result<Wake, TransportError> {
        Ok(IceoryxWorker::wait(self, timeout)?)
    }

    fn receive_plan(&self) -> Result<Option<PlanSample>, TransportError> {
        Ok(IceoryxWorker::receive_plan(self)?)
    }

    fn publish(
        &self,
        header: &ResultHeader,
        costs: &[f64],
        violations: &[f64],
    ) -> Result<(), TransportError> {
        Ok(IceoryxWorker::publish(self, header, costs, violations)?)
    }

    fn planner_presence(&self) -> Result<Presence, TransportError> {
        Ok(IceoryxWorker::planner_presence(self)?)
    }
}
