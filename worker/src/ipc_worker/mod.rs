//! The worker process's main loop, the same over either transport (iceoryx2 on the
//! planner's host, Zenoh anywhere: [`WorkerTransport`]) and generic over the
//! computation so tests can run it with a fake one
//! ([`crate::domain_rollouts::DomainRollouts`] is the real one).
//!
//! Loop: block on the plan event (WaitSet, no spinning) with a heartbeat timeout;
//! on the first `Hello` of its planner set up from the run it describes
//! ([`DomainServer::prepare`]: the object, the model hash and the prior the worker
//! must match), then answer every `Hello` with `Ready`; of the queued batches evaluate only the newest
//! (older ones are stale: the planner has moved on); publish per-sample J and C
//! and wake the planner; exit on `Shutdown`, on SIGINT/SIGTERM, or when the
//! planner is gone (its node vanished or died). A planner that speaks another
//! protocol version, or whose `Hello` states another engine ([`crate::engine`]),
//! is refused: the worker answers with a `Failure` carrying its own version and
//! the reason (so the planner can report it too) and returns an error. The
//! `Ready` states this worker's engine, so the planner checks it as well.

pub mod cli;
pub mod planner_run;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::SignalHandlingMode;
use pgcem_protocol::ipc::{IceoryxWorker, IpcError, RunId};
use pgcem_protocol::transport::{PlanMessage, Presence, TransportError, Wake, WorkerTransport};
use pgcem_protocol::wire::{
    check_engine, check_version, FailureCode, PlanHeader, PlanKind, ResultHeader, RunDescription, WireError,
    WorkerIdentity,
};
use pgcem_protocol::{Batch, DomainResult};

use pgcem_zenoh::{ZenohError, ZenohOptions, ZenohWorker};

use crate::domain_rollouts::ComputeError;

/// Which transport a planner and its workers talk over.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum TransportChoice {
    /// iceoryx2 shared memory: planner and workers on one host (the default).
    #[default]
    Iceoryx2,
    /// Zenoh sessions with these endpoints: the workers may be on any host.
    Zenoh(ZenohOptions),
}

impl TransportChoice {
    /// The worker arguments that reach a planner with this transport, for workers it
    /// starts itself: none for iceoryx2; over Zenoh, `--transport zenoh` and a
    /// `--connect` to each of the planner's `listen` endpoints on loopback (or to its
    /// own `connect` endpoints, e.g. a router, when it listens on none).
    pub fn local_worker_args(&self) -> Vec<String> {
        let TransportChoice::Zenoh(z) = self else { return Vec::new() };
        let mut args = vec!["--transport".to_string(), "zenoh".to_string()];
        let targets: Vec<String> = if z.listen.is_empty() {
            z.connect.clone()
        } else {
            z.listen.iter().map(|e| pgcem_zenoh::on_loopback(e)).collect()
        };
        for t in targets {
            args.extend(["--connect".to_string(), t]);
        }
        if let Some(file) = &z.config_file {
            args.extend(["--zenoh-config".to_string(), file.display().to_string()]);
        }
        args
    }
}

/// What a worker is set up with, once [`DomainServer::prepare`] accepted the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WorkerSetup {
    /// Length of the simulation state (batches must match it).
    pub state_len: usize,
    /// Content hash of the compiled nominal model ([`RunDescription::scene_hash`]).
    pub scene_hash: u64,
    /// Checksum of the loaded prior; `None` without one.
    pub policy_checksum: Option<u64>,
}

/// What a worker serves: [`serve`] calls `prepare` once, with the run its planner
/// describes in its first `Hello`, then `compute` for every batch.
pub trait DomainServer {
    /// Sets the worker up for `run`, or checks the set-up it already has against it.
    /// `Err` is the one-line reason for refusing the run (sent to the planner).
    fn prepare(&mut self, run: &RunDescription) -> Result<WorkerSetup, String>;

    /// Fills `out` for one batch in domain `domain`.
    fn compute(
        &mut self,
        batch: &Batch<'_>,
        domain: usize,
        out: &mut DomainResult,
    ) -> Result<(), ComputeError>;
}

