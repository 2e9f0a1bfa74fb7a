//! Worker processes started by the planner itself ([`super::IpcBackend::spawn_workers`]).

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use pgcem_protocol::ipc::RunId;

use crate::backend::BackendError;

/// The spawned workers, index = domain; stopped and reaped on drop.
pub(super) struct Children {
    procs: Vec<(usize, Child)>,
    grace: Duration,
}

impl Children {
    /// No children (workers are managed elsewhere).
    pub(super) fn none() -> Self {
        Self { procs: Vec::new(), grace: Duration::ZERO }
    }

    /// Starts `exe --run-id <run> --domain <d> [--shard <k> --shards <W>] <args...>`
    /// for every domain (and every shard k < W of it, with sample sharding).
    pub(super) fn spawn(
        exe: &Path,
        args: &[String],
        run: &RunId,
        domains: usize,
        shards: usize,
        grace: Duration,
    ) -> Result<Self, BackendError> {
        let mut children = Self { procs: Vec::with_capacity(domains * shards), grace };
        for slot in 0..domains * shards {
            let (d, k) = (slot / shards, slot % shards);
            let mut command = Command::new(exe);
            command.arg("--run-id").arg(run.as_str()).arg("--domain").arg(d.to_string());
            if shards > 1 {
                command.args([
                    "--shard".to_string(),
                    k.to_string(),
                    "--shards".to_string(),
                    shards.to_string(),
                ]);
            }
            let child = command
                .args(args)
                // The worker stops itself when this process dies (see pgcem_protocol::lifecycle).
                .env(pgcem_protocol::lifecycle::PARENT_PID_ENV, std::process::id().to_string())
                .stdin(Stdio::null())
                .spawn()
                .map_err(|e| {
                    children.kill_all();
                    BackendError::Other(format!("cannot start worker {} for domain {d}: {e}", exe.display()))
                })?;
            children.procs.push((d, child));
        }
        Ok(children)
    }

    pub(super) fn is_empty(&self) -> bool {
        self.procs.is_empty()
    }

    /// Fails if a worker has already exited (used while waiting for readiness).
    pub(super) fn check_alive(&mut self) -> Result<(), BackendError> {
        for (d, child) in &mut self.procs {
            if let Ok(Some(status)) = child.try_wait() {
                return Err(BackendError::WorkerLost {
                    domain: *d,
                    reason: format!("worker process {} exited ({status}) before it became ready", child.id()),
                });
            }
        }
        Ok(())
    }

    /// Waits up to the grace period for every worker to exit, kills the rest, reaps all.
    pub(super) fn stop(&mut self) {
        let until = Instant::now() + self.grace;
        while Instant::now() < until && self.procs.iter_mut().any(|(_, c)| matches!(c.try_wait(), Ok(None))) {
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill_all();
    }

    /// Kills every worker still running and reaps all.
    pub(super) fn kill_all(&mut self) {
        for (d, mut child) in self.procs.drain(..) {
            if matches!(child.try_wait(), Ok(None)) {
                tracing::warn!(domain = d, pid = child.id(), "worker still running; killing it");
                let _ = child.kill();
            }
            let _ = child.wait();
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop();
    }
}
