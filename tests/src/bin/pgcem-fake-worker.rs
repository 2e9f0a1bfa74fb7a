//! The worker loop of `pgcem-worker` with the fake computation of
//! [`pgcem_e2e::fake_compute`] instead of physics; accepts the real worker's options.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use iceoryx2::prelude::SignalHandlingMode;
use pgcem_e2e::{fake_compute, FAKE_STATE_LEN};
use pgcem_protocol::ipc::{quiet_iceoryx2_logs, RunId};
use pgcem_worker::ipc_worker::{serve, BatchView, DomainOutput, WorkerError, WorkerOptions};

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    domain: usize,
    #[arg(long, default_value = "prism")]
    object: String,
    #[arg(long)]
    policy: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    threads: usize,
    #[arg(long)]
    ready_file: Option<PathBuf>,
    #[arg(long, default_value_t = 30.0)]
    planner_timeout: f64,
    #[arg(long, default_value_t = 0.1)]
    heartbeat: f64,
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
    let tag = format!("pgcem-fake-worker[domain {} pid {}]", args.domain, std::process::id());
    let run = match RunId::parse(&args.run_id) {
        Ok(run) => run,
        Err(e) => {
            eprintln!("{tag}: error: {e}");
            return ExitCode::from(64);
        }
    };
    let slow = args.slow_domain == Some(args.domain);
    let mut batches_done = 0u64;
    let options = WorkerOptions {
        run,
        domain: args.domain,
        state_len: FAKE_STATE_LEN,
        policy_checksum: args.policy_checksum,
        planner_timeout: Duration::from_secs_f64(args.planner_timeout),
        heartbeat: Duration::from_secs_f64(args.heartbeat),
        ready_file: args.ready_file.clone(),
        signals: SignalHandlingMode::HandleTerminationRequests,
    };
    let compute = |view: &BatchView<'_>, out: &mut DomainOutput| {
        let slow_now = slow && args.slow_batches.is_none_or(|k| batches_done < k);
        batches_done += 1;
        let delay = Duration::from_millis(if slow_now { args.slow_ms } else { args.compute_ms });
        fake_compute(view, out, delay)
    };
    match serve(&options, compute) {
        Ok(exit) => {
            eprintln!("{tag}: exiting ({exit:?})");
            ExitCode::SUCCESS
        }
        Err(e @ WorkerError::Protocol(_)) => {
            eprintln!("{tag}: error: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("{tag}: error: {e}");
            ExitCode::FAILURE
        }
    }
}
