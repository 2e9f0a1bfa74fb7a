//! The planner's iceoryx2 endpoint.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::{
    create_listener, create_node, create_notifier, open_event_service, open_plan_service,
    open_result_service, run_presence, IpcError, LastOneOut, RunId, PLANNER_NODE,
};
use crate::transport::{PlannerTransport, Presence, TransportError};
use crate::wire::{PlanHeader, ResultHeader};

/// The planner side of a run: publishes plans, wakes the workers, gathers results.
///
/// The node is built with [`SignalHandlingMode::Disabled`]: signals stay the
/// business of the planner binary.
pub struct IceoryxPlanner {
    run: RunId,
    plan_publisher: Publisher<ipc::Service, [f32], PlanHeader>,
    plan_notifier: Notifier<ipc::Service>,
    result_subscriber: Subscriber<ipc::Service, [f64], ResultHeader>,
    result_listener: Listener<ipc::Service>,
    waitset: WaitSet<ipc::Service>,
    // Declared after the ports: ports are dropped before their node.
    node: Node<ipc::Service>,
    // Declared last: removes the run's files once the node is gone, if no one is left.
    _last_one_out: LastOneOut,
}

impl IceoryxPlanner {
    /// Joins (or creates) the services of `run` as its planner.
    /// `initial_max_samples_len` is the expected N x T x action length of a batch; the
    /// shared-memory pool is sized for it and grows (power of two) if a batch is larger.
    pub fn open(run: &RunId, initial_max_samples_len: usize) -> Result<Self, IpcError> {
        // Declared first: dropped last, after the node, on every error path too.
        let last_one_out = LastOneOut { run: run.clone() };
        let node = create_node(run, PLANNER_NODE, SignalHandlingMode::Disabled)?;
        let plan = open_plan_service(&node, run)?;
        let result = open_result_service(&node, run)?;
        let plan_event = open_event_service(&node, run, "plan-event")?;
        let result_event = open_event_service(&node, run, "result-event")?;
        let plan_publisher = plan
            .publisher_builder()
            .initial_max_slice_len(initial_max_samples_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IpcError::iceoryx("creating the plan publisher", e))?;
        let result_subscriber = result
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("creating the result subscriber", e))?;
        let plan_notifier = create_notifier(&plan_event, "plan")?;
        let result_listener = create_listener(&result_event, "result")?;
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::iceoryx("creating the planner wait set", e))?;
        Ok(Self {
            run: run.clone(),
            plan_publisher,
            plan_notifier,
            result_subscriber,
            result_listener,
            waitset,
            node,
            _last_one_out: last_one_out,
        })
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    fn send(&self, header: &PlanHeader, samples: &[f32]) -> Result<(), IpcError> {
        let mut sample = self
            .plan_publisher
            .loan_slice_uninit(samples.len())
            .map_err(|e| IpcError::iceoryx(format!("loaning a plan of {} floats", samples.len()), e))?;
        *sample.user_header_mut() = *header;
        let sample = sample.write_from_slice(samples);
        sample.send().map_err(|e| IpcError::iceoryx("sending a plan", e))?;
        self.plan_notifier.notify().map_err(|e| IpcError::iceoryx("waking the workers", e))?;
        Ok(())
    }

    fn drain(&self, on_result: &mut dyn FnMut(&ResultHeader, &[f64])) -> Result<usize, IpcError> {
        // Consume the wake-ups first: a result sent after this point either shows
        // up in the loop below or leaves its wake-up pending for the next wait.
        self.result_listener.try_wait(|_| {}).map_err(|e| IpcError::iceoryx("reading result wake-ups", e))?;
        let mut delivered = 0;
        while let Some(sample) =
            self.result_subscriber.receive().map_err(|e| IpcError::iceoryx("receiving a result", e))?
        {
            on_result(sample.user_header(), sample.payload());
            delivered += 1;
        }
        Ok(delivered)
    }

    fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        let _guard = self
            .waitset
            .attach_notification(&self.result_listener)
            .map_err(|e| IpcError::iceoryx("attaching the result listener", e))?;
        // Timeouts and interrupts both just end the wait; the caller re-checks its deadline.
        self.waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout)
            .map_err(|e| IpcError::iceoryx("waiting for results", e))?;
        Ok(())
    }
}

impl PlannerTransport for IceoryxPlanner {
    fn name(&self) -> &'static str {
        "iceoryx2"
    }

    fn publish(&mut self, header: &PlanHeader, samples: &[f32]) -> Result<(), TransportError> {
        Ok(self.send(header, samples)?)
    }

    fn wait_and_drain(
        &mut self,
        timeout: Duration,
        on_result: &mut dyn FnMut(&ResultHeader, &[f64]),
    ) -> Result<usize, TransportError> {
        let delivered = self.drain(on_result)?;
        if delivered > 0 {
            return Ok(delivered);
        }
        self.wait(timeout)?;
        Ok(self.drain(on_result)?)
    }

    fn presence(&mut self, domains: usize) -> Result<Vec<Presence>, TransportError> {
        Ok(run_presence(&self.node, domains)?.workers)
    }
}
