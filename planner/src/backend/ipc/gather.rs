//! Transport-independent planner logic of the distributed backend: the ready
//! handshake, one batch out and D results back within a deadline, stale results
//! dropped, lost workers detected and handled by the configured policy.
//!
//! With sample sharding (`W = shards_per_domain > 1`) each domain has W workers,
//! worker slot `d * W + k` rolling out the contiguous samples
//! `shard_range(N, W, k)`; the planner stitches the W answers back in sample order,
//! so the domain's J and C are the unsharded ones. A domain with a lost shard is a
//! lost domain.

use std::time::{Duration, Instant};

use pgcem_protocol::shard_range;
use pgcem_protocol::transport::{PlannerTransport, Presence, TransportError};
use pgcem_protocol::wire::{
    check_engine, check_version, split_result_payload, BatchTag, FailureCode, PlanHeader, PlanKind,
    ResultHeader, ResultKind, RunDescription,
};

use super::timing::IpcTiming;
use crate::backend::{BackendError, Batch, BatchResult, DomainResult, RolloutBackend};
use crate::config::WorkerLossPolicy;

/// A wait that returns this much later than asked means the planner itself was
/// paused (SIGSTOP, a debugger, a swapping host), not that its workers were slow.
const OWN_PAUSE: Duration = Duration::from_secs(1);

/// How often the handshake repeats its `Hello` (workers may still be starting).
const HELLO_PERIOD: Duration = Duration::from_millis(100);

/// Settings of [`DistributedBackend`] (see `IpcOptions` for their meaning).
#[derive(Clone, Debug)]
pub struct GatherOptions {
    pub deadline: Duration,
    pub liveness_poll: Duration,
    pub on_worker_loss: WorkerLossPolicy,
    /// The run the workers must serve: sent in the `Hello`; its model hash and prior
    /// checksum also with every batch.
    pub run: RunDescription,
}

/// What the planner knows about the worker of one domain.
#[derive(Clone, Debug)]
struct WorkerSlot {
    pid: u32,
    /// `Some(reason)` once the worker is gone for good.
    gone: Option<String>,
}

/// A [`RolloutBackend`] whose D domains are evaluated by D workers behind a
/// [`PlannerTransport`].
pub struct DistributedBackend<T: PlannerTransport> {
    transport: T,
    run_id: String,
    /// This planner's random run nonce: sent with every plan, required on every result.
    run_nonce: u64,
    /// Results of another planner's workers dropped so far (a shared run id).
    strays: u64,
    options: GatherOptions,
    /// W: workers per domain.
    shards: usize,
    /// Index = worker slot `domain * W + shard`.
    workers: Vec<WorkerSlot>,
    next_batch_id: u64,
    timing: IpcTiming,
}

fn transport_error(e: TransportError) -> BackendError {
    match e {
        TransportError::Incompatible(m) => BackendError::Protocol(m),
        TransportError::Failed(m) => BackendError::Other(m),
    }
}

