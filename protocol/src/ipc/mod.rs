//! The iceoryx2 transport: run isolation, service layout and the two endpoints.
//!
//! # Isolation
//! Every run has a [`RunId`]. All iceoryx2 resources of a run are created with a
//! [`Config`] whose `global.prefix` is `pgcem_<run id>_` ([`RunId::config`]), and
//! every service name starts with `pgcem/<run id>/`, so concurrent runs and
//! parallel tests never see each other. Run ids are `[A-Za-z0-9-]`, so one run's
//! prefix is never a prefix of another's and [`remove_run_files`] removes exactly
//! one run's files.
//!
//! # Services (all `open_or_create`, so start order does not matter)
//! | name                        | pattern | sender -> receiver        |
//! |-----------------------------|---------|---------------------------|
//! | `pgcem/<run>/plan`          | pub/sub `[f32]` + [`PlanHeader`]   | planner -> D workers |
//! | `pgcem/<run>/result`        | pub/sub `[f64]` + [`ResultHeader`] | D workers -> planner |
//! | `pgcem/<run>/plan-event`    | event   | planner wakes the workers |
//! | `pgcem/<run>/result-event`  | event   | workers wake the planner  |
//!
//! Node names: `planner` and `worker-<d>`; liveness ([`crate::transport::Presence`])
//! comes from `Node::list`, which also sees processes killed with SIGKILL.

mod planner;
mod worker;

pub use crate::transport::Wake;
pub use planner::IceoryxPlanner;
pub use worker::{IceoryxWorker, PlanSample};

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::dims::MAX_DOMAINS;
use crate::transport::{Presence, TransportError};
use crate::wire::{PlanHeader, ResultHeader};

/// Environment variable with a prefix for [`RunId::unique`] ids (`[A-Za-z0-9-]`,
/// at most [`MAX_RUN_TAG_LEN`] characters; anything else is ignored).
pub const RUN_TAG_ENV: &str = "PGCEM_RUN_TAG";
/// Longest run tag: leaves room for the unique part within [`MAX_RUN_ID_LEN`].
pub const MAX_RUN_TAG_LEN: usize = 12;
/// Longest accepted run id.
pub const MAX_RUN_ID_LEN: usize = crate::wire::RUN_ID_BYTES;
/// Node name of the planner.
pub const PLANNER_NODE: &str = "planner";
/// Spare port slots on every service, e.g. for `iox2 ... subscribe` while debugging.
const SPARE_PORTS: usize = 2;
/// How long opening a service retries while another process creates or removes it.
const OPEN_RETRY_FOR: Duration = Duration::from_secs(3);

/// Errors of the iceoryx2 transport.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error(
        "invalid run id {0:?}: use 1..={MAX_RUN_ID_LEN} characters from [A-Za-z0-9-] \
         (no '_', '/', spaces)"
    )]
    InvalidRunId(String),
    #[error("domain {0} is out of range (at most {MAX_DOMAINS} domains)")]
    InvalidDomain(usize),
    /// The peer's services exist with other types or settings (usually: another
    /// protocol version).
    #[error(
        "iceoryx2 service {service} exists with incompatible types or settings \
         (peer built from another protocol version?): {detail}"
    )]
    Incompatible { service: String, detail: String },
    #[error("iceoryx2 {what} failed: {detail}")]
    Iceoryx { what: String, detail: String },
    /// Another live process already holds this node name in the run: two runs share a run id.
    #[error(
        "run id {run} is in use: the {node} of another run (pid {pid}) is alive; \
         pick another --run-id or stop that run first"
    )]
    RunInUse { run: RunId, node: String, pid: u32 },
}

impl IpcError {
    fn iceoryx(what: impl Into<String>, detail: impl core::fmt::Debug) -> Self {
        IpcError::Iceoryx { what: what.into(), detail: format!("{detail:?}") }
    }
}

impl From<IpcError> for TransportError {
    fn from(e: IpcError) -> Self {
        match e {
            IpcError::Incompatible { .. } => TransportError::Incompatible(e.to_string()),
            _ => TransportError::Failed(e.to_string()),
        }
    }
}

