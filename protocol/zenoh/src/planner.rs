//! The planner's Zenoh endpoint.

use std::time::{Duration, Instant};

use pgcem_protocol::frame;
use pgcem_protocol::ipc::RunId;
use pgcem_protocol::transport::{PlannerTransport, Presence, TransportError};
use pgcem_protocol::wire::{PlanHeader, ResultHeader};
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

use crate::silence::OwnPauses;
use crate::slots::Slots;
use crate::{key, parse_worker_key, planner_token, ZenohError, ZenohOptions};

/// The planner side of a run over Zenoh: publishes plan frames, gathers result
/// frames, follows the workers' liveliness tokens.
pub struct ZenohPlanner {
    run: RunId,
    plan_publisher: Publisher<'static>,
    results: Subscriber<FifoChannelHandler<Sample>>,
    workers: Slots,
    _liveliness: Subscriber<()>,
    _byes: Subscriber<()>,
    _token: LivelinessToken,
    bytes: Vec<u8>,
    warned_bad_frame: bool,
    /// This planner's own pauses, which excuse the workers lost in them.
    pauses: OwnPauses,
    // Declared last: closed after every entity above is undeclared.
    _session: zenoh::Session,
}

impl ZenohPlanner {
    /// Opens a session with `options` and joins `run` as its planner.
    pub fn open(run: &RunId, options: &ZenohOptions) -> Result<Self, ZenohError> {
        let session = options.open()?;
        // Drop, not Block: a worker that stops reading (SIGSTOP, a stalled host) must
        // not stall the planner; it needs only the newest plan anyway, and a batch it
        // misses is a missed deadline, as over iceoryx2.
        let plan_publisher = session
            .declare_publisher(key(run, "plan"))
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| ZenohError::zenoh("declaring the plan publisher", e))?;
        let results = session
            .declare_subscriber(key(run, "result/*"))
            .wait()
            .map_err(|e| ZenohError::zenoh("declaring the result subscriber", e))?;
        let workers = Slots::default();
        let seen = workers.clone();
        let liveliness = session
            .liveliness()
            .declare_subscriber(key(run, "alive/*/*"))
            .history(true)
            .callback(move |sample: Sample| {
                if let Some((slot, pid)) = parse_worker_key(sample.key_expr().as_str()) {
                    match sample.kind() {
                        SampleKind::Put => seen.token_put(slot, pid),
                        SampleKind::Delete => seen.token_deleted(slot, pid),
                    }
                }
            })
            .wait()
            .map_err(|e| ZenohError::zenoh("subscribing to the workers' liveliness", e))?;
        let said_bye = workers.clone();
        let byes = session
            .declare_subscriber(key(run, "bye/*/*"))
            .callback(move |sample: Sample| {
                if let Some((slot, pid)) = parse_worker_key(sample.key_expr().as_str()) {
                    said_bye.bye(slot, pid);
                }
            })
            .wait()
            .map_err(|e| ZenohError::zenoh("subscribing to the workers' exits", e))?;
        let token = planner_token(&session, run)?;
        Ok(Self {
            run: run.clone(),
            plan_publisher,
            results,
            workers,
            _liveliness: liveliness,
            _byes: byes,
            _token: token,
            bytes: Vec::new(),
            warned_bad_frame: false,
            pauses: OwnPauses::new(Instant::now()),
            _session: session,
        })
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    fn deliver(&mut self, sample: &Sample, on_result: &mut dyn FnMut(&ResultHeader, &[f64])) -> bool {
        let bytes = sample.payload().to_bytes();
        match frame::decode_result(&bytes) {
            Ok(result) => {
                on_result(&result.header, &result.values);
                true
            }
            Err(e) => {
                if !self.warned_bad_frame {
                    eprintln!("pgcem: ignoring an unreadable message on {}: {e}", sample.key_expr());
                    self.warned_bad_frame = true;
                }
                false
            }
        }
    }

    fn drain(&mut self, on_result: &mut dyn FnMut(&ResultHeader, &[f64])) -> Result<usize, TransportError> {
        let mut delivered = 0;
        while let Some(sample) =
            self.results.try_recv().map_err(|e| ZenohError::zenoh("receiving a result", e))?
        {
            delivered += self.deliver(&sample, on_result) as usize;
        }
        Ok(delivered)
    }
}

impl PlannerTransport for ZenohPlanner {
    fn name(&self) -> &'static str {
        "zenoh"
    }

    fn publish(&mut self, header: &PlanHeader, samples: &[f32]) -> Result<(), TransportError> {
        self.pauses.touch(Instant::now(), None);
        frame::encode_plan(header, samples, &mut self.bytes);
        self.plan_publisher
            .put(self.bytes.as_slice())
            .wait()
            .map_err(|e| ZenohError::zenoh("publishing a plan", e).into())
    }

    fn wait_and_drain(
        &mut self,
        timeout: Duration,
        on_result: &mut dyn FnMut(&ResultHeader, &[f64]),
    ) -> Result<usize, TransportError> {
        let start = Instant::now();
        self.pauses.touch(start, None);
        let delivered = self.drain(on_result)?;
        if delivered > 0 {
            return Ok(delivered);
        }
        let received =
            self.results.recv_timeout(timeout).map_err(|e| ZenohError::zenoh("waiting for results", e))?;
        self.pauses.touch(Instant::now(), start.checked_add(timeout));
        match received {
            Some(sample) => {
                let first = self.deliver(&sample, on_result) as usize;
                Ok(first + self.drain(on_result)?)
            }
            None => Ok(0),
        }
    }

    /// As the tokens say, except that a worker whose token went in this planner's
    /// own pause is [`Presence::Rejoining`] for [`crate::REJOIN`].
    fn presence(&mut self, slots: usize) -> Result<Vec<Presence>, TransportError> {
        let now = Instant::now();
        self.pauses.touch(now, None);
        Ok((0..slots)
            .map(|s| match self.workers.presence(s) {
                Presence::Dead { pid }
                    if self.workers.lost_without_bye(s).is_some_and(|at| self.pauses.excuses(at, now)) =>
                {
                    Presence::Rejoining { pid }
                }
                p => p,
            })
            .collect())
    }

    fn rejoined_since(&self, slot: usize, t: Instant) -> bool {
        self.workers.joined_after(slot, t)
    }
}