impl<T: PlannerTransport> DistributedBackend<T> {
    /// Waits until the workers of all `domains` answered a `Hello` (repeated every
    /// 100 ms), at most `ready_timeout`. `check_children` is called between
    /// attempts so a caller that spawned the workers can report one that exited.
    pub fn connect(
        mut transport: T,
        run_id: &str,
        domains: usize,
        options: GatherOptions,
        ready_timeout: Duration,
        mut check_children: impl FnMut() -> Result<(), BackendError>,
    ) -> Result<Self, BackendError> {
        let shards = options.run.shards_per_domain.max(1) as usize;
        if domains == 0 || domains * shards > pgcem_protocol::MAX_DOMAINS {
            return Err(BackendError::Other(format!(
                "{domains} domains x {shards} workers per domain requested; the {} backend supports at \
                 most {} workers",
                transport.name(),
                pgcem_protocol::MAX_DOMAINS
            )));
        }
        let start = Instant::now();
        let mut pids: Vec<Option<u32>> = vec![None; domains * shards];
        // Workers refuse a planner of another engine, and the planner refuses them.
        let engine = pgcem_worker::engine();
        // Never 0: a worker's answers to no plan carry 0.
        let run_nonce = rand::random::<u64>() | 1;
        let hello = PlanHeader::hello(run_id, run_nonce, &engine, &options.run)
            .map_err(|e| BackendError::Other(e.to_string()))?;
        let (mut strays, mut new_strays) = (0u64, 0u64);
        while pids.iter().any(Option::is_none) {
            if start.elapsed() > ready_timeout {
                let missing: Vec<usize> =
                    (0..domains).filter(|&d| (0..shards).any(|k| pids[d * shards + k].is_none())).collect();
                return Err(BackendError::Other(format!(
                    "the workers of domains {missing:?} did not become ready within {:.1} s (run id {run_id}); \
                     start them with `pgcem-worker --run-id {run_id} --domain <d> ...` (or use deploy/supervise.sh)",
                    ready_timeout.as_secs_f64()
                )));
            }
            transport.publish(&hello, &[]).map_err(transport_error)?;
            let round = Instant::now();
            let mut failure: Option<BackendError> = None;
            while round.elapsed() < HELLO_PERIOD && failure.is_none() {
                let left = HELLO_PERIOD.saturating_sub(round.elapsed());
                transport
                    .wait_and_drain(left, &mut |h, _| {
                        if failure.is_none() {
                            failure = accept_ready(
                                h,
                                &mut pids,
                                shards,
                                &options.run,
                                &engine,
                                run_nonce,
                                &mut new_strays,
                            )
                            .err();
                        }
                    })
                    .map_err(transport_error)?;
                warn_strays(run_id, &mut strays, std::mem::take(&mut new_strays));
            }
            if let Some(e) = failure {
                return Err(e);
            }
            check_children()?;
        }
        let workers = pids.into_iter().map(|pid| WorkerSlot { pid: pid.unwrap_or(0), gone: None }).collect();
        tracing::info!(run_id, domains, transport = transport.name(), "all workers are ready");
        Ok(Self {
            transport,
            run_id: run_id.to_owned(),
            run_nonce,
            strays,
            options,
            shards,
            workers,
            next_batch_id: 1,
            timing: IpcTiming::default(),
        })
    }

    /// Number of domains this backend was set up for.
    pub fn domains(&self) -> usize {
        self.workers.len() / self.shards
    }

    /// Process ids of the workers, index = worker slot `domain * W + shard` (= domain without sharding).
    pub fn worker_pids(&self) -> Vec<u32> {
        self.workers.iter().map(|w| w.pid).collect()
    }

    /// The worker slots of `domain`.
    fn slots(&self, domain: usize) -> std::ops::Range<usize> {
        domain * self.shards..(domain + 1) * self.shards
    }

    /// Domains with a worker gone for good.
    pub fn lost_domains(&self) -> Vec<usize> {
        (0..self.domains()).filter(|&d| self.lost_reason(d).is_some()).collect()
    }

    /// Why a worker of `domain` is gone for good (`None` while none is), e.g.
    /// "worker process 101 died" when the liveness poll found it dead.
    pub fn lost_reason(&self, domain: usize) -> Option<&str> {
        self.workers.get(self.slots(domain))?.iter().find_map(|w| w.gone.as_deref())
    }

    /// Accumulated timing, for the IPC-overhead report.
    pub fn timing(&self) -> &IpcTiming {
        &self.timing
    }

    pub fn reset_timing(&mut self) {
        self.timing = IpcTiming::default();
    }

    /// Tells every worker to exit (best effort).
    pub fn shutdown(&mut self) {
        let bye = PlanHeader::control(PlanKind::Shutdown, &self.run_id, self.run_nonce);
        if let Err(e) = self.transport.publish(&bye, &[]) {
            tracing::warn!("could not send shutdown to the workers: {e}");
        }
    }

    /// Marks the pending worker slots whose worker is dead or absent as gone
    /// (a worker rejoining after the planner's own pause is not). Returns whether a
    /// pending worker joined again after `sent_at`, so that it may have missed the batch.
    fn check_presence(&mut self, gathering: &mut Gathering, sent_at: Instant) -> Result<bool, BackendError> {
        let presence = self.transport.presence(self.workers.len()).map_err(transport_error)?;
        let mut back = false;
        for (slot, p) in presence.iter().enumerate() {
            if !gathering.pending[slot] {
                continue;
            }
            let reason = match *p {
                Presence::Alive { .. } => {
                    back |= self.transport.rejoined_since(slot, sent_at);
                    continue;
                }
                Presence::Rejoining { .. } => continue,
                Presence::Dead { pid } => format!("worker process {pid} died"),
                Presence::Absent => format!("worker process {} exited", self.workers[slot].pid),
            };
            gathering.pending[slot] = false;
            self.workers[slot].gone = Some(reason.clone());
            gathering.lost_now.push((slot, reason));
        }
        Ok(back)
    }