/// The identity of one run: selects the shared-memory prefix and service names.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// Validates a user-supplied run id.
    pub fn parse(id: &str) -> Result<Self, IpcError> {
        let valid = !id.is_empty()
            && id.len() <= MAX_RUN_ID_LEN
            && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-');
        if valid {
            Ok(Self(id.to_owned()))
        } else {
            Err(IpcError::InvalidRunId(id.to_owned()))
        }
    }

    /// A fresh id, unique on this machine: pid, wall-clock nanoseconds and a
    /// process-wide counter (used by tests and when no id is given), after the
    /// tag in [`RUN_TAG_ENV`] if that is set and valid (`deploy/test.sh` sets one to
    /// find the shared-memory files of its own test run).
    pub fn unique() -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tag = std::env::var(RUN_TAG_ENV)
            .ok()
            .filter(|t| {
                t.len() <= MAX_RUN_TAG_LEN && t.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
            })
            .unwrap_or_default();
        Self(format!("{tag}r{}-{:x}-{n}", std::process::id(), nanos & 0xffff_ffff_ffff))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// File-name prefix of every iceoryx2 resource of this run.
    pub fn prefix(&self) -> String {
        format!("pgcem_{}_", self.0)
    }

    /// The iceoryx2 config of this run: defaults plus the run's `global.prefix`.
    /// No config file is read, so a stray `config/iceoryx2.toml` cannot change it.
    pub fn config(&self) -> Result<Config, IpcError> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.prefix().as_bytes())
            .map_err(|e| IpcError::iceoryx("building the run prefix", e))?;
        Ok(config)
    }

    fn service_name(&self, leaf: &str) -> Result<ServiceName, IpcError> {
        let name = format!("pgcem/{}/{leaf}", self.0);
        ServiceName::new(&name).map_err(|e| IpcError::iceoryx(format!("service name {name}"), e))
    }
}

impl core::fmt::Display for RunId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Node name of the worker of domain `d`.
pub fn worker_node_name(domain: usize) -> String {
    format!("worker-{domain}")
}

fn domain_of_worker_node(name: &str) -> Option<usize> {
    name.strip_prefix("worker-")?.parse().ok()
}

type PlanService = publish_subscribe::PortFactory<ipc::Service, [f32], PlanHeader>;
type ResultService = publish_subscribe::PortFactory<ipc::Service, [f64], ResultHeader>;
type EventService = event::PortFactory<ipc::Service>;

