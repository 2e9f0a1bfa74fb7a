//! The `pgcem` command line: argument types and the commands built from the library.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use rand::SeedableRng;

use pgcem_worker::assets::{default_policy_path, ObjectSpec};
use pgcem_worker::policy::{load_prior, Prior};
use pgcem_worker::task::sampling::TargetSampling;
use pgcem_worker::task::PushModel;

use crate::backend::in_process::InProcessBackend;
use crate::backend::RolloutBackend;
use crate::config::PlannerConfig;
use crate::episode::{run_episode, Condition, EpisodeSetup};

/// Policy-guided CEM: sampling-based MPC guided by an RL policy, for the Franka push task.
#[derive(Parser, Debug)]
#[command(name = "pgcem", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run one closed-loop push episode; writes DIR/summary.json and DIR/plan.mcap.
    Episode(EpisodeArgs),
    /// Rollout-engine throughput against raw mj_step on the same cores.
    BenchRollout(BenchRolloutArgs),
    /// Batched policy inference time against the physics time of one control step.
    BenchPolicy(BenchPolicyArgs),
    /// Train the RL prior with PPO on the push task (checkpoints; resumable).
    Train(TrainArgs),
    /// Behaviour-clone the scripted push expert into a policy file (PPO warm start).
    Bc(BcArgs),
    /// Run (or resume) an evaluation suite: seeded episodes for every cell.
    Eval(EvalArgs),
    /// Merge suite run folders (shards) and write tables, CSV/JSON and plots.
    Report(ReportArgs),
    /// Plan-step time with the iceoryx2 backend against the in-process backend, same work.
    BenchIpc(BenchIpcArgs),
    /// Plan-step latency and rollout throughput against D (and N): CSV + PNG.
    Scaling(ScalingArgs),
    /// Re-plan one logged step from DIR/plan.mcap and check the action bit for bit.
    Replay(crate::replay::ReplayArgs),
}

