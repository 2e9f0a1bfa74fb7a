//! `pgcem episode`: one closed-loop episode of a registered task (the push task by default).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;

use pgcem_eval::metrics::Band;
use pgcem_eval::plots::{PlotError, Tolerances, TraceSeries};
use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::backend::RolloutBackend;
use pgcem_planner::condition::Condition;
use pgcem_planner::config::{BackendKind, Clock, ControllerKind, PlannerConfig, RiskKind};
use pgcem_planner::episode::{run_episode_with_progress, EpisodeSetup, PlantSource};
use pgcem_planner::out_dir::OutDir;
use pgcem_planner::summary::EpisodeSummary;
use pgcem_protocol::ipc::RunId;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::Prior;
use pgcem_worker::task::plant::PlantTask;
use pgcem_worker::task::push::sampling::{BoundaryBand, TargetSampling};
use pgcem_worker::with_task;

use crate::common::{load_config, load_task_policy_opt, stop_on_signal};
use crate::progress::EpisodeProgress;

/// Arguments of `pgcem episode` (a contract: scripts depend on these names).
#[derive(Args, Debug, Clone)]
pub struct EpisodeArgs {
    /// Planner configuration (TOML); default: the shipped configs/default.toml values.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The task: a registered one (push, ...; overrides the config's [task] name).
    #[arg(long)]
    pub task: Option<String>,
    /// policy | cem | pg-cem | pg-ccem (overrides the config).
    #[arg(long)]
    pub controller: Option<ControllerKind>,
    /// The push task: prism | cube | tblock | PATH to an MJCF file with one free body
    /// (default: the task's own object, the prism for the push task).
    #[arg(long)]
    pub object: Option<ObjectSpec>,
    /// Plant perturbation (Table V): nominal | light | heavy | slippery | sticky | light-slippery.
    #[arg(long, default_value = "nominal")]
    pub condition: Condition,
    /// Number of planner domains D (overrides the config).
    #[arg(long)]
    pub domains: Option<usize>,
    /// nominal | average | cvar | worst-case | exp-weight (overrides the config).
    #[arg(long)]
    pub risk: Option<RiskKind>,
    /// in-process | iceoryx2 | zenoh (overrides the config).
    #[arg(long)]
    pub backend: Option<BackendKind>,
    /// Zenoh backend: an endpoint to listen on for workers, e.g. tcp/0.0.0.0:7447
    /// (repeatable; replaces runtime.zenoh_listen).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh backend: an endpoint to connect to, e.g. a Zenoh router's
    /// tcp/ROUTER:7447 (repeatable; replaces runtime.zenoh_connect).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh backend: a Zenoh config file (JSON5) to start from (runtime.zenoh_config).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// W: worker processes per domain, each rolling out one shard of the
    /// samples (overrides runtime.workers_per_domain; the results do not change).
    #[arg(long)]
    pub workers_per_domain: Option<usize>,
    /// Episode seed: fixes the initial and target poses and the planner's samples.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episode length in seconds (overrides the config).
    #[arg(long)]
    pub duration: Option<f64>,
    /// lock-step (the plant waits for every plan: reproducible) | wall (the plant steps
    /// at the control period on the wall clock; overrides [episode] clock).
    #[arg(long)]
    pub clock: Option<Clock>,
    /// Wall clock: delay every plan by this many ms before it is sent, standing in
    /// for a slower planner (overrides [episode] plan_delay_ms).
    #[arg(long, value_name = "MS")]
    pub plan_delay_ms: Option<f64>,
    /// Wall clock: where the plant runs: thread (a simulation in this process) | zenoh
    /// (any process that speaks the plant messages, e.g. deploy/plant.py; docs/realtime.md).
    #[arg(long, default_value = "thread")]
    pub plant: PlantKind,
    /// --plant zenoh: an endpoint to listen on for the plant, e.g. tcp/0.0.0.0:7448 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub plant_listen: Vec<String>,
    /// --plant zenoh: an endpoint to connect to, e.g. the plant's host tcp/ROBOT:7448 or a router (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub plant_connect: Vec<String>,
    /// Output folder (default: runs/<controller>-<object>-<condition>-s<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Policy weights (safetensors); default: assets/policy/push_prism.safetensors.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Also log the raw sample batches to the MCAP file.
    #[arg(long)]
    pub log_samples: bool,
    /// Rollout threads for the in-process backend (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Run id shared with the workers started elsewhere (iceoryx2 and zenoh backends);
    /// without one the planner starts its own workers. With --plant zenoh the plant
    /// uses it too (one is made up and printed when none is given).
    #[arg(long)]
    pub run_id: Option<String>,
    /// Draw targets near the workspace boundary (the constraint experiment).
    #[arg(long)]
    pub near_boundary: bool,
    /// Only check the arguments, the config, the scene and the prior, say what would
    /// run and exit (deploy/supervise.sh does this before it starts any worker).
    #[arg(long)]
    pub check: bool,
}

