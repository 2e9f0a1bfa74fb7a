//! Stand-in for `pgcem episode --backend iceoryx2 --run-id ID --domains D ...`
//! in supervisor tests: connects to the workers, evaluates fake batches, prints
//! `connected <worker pids>` and `done <batches>` on stdout and exits with
//! `--exit-code`.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use pgcem_e2e::BatchData;
use pgcem_planner::backend::ipc::{IpcBackend, IpcOptions, RunId};
use pgcem_planner::backend::RolloutBackend;

#[derive(Parser, Debug)]
struct Args {
    /// Must be `episode`.
    command: String,
    #[arg(long)]
    backend: String,
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    domains: usize,
    #[arg(long, default_value_t = 1)]
    workers_per_domain: u32,
    #[arg(long, default_value_t = 3)]
    batches: u64,
    /// Pause between batches (ms).
    #[arg(long, default_value_t = 0)]
    pause_ms: u64,
    #[arg(long, default_value_t = 0)]
    exit_code: u8,
    /// As `pgcem episode --check`: accept (or, with `--refuse-check`, refuse) and exit.
    #[arg(long)]
    check: bool,
    #[arg(long)]
    refuse_check: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.command != "episode" || args.backend != "iceoryx2" {
        eprintln!("fake planner: expected `episode --backend iceoryx2`, got {args:?}");
        return ExitCode::from(64);
    }
    if args.check {
        if args.refuse_check {
            eprintln!("fake planner: these arguments are refused");
            return ExitCode::from(1);
        }
        println!("episode arguments ok");
        return ExitCode::SUCCESS;
    }
    let run = RunId::parse(&args.run_id).expect("valid run id");
    let mut options = IpcOptions { ready_timeout_s: 10.0, deadline_s: 5.0, ..IpcOptions::default() };
    options.run.shards_per_domain = args.workers_per_domain;
    let mut backend = match IpcBackend::connect(&run, args.domains, &options) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("fake planner: {e}");
            return ExitCode::from(3);
        }
    };
    let pids: Vec<String> = backend.worker_pids().iter().map(u32::to_string).collect();
    println!("connected {}", pids.join(" "));
    let data = BatchData::constant(1.0, 8, 2, args.domains, |i| i as f32);
    for step in 0..args.batches {
        if let Err(e) = backend.evaluate(&data.batch(step, 0, false)) {
            eprintln!("fake planner: {e}");
            return ExitCode::from(4);
        }
        std::thread::sleep(Duration::from_millis(args.pause_ms));
    }
    println!("done {}", args.batches);
    ExitCode::from(args.exit_code)
}