    fn evaluate_batch(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        let domains = self.domains();
        if batch.domains.len() != domains {
            return Err(BackendError::Other(format!(
                "the batch has {} domains, but the {} backend runs {domains} workers",
                batch.domains.len(),
                self.transport.name()
            )));
        }
        let batch_id = self.next_batch_id;
        self.next_batch_id += 1;
        let tag = BatchTag {
            batch_id,
            policy_checksum: self.options.run.policy_checksum,
            scene_hash: self.options.run.scene_hash,
            shards_per_domain: self.shards as u32,
            run_nonce: self.run_nonce,
        };
        let header =
            PlanHeader::batch(&self.run_id, batch, tag).map_err(|e| BackendError::Protocol(e.to_string()))?;
        let mut gathering = Gathering::new(&header, &self.workers, self.shards);
        let start = Instant::now();
        self.transport.publish(&header, batch.samples).map_err(transport_error)?;
        let mut sent_at = start;

        let mut deadline = start + self.options.deadline;
        let mut next_presence_check = start + self.options.liveness_poll;
        while gathering.pending.iter().any(|&p| p) {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            if now >= next_presence_check {
                if self.check_presence(&mut gathering, sent_at)? {
                    tracing::info!(
                        batch_id,
                        "a worker is back after the planner's pause; sending the batch again"
                    );
                    sent_at = Instant::now();
                    self.transport.publish(&header, batch.samples).map_err(transport_error)?;
                }
                next_presence_check = now + self.options.liveness_poll;
                continue;
            }
            let timeout = deadline.min(next_presence_check) - now;
            self.transport
                .wait_and_drain(timeout, &mut |h, p| gathering.accept(h, p))
                .map_err(transport_error)?;
            // This process's own pause (SIGSTOP, a debugger) is not the workers' delay.
            let overshoot = Instant::now().saturating_duration_since(now + timeout);
            if overshoot > OWN_PAUSE {
                tracing::info!(
                    batch_id,
                    "the planner was paused for {:.1} s; the pause does not count against the workers' deadline",
                    overshoot.as_secs_f64()
                );
                deadline += overshoot;
                next_presence_check = Instant::now();
            }
            if gathering.strays > 0 {
                warn_strays(&self.run_id, &mut self.strays, std::mem::take(&mut gathering.strays));
            }
            if let Some(e) = gathering.error.take() {
                return Err(e);
            }
        }
        if gathering.pending.iter().any(|&p| p) {
            // Dead or exited workers are gone for good; live ones only missed this batch.
            self.check_presence(&mut gathering, sent_at)?;
            for slot in 0..self.workers.len() {
                if gathering.pending[slot] {
                    gathering.pending[slot] = false;
                    let reason = format!(
                        "worker process {} missed the deadline of {:.3} s",
                        self.workers[slot].pid,
                        self.options.deadline.as_secs_f64()
                    );
                    gathering.lost_now.push((slot, reason));
                }
            }
        }
        let wall_s = start.elapsed().as_secs_f64();
        self.finish(batch, gathering, wall_s)
    }

    fn finish(
        &mut self,
        batch: &Batch<'_>,
        gathering: Gathering,
        wall_s: f64,
    ) -> Result<BatchResult, BackendError> {
        let Gathering { results, lost_now, .. } = gathering;
        let shards = self.shards;
        let mut per_domain: Vec<Option<DomainResult>> = Vec::with_capacity(self.domains());
        let mut results = results.into_iter();
        for _ in 0..self.domains() {
            let parts: Vec<Option<DomainResult>> = results.by_ref().take(shards).collect();
            per_domain.push(parts.into_iter().collect::<Option<Vec<_>>>().map(stitch));
        }
        let lost: Vec<usize> = (0..per_domain.len()).filter(|&d| per_domain[d].is_none()).collect();
        if let (WorkerLossPolicy::Stop, Some(&domain)) = (self.options.on_worker_loss, lost.first()) {
            let reason = lost_now
                .iter()
                .find(|(slot, _)| slot / shards == domain)
                .map(|(_, r)| r.clone())
                .or_else(|| self.lost_reason(domain).map(str::to_owned))
                .unwrap_or_else(|| "no result".into());
            return Err(BackendError::WorkerLost { domain, reason });
        }
        for (slot, reason) in &lost_now {
            tracing::warn!(
                domain = slot / shards,
                shard = slot % shards,
                step = batch.step,
                iteration = batch.iteration,
                "{reason}; continuing with the surviving domains"
            );
        }
        let domains: Vec<DomainResult> = per_domain.into_iter().flatten().collect();
        if domains.is_empty() {
            return Err(BackendError::AllDomainsLost { step: batch.step, iteration: batch.iteration });
        }
        let max_compute_s = domains.iter().map(|r| r.compute_s).fold(0.0, f64::max);
        self.timing.record(wall_s, max_compute_s);
        Ok(BatchResult { domains, lost })
    }
}