/// Applies the command-line overrides of `pgcem episode` to a config and validates it.
pub fn apply_episode_overrides(cfg: &mut PlannerConfig, a: &EpisodeArgs) -> Result<()> {
    if let Some(t) = &a.task {
        cfg.task.name = t.clone();
    }
    if let Some(c) = a.controller {
        cfg.planner.controller = c;
    }
    if let Some(d) = a.domains {
        cfg.randomization.domains = d;
    }
    if let Some(r) = a.risk {
        cfg.randomization.risk = r;
    }
    if let Some(b) = a.backend {
        cfg.runtime.backend = b;
    }
    if let Some(w) = a.workers_per_domain {
        cfg.runtime.workers_per_domain = w;
    }
    if a.workers_per_domain.is_some_and(|w| w > 1) && cfg.runtime.backend == BackendKind::InProcess {
        anyhow::bail!(
            "--workers-per-domain shares each domain's samples among worker processes, and the in-process \
             backend has none; add --backend iceoryx2 (or zenoh), or use --threads for in-process threads"
        );
    }
    let zenoh_flags = !a.listen.is_empty() || !a.connect.is_empty() || a.zenoh_config.is_some();
    if zenoh_flags && cfg.runtime.backend != BackendKind::Zenoh {
        anyhow::bail!(
            "--listen, --connect and --zenoh-config are settings of the zenoh backend; add --backend zenoh \
             (the backend is {})",
            cfg.runtime.backend
        );
    }
    if !a.listen.is_empty() || !a.connect.is_empty() {
        // Either flag names the endpoints in full: the config's defaults do not add to them.
        cfg.runtime.zenoh_listen = a.listen.clone();
        cfg.runtime.zenoh_connect = a.connect.clone();
    }
    if let Some(file) = &a.zenoh_config {
        cfg.runtime.zenoh_config = Some(file.clone());
    }
    if let Some(s) = a.seed {
        cfg.episode.seed = s;
    }
    if let Some(d) = a.duration {
        cfg.episode.duration_s = d;
    }
    if let Some(c) = a.clock {
        cfg.episode.clock = c;
    }
    if let Some(d) = a.plan_delay_ms {
        cfg.episode.plan_delay_ms = d;
    }
    let plant_flags = !a.plant_listen.is_empty() || !a.plant_connect.is_empty();
    match a.plant {
        PlantKind::Thread if plant_flags => {
            anyhow::bail!(
                "--plant-listen and --plant-connect are settings of --plant zenoh (the plant is a thread)"
            )
        }
        PlantKind::Zenoh if cfg.episode.clock != Clock::Wall => {
            anyhow::bail!(
                "--plant zenoh: a plant in another process runs on the wall clock; add --clock wall"
            )
        }
        PlantKind::Zenoh if !plant_flags => {
            anyhow::bail!("--plant zenoh needs an endpoint: --plant-listen tcp/0.0.0.0:7448 or --plant-connect tcp/HOST:PORT")
        }
        _ => {}
    }
    for e in a.plant_listen.iter().chain(&a.plant_connect) {
        pgcem_zenoh::check_endpoint(e).map_err(|e| anyhow::anyhow!("--plant-listen/--plant-connect: {e}"))?;
    }
    cfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Where the plant of a wall-clock episode runs (`--plant`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlantKind {
    Thread,
    Zenoh,
}

/// The plant `--plant` names, with its run id for Zenoh.
fn plant_source(a: &EpisodeArgs) -> Result<PlantSource> {
    Ok(match a.plant {
        PlantKind::Thread => PlantSource::Thread,
        PlantKind::Zenoh => {
            let run = match &a.run_id {
                Some(id) => RunId::parse(id).map_err(|e| anyhow::anyhow!("--run-id {id}: {e}"))?,
                None => RunId::unique(),
            };
            let options = pgcem_zenoh::ZenohOptions {
                listen: a.plant_listen.clone(),
                connect: a.plant_connect.clone(),
                config_file: None,
            };
            println!("plant: over Zenoh, run id {}, {}", run.as_str(), options.describe());
            PlantSource::Zenoh { options, run }
        }
    })
}

/// `pgcem episode`.
pub fn run(a: &EpisodeArgs) -> Result<()> {
    let mut cfg = load_config(a.config.as_deref())?;
    apply_episode_overrides(&mut cfg, a)?;
    let task = cfg.task.name.clone();
    with_task!(&task, T => run_task::<T>(a, cfg))?
}

/// `pgcem episode` of the task `T`.
fn run_task<T: PlantTask>(a: &EpisodeArgs, cfg: PlannerConfig) -> Result<()> {
    let object = a.object.clone().unwrap_or(T::DEFAULT_OBJECT);
    let condition = a.condition;
    let nominal = Arc::new(T::load(&object).with_context(|| format!("loading the {object} scene"))?);
    let needs_prior = cfg.planner.controller != pgcem_planner::config::ControllerKind::Cem;
    let prior = load_task_policy_opt::<T>(a.policy.as_deref(), needs_prior)?;
    if a.check {
        println!(
            "episode arguments ok: {} on {} ({}, D={}, risk {}, backend {}, prior {})",
            cfg.planner.controller,
            object,
            condition.as_str(),
            cfg.randomization.domains,
            cfg.randomization.risk,
            cfg.runtime.backend,
            prior.as_ref().map_or("none".to_string(), |p| format!("{:016x}", p.checksum()))
        );
        return Ok(());
    }
    let seed = cfg.episode.seed;
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-{}-s{seed}",
            cfg.planner.controller,
            object,
            condition.as_str()
        ))
    });
    let target_sampling =
        if a.near_boundary { BoundaryBand::NEAR.sampling(cfg.workspace()) } else { TargetSampling::Standard };
    // Before anything is started or removed: a folder another live run writes is refused.
    let out_dir = Arc::new(OutDir::lock(&out)?);
    let setup = EpisodeSetup {
        config: cfg.clone(),
        object,
        condition,
        seed,
        target_sampling,
        out_dir: Some(out_dir),
        log_samples: a.log_samples,
        plant: plant_source(a)?,
        cancel: Some(stop_on_signal(
            "interrupt: ending the episode at the next control step and finishing plan.mcap (again to exit at once)",
            "second interrupt: exiting; plan.mcap is readable up to its last flushed step",
        )?),
    };
    let mut backend = make_backend(&cfg, a, &nominal, prior.clone(), setup.cancel.clone())?;
    let mut progress = EpisodeProgress::on_stderr();
    let s =
        run_episode_with_progress(&setup, &nominal, prior, backend.as_mut(), &mut |p| progress.update(p))?;
    println!(
        "{} on {} ({}, D={}, {}): success={} final pos err {:.3} m, ori err {:.1} deg, total cost {:.1}, plan step median {:.1} ms (p99 {:.1}), overhead {:.2}%",
        s.controller,
        s.object,
        s.condition,
        s.domains,
        s.backend,
        s.success,
        s.final_pos_err_m,
        s.final_ori_err_deg,
        s.total_cost,
        s.plan_ms_median,
        s.plan_ms_p99,
        s.ipc_overhead_pct
    );
    if let Some(r) = &s.realtime {
        println!(
            "wall clock: {} plans ({:.1} per s), latency p50 {:.1} ms / p99 {:.1} ms (+{} ms injected), \
             lead {:.1} steps, stale actions {:.1}% (holds {:.1}%), plant late by at most {:.1} ms ({} steps over half a period)",
            r.plans,
            r.replan_hz,
            r.latency_ms_p50,
            r.latency_ms_p99,
            r.plan_delay_ms,
            r.lead_steps_mean,
            r.stale_pct,
            r.hold_pct,
            r.plant_late_ms_max,
            r.plant_overruns
        );
    }
    println!("summary: {}", out.join("summary.json").display());
    println!(
        "mcap:    {} (open it in Foxglove: 3D panel on /scene/entities, Plot panel on /plan/step)",
        out.join("plan.mcap").display()
    );
    let plot = out.join("errors.png");
    match plot_errors(&s, &plot, &T::TOLERANCE) {
        Ok(()) => println!("plot:    {}", plot.display()),
        // No font is a property of the machine, not a lost output: say so and go on.
        Err(e @ PlotError::NoFont { .. }) => tracing::warn!("no error plot: {e}"),
        Err(e) => {
            return Err(e).context("the episode ran and its log and summary are written, but not its plot")
        }
    }
    Ok(())
}

