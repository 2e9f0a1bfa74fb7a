//! The command-line options every worker binary shares (the real `pgcem-worker`
//! and test doubles that flatten [`WorkerArgs`] into their own parser), their
//! validation into [`WorkerOptions`], and the exit codes a supervisor sees.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::prelude::SignalHandlingMode;
use pgcem_protocol::ipc::RunId;

use pgcem_zenoh::ZenohOptions;

use super::{TransportChoice, WorkerError, WorkerExit, WorkerOptions};

/// The transports a worker can reach its planner through.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TransportKind {
    /// Shared memory: the planner is on this host.
    #[default]
    Iceoryx2,
    /// Zenoh over TCP: the planner is wherever --connect points.
    Zenoh,
}

/// Exit code for bad options (EX_USAGE).
pub const EXIT_USAGE: u8 = 64;
/// Exit code for a planner speaking another protocol version, or whose run this worker refused.
pub const EXIT_PROTOCOL: u8 = 2;

/// Options of a worker process.
#[derive(clap::Args, Debug, Clone)]
pub struct WorkerArgs {
    /// Run id shared with the planner (`pgcem episode --run-id`): [A-Za-z0-9-], at most 40 characters.
    #[arg(long)]
    pub run_id: String,
    /// Index d of the physics domain this worker evaluates (0-based).
    #[arg(long)]
    pub domain: usize,
    /// With sample sharding: the shard k (0-based) of the domain's samples this worker
    /// rolls out, of `--shards` (the planner's --workers-per-domain).
    #[arg(long, default_value_t = 0)]
    pub shard: usize,
    /// Workers per domain W (sample sharding); 1: this worker rolls out all samples.
    #[arg(long, default_value_t = 1)]
    pub shards: usize,
    /// Serve only this task (a registered one: push, ...), refusing a planner of another;
    /// by default the worker serves the task the planner names.
    #[arg(long)]
    pub task: Option<String>,
    /// Use this object instead of loading the one the planner names (prism, cube,
    /// tblock, or the path of an MJCF file with one free body); its compiled model must
    /// still be the planner's. By default the worker takes the planner's.
    #[arg(long)]
    pub object: Option<String>,
    /// Use this prior file (safetensors) instead of the planner's path, e.g. on a host
    /// that keeps it elsewhere; its checksum must still be the planner's.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// How to reach the planner: iceoryx2 (shared memory, same host) or zenoh (any host).
    #[arg(long, value_enum, default_value_t = TransportKind::Iceoryx2)]
    pub transport: TransportKind,
    /// With --transport zenoh: an endpoint to connect to, e.g. tcp/PLANNER-HOST:7447
    /// (the planner's --listen) or a Zenoh router's; repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// With --transport zenoh: an endpoint to listen on as well (e.g. for a planner
    /// that connects to its workers); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// With --transport zenoh: a Zenoh config file (JSON5: routers, TLS, scouting)
    /// to start from; --connect/--listen are added to it.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Rollout threads (0: all cores; with D workers on one machine give each about cores / D).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// File to create once the worker is ready (for a supervisor to wait on).
    #[arg(long)]
    pub ready_file: Option<PathBuf>,
    /// Seconds to wait for a planner that has not shown up yet before giving up.
    #[arg(long, default_value_t = 120.0)]
    pub planner_timeout: f64,
    /// Idle seconds after which the worker checks that its planner still exists.
    #[arg(long, default_value_t = 0.5)]
    pub heartbeat: f64,
}

/// Why a worker process stops with an error.
#[derive(Debug)]
pub enum Failure {
    /// Bad options (exit [`EXIT_USAGE`]).
    Usage(String),
    Worker(WorkerError),
}

impl WorkerArgs {
    /// The tag that starts each of the worker's log lines.
    pub fn tag(&self, binary: &str) -> String {
        format!("{binary}[domain {} pid {}]", self.domain, std::process::id())
    }

