//! The worker loop of `pgcem-worker` with the fake computation of
//! [`pgcem_e2e::fake_compute`] instead of physics; accepts the real worker's options.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use pgcem_e2e::{fake_compute, FAKE_STATE_LEN};
use pgcem_protocol::ipc::quiet_iceoryx2_logs;
use pgcem_protocol::{Batch, DomainResult};
use pgcem_worker::ipc_worker::cli::{exit_code, Failure, WorkerArgs};
use pgcem_worker::ipc_worker::serve;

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
}

fn main() -> ExitCode {
    let args = Args::parse();
    quiet_iceoryx2_logs();
    let tag = args.worker.tag("pgcem-fake-worker");
    if let Err(e) = pgcem_protocol::lifecycle::die_with_parent() {
        eprintln!("{tag}: error: {e}");
        return ExitCode::FAILURE;
    }
    let options = match args.worker.options(FAKE_STATE_LEN, args.policy_checksum) {
        Ok(o) => o,
        Err(e) => return exit_code(&tag, Err(e)),
    };
    let slow = args.slow_domain == Some(args.worker.domain);
    let mut batches_done = 0u64;
    let compute = |batch: &Batch<'_>, domain: usize, out: &mut DomainResult| {
        let slow_now = slow && args.slow_batches.is_none_or(|k| batches_done < k);
        batches_done += 1;
        let delay = Duration::from_millis(if slow_now { args.slow_ms } else { args.compute_ms });
        fake_compute(batch, domain, out, delay)
    };
    exit_code(&tag, serve(&options, compute).map_err(Failure::Worker))
}