/// The rollout backend named by the config.
pub fn make_backend<T: PlantTask>(
    cfg: &PlannerConfig,
    a: &EpisodeArgs,
    nominal: &Arc<T>,
    prior: Option<Arc<dyn Prior>>,
    cancel: Option<Arc<std::sync::atomic::AtomicBool>>,
) -> Result<Box<dyn RolloutBackend>> {
    let value =
        pgcem_planner::terminal_value::load_terminal_value::<T>(cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    match cfg.runtime.backend {
        BackendKind::InProcess => Ok(Box::new(
            InProcessBackend::new(nominal.clone(), prior, a.threads)
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .with_value(value),
        )),
        BackendKind::Iceoryx2 | BackendKind::Zenoh => {
            use pgcem_planner::backend::ipc::{
                describe_run, describe_value, sibling_worker_exe, CancelFlag, IpcBackend, IpcOptions,
                TransportChoice, ZenohOptions,
            };
            let prior_path = a.policy.clone().or_else(T::default_prior).unwrap_or_default();
            let mut run = describe_run(&**nominal, prior.as_deref().map(|p| (p, prior_path.as_path())))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            run.shards_per_domain = cfg.runtime.workers_per_domain as u32;
            if let (Some(v), Some(path)) = (&value, &cfg.cost.value_file) {
                describe_value(&mut run, v.as_ref(), path).map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            let options = IpcOptions {
                deadline_s: cfg.runtime.worker_deadline_ms as f64 / 1000.0,
                on_worker_loss: cfg.runtime.on_worker_loss,
                run,
                transport: match cfg.runtime.backend {
                    BackendKind::Zenoh => TransportChoice::Zenoh(ZenohOptions {
                        listen: cfg.runtime.zenoh_listen.clone(),
                        connect: cfg.runtime.zenoh_connect.clone(),
                        config_file: cfg.runtime.zenoh_config.clone(),
                    }),
                    _ => TransportChoice::Iceoryx2,
                },
                cancel: CancelFlag(cancel),
                ..IpcOptions::default()
            };
            let d = cfg.randomization.domains;
            let backend = match &a.run_id {
                // Workers started by deploy/supervise.sh under this run id.
                Some(id) => {
                    let run = pgcem_protocol::ipc::RunId::parse(id)
                        .map_err(|e| anyhow::anyhow!("--run-id {id}: {e}"))?;
                    IpcBackend::connect(&run, d, &options)
                }
                // No run id: start the D workers as child processes; they take the
                // run from the handshake.
                None => IpcBackend::spawn_workers(&sibling_worker_exe()?, &[], d, &options),
            }
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok(Box::new(backend))
        }
    }
}

/// The episode's position and orientation error against time (the single-episode
/// version of Fig. 2).
fn plot_errors(s: &EpisodeSummary, path: &Path, tolerances: &Tolerances) -> Result<(), PlotError> {
    let trace = |v: &[f64]| Band { mean: v.to_vec(), std: vec![0.0; v.len()] };
    let series = TraceSeries {
        label: format!("{} (seed {})", s.controller, s.seed),
        dt_s: s.trace_dt_s,
        pos: trace(&s.pos_err_trace),
        ori: trace(&s.ori_err_trace),
        first_success_s: s.time_to_success_s,
    };
    let title =
        format!("{} pushing the {} ({}), success = {}", s.controller, s.object, s.condition, s.success);
    pgcem_eval::plots::error_traces(path, &title, &[series], tolerances)
}