/// One domain's result from the results of its shards, in shard order: J and C
/// concatenated (the shards are contiguous, so in sample order), divergences
/// summed, the slowest shard's compute time, the first shard's worker.
fn stitch(shards: Vec<DomainResult>) -> DomainResult {
    let mut whole =
        DomainResult { domain: shards[0].domain, worker_pid: shards[0].worker_pid, ..Default::default() };
    for part in shards {
        whole.costs.extend(part.costs);
        whole.violations.extend(part.violations);
        whole.diverged += part.diverged;
        whole.compute_s = whole.compute_s.max(part.compute_s);
    }
    whole
}

/// Counts results dropped for a foreign nonce; warns at the first one.
fn warn_strays(run_id: &str, total: &mut u64, new: u64) {
    if *total == 0 && new > 0 {
        tracing::warn!(
            "dropping messages of another run's workers on run id {run_id}: two runs share this run id"
        );
    }
    *total += new;
}

/// Records one `Ready` of the handshake; answers to another planner's `Hello`
/// (another run nonce) are counted in `strays` and dropped.
fn accept_ready(
    h: &ResultHeader,
    pids: &mut [Option<u32>],
    shards: usize,
    run: &RunDescription,
    engine: &str,
    run_nonce: u64,
    strays: &mut u64,
) -> Result<(), BackendError> {
    let peer = format!("worker of domain {} (pid {})", h.domain, h.worker_pid);
    check_version(h.version, "planner", &peer).map_err(|e| BackendError::Protocol(e.to_string()))?;
    if h.run_nonce != run_nonce {
        *strays += 1;
        return Ok(());
    }
    match h.result_kind() {
        Ok(ResultKind::Ready) => {
            check_engine(engine, h.engine(), "planner", &peer)
                .map_err(|e| BackendError::Protocol(e.to_string()))?;
            let (d, k) = (h.domain as usize, h.shard as usize);
            let domains = pids.len() / shards;
            let Some(slot) = pids.get_mut(d * shards + k).filter(|_| k < shards) else {
                tracing::warn!(
                    "ignoring {peer} (shard {k}): the run has {domains} domains x {shards} shards"
                );
                return Ok(());
            };
            let ours = run.policy_checksum;
            if ours != 0 && h.policy_checksum != 0 && h.policy_checksum != ours {
                return Err(BackendError::Protocol(format!(
                    "{peer} loaded another policy (checksum {:#x}, the planner's is {ours:#x})",
                    h.policy_checksum
                )));
            }
            if h.scene_hash != run.scene_hash {
                return Err(BackendError::Protocol(format!(
                    "{peer} compiled another model (hash {:016x}, the planner's {:016x} for object {})",
                    h.scene_hash, run.scene_hash, run.object
                )));
            }
            *slot = Some(h.worker_pid);
            Ok(())
        }
        Ok(ResultKind::Failure) => {
            Err(BackendError::Protocol(format!("{peer} refused the run: {}", h.message())))
        }
        Ok(ResultKind::Result) => Ok(()),
        Err(e) => Err(BackendError::Protocol(format!("{peer}: {e}"))),
    }
}

/// The state of one batch while its results come in.
struct Gathering {
    run_nonce: u64,
    /// Messages dropped because they carry another planner's run nonce.
    strays: u64,
    batch_id: u64,
    step: u64,
    iteration: u32,
    n_samples: usize,
    /// W: workers per domain.
    shards: usize,
    /// Worker slots still expected.
    pending: Vec<bool>,
    /// Per worker slot: its shard's result.
    results: Vec<Option<DomainResult>>,
    /// Worker slots lost during this batch, with the reason.
    lost_now: Vec<(usize, String)>,
    /// First error found in a message; ends the batch.
    error: Option<BackendError>,
}

impl Gathering {
    fn new(header: &PlanHeader, workers: &[WorkerSlot], shards: usize) -> Self {
        Self {
            run_nonce: header.run_nonce,
            strays: 0,
            batch_id: header.batch_id,
            step: header.step,
            iteration: header.iteration,
            n_samples: header.n_samples as usize,
            shards,
            pending: workers.iter().map(|w| w.gone.is_none()).collect(),
            results: vec![None; workers.len()],
            lost_now: Vec::new(),
            error: None,
        }
    }