/// How a worker finds and serves its run.
#[derive(Clone, Debug)]
pub struct WorkerOptions {
    pub run: RunId,
    pub domain: usize,
    /// How the worker reaches its planner.
    pub transport: TransportChoice,
    /// This worker's shard k of its domain's samples, and W, the shards per domain
    /// (0 and 1 without sharding); its endpoint is worker slot `domain * W + k`.
    pub shard: usize,
    pub shards: usize,
    /// How long to wait for a planner that has never shown up.
    pub planner_timeout: Duration,
    /// Idle period after which the worker checks that its planner still exists.
    pub heartbeat: Duration,
    /// Written (atomically) once the worker is ready, for a supervisor to wait on.
    pub ready_file: Option<PathBuf>,
    /// `HandleTerminationRequests` in the worker binary, `Disabled` in in-process tests.
    pub signals: SignalHandlingMode,
}

/// How [`serve`] ended without error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorkerExit {
    /// The planner sent `Shutdown`.
    Shutdown,
    /// The planner's node vanished or died.
    PlannerGone,
    /// SIGINT or SIGTERM.
    Terminated,
}

/// How long a worker that refuses a planner stays alive after sending its refusal.
const REFUSAL_LINGER: std::time::Duration = std::time::Duration::from_secs(1);

/// Why [`serve`] failed.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("refusing the planner: {0}")]
    Protocol(#[from] WireError),
    #[error("refusing the planner's run: {0}")]
    Refused(String),
    #[error("no planner joined run {run} within {waited:?}")]
    NoPlanner { run: RunId, waited: Duration },
    #[error("cannot write the ready file {path}: {source}")]
    ReadyFile { path: PathBuf, source: std::io::Error },
}

/// Serves batches for one domain until the planner says stop, goes away, or a
/// termination signal arrives.
pub fn serve(options: &WorkerOptions, server: &mut impl DomainServer) -> Result<WorkerExit, WorkerError> {
    let slot = options.domain * options.shards + options.shard;
    match &options.transport {
        TransportChoice::Iceoryx2 => {
            serve_on(&IceoryxWorker::open(&options.run, slot, options.signals)?, options, server)
        }
        TransportChoice::Zenoh(zenoh) => {
            let handle_signals = options.signals == SignalHandlingMode::HandleTerminationRequests;
            serve_on(&ZenohWorker::open(&options.run, slot, zenoh, handle_signals)?, options, server)
        }
    }
}