/// Creates the node of one endpoint of a run, refusing with [`IpcError::RunInUse`]
/// when another live node of the run already has that name (a planner or the worker
/// of the same domain of another run on the same run id). Checked after the node
/// exists, so of two processes that start at the same moment both refuse rather
/// than both join.
fn create_node(run: &RunId, name: &str, signals: SignalHandlingMode) -> Result<Node<ipc::Service>, IpcError> {
    let config = run.config()?;
    let node_name = NodeName::new(name).map_err(|e| IpcError::iceoryx(format!("node name {name}"), e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(signals)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::iceoryx(format!("creating node {name} of run {run}"), e))?;
    if let Some(pid) = other_live_node(&node, name)? {
        return Err(IpcError::RunInUse { run: run.clone(), node: describe_node(name), pid });
    }
    Ok(node)
}

/// "planner" or "worker of domain d", for messages.
fn describe_node(name: &str) -> String {
    match domain_of_worker_node(name) {
        Some(d) => format!("worker of domain {d}"),
        None => name.to_owned(),
    }
}

/// The pid of a live node named `name` of the run other than `node` itself.
fn other_live_node(node: &Node<ipc::Service>, name: &str) -> Result<Option<u32>, IpcError> {
    let mut found = None;
    Node::<ipc::Service>::list(node.config(), |state| {
        if let NodeState::Alive(view) = &state {
            if view.id() != node.id() {
                if let Some(details) = view.details() {
                    if details.name().as_str() == name {
                        found = Some(details.process_id().value() as u32);
                        return CallbackProgression::Stop;
                    }
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::iceoryx("listing the nodes of the run", e))?;
    Ok(found)
}

/// Whether any process of the run is alive (dead nodes do not count).
fn any_live_node(run: &RunId) -> Result<bool, IpcError> {
    let config = run.config()?;
    let mut alive = false;
    Node::<ipc::Service>::list(&config, |state| {
        alive |= matches!(state, NodeState::Alive(_));
        if alive {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    })
    .map_err(|e| IpcError::iceoryx("listing the nodes of the run", e))?;
    Ok(alive)
}

/// The last process of a run to leave removes the run's files: held as the last
/// field of an endpoint, it runs after the endpoint's node is gone and removes
/// every file of the run ([`remove_run_files`]) if no live node is left. So no
/// shared-memory file (not even iceoryx2's `...global_mgmt`) outlives a run,
/// whoever ends last and however the others ended.
struct LastOneOut {
    run: RunId,
}

impl Drop for LastOneOut {
    fn drop(&mut self) {
        if let Ok(false) = any_live_node(&self.run) {
            let _ = remove_run_files(&self.run);
        }
    }
}

/// Runs `open` until it succeeds, fails for good, or [`OPEN_RETRY_FOR`] passed.
/// Transient states (service being created or removed by another process) are retried.
fn open_with_retry<T, E: core::fmt::Debug>(
    service: &str,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let start = Instant::now();
    loop {
        match open() {
            Ok(v) => return Ok(v),
            Err(e) => {
                let detail = format!("{e:?}");
                if detail.contains("Incompatible") || detail.contains("DoesNotSupport") {
                    return Err(IpcError::Incompatible { service: service.to_owned(), detail });
                }
                if start.elapsed() > OPEN_RETRY_FOR {
                    return Err(IpcError::Iceoryx { what: format!("opening {service}"), detail });
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

/// The plan service; both endpoints open it with exactly these settings.
fn open_plan_service(node: &Node<ipc::Service>, run: &RunId) -> Result<PlanService, IpcError> {
    let name = run.service_name("plan")?;
    open_with_retry(name.as_str(), || {
        node.service_builder(&name)
            .publish_subscribe::<[f32]>()
            .user_header::<PlanHeader>()
            .max_publishers(1 + SPARE_PORTS)
            .max_subscribers(MAX_DOMAINS + SPARE_PORTS)
            .max_nodes(MAX_DOMAINS + 1 + 2 * SPARE_PORTS)
            // a worker only ever needs the newest plan; older ones may be overwritten
            .subscriber_max_buffer_size(PLAN_BUFFER)
            // the newest batch is held while the queue behind it is drained
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// The result service: up to [`MAX_DOMAINS`] worker publishers.
fn open_result_service(node: &Node<ipc::Service>, run: &RunId) -> Result<ResultService, IpcError> {
    let name = run.service_name("result")?;
    open_with_retry(name.as_str(), || {
        node.service_builder(&name)
            .publish_subscribe::<[f64]>()
            .user_header::<ResultHeader>()
            .max_publishers(MAX_DOMAINS + SPARE_PORTS)
            .max_subscribers(1 + SPARE_PORTS)
            .max_nodes(MAX_DOMAINS + 1 + 2 * SPARE_PORTS)
            .subscriber_max_buffer_size(RESULT_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// Plan messages a worker's subscriber keeps (newest win).
const PLAN_BUFFER: usize = 4;
/// Result messages the planner's subscriber keeps: room for a Ready and a
/// Result of every worker, plus stragglers.
const RESULT_BUFFER: usize = 4 * MAX_DOMAINS;

fn open_event_service(node: &Node<ipc::Service>, run: &RunId, leaf: &str) -> Result<EventService, IpcError> {
    let name = run.service_name(leaf)?;
    open_with_retry(name.as_str(), || {
        node.service_builder(&name)
            .event()
            .max_notifiers(MAX_DOMAINS + SPARE_PORTS)
            .max_listeners(MAX_DOMAINS + SPARE_PORTS)
            .max_nodes(MAX_DOMAINS + 1 + 2 * SPARE_PORTS)
            .open_or_create()
    })
}

fn create_notifier(service: &EventService, what: &str) -> Result<Notifier<ipc::Service>, IpcError> {
    service.notifier_builder().create().map_err(|e| IpcError::iceoryx(format!("creating {what} notifier"), e))
}

fn create_listener(service: &EventService, what: &str) -> Result<Listener<ipc::Service>, IpcError> {
    service.listener_builder().create().map_err(|e| IpcError::iceoryx(format!("creating {what} listener"), e))
}

/// What `Node::list` says about the nodes of one run: per domain the worker's
/// presence (`workers.len()` = requested domains) and the planner's presence.
struct RunPresence {
    workers: Vec<Presence>,
    planner: Presence,
}

/// Lists the nodes of the run and, if any died, removes their stale resources.
fn run_presence(node: &Node<ipc::Service>, domains: usize) -> Result<RunPresence, IpcError> {
    let mut out = RunPresence { workers: vec![Presence::Absent; domains], planner: Presence::Absent };
    let mut any_dead = false;
    let note = |slot: &mut Presence, seen: Presence| {
        // Alive beats Dead beats Absent (a restarted worker reuses the name).
        let rank = |p: &Presence| match p {
            Presence::Alive { .. } | Presence::Rejoining { .. } => 2,
            Presence::Dead { .. } => 1,
            Presence::Absent => 0,
        };
        if rank(&seen) > rank(slot) {
            *slot = seen;
        }
    };
    Node::<ipc::Service>::list(node.config(), |state| {
        let (details, alive) = match &state {
            NodeState::Alive(view) => (view.details().clone(), true),
            NodeState::Dead(view) => {
                any_dead = true;
                (view.details().clone(), false)
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => (None, false),
        };
        if let Some(details) = details {
            let pid = details.process_id().value() as u32;
            let seen = if alive { Presence::Alive { pid } } else { Presence::Dead { pid } };
            let name = details.name().as_str();
            if name == PLANNER_NODE {
                note(&mut out.planner, seen);
            } else if let Some(d) = domain_of_worker_node(name) {
                if let Some(slot) = out.workers.get_mut(d) {
                    note(slot, seen);
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::iceoryx("listing the nodes of the run", e))?;
    if any_dead {
        node.try_cleanup_dead_nodes();
    }
    Ok(out)
}

/// Every file of the run in `/dev/shm` and under iceoryx2's root folder
/// (`/tmp/iceoryx2/` by default), found by the run's prefix.
pub fn run_files(run: &RunId) -> Vec<PathBuf> {
    let prefix = run.prefix();
    let mut found = Vec::new();
    let root = run
        .config()
        .map(|c| PathBuf::from(c.global.root_path().to_string()))
        .unwrap_or_else(|_| PathBuf::from("/tmp/iceoryx2"));
    for dir in [Path::new("/dev/shm"), root.as_path()] {
        collect_prefixed(dir, &prefix, 3, &mut found);
    }
    found
}

fn collect_prefixed(dir: &Path, prefix: &str, depth: usize, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        } else if is_dir && depth > 0 {
            collect_prefixed(&path, prefix, depth - 1, found);
        }
    }
}

/// Removes every file of the run (see [`run_files`]); call it only once no
/// process of the run is alive. Returns the removed paths.
pub fn remove_run_files(run: &RunId) -> std::io::Result<Vec<PathBuf>> {
    let files = run_files(run);
    for path in &files {
        let result = if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) };
        match result {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    Ok(files)
}

/// Lowers iceoryx2's own log output to errors only (its info and warning lines
/// about dead-node cleanup are expected here and only noise).
pub fn quiet_iceoryx2_logs() {
    set_log_level(LogLevel::Error);
}

#[cfg(test)]
mod tests;