    fn accept(&mut self, h: &ResultHeader, payload: &[f64]) {
        if self.error.is_none() {
            self.error = self.try_accept(h, payload).err();
        }
    }

    fn try_accept(&mut self, h: &ResultHeader, payload: &[f64]) -> Result<(), BackendError> {
        let peer = format!("worker of domain {} (pid {})", h.domain, h.worker_pid);
        check_version(h.version, "planner", &peer).map_err(|e| BackendError::Protocol(e.to_string()))?;
        if h.run_nonce != self.run_nonce {
            self.strays += 1;
            return Ok(());
        }
        let current = h.batch_id == self.batch_id && h.step == self.step && h.iteration == self.iteration;
        match h.result_kind() {
            Ok(ResultKind::Ready) => Ok(()), // late answer to a handshake Hello
            Ok(_) if !current => {
                tracing::debug!(
                    "dropping a stale message of {peer} for step {}/{} (batch {}); now at {}/{}",
                    h.step,
                    h.iteration,
                    h.batch_id,
                    self.step,
                    self.iteration
                );
                Ok(())
            }
            Ok(ResultKind::Failure) => {
                let text =
                    format!("{peer} could not evaluate step {}/{}: {}", h.step, h.iteration, h.message());
                Err(match h.failure_kind() {
                    Some(FailureCode::Compute) => BackendError::Other(text),
                    _ => BackendError::Protocol(text),
                })
            }
            Ok(ResultKind::Result) => {
                let (d, k) = (h.domain as usize, h.shard as usize);
                let slot = d * self.shards + k;
                if k >= self.shards || !self.pending.get(slot).copied().unwrap_or(false) {
                    tracing::debug!("dropping an unexpected result of {peer} (shard {k})");
                    return Ok(());
                }
                let expected = shard_range(self.n_samples, self.shards, k).len();
                if h.n_samples as usize != expected {
                    return Err(BackendError::Protocol(format!(
                        "{peer} answered {} samples, its shard {k} of the batch has {expected}",
                        h.n_samples
                    )));
                }
                let (costs, violations) = split_result_payload(payload, expected)
                    .map_err(|e| BackendError::Protocol(format!("{peer}: {e}")))?;
                self.results[slot] = Some(DomainResult {
                    domain: d,
                    costs: costs.to_vec(),
                    violations: violations.to_vec(),
                    diverged: h.diverged,
                    compute_s: h.compute_s,
                    worker_pid: h.worker_pid,
                });
                self.pending[slot] = false;
                Ok(())
            }
            Err(e) => Err(BackendError::Protocol(format!("{peer}: {e}"))),
        }
    }
}