#[derive(Args, Debug)]
pub struct BenchIpcArgs {
    #[arg(long, default_value_t = 96)]
    pub n: usize,
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    /// Domain counts to measure (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub domains: Vec<usize>,
    #[arg(long, default_value_t = 15)]
    pub repeats: usize,
    #[arg(long, default_value = "prism")]
    pub object: String,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct ScalingArgs {
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub domains: Vec<usize>,
    /// Sample counts N (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "96")]
    pub samples: Vec<usize>,
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    #[arg(long, default_value = "prism")]
    pub object: String,
    #[arg(long, default_value = "results/scaling")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct BcArgs {
    /// Output policy file.
    #[arg(long, default_value = "runs/bc/bc_prior_prism.safetensors")]
    pub out: PathBuf,
    /// BcConfig fields as TOML (default: BcConfig::default()).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Suite file, e.g. configs/suites/performance.toml.
    #[arg(long)]
    pub suite: PathBuf,
    /// Output folder (default: results/<suite name>/run).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Episodes per cell (default: the suite's, the paper's 100).
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Run only shard i of n (0-based: 0/2 and 1/2), for splitting across processes.
    #[arg(long)]
    pub shard: Option<String>,
    /// Episodes at once (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Episode length (s) instead of the suite's.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Keep going after a failed episode.
    #[arg(long)]
    pub keep_going: bool,
    /// Policy weights; default: the suite's `policy`, else the shipped one.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Run only these cells (comma-separated ids; default: all).
    #[arg(long, value_delimiter = ',')]
    pub cells: Vec<String>,
}

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run folders of `pgcem eval` (shards of one suite are merged).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder; the report goes to OUT/<suite>/.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Output folder: policy.safetensors, checkpoint/, learning_curve.{csv,png}.
    #[arg(long, default_value = "runs/train")]
    pub out: PathBuf,
    /// Continue from OUT/checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// PPO settings (TOML with PpoConfig fields); command-line flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Total environment steps (all envs together).
    #[arg(long)]
    pub env_steps: Option<u64>,
    /// Parallel environments.
    #[arg(long, default_value_t = 64)]
    pub num_envs: usize,
    /// Stop this invocation after this many minutes (a checkpoint is written).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Warm start from this policy file (e.g. behaviour-cloned demonstrations).
    #[arg(long)]
    pub init: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Rayon threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Arguments of `pgcem episode` (a contract: scripts depend on these names).
#[derive(Args, Debug, Clone)]
pub struct EpisodeArgs {
    /// Planner configuration (TOML); default: the shipped configs/default.toml values.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// policy | cem | pg-cem | pg-ccem (overrides the config).
    #[arg(long)]
    pub controller: Option<String>,
    /// prism | cube | tblock | PATH to an MJCF file with one free body.
    #[arg(long, default_value = "prism")]
    pub object: String,
    /// Plant perturbation (Table V): nominal | light | heavy | slippery | sticky | light-slippery.
    #[arg(long, default_value = "nominal")]
    pub condition: String,
    /// Number of planner domains D (overrides the config).
    #[arg(long)]
    pub domains: Option<usize>,
    /// nominal | average | cvar | worst-case | exp-weight (overrides the config).
    #[arg(long)]
    pub risk: Option<String>,
    /// in-process | iceoryx2 (overrides the config).
    #[arg(long)]
    pub backend: Option<String>,
    /// Episode seed: fixes the initial and target poses and the planner's samples.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episode length in seconds (overrides the config).
    #[arg(long)]
    pub duration: Option<f64>,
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
    /// Run id shared with the workers (iceoryx2 backend).
    #[arg(long)]
    pub run_id: Option<String>,
    /// Draw targets near the workspace boundary (the constraint experiment).
    #[arg(long)]
    pub near_boundary: bool,
}

#[derive(Args, Debug)]
pub struct BenchRolloutArgs {
    #[arg(long, default_value_t = 96)]
    pub n: usize,
    /// Control steps per rollout (25 = 0.5 s).
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    /// Threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    /// Policy for the with-policy figure (default: the shipped one if present).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    #[arg(long, default_value = "prism")]
    pub object: String,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct BenchPolicyArgs {
    #[arg(long, default_value_t = 96)]
    pub n: usize,
    #[arg(long, default_value_t = 51)]
    pub repeats: usize,
    #[arg(long)]
    pub policy: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// Loads the planner config (file or the built-in default).
pub fn load_config(path: Option<&Path>) -> Result<PlannerConfig> {
    let cfg = match path {
        Some(p) => PlannerConfig::load(p).with_context(|| format!("loading config {}", p.display()))?,
        None => PlannerConfig::default(),
    };
    Ok(cfg)
}

/// Applies the command-line overrides of `pgcem episode` to a config and validates it.
pub fn apply_episode_overrides(cfg: &mut PlannerConfig, a: &EpisodeArgs) -> Result<()> {
    if let Some(c) = &a.controller {
        cfg.planner.controller = c.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if let Some(d) = a.domains {
        cfg.randomization.domains = d;
    }
    if let Some(r) = &a.risk {
        cfg.randomization.risk = r.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if let Some(b) = &a.backend {
        cfg.runtime.backend = b.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if let Some(s) = a.seed {
        cfg.episode.seed = s;
    }
    if let Some(d) = a.duration {
        cfg.episode.duration_s = d;
    }
    cfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Loads the policy prior from `path`, or from the shipped default if it exists.
pub fn load_policy_opt(path: Option<&Path>, required: bool) -> Result<Option<Arc<dyn Prior>>> {
    let p = path.map(Path::to_path_buf).unwrap_or_else(default_policy_path);
    if !p.exists() {
        if required || path.is_some() {
            anyhow::bail!(
                "policy file {} does not exist (train one with `pgcem train` or pass --policy)",
                p.display()
            );
        }
        return Ok(None);
    }
    let prior = load_prior(&p).with_context(|| format!("loading policy {}", p.display()))?;
    Ok(Some(Arc::new(prior)))
}

/// `pgcem episode`.
pub fn cmd_episode(a: &EpisodeArgs) -> Result<()> {
    let mut cfg = load_config(a.config.as_deref())?;
    apply_episode_overrides(&mut cfg, a)?;
    let object: ObjectSpec = a.object.parse().expect("infallible");
    let condition: Condition = a.condition.parse()?;
    let nominal = Arc::new(PushModel::load(&object).with_context(|| format!("loading the {object} scene"))?);
    let needs_prior = cfg.planner.controller != crate::config::ControllerKind::Cem;
    let prior = load_policy_opt(a.policy.as_deref(), needs_prior)?;
    let seed = cfg.episode.seed;
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-{}-s{seed}",
            cfg.planner.controller,
            object,
            condition.as_str()
        ))
    });
    let target_sampling = if a.near_boundary {
        TargetSampling::NearBoundary { workspace: cfg.cost_params().workspace, inside: 0.05, outside: 0.02 }
    } else {
        TargetSampling::Standard
    };
    let setup = EpisodeSetup {
        config: cfg.clone(),
        object,
        condition,
        seed,
        target_sampling,
        out_dir: Some(out.clone()),
        log_samples: a.log_samples,
        cancel: Some(stop_on_signal(
            "interrupt: ending the episode at the next control step and finishing plan.mcap (again to exit at once)",
            "second interrupt: exiting; plan.mcap is readable up to its last flushed step",
        )?),
    };
    let mut backend = make_backend(&cfg, a, &nominal, prior.clone())?;
    let s = run_episode(&setup, &nominal, prior, backend.as_mut())?;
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
    println!("summary: {}", out.join("summary.json").display());
    println!("mcap:    {}", out.join("plan.mcap").display());
    Ok(())
}

/// The rollout backend named by the config.
pub fn make_backend(
    cfg: &PlannerConfig,
    a: &EpisodeArgs,
    nominal: &Arc<PushModel>,
    prior: Option<Arc<dyn Prior>>,
) -> Result<Box<dyn RolloutBackend>> {
    match cfg.runtime.backend {
        crate::config::BackendKind::InProcess => Ok(Box::new(
            InProcessBackend::new(nominal.clone(), prior, a.threads).map_err(|e| anyhow::anyhow!("{e}"))?,
        )),
        crate::config::BackendKind::Iceoryx2 => {
            use crate::backend::ipc::{sibling_worker_exe, IpcBackend, IpcOptions};
            let options = IpcOptions {
                deadline_s: cfg.runtime.worker_deadline_ms as f64 / 1000.0,
                on_worker_loss: cfg.runtime.on_worker_loss,
                policy_checksum: prior.as_ref().map(|p| p.checksum()),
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
                // No run id: start the D workers as child processes.
                None => {
                    let mut args = vec!["--object".to_string(), a.object.clone()];
                    if prior.is_some() {
                        let p = a.policy.clone().unwrap_or_else(default_policy_path);
                        args.extend(["--policy".to_string(), p.display().to_string()]);
                    }
                    IpcBackend::spawn_workers(&sibling_worker_exe()?, &args, d, &options)
                }
            }
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok(Box::new(backend))
        }
    }
}

fn scene(object: &str) -> Result<Arc<PushModel>> {
    let object: ObjectSpec = object.parse().expect("infallible");
    Ok(Arc::new(PushModel::load(&object).with_context(|| format!("loading the {object} scene"))?))
}

/// A policy for benchmarks: the given or shipped one, else a freshly initialised
/// network of the shipped architecture (inference cost does not depend on the weights).
fn bench_prior(path: Option<&Path>) -> Result<(Arc<dyn Prior>, String)> {
    if let Some(p) = load_policy_opt(path, false)? {
        return Ok((p, "trained".into()));
    }
    use pgcem_worker::policy::gaussian::{HeadConfig, ObsNormaliser};
    use pgcem_worker::policy::mlp::Mlp;
    use pgcem_worker::task::observation::OBS_DIM;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let act = pgcem_protocol::ACTION_DIM;
    let mlp =
        Mlp::init(&[OBS_DIM, 64, 64, 64, 64, 2 * act], 0.01, &mut rng).map_err(|e| anyhow::anyhow!("{e}"))?;
    let p = pgcem_worker::policy::GaussianPolicy::new(
        mlp,
        ObsNormaliser::identity(OBS_DIM),
        HeadConfig::new(act),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((Arc::new(p), "untrained 4x64 (same architecture)".into()))
}

/// `pgcem bench-rollout`.
pub fn cmd_bench_rollout(a: &BenchRolloutArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    let x0 = pgcem_worker::task::scripted::pushing_state(pm.clone());
    let cost = PlannerConfig::default().cost_params();
    let (prior, kind) = bench_prior(a.policy.as_deref())?;
    let r = pgcem_worker::bench::bench_rollout(
        pm,
        &x0,
        a.n,
        a.horizon,
        a.threads,
        a.repeats,
        Some(prior.as_ref()),
        &cost,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "rollout benchmark: N={} T={} ({} physics steps each), {} threads, median of {} repeats",
            r.n_samples,
            r.horizon,
            r.horizon * 4,
            r.threads,
            r.repeats
        );
        println!("  raw mj_step, 1 thread      {:>12.0} steps/s", r.raw_steps_per_s_1thread);
        println!("  raw mj_step, all threads   {:>12.0} steps/s", r.raw_steps_per_s_all_cores);
        println!(
            "  engine, no policy          {:>12.0} steps/s   ratio {:.3}",
            r.engine_steps_per_s, r.ratio
        );
        if let (Some(w), Some(rw)) = (r.engine_with_policy_steps_per_s, r.ratio_with_policy) {
            println!("  engine, with policy ({kind}) {:>8.0} steps/s   ratio {:.3}", w, rw);
        }
    }
    Ok(())
}

/// `pgcem bench-policy`: one batched inference of N observations against the
/// physics of one control step for N samples, both on one thread.
pub fn cmd_bench_policy(a: &BenchPolicyArgs) -> Result<()> {
    let pm = scene("prism")?;
    let x0 = pgcem_worker::task::scripted::pushing_state(pm.clone());
    let cost = PlannerConfig::default().cost_params();
    let (prior, kind) = bench_prior(a.policy.as_deref())?;
    let engine = pgcem_worker::rollout::RolloutEngine::new(1).map_err(|e| anyhow::anyhow!("{e}"))?;
    let controls = vec![0.1f32; a.n * pgcem_protocol::ACTION_DIM];
    let mut out = Vec::new();
    let mut phys = Vec::new();
    for _ in 0..a.repeats.max(1) {
        let t0 = std::time::Instant::now();
        engine
            .rollout(&pm, &x0, &controls, a.n, 1, None, &cost, &mut out)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        phys.push(t0.elapsed().as_secs_f64());
    }
    phys.sort_by(|x, y| x.total_cmp(y));
    let physics_s = phys[phys.len() / 2];
    let inference_s = pgcem_worker::policy::time_inference(prior.as_ref(), a.n, a.repeats.max(1));
    let ratio = inference_s / physics_s;
    if a.json {
        println!(
            "{}",
            serde_json::json!({"n": a.n, "policy": kind, "inference_s": inference_s, "physics_s": physics_s, "ratio": ratio})
        );
    } else {
        println!("policy inference ({kind}) for {} observations: {:.1} us", a.n, inference_s * 1e6);
        println!("physics of one control step for {} samples:   {:.1} us", a.n, physics_s * 1e6);
        println!("ratio inference / physics: {:.3} (target <= 0.15)", ratio);
    }
    Ok(())
}

/// `pgcem train`.
pub fn cmd_train(a: &TrainArgs) -> Result<()> {
    use crate::train::push_env::{PushRewardConfig, PushVecEnv};
    use crate::train::{train_until, PpoConfig};
    if a.threads > 0 {
        rayon::ThreadPoolBuilder::new().num_threads(a.threads).build_global().ok();
    }
    let mut cfg: PpoConfig = toml_or_default(a.config.as_deref())?;
    if let Some(n) = a.env_steps {
        cfg.total_env_steps = n;
    }
    if let Some(m) = a.minutes {
        cfg.max_wall_s = Some(m * 60.0);
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if a.init.is_some() {
        cfg.init_policy = a.init.clone();
    }
    cfg.training_revision =
        crate::eval::runner::git(&["rev-parse", "HEAD"]).unwrap_or_else(|| cfg.training_revision.clone());
    let pm = scene("prism")?;
    let approach = PlannerConfig::default().cost.approach_offset;
    let mut env = PushVecEnv::new(pm, a.num_envs, PushRewardConfig::default(), approach);
    let stop = stop_on_signal(
        "interrupt: finishing this iteration and writing the checkpoint (again to exit at once)",
        "second interrupt: exiting without a final checkpoint",
    )?;
    let r = train_until(&mut env, &cfg, &a.out, a.resume, &stop)?;
    if r.stopped {
        println!("stopped by signal; continue with the same command and --resume");
    }
    let last = r.curve.last();
    println!(
        "trained {} env steps in {:.0} s (physics {:.0} s, update {:.0} s, inference {:.0} s); last mean return {:.1}, success rate {:.2}",
        r.env_steps,
        r.wall_s,
        r.physics_s,
        r.update_s,
        r.inference_s,
        last.map_or(f64::NAN, |c| c.mean_return),
        last.map_or(f64::NAN, |c| c.success_rate)
    );
    println!("curve: {}", r.curve_csv.display());
    println!("policy: {}", a.out.join("policy.safetensors").display());
    Ok(())
}

/// The settings in the TOML file `path`, or the defaults without one.
fn toml_or_default<T: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<T> {
    let Some(p) = path else { return Ok(T::default()) };
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// Runs the episode an evaluation suite asks for, in-process.
pub fn run_spec_episode(
    spec: &crate::eval::suite::EpisodeSpec,
    prior: Option<Arc<dyn Prior>>,
    threads: usize,
    cancel: Option<Arc<AtomicBool>>,
) -> Result<crate::summary::EpisodeSummary> {
    let toml_text = spec.planner_config_toml()?;
    let cfg = PlannerConfig::from_toml_str(&toml_text).map_err(|e| anyhow::anyhow!("{e}"))?;
    let object: ObjectSpec = spec.object.parse().expect("infallible");
    let condition: Condition = spec.condition.parse()?;
    let nominal = Arc::new(PushModel::load(&object).with_context(|| format!("loading the {object} scene"))?);
    let target_sampling = match spec.target_sampling {
        crate::eval::suite::TargetSampling::Default => TargetSampling::Standard,
        crate::eval::suite::TargetSampling::NearBoundary => TargetSampling::NearBoundary {
            workspace: spec.workspace.unwrap_or(cfg.cost_params().workspace),
            inside: 0.05,
            outside: 0.02,
        },
    };
    let setup = EpisodeSetup {
        config: cfg,
        object,
        condition,
        seed: spec.seed,
        target_sampling,
        out_dir: None,
        log_samples: false,
        cancel,
    };
    let mut backend =
        InProcessBackend::new(nominal.clone(), prior.clone(), threads).map_err(|e| anyhow::anyhow!("{e}"))?;
    run_episode(&setup, &nominal, prior, &mut backend)
}

/// A flag raised by the first Ctrl-C or SIGTERM (printing `first`); a second
/// signal prints `second` and exits at once with status 130.
fn stop_on_signal(first: &'static str, second: &'static str) -> Result<Arc<AtomicBool>> {
    use std::sync::atomic::Ordering;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("{second}");
            std::process::exit(130);
        }
        eprintln!("{first}");
    })
    .context("installing the Ctrl-C/SIGTERM handler")?;
    Ok(stop)
}

/// `pgcem eval`.
pub fn cmd_eval(a: &EvalArgs) -> Result<()> {
    use crate::eval::runner::{run_suite, RunOptions, Shard};
    use crate::eval::suite::Suite;
    let suite = Suite::load(&a.suite).with_context(|| format!("loading suite {}", a.suite.display()))?;
    let needs_prior = suite
        .cells
        .iter()
        .filter(|c| a.cells.is_empty() || a.cells.contains(&c.id))
        .any(|c| c.controller != "cem");
    let policy_path = a.policy.clone().or_else(|| suite.policy.clone());
    let prior = load_policy_opt(policy_path.as_deref(), needs_prior)?;
    let policy = prior.as_ref().map(|p| crate::eval::runner::PolicyRecord {
        path: policy_path.clone().unwrap_or_else(default_policy_path),
        checksum: format!("{:016x}", p.checksum()),
    });
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("results").join(&suite.name).join("run"));
    let shard: Option<Shard> = match &a.shard {
        Some(s) => Some(s.parse().map_err(|e| anyhow::anyhow!("--shard {s}: {e}"))?),
        None => None,
    };
    let jobs = if a.jobs == 0 { rayon::current_num_threads() } else { a.jobs };
    // Parallel episodes each roll out on one thread; a single episode uses every core.
    let threads = if jobs > 1 { 1 } else { 0 };
    let opts = RunOptions {
        episodes: a.episodes,
        shard,
        jobs,
        duration_s: a.duration,
        keep_going: a.keep_going,
        progress: true,
        command_line: std::env::args().collect(),
        cells: a.cells.clone(),
        policy,
        interrupt: Some(stop_on_signal(
            "interrupt: stopping the episodes in flight (they run again on resume) and writing run.json (again to exit at once)",
            "second interrupt: exiting without run.json",
        )?),
    };
    let cancel = opts.interrupt.clone();
    let outcome = run_suite(&suite, &out, &opts, &|spec| {
        run_spec_episode(spec, prior.clone(), threads, cancel.clone())
    })?;
    println!(
        "suite {}: {} planned, {} already done, {} completed, {} failed, {:.0} s; episodes in {}",
        suite.name,
        outcome.planned,
        outcome.skipped,
        outcome.completed,
        outcome.failed.len(),
        outcome.wall_s,
        out.join("episodes.jsonl").display()
    );
    Ok(())
}

/// `pgcem report`.
pub fn cmd_report(a: &ReportArgs) -> Result<()> {
    let outcome = crate::eval::report::report(&a.dirs, &a.out)?;
    for s in &outcome.suites {
        println!(
            "{}: {} episodes ({} duplicates dropped) -> {}",
            s.suite,
            s.episodes,
            s.duplicates,
            s.dir.display()
        );
        for f in &s.files {
            println!("  {}", f.display());
        }
    }
    Ok(())
}

/// `pgcem bench-ipc`.
pub fn cmd_bench_ipc(a: &BenchIpcArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    for &d in &a.domains {
        let r = crate::scaling::bench_ipc(pm.clone(), &a.object, a.n, a.horizon, d, a.repeats)?;
        if a.json {
            println!(
                "{}",
                serde_json::json!({"domains": d, "n": a.n, "horizon": a.horizon, "repeats": r.repeats,
                    "in_process_median_s": r.in_process_median_s, "ipc_median_s": r.ipc_median_s,
                    "step_time_overhead_pct": r.step_time_overhead_pct, "ipc_overhead_pct": r.ipc_overhead_pct})
            );
        } else {
            println!("D={d} N={} T={}: {r}", a.n, a.horizon);
        }
    }
    Ok(())
}

/// `pgcem scaling`.
pub fn cmd_scaling(a: &ScalingArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    let rows =
        crate::scaling::scaling_study(pm, &a.object, &a.domains, &a.samples, a.horizon, a.repeats, &a.out)?;
    println!(
        "{:<11} {:>3} {:>5} {:>12} {:>12} {:>14}",
        "backend", "D", "N", "plan ms p50", "plan ms p90", "steps/s"
    );
    for r in &rows {
        println!(
            "{:<11} {:>3} {:>5} {:>12.1} {:>12.1} {:>14.0}",
            r.backend, r.domains, r.n_samples, r.plan_ms_median, r.plan_ms_p90, r.steps_per_s
        );
    }
    println!("wrote {} and {}", a.out.join("scaling.csv").display(), a.out.join("scaling.png").display());
    Ok(())
}

/// `pgcem bc`.
pub fn cmd_bc(a: &BcArgs) -> Result<()> {
    use crate::train::bc::{behaviour_clone, BcConfig};
    let mut cfg: BcConfig = toml_or_default(a.config.as_deref())?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let r = behaviour_clone(&cfg, &a.out)?;
    let report = a.out.with_extension("json");
    std::fs::write(&report, serde_json::to_string_pretty(&r)? + "\n")
        .with_context(|| format!("writing {}", report.display()))?;
    println!("policy: {}  report: {}", r.policy_path.display(), report.display());
    Ok(())
}

/// The one line `pgcem` prints for a failed command: the error and each of its causes,
/// joined by ": ", leaving out a cause whose text the message before it already ends with
/// (this crate's thiserror messages spell out their source, anyhow's `{:#}` would repeat it).
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    let mut previous = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !previous.ends_with(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
        previous = text;
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_line_names_each_cause_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let suite = crate::eval::suite::SuiteError::Read { path: "s.toml".into(), source: io };
        let e = anyhow::Error::new(suite).context("loading suite s.toml");
        assert_eq!(error_line(&e), "loading suite s.toml: cannot read suite file s.toml: no such file");
        // A cause the message does not spell out is kept.
        let e = anyhow::Error::new(std::io::Error::other("disk full")).context("cannot write a.json");
        assert_eq!(error_line(&e), "cannot write a.json: disk full");
    }
}