    /// Validated serve options.
    pub fn options(&self) -> Result<WorkerOptions, Failure> {
        let (run, planner_timeout, heartbeat) = self.checked()?;
        Ok(WorkerOptions {
            run,
            domain: self.domain,
            transport: self.transport_choice()?,
            shard: self.shard,
            shards: self.shards,
            planner_timeout,
            heartbeat,
            ready_file: self.ready_file.clone(),
            signals: SignalHandlingMode::HandleTerminationRequests,
        })
    }

    /// Checks the options that need no set-up (run id, domain index, durations), so
    /// a typo is refused before the scene loads.
    pub fn validate(&self) -> Result<(), Failure> {
        self.checked().map(|_| ())
    }

    fn transport_choice(&self) -> Result<TransportChoice, Failure> {
        let zenoh_only = !self.connect.is_empty() || !self.listen.is_empty() || self.zenoh_config.is_some();
        match self.transport {
            TransportKind::Iceoryx2 if zenoh_only => {
                Err(Failure::Usage("--connect, --listen and --zenoh-config need --transport zenoh".into()))
            }
            TransportKind::Iceoryx2 => Ok(TransportChoice::Iceoryx2),
            TransportKind::Zenoh => {
                let options = ZenohOptions {
                    listen: self.listen.clone(),
                    connect: self.connect.clone(),
                    config_file: self.zenoh_config.clone(),
                };
                if options.listen.is_empty() && options.connect.is_empty() && options.config_file.is_none() {
                    return Err(Failure::Usage(format!(
                        "--transport zenoh needs --connect tcp/PLANNER-HOST:{} (or --listen, or --zenoh-config)",
                        pgcem_zenoh::DEFAULT_PORT
                    )));
                }
                options.config().map_err(|e| Failure::Usage(e.to_string()))?;
                Ok(TransportChoice::Zenoh(options))
            }
        }
    }

    fn checked(&self) -> Result<(RunId, Duration, Duration), Failure> {
        self.transport_choice()?;
        let run = RunId::parse(&self.run_id).map_err(|e| Failure::Usage(e.to_string()))?;
        if self.domain >= pgcem_protocol::MAX_DOMAINS {
            return Err(Failure::Usage(format!(
                "--domain {} is out of range: a run has at most {} domains",
                self.domain,
                pgcem_protocol::MAX_DOMAINS
            )));
        }
        if self.shards == 0 || self.shard >= self.shards {
            return Err(Failure::Usage(format!(
                "--shard {} of --shards {}: the shard must lie in 0..shards",
                self.shard, self.shards
            )));
        }
        if self.domain * self.shards + self.shard >= pgcem_protocol::MAX_DOMAINS {
            return Err(Failure::Usage(format!(
                "domain {} shard {} of {} is worker slot {}: a run has at most {} workers (domains x shards)",
                self.domain,
                self.shard,
                self.shards,
                self.domain * self.shards + self.shard,
                pgcem_protocol::MAX_DOMAINS
            )));
        }
        let heartbeat = seconds("heartbeat", self.heartbeat)?;
        if heartbeat < Duration::from_millis(10) {
            return Err(Failure::Usage("--heartbeat must be at least 0.01 s".into()));
        }
        Ok((run, seconds("planner-timeout", self.planner_timeout)?, heartbeat))
    }
}

fn seconds(name: &str, value: f64) -> Result<Duration, Failure> {
    Duration::try_from_secs_f64(value).map_err(|_| {
        Failure::Usage(format!("--{name} must be a non-negative number of seconds, got {value}"))
    })
}