/// [`serve`] on an open endpoint.
pub fn serve_on<T: WorkerTransport>(
    endpoint: &T,
    options: &WorkerOptions,
    server: &mut impl DomainServer,
) -> Result<WorkerExit, WorkerError> {
    // State length, model hash and prior checksum stay 0 until the run is set up.
    let mut who = WorkerIdentity {
        domain: options.domain as u32,
        shard: options.shard as u32,
        pid: std::process::id(),
        state_len: 0,
        scene_hash: 0,
        policy_checksum: 0,
    };
    let mut setup: Option<WorkerSetup> = None;
    if let Some(path) = &options.ready_file {
        write_ready_file(path, options, who.pid)?;
    }
    let engine = crate::engine();
    let started = Instant::now();
    let mut planner_seen = false;
    // The run nonce of the planner this worker serves: bound at its first Hello.
    let mut bound: Option<u64> = None;
    let mut foreign_warned = false;
    let mut out = DomainResult::default();
    loop {
        match endpoint.wait(options.heartbeat)? {
            Wake::Terminate => return Ok(WorkerExit::Terminated),
            Wake::Timeout => match endpoint.planner_presence()? {
                Presence::Alive { .. } => planner_seen = true,
                // A paused planner's lease ran out: wait for it to come back.
                Presence::Rejoining { .. } => {}
                Presence::Dead { .. } | Presence::Absent if planner_seen => {
                    return Ok(WorkerExit::PlannerGone)
                }
                _ if started.elapsed() > options.planner_timeout => {
                    return Err(WorkerError::NoPlanner {
                        run: options.run.clone(),
                        waited: options.planner_timeout,
                    })
                }
                _ => {}
            },
            Wake::Notified => {}
        }
        // Drain the queue: answer Hellos, keep only the newest batch.
        let mut newest: Option<T::Plan> = None;
        while let Some(sample) = endpoint.receive_plan()? {
            planner_seen = true;
            let header = sample.header();
            let hello = header.plan_kind() == Ok(PlanKind::Hello);
            let compatible = check_version(header.version, "worker", "planner").and_then(|()| {
                if hello {
                    check_engine(&engine, header.engine(), "worker", "planner")
                } else {
                    Ok(())
                }
            });
            if let Err(e) = compatible {
                refuse(endpoint, &who, None, &e.to_string());
                return Err(WorkerError::Protocol(e));
            }
            let ours = match bound {
                Some(nonce) => header.run_nonce == nonce,
                None if header.plan_kind() == Ok(PlanKind::Hello) => {
                    bound = Some(header.run_nonce);
                    true
                }
                None => false,
            };
            if !ours {
                if !foreign_warned {
                    eprintln!(
                        "pgcem-worker[domain {} pid {}]: ignoring plans of another planner on run id {} \
                         (two runs share this run id)",
                        options.domain, who.pid, options.run
                    );
                    foreign_warned = true;
                }
                continue;
            }
            match header.plan_kind() {
                Ok(PlanKind::Hello) => {
                    if setup.is_none() {
                        let run = header.run_description();
                        let prepared = check_shards(&run, options).and_then(|()| server.prepare(&run));
                        match prepared {
                            Ok(s) => {
                                who.state_len = s.state_len as u32;
                                who.scene_hash = s.scene_hash;
                                who.policy_checksum = s.policy_checksum.unwrap_or(0);
                                setup = Some(s);
                            }
                            Err(reason) => {
                                refuse(endpoint, &who, Some(header), &reason);
                                return Err(WorkerError::Refused(reason));
                            }
                        }
                    }
                    endpoint.publish(&ResultHeader::ready(&who, header).with_engine(&engine), &[], &[])?
                }
                Ok(PlanKind::Shutdown) => return Ok(WorkerExit::Shutdown),
                Ok(PlanKind::Batch) => newest = Some(sample),
                Err(e) => {
                    let refusal =
                        ResultHeader::failure(&who, Some(header), FailureCode::Protocol, &e.to_string());
                    endpoint.publish(&refusal, &[], &[])?;
                }
            }
        }
        if let Some(sample) = newest {
            let reply = match &setup {
                Some(s) => evaluate(&who, options.domain, s, &sample, server, &mut out),
                None => Err(ResultHeader::failure(
                    &who,
                    Some(sample.header()),
                    FailureCode::Protocol,
                    "a batch before the handshake: this worker has no run yet",
                )),
            };
            match reply {
                Ok(header) => endpoint.publish(&header, &out.costs, &out.violations)?,
                Err(failure) => endpoint.publish(&failure, &[], &[])?,
            }
        }
    }
}

/// A planner that splits each domain's samples into another number of shards than
/// this worker was started for is refused.
fn check_shards(run: &RunDescription, options: &WorkerOptions) -> Result<(), String> {
    let theirs = run.shards_per_domain.max(1) as usize;
    if theirs == options.shards {
        Ok(())
    } else {
        Err(format!(
            "shard mismatch: this worker was started as shard {} of {} of domain {}, the planner splits each \
             domain's samples into {theirs} shards (--workers-per-domain)",
            options.shard, options.shards, options.domain
        ))
    }
}

/// Sends a refusal (best effort: the planner may not be able to read it either),
/// then stays a moment: over iceoryx2 the sample lives in this process's shared
/// memory, over Zenoh it is still in flight, and the planner must read it before
/// it goes away with us.
fn refuse(endpoint: &impl WorkerTransport, who: &WorkerIdentity, plan: Option<&PlanHeader>, reason: &str) {
    let refusal = ResultHeader::failure(who, plan, FailureCode::Protocol, reason);
    let _ = endpoint.publish(&refusal, &[], &[]);
    std::thread::sleep(REFUSAL_LINGER);
}