impl<T: PlannerTransport> RolloutBackend for DistributedBackend<T> {
    fn name(&self) -> &'static str {
        self.transport.name()
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        self.evaluate_batch(batch)
    }

    /// One worker process per domain.
    fn concurrent_domains(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    //! The gathering logic against a scripted in-memory transport.
    use std::collections::VecDeque;

    use super::*;
    use pgcem_protocol::wire::WorkerIdentity;
    use pgcem_protocol::{DomainParams, TaskParams};

    type Reply = Box<dyn FnMut(&PlanHeader) -> Vec<(ResultHeader, Vec<f64>)>>;

    /// Answers every published plan with what `reply` returns; fixed presence.
    struct Scripted {
        reply: Reply,
        queue: VecDeque<(ResultHeader, Vec<f64>)>,
        presence: Vec<Presence>,
    }

    impl PlannerTransport for Scripted {
        fn name(&self) -> &'static str {
            "scripted"
        }
        fn publish(&mut self, header: &PlanHeader, _samples: &[f32]) -> Result<(), TransportError> {
            let replies = (self.reply)(header);
            self.queue.extend(replies);
            Ok(())
        }
        fn wait_and_drain(
            &mut self,
            timeout: Duration,
            on_result: &mut dyn FnMut(&ResultHeader, &[f64]),
        ) -> Result<usize, TransportError> {
            if self.queue.is_empty() {
                std::thread::sleep(timeout.min(Duration::from_millis(5)));
            }
            let n = self.queue.len();
            while let Some((h, p)) = self.queue.pop_front() {
                on_result(&h, &p);
            }
            Ok(n)
        }
        fn presence(&mut self, domains: usize) -> Result<Vec<Presence>, TransportError> {
            Ok(self.presence.iter().copied().take(domains).collect())
        }
    }

    fn who(domain: u32) -> WorkerIdentity {
        WorkerIdentity {
            domain,
            shard: 0,
            pid: 100 + domain,
            state_len: 2,
            scene_hash: 5,
            policy_checksum: 9,
        }
    }

    /// The Ready of domain `domain`'s worker to `hello`, on this build's engine.
    fn ready(domain: u32, hello: &PlanHeader) -> ResultHeader {
        ResultHeader::ready(&who(domain), hello).with_engine(&pgcem_worker::engine())
    }

    /// Ready to Hello; to a batch, the worker of domain d answers J_i = d + i, C_i = 0.
    fn honest(domains: u32) -> Reply {
        Box::new(move |h: &PlanHeader| {
            (0..domains)
                .map(|d| match h.plan_kind() {
                    Ok(PlanKind::Hello) => (ready(d, h), vec![]),
                    _ => {
                        let n = h.n_samples as usize;
                        let mut payload: Vec<f64> = (0..n).map(|i| f64::from(d) + i as f64).collect();
                        payload.extend(std::iter::repeat_n(0.0, n));
                        (ResultHeader::result(&who(d), h, n, 0, 0.001), payload)
                    }
                })
                .collect()
        })
    }

    fn options(on_worker_loss: WorkerLossPolicy, policy_checksum: u64) -> GatherOptions {
        GatherOptions {
            deadline: Duration::from_millis(200),
            liveness_poll: Duration::from_millis(20),
            on_worker_loss,
            run: RunDescription {
                task: "push".into(),
                object: "prism".into(),
                scene_hash: 5,
                policy_path: String::new(),
                policy_checksum,
                shards_per_domain: 1,
                ..RunDescription::default()
            },
        }
    }

    fn connect(
        reply: Reply,
        domains: usize,
        opts: GatherOptions,
    ) -> Result<DistributedBackend<Scripted>, BackendError> {
        let presence = (0..domains).map(|d| Presence::Alive { pid: 100 + d as u32 }).collect();
        let transport = Scripted { reply, queue: VecDeque::new(), presence };
        DistributedBackend::connect(transport, "t", domains, opts, Duration::from_secs(1), || Ok(()))
    }

    fn evaluate(backend: &mut DistributedBackend<Scripted>, n: usize) -> Result<BatchResult, BackendError> {
        let x0 = [0.0, 1.0];
        let samples = vec![0.0f32; n * 7];
        let domains = vec![DomainParams::new(&[1.0, 1.0]).unwrap(); backend.domains()];
        let batch = Batch {
            step: 3,
            iteration: 1,
            x0: &x0,
            samples: &samples,
            n_samples: n,
            horizon: 1,
            action_dim: 7,
            residual: false,
            domains: &domains,
            task_params: TaskParams::new(1, &[1.0; 9]).unwrap(),
            kl_weight: 0.0,
            value_weight: 0.0,
            value_adds: false,
        };
        backend.evaluate(&batch)
    }

    /// Workers of `domains` domains x `shards` shards: shard k of domain d answers, for
    /// its samples i (global index), J_i = 10 d + i and C_i = i / 100; slot `silent`
    /// never answers a batch.
    fn sharded(domains: u32, shards: u32, silent: Option<u32>) -> Reply {
        Box::new(move |h: &PlanHeader| {
            let mut out = Vec::new();
            for slot in 0..domains * shards {
                let (d, k) = (slot / shards, slot % shards);
                let who = WorkerIdentity { shard: k, pid: 100 + slot, ..who(d) };
                match h.plan_kind() {
                    Ok(PlanKind::Hello) => {
                        out.push((ResultHeader::ready(&who, h).with_engine(&pgcem_worker::engine()), vec![]))
                    }
                    _ if silent == Some(slot) => {}
                    _ => {
                        let range = shard_range(h.n_samples as usize, h.shards() as usize, k as usize);
                        let mut payload: Vec<f64> =
                            range.clone().map(|i| f64::from(10 * d) + i as f64).collect();
                        payload.extend(range.clone().map(|i| i as f64 / 100.0));
                        // The shards answer in reverse order: stitching must not depend on it.
                        out.insert(0, (ResultHeader::result(&who, h, range.len(), 0, 0.001), payload));
                    }
                }
            }
            out
        })
    }

    #[test]
    fn the_shards_of_a_domain_are_stitched_back_in_sample_order() {
        let mut opts = options(WorkerLossPolicy::Stop, 0);
        opts.run.shards_per_domain = 3;
        let presence = (0..6).map(|s| Presence::Alive { pid: 100 + s }).collect();
        let transport = Scripted { reply: sharded(2, 3, None), queue: VecDeque::new(), presence };
        let mut backend =
            DistributedBackend::connect(transport, "t", 2, opts.clone(), Duration::from_secs(1), || Ok(()))
                .unwrap();
        assert_eq!((backend.domains(), backend.worker_pids().len()), (2, 6));
        let r = evaluate(&mut backend, 7).unwrap();
        assert_eq!(r.domains[0].costs, (0..7).map(|i| i as f64).collect::<Vec<_>>());
        assert_eq!(r.domains[1].costs, (0..7).map(|i| 10.0 + i as f64).collect::<Vec<_>>());
        assert_eq!(r.domains[1].violations, (0..7).map(|i| i as f64 / 100.0).collect::<Vec<_>>());
        assert_eq!(r.domains[1].worker_pid, 103, "the first shard's worker names the domain");
        // A silent shard (slot 4: domain 1, shard 1) loses its whole domain.
        opts.on_worker_loss = WorkerLossPolicy::Continue;
        let presence = (0..6).map(|s| Presence::Alive { pid: 100 + s }).collect();
        let transport = Scripted { reply: sharded(2, 3, Some(4)), queue: VecDeque::new(), presence };
        let mut backend =
            DistributedBackend::connect(transport, "t", 2, opts, Duration::from_secs(1), || Ok(())).unwrap();
        let r = evaluate(&mut backend, 7).unwrap();
        assert_eq!(r.lost, vec![1]);
        assert_eq!(r.domains.len(), 1);
        assert_eq!(r.domains[0].costs.len(), 7);
    }

    #[test]
    fn results_are_gathered_per_domain_and_stale_ones_dropped() {
        let mut inner = honest(2);
        let reply: Reply = Box::new(move |h: &PlanHeader| {
            let mut out = inner(h);
            if h.plan_kind() == Ok(PlanKind::Batch) {
                // a stale answer (previous batch id) with absurd values arrives first
                let stale = PlanHeader { batch_id: h.batch_id - 1, ..*h };
                out.insert(
                    0,
                    (
                        ResultHeader::result(&who(1), &stale, h.n_samples as usize, 0, 0.0),
                        vec![-1.0; 2 * h.n_samples as usize],
                    ),
                );
            }
            out
        });
        let mut backend = connect(reply, 2, options(WorkerLossPolicy::Stop, 0)).unwrap();
        assert_eq!(backend.worker_pids(), vec![100, 101]);
        let r = evaluate(&mut backend, 3).unwrap();
        assert_eq!(r.domains[0].costs, vec![0.0, 1.0, 2.0]);
        assert_eq!(r.domains[1].costs, vec![1.0, 2.0, 3.0]);
        assert_eq!(r.domains[1].worker_pid, 101);
        assert!(r.lost.is_empty());
        assert_eq!(backend.name(), "scripted");
    }

    #[test]
    fn messages_of_another_planner_on_the_same_run_id_are_dropped() {
        let mut inner = honest(2);
        // Every plan is answered first by the workers of another run (another nonce)
        // with absurd values, Ready and Result alike.
        let reply: Reply = Box::new(move |h: &PlanHeader| {
            let foreign = PlanHeader { run_nonce: h.run_nonce ^ 0x55, ..*h };
            let mut out: Vec<_> = inner(&foreign)
                .into_iter()
                .map(|(mut r, p)| {
                    r.worker_pid += 1000;
                    (r, p.iter().map(|_| -1.0).collect())
                })
                .collect();
            out.extend(inner(h));
            out
        });
        let mut backend = connect(reply, 2, options(WorkerLossPolicy::Stop, 0)).unwrap();
        assert_eq!(backend.worker_pids(), vec![100, 101], "only our own workers are ready");
        let r = evaluate(&mut backend, 3).unwrap();
        assert_eq!(r.domains[0].costs, vec![0.0, 1.0, 2.0]);
        assert_eq!(r.domains[1].costs, vec![1.0, 2.0, 3.0]);
        assert!(backend.strays >= 4, "{} strays counted", backend.strays);
    }

    #[test]
    fn a_dead_worker_is_lost_early_or_stops_the_run() {
        for policy in [WorkerLossPolicy::Continue, WorkerLossPolicy::Stop] {
            let mut inner = honest(2);
            // domain 1 answers the Hello, then never again
            let reply: Reply = Box::new(move |h: &PlanHeader| {
                let out = inner(h);
                if h.plan_kind() == Ok(PlanKind::Hello) {
                    out
                } else {
                    out.into_iter().take(1).collect()
                }
            });
            // A deadline that a test never reaches: the batch can only end through
            // the liveness poll (every 20 ms) finding the dead worker.
            let long = GatherOptions { deadline: Duration::from_secs(600), ..options(policy, 0) };
            let mut backend = connect(reply, 2, long).unwrap();
            backend.transport.presence[1] = Presence::Dead { pid: 101 };
            let start = Instant::now();
            let r = evaluate(&mut backend, 2);
            assert!(start.elapsed() < Duration::from_secs(300), "the loss was found by the deadline");
            assert_eq!(backend.lost_reason(1), Some("worker process 101 died"));
            assert_eq!(backend.lost_reason(0), None);
            match (policy, r) {
                (WorkerLossPolicy::Continue, Ok(r)) => assert_eq!((r.domains.len(), r.lost), (1, vec![1])),
                (WorkerLossPolicy::Stop, Err(BackendError::WorkerLost { domain: 1, reason })) => {
                    assert!(reason.contains("101 died"), "{reason}")
                }
                (p, other) => panic!("{p:?}: unexpected {other:?}"),
            }
        }
    }

    #[test]
    fn malformed_or_failed_answers_are_errors() {
        // wrong sample count
        let mut inner = honest(1);
        let reply: Reply = Box::new(move |h: &PlanHeader| {
            inner(h)
                .into_iter()
                .map(|(mut r, p)| {
                    if r.kind == ResultKind::Result as u32 {
                        r.n_samples += 1;
                    }
                    (r, p)
                })
                .collect()
        });
        let mut backend = connect(reply, 1, options(WorkerLossPolicy::Continue, 0)).unwrap();
        assert!(
            matches!(evaluate(&mut backend, 2), Err(BackendError::Protocol(m)) if m.contains("answered 3 samples"))
        );

        // a computation failure is not a protocol error
        let mut inner = honest(1);
        let reply: Reply = Box::new(move |h: &PlanHeader| match h.plan_kind() {
            Ok(PlanKind::Batch) => vec![(
                ResultHeader::failure(&who(0), Some(h), FailureCode::Compute, "mj_step exploded"),
                vec![],
            )],
            _ => inner(h),
        });
        let mut backend = connect(reply, 1, options(WorkerLossPolicy::Continue, 0)).unwrap();
        assert!(
            matches!(evaluate(&mut backend, 2), Err(BackendError::Other(m)) if m.contains("mj_step exploded"))
        );
    }

    #[test]
    fn the_handshake_checks_version_and_policy() {
        let wrong_version: Reply = Box::new(|h: &PlanHeader| {
            vec![(ResultHeader { version: pgcem_protocol::PROTOCOL_VERSION + 1, ..ready(0, h) }, vec![])]
        });
        assert!(
            matches!(connect(wrong_version, 1, options(WorkerLossPolicy::Stop, 0)), Err(BackendError::Protocol(m)) if m.contains("version"))
        );
        // the workers' policy checksum is 9
        assert!(
            matches!(connect(honest(1), 1, options(WorkerLossPolicy::Stop, 8)), Err(BackendError::Protocol(m)) if m.contains("another policy"))
        );
        assert!(connect(honest(1), 1, options(WorkerLossPolicy::Stop, 9)).is_ok());
        // the workers' model hash is 5
        let mut other_model = options(WorkerLossPolicy::Stop, 9);
        other_model.run.scene_hash = 6;
        let err = connect(honest(1), 1, other_model).err().expect("refused");
        assert!(
            matches!(&err, BackendError::Protocol(m) if m.contains("compiled another model") && m.contains("prism")),
            "{err}"
        );
        // a worker simulating with another engine (or stating none) is refused
        for engine in ["MuJoCo 9.9.9 (euler-bias)", ""] {
            let other_engine: Reply =
                Box::new(move |h: &PlanHeader| vec![(ready(0, h).with_engine(engine), vec![])]);
            assert!(
                matches!(connect(other_engine, 1, options(WorkerLossPolicy::Stop, 0)), Err(BackendError::Protocol(m)) if m.contains("engine mismatch")),
                "engine {engine:?} accepted"
            );
        }
    }
}