/// Logs how the worker ended and maps it to the process exit code: 0 for a normal
/// end, [`EXIT_USAGE`] for bad options, [`EXIT_PROTOCOL`] for a protocol mismatch,
/// 1 for other errors.
pub fn exit_code(tag: &str, result: Result<WorkerExit, Failure>) -> ExitCode {
    match result {
        Ok(exit) => {
            let why = match exit {
                WorkerExit::Shutdown => "planner finished",
                WorkerExit::PlannerGone => "planner is gone",
                WorkerExit::Terminated => "termination signal",
            };
            eprintln!("{tag}: exiting ({why})");
            ExitCode::SUCCESS
        }
        Err(Failure::Usage(message)) => {
            eprintln!("{tag}: error: {message}");
            ExitCode::from(EXIT_USAGE)
        }
        Err(Failure::Worker(e @ (WorkerError::Protocol(_) | WorkerError::Refused(_)))) => {
            eprintln!("{tag}: error: {e}");
            ExitCode::from(EXIT_PROTOCOL)
        }
        Err(Failure::Worker(e)) => {
            eprintln!("{tag}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        worker: WorkerArgs,
    }

    fn parse(args: &[&str]) -> WorkerArgs {
        Wrapper::try_parse_from(std::iter::once("w").chain(args.iter().copied())).unwrap().worker
    }

    fn usage_error(args: &[&str]) -> String {
        match parse(args).validate() {
            Err(Failure::Usage(m)) => m,
            other => panic!("expected a usage error, got {other:?}"),
        }
    }

    #[test]
    fn defaults_become_the_serve_options() {
        let a = parse(&["--run-id", "r1", "--domain", "2"]);
        let o = a.options().unwrap();
        assert_eq!((o.run.as_str(), o.domain), ("r1", 2));
        assert_eq!((o.planner_timeout, o.heartbeat), (Duration::from_secs(120), Duration::from_millis(500)));
        // Object and prior come from the planner unless overridden.
        assert_eq!((a.task, a.object, a.policy), (None, None, None));
    }

    #[test]
    fn bad_options_are_usage_errors_that_name_the_option() {
        assert!(usage_error(&["--run-id", "a b", "--domain", "0"]).contains("invalid run id"));
        assert!(usage_error(&["--run-id", "r", "--domain", "16"]).contains("--domain 16 is out of range"));
        assert!(
            usage_error(&["--run-id", "r", "--domain", "0", "--heartbeat", "0.001"]).contains("--heartbeat")
        );
        assert!(usage_error(&["--run-id", "r", "--domain", "0", "--planner-timeout=-1"])
            .contains("--planner-timeout"));
        assert!(usage_error(&["--run-id", "r", "--domain", "0", "--shard", "2", "--shards", "2"])
            .contains("0..shards"));
        assert!(usage_error(&["--run-id", "r", "--domain", "4", "--shard", "0", "--shards", "4"])
            .contains("worker slot 16"));
        assert!(usage_error(&["--run-id", "r", "--domain", "0", "--connect", "tcp/h:7447"])
            .contains("need --transport zenoh"));
        assert!(
            usage_error(&["--run-id", "r", "--domain", "0", "--transport", "zenoh"]).contains("--connect")
        );
        assert!(usage_error(&[
            "--run-id",
            "r",
            "--domain",
            "0",
            "--transport",
            "zenoh",
            "--connect",
            "h:7447"
        ])
        .contains("<protocol>/<address>"));
    }

    #[test]
    fn a_zenoh_planner_hands_the_workers_it_starts_a_loopback_endpoint() {
        let planner = TransportChoice::Zenoh(ZenohOptions {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..Default::default()
        });
        let extra = planner.local_worker_args();
        assert_eq!(extra, ["--transport", "zenoh", "--connect", "tcp/127.0.0.1:7447"]);
        let mut args = vec!["--run-id", "r1", "--domain", "0"];
        args.extend(extra.iter().map(String::as_str));
        let expected = ZenohOptions { connect: vec!["tcp/127.0.0.1:7447".into()], ..Default::default() };
        assert_eq!(parse(&args).options().unwrap().transport, TransportChoice::Zenoh(expected));
        assert!(TransportChoice::Iceoryx2.local_worker_args().is_empty());
    }

    #[test]
    fn zenoh_options_reach_the_serve_options() {
        let a = parse(&[
            "--run-id",
            "r1",
            "--domain",
            "0",
            "--transport",
            "zenoh",
            "--connect",
            "tcp/10.0.0.2:7447",
        ]);
        let expected = ZenohOptions { connect: vec!["tcp/10.0.0.2:7447".into()], ..Default::default() };
        assert_eq!(a.options().unwrap().transport, TransportChoice::Zenoh(expected));
        assert_eq!(
            parse(&["--run-id", "r1", "--domain", "0"]).options().unwrap().transport,
            TransportChoice::Iceoryx2
        );
    }
}
