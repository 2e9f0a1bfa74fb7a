//! The distributed rollout backend: worker processes over iceoryx2 shared memory
//! (one host, zero copy) or over Zenoh (any hosts, [`pgcem_zenoh`]); the same
//! handshake, deadlines and loss handling either way ([`DistributedBackend`]).
//!
//! The planner publishes each batch once ([`pgcem_protocol::wire`]);
//! the worker of domain d (`pgcem-worker --run-id R --domain d`) evaluates the
//! whole batch in theta_d and publishes per-sample J and C; the planner gathers
//! the D results with a deadline.
//!
//! # Two ways to get workers
//! * **Connect** to workers started by someone else (`deploy/supervise.sh`, or by
//!   hand): [`IpcBackend::connect`] with the same run id. It repeats a `Hello`
//!   until every domain answered `Ready`, or fails after `ready_timeout_s` with a
//!   message naming the missing domains.
//! * **Spawn** them: [`IpcBackend::spawn_workers`] starts D child processes with
//!   a fresh run id, waits for them the same way (a child that exits early is
//!   reported), and on drop stops and reaps them and removes the run's
//!   shared-memory files.
//!
//! Either way dropping the backend sends `Shutdown`, so workers exit on their own.
//!
//! # Lost workers
//! While waiting, the backend checks every `liveness_poll_s` (and at the
//! deadline) which pending workers still exist (iceoryx2's `Node::list`, which also sees a
//! SIGKILLed process and cleans up after it; Zenoh's liveliness tokens). A dead or exited worker is gone for
//! good; a live one past the deadline only misses that batch (its late answer is
//! dropped as stale). `on_worker_loss = "continue"` (default) logs a warning
//! and returns the surviving domains with the lost ones in [`BatchResult::lost`];
//! `"stop"` returns [`BackendError::WorkerLost`].
//!
//! # Timing
//! [`IpcBackend::timing`] accumulates backend wall time and the slowest worker's
//! compute time per batch; IPC overhead = (wall - max compute) / plan-step time
//! ([`IpcTiming::overhead_fraction`]). [`compare_backends`] measures plan-step
//! time against the in-process backend.

pub mod bench;
mod gather;
mod spawn;
mod timing;

pub use bench::{compare_backends, fixed_plan_step, BenchReport};
pub use gather::{DistributedBackend, GatherOptions};
pub use pgcem_protocol::ipc::RunId;
pub use timing::IpcTiming;

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use pgcem_protocol::ipc::{quiet_iceoryx2_logs, remove_run_files, IceoryxPlanner};
use pgcem_protocol::transport::PlannerTransport;
pub use pgcem_protocol::wire::RunDescription;
pub use pgcem_worker::ipc_worker::TransportChoice;
pub use pgcem_zenoh::ZenohOptions;

use crate::backend::{BackendError, Batch, BatchResult, RolloutBackend};
use spawn::Children;

/// What to do when a worker is lost: the config's `runtime.on_worker_loss`.
use crate::config::WorkerLossPolicy;

/// Settings of the iceoryx2 backend (a `[ipc]`-style config table).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcOptions {
    /// Longest wait for the D results of one batch (s).
    pub deadline_s: f64,
    /// Longest wait for all workers to become ready (s).
    pub ready_timeout_s: f64,
    /// While waiting for results, how often to check that pending workers exist (s).
    pub liveness_poll_s: f64,
    /// `"continue"` or `"stop"`.
    pub on_worker_loss: WorkerLossPolicy,
    /// On drop, how long spawned workers get to exit before they are killed (s).
    pub shutdown_grace_s: f64,
    /// The run the workers must serve (object, model hash, prior path and checksum),
    /// sent in the handshake. Not a config key.
    #[serde(skip)]
    pub run: RunDescription,
    /// How the planner reaches its workers. Not a config key (`runtime.backend`).
    #[serde(skip)]
    pub transport: TransportChoice,
    /// Raised by a signal handler: the wait for the workers ends at once. Not a config key.
    #[serde(skip)]
    pub cancel: CancelFlag,
}

/// A flag raised from outside (Ctrl-C, SIGTERM); none by default. Two flags are
/// equal when they are the same flag.
#[derive(Clone, Debug, Default)]
pub struct CancelFlag(pub Option<Arc<AtomicBool>>);

impl CancelFlag {
    pub fn is_raised(&self) -> bool {
        self.0.as_ref().is_some_and(|f| f.load(Ordering::SeqCst))
    }

    /// An error if the flag is raised: what the wait for the workers checks between attempts.
    fn check(&self) -> Result<(), BackendError> {
        if self.is_raised() {
            Err(BackendError::Other("interrupted while waiting for the workers to become ready".into()))
        } else {
            Ok(())
        }
    }
}

