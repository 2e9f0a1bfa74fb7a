//! The worker loop of `pgcem-worker` with the fake computation of
//! [`pgcem_e2e::fake_compute`] instead of physics; accepts the real worker's options.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use pgcem_e2e::{fake_compute, FAKE_STATE_LEN};
use pgcem_protocol::ipc::quiet_iceoryx2_logs;
use pgcem_protocol::wire::RunDescription;
use pgcem_protocol::{Batch, DomainResult};
use pgcem_worker::domain_rollouts::ComputeError;
use pgcem_worker::ipc_worker::cli::{exit_code, Failure, WorkerArgs};
use pgcem_worker::ipc_worker::{serve, DomainServer, WorkerSetup};

#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    worker: WorkerArgs,
    /// Simulated compute time per batch (ms).
    #[arg(long, default_value_t = 0)]
    compute_ms: u64,
    /// This domain takes `slow_ms` instead.
    #[arg(long)]
    slow_domain: Option<usize>,
    #[arg(long, default_value_t = 0)]
    slow_ms: u64,
    /// Only the first this many batches are slow (default: all).
    #[arg(long)]
    slow_batches: Option<u64>,
    /// Pretend to have a policy with this checksum.
    #[arg(long)]
    policy_checksum: Option<u64>,
    /// Pretend to have compiled a model with this content hash (default: the one the planner names).
    #[arg(long)]
    scene_hash: Option<u64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    quiet_iceoryx2_logs();
    let tag = args.worker.tag("pgcem-fake-worker");
    if let Err(e) = pgcem_protocol::lifecycle::die_with_parent() {
        eprintln!("{tag}: error: {e}");
        return ExitCode::FAILURE;
    }
    let options = match args.worker.options() {
        Ok(o) => o,
        Err(e) => return exit_code(&tag, Err(e)),
    };
    let mut server = Fake { args: &args, batches_done: 0 };
    exit_code(&tag, serve(&options, &mut server).map_err(Failure::Worker))
}

/// Any run is accepted as it is described, with the fake's state length (and the
/// policy checksum and model hash it was told to pretend to have).
struct Fake<'a> {
    args: &'a Args,
    batches_done: u64,
}

impl DomainServer for Fake<'_> {
    fn prepare(&mut self, run: &RunDescription) -> Result<WorkerSetup, String> {
        Ok(WorkerSetup {
            state_len: FAKE_STATE_LEN,
            scene_hash: self.args.scene_hash.unwrap_or(run.scene_hash),
            policy_checksum: self.args.policy_checksum,
        })
    }

    fn compute(
        &mut self,
        batch: &Batch<'_>,
        domain: usize,
        out: &mut DomainResult,
    ) -> Result<(), ComputeError> {
        let a = self.args;
        let slow =
            a.slow_domain == Some(a.worker.domain) && a.slow_batches.is_none_or(|k| self.batches_done < k);
        self.batches_done += 1;
        fake_compute(batch, domain, out, Duration::from_millis(if slow { a.slow_ms } else { a.compute_ms }))
    }
}