/// Checks one batch against this worker, runs the computation and builds the
/// header of the answer (`Err`: a `Failure` header to send instead).
// Both arms are one header, copied into shared memory right after: no boxing.
#[allow(clippy::result_large_err)]
fn evaluate(
    who: &WorkerIdentity,
    domain: usize,
    setup: &WorkerSetup,
    sample: &impl PlanMessage,
    server: &mut impl DomainServer,
    out: &mut DomainResult,
) -> Result<ResultHeader, ResultHeader> {
    let header: &PlanHeader = sample.header();
    let refuse =
        |code: FailureCode, message: String| ResultHeader::failure(who, Some(header), code, &message);
    header.check_batch(sample.payload().len()).map_err(|e| refuse(FailureCode::Protocol, e.to_string()))?;
    check_fit(header, domain, setup).map_err(|m| refuse(FailureCode::Protocol, m))?;
    let whole = header.as_batch(sample.payload());
    let range = pgcem_protocol::shard_range(whole.n_samples, header.shards() as usize, who.shard as usize);
    if range.is_empty() {
        return Err(refuse(
            FailureCode::Protocol,
            format!(
                "the batch has {} samples, too few for shard {} of {}",
                whole.n_samples,
                who.shard,
                header.shards()
            ),
        ));
    }
    let batch = whole.shard(range);
    let start = Instant::now();
    server.compute(&batch, domain, out).map_err(|e| match e {
        ComputeError::Protocol(m) => refuse(FailureCode::Protocol, m),
        ComputeError::Compute(m) => refuse(FailureCode::Compute, m),
    })?;
    let compute_s = start.elapsed().as_secs_f64();
    let n = batch.n_samples;
    if out.costs.len() != n || out.violations.len() != n {
        return Err(refuse(
            FailureCode::Compute,
            format!(
                "computation returned {} costs and {} violations for {n} samples",
                out.costs.len(),
                out.violations.len()
            ),
        ));
    }
    Ok(ResultHeader::result(who, header, n, out.diverged, compute_s))
}

/// Whether a (well-formed) batch fits this worker: its domain exists in the
/// batch, the model and the state length match, and residual batches come with our prior.
fn check_fit(header: &PlanHeader, domain: usize, setup: &WorkerSetup) -> Result<(), String> {
    if domain >= header.domain_count as usize {
        return Err(format!(
            "the batch has {} domains, this worker serves domain {domain}",
            header.domain_count
        ));
    }
    if header.scene_hash != setup.scene_hash {
        return Err(format!(
            "the batch is for the model {:016x}, this worker's is {:016x}",
            header.scene_hash, setup.scene_hash
        ));
    }
    if header.state_len as usize != setup.state_len {
        return Err(format!(
            "x0 has {} values, this worker's scene has a state of {} (different object or scene?)",
            header.state_len, setup.state_len
        ));
    }
    if header.residual != 0 {
        match setup.policy_checksum {
            None => return Err("residual batch, but the planner's run named no prior".into()),
            Some(ours) if header.policy_checksum != 0 && header.policy_checksum != ours => {
                return Err(format!(
                    "policy mismatch: the planner's policy has checksum {:#x}, this worker's {ours:#x}",
                    header.policy_checksum
                ))
            }
            Some(_) => {}
        }
    }
    Ok(())
}

fn write_ready_file(path: &Path, options: &WorkerOptions, pid: u32) -> Result<(), WorkerError> {
    let text = format!("{{\"run_id\":\"{}\",\"domain\":{},\"pid\":{pid}}}\n", options.run, options.domain);
    crate::atomic_write::write_atomic(path, text.as_bytes())
        .map_err(|source| WorkerError::ReadyFile { path: path.to_path_buf(), source })
}