impl PartialEq for CancelFlag {
    fn eq(&self, other: &Self) -> bool {
        match (&self.0, &other.0) {
            (None, None) => true,
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

impl Default for IpcOptions {
    fn default() -> Self {
        Self {
            deadline_s: 10.0,
            ready_timeout_s: 60.0,
            liveness_poll_s: 0.25,
            on_worker_loss: WorkerLossPolicy::Continue,
            shutdown_grace_s: 3.0,
            run: RunDescription::default(),
            transport: TransportChoice::Iceoryx2,
            cancel: CancelFlag::default(),
        }
    }
}

fn positive_seconds(name: &str, value: f64) -> Result<Duration, BackendError> {
    if value > 0.0 {
        Duration::try_from_secs_f64(value)
            .map_err(|_| BackendError::Other(format!("ipc.{name} = {value} is not a usable duration")))
    } else {
        Err(BackendError::Other(format!("ipc.{name} must be > 0 seconds, got {value}")))
    }
}

impl IpcOptions {
    fn gather_options(&self) -> Result<GatherOptions, BackendError> {
        Ok(GatherOptions {
            deadline: positive_seconds("deadline_s", self.deadline_s)?,
            liveness_poll: positive_seconds("liveness_poll_s", self.liveness_poll_s)?,
            on_worker_loss: self.on_worker_loss,
            run: self.run.clone(),
        })
    }
}

/// Expected N x T x action length of a batch, to size the shared-memory pool up front
/// (larger batches still work: the pool grows).
const EXPECTED_BATCH_LEN: usize = 128 * 32 * 8;

/// The distributed [`RolloutBackend`] (iceoryx2 or Zenoh); see the module documentation.
pub struct IpcBackend {
    /// `None` only while dropping.
    inner: Option<DistributedBackend<Box<dyn PlannerTransport>>>,
    /// Whether the run has shared-memory files to remove (iceoryx2).
    shared_memory: bool,
    run: RunId,
    /// Workers this backend started (empty when connected to external ones).
    children: Children,
}

/// `pgcem-worker` next to the running executable (where cargo puts both), for
/// [`IpcBackend::spawn_workers`].
pub fn sibling_worker_exe() -> Result<std::path::PathBuf, BackendError> {
    let exe = std::env::current_exe()
        .map_err(|e| BackendError::Other(format!("cannot locate the running executable: {e}")))?;
    let worker = exe.with_file_name("pgcem-worker");
    if worker.is_file() {
        Ok(worker)
    } else {
        Err(BackendError::Other(format!(
            "{} not found; build it with `cargo build --release -p pgcem-worker`",
            worker.display()
        )))
    }
}

use pgcem_worker::task::plant::PlantTask;

/// The run description of a planner that simulates `nominal` (the nominal model of
/// its task's object) and plans with `prior` loaded from `prior_path`: paths made
/// absolute, so that workers started elsewhere find the same files.
pub fn describe_run<T: PlantTask>(
    nominal: &T,
    prior: Option<(&dyn pgcem_worker::policy::Prior, &Path)>,
) -> Result<RunDescription, BackendError> {
    let absolute = |what: &str, p: &Path| {
        std::fs::canonicalize(p)
            .map(|p| p.display().to_string())
            .map_err(|e| BackendError::Other(format!("cannot resolve the {what} path {}: {e}", p.display())))
    };
    let object = match nominal.object() {
        pgcem_worker::assets::ObjectSpec::Path(p) => absolute("object", p)?,
        shipped => shipped.label(),
    };
    let (policy_path, policy_checksum) = match prior {
        Some((prior, path)) => (absolute("prior", path)?, prior.checksum()),
        None => (String::new(), 0),
    };
    Ok(RunDescription {
        task: T::NAME.into(),
        task_layout: T::layout(),
        object,
        scene_hash: nominal.model().content_hash(),
        policy_path,
        policy_checksum,
        value_path: String::new(),
        value_checksum: 0,
        shards_per_domain: 1,
    })
}

/// Adds the learned terminal value at `path` to the run its workers must serve.
pub fn describe_value(
    run: &mut RunDescription,
    value: &dyn pgcem_worker::value::TerminalValue,
    path: &Path,
) -> Result<(), BackendError> {
    run.value_path = std::fs::canonicalize(path)
        .map(|p| p.display().to_string())
        .map_err(|e| BackendError::Other(format!("cannot resolve the value path {}: {e}", path.display())))?;
    run.value_checksum = value.checksum();
    Ok(())
}

fn open_planner(run: &RunId, transport: &TransportChoice) -> Result<Box<dyn PlannerTransport>, BackendError> {
    match transport {
        TransportChoice::Iceoryx2 => {
            quiet_iceoryx2_logs();
            let planner = IceoryxPlanner::open(run, EXPECTED_BATCH_LEN).map_err(|e| match e {
                pgcem_protocol::ipc::IpcError::Incompatible { .. } => BackendError::Protocol(e.to_string()),
                other => BackendError::Other(other.to_string()),
            })?;
            Ok(Box::new(planner))
        }
        TransportChoice::Zenoh(options) => {
            let planner = pgcem_zenoh::ZenohPlanner::open(run, options)
                .map_err(|e| BackendError::Other(e.to_string()))?;
            tracing::info!(run = %run, "zenoh planner session: {}", options.describe());
            Ok(Box::new(planner))
        }
    }
}

impl IpcBackend {
    /// Connects to the `domains` workers of run `run` started elsewhere (e.g. by
    /// `deploy/supervise.sh`), waiting up to `ready_timeout_s` for all of them.
    pub fn connect(run: &RunId, domains: usize, options: &IpcOptions) -> Result<Self, BackendError> {
        let gather = options.gather_options()?;
        let ready_timeout = positive_seconds("ready_timeout_s", options.ready_timeout_s)?;
        let transport = open_planner(run, &options.transport)?;
        let shared_memory = options.transport == TransportChoice::Iceoryx2;
        let connected =
            DistributedBackend::connect(transport, run.as_str(), domains, gather, ready_timeout, || {
                options.cancel.check()
            });
        let inner = match connected {
            Ok(inner) => inner,
            Err(e) => {
                // Interrupted: the run ends here, so none of its files may stay behind.
                if shared_memory && options.cancel.is_raised() {
                    let _ = remove_run_files(run);
                }
                return Err(e);
            }
        };
        Ok(Self { inner: Some(inner), shared_memory, run: run.clone(), children: Children::none() })
    }

    /// Starts `domains` workers `worker_exe --run-id <fresh id> --domain <d> <worker_args...>`
    /// (W per domain with sample sharding, `options.run.shards_per_domain`; stdout/stderr
    /// inherited) and connects to them. They are stopped and reaped,
    /// and the run's shared-memory files removed, when the backend is dropped.
    pub fn spawn_workers(
        worker_exe: &Path,
        worker_args: &[String],
        domains: usize,
        options: &IpcOptions,
    ) -> Result<Self, BackendError> {
        let gather = options.gather_options()?;
        let ready_timeout = positive_seconds("ready_timeout_s", options.ready_timeout_s)?;
        let grace = positive_seconds("shutdown_grace_s", options.shutdown_grace_s)?;
        let run = RunId::unique();
        let transport = open_planner(&run, &options.transport)?;
        let shards = options.run.shards_per_domain.max(1) as usize;
        let mut args = options.transport.local_worker_args();
        args.extend(worker_args.iter().cloned());
        let mut children = Children::spawn(worker_exe, &args, &run, domains, shards, grace)?;
        let shared_memory = options.transport == TransportChoice::Iceoryx2;
        let connected =
            DistributedBackend::connect(transport, run.as_str(), domains, gather, ready_timeout, || {
                options.cancel.check()?;
                children.check_alive()
            });
        match connected {
            Ok(inner) => Ok(Self { inner: Some(inner), shared_memory, run, children }),
            Err(e) => {
                children.kill_all();
                if shared_memory {
                    let _ = remove_run_files(&run);
                }
                Err(e)
            }
        }
    }

    fn inner(&self) -> &DistributedBackend<Box<dyn PlannerTransport>> {
        self.inner.as_ref().expect("present until drop")
    }

    fn inner_mut(&mut self) -> &mut DistributedBackend<Box<dyn PlannerTransport>> {
        self.inner.as_mut().expect("present until drop")
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    /// Number of domains (workers).
    pub fn domains(&self) -> usize {
        self.inner().domains()
    }

    /// Process ids of the workers, index = domain.
    pub fn worker_pids(&self) -> Vec<u32> {
        self.inner().worker_pids()
    }

    /// Domains whose worker is gone for good.
    pub fn lost_domains(&self) -> Vec<usize> {
        self.inner().lost_domains()
    }

    /// Why the worker of `domain` is gone for good (`None` while it is not).
    pub fn lost_reason(&self, domain: usize) -> Option<&str> {
        self.inner().lost_reason(domain)
    }

    /// Accumulated backend wall time and slowest-worker compute time.
    pub fn timing(&self) -> &IpcTiming {
        self.inner().timing()
    }

    pub fn reset_timing(&mut self) {
        self.inner_mut().reset_timing()
    }
}

impl RolloutBackend for IpcBackend {
    fn name(&self) -> &'static str {
        self.inner().name()
    }

    fn evaluate(&mut self, batch: &Batch<'_>) -> Result<BatchResult, BackendError> {
        self.inner_mut().evaluate(batch)
    }

    fn concurrent_domains(&self) -> bool {
        true
    }
}

impl Drop for IpcBackend {
    fn drop(&mut self) {
        if let Some(mut inner) = self.inner.take() {
            inner.shutdown();
            let spawned = !self.children.is_empty();
            self.children.stop();
            drop(inner);
            if spawned && self.shared_memory {
                if let Err(e) = remove_run_files(&self.run) {
                    tracing::warn!("could not remove the shared-memory files of run {}: {e}", self.run);
                }
            }
        }
    }
}
