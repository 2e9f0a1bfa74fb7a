//! The benchmarks of one host: `pgcem bench-rollout`, `pgcem bench-policy`, `pgcem bench-ipc`.
//! Each prints its ratio to a baseline measured in the same run.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Result;
use clap::Args;
use rand::SeedableRng;

use pgcem_planner::config::PlannerConfig;
use pgcem_protocol::Batch;
use pgcem_worker::policy::Prior;

use crate::common::{load_policy_opt, scene};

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
    /// Also time the with-prior batch with this learned terminal value (a `pgcem fit-value`
    /// file) against the same batch without it, alternating.
    #[arg(long)]
    pub value: Option<PathBuf>,
    /// Start from the flat state of this state.json (written by --export) instead of the scripted push.
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// Also write DIR/model.mjb and DIR/state.json for a peer engine, and DIR/replay.json with the
    /// torques of every physics step of one with-prior batch and the final states they reach, so the
    /// peer can run exactly the same steps (results/bench/engines.sh).
    #[arg(long)]
    pub export: Option<PathBuf>,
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
    /// Transports to measure (comma-separated: iceoryx2, zenoh; Zenoh on loopback TCP),
    /// each against the in-process backend of the same run.
    #[arg(long, value_delimiter = ',', default_value = "iceoryx2")]
    pub transports: Vec<String>,
    #[arg(long)]
    pub json: bool,
}

/// A policy for benchmarks: the given or shipped one, else a freshly initialised
/// network of the shipped architecture (inference cost does not depend on the weights).
fn bench_prior(path: Option<&Path>) -> Result<(Arc<dyn Prior>, String)> {
    if let Some(p) = load_policy_opt(path, false)? {
        return Ok((p, "trained".into()));
    }
    use pgcem_worker::policy::gaussian::{HeadConfig, ObsNormaliser};
    use pgcem_worker::policy::mlp::Mlp;
    use pgcem_worker::task::push::observation::OBS_DIM;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let act = pgcem_worker::task::push::ACTION_DIM;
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

/// A push batch of the shipped config's cost parameters and KL weight, no samples.
fn default_batch() -> Batch<'static> {
    let cfg = PlannerConfig::default();
    Batch {
        action_dim: pgcem_worker::task::push::ACTION_DIM,
        task_params: cfg.task_params::<pgcem_worker::task::push::PushModel>(),
        kl_weight: cfg.cost.eta,
        value_weight: 0.0,
        value_adds: false,
        ..Batch::EMPTY
    }
}

/// `pgcem bench-rollout`.
pub fn rollout(a: &BenchRolloutArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    let x0 = match &a.state {
        Some(path) => pgcem_worker::bench::read_state(path, &pm.model).map_err(anyhow::Error::msg)?,
        None => pgcem_worker::task::push::scripted::pushing_state(pm.clone()),
    };
    let (prior, kind) = bench_prior(a.policy.as_deref())?;
    let controls = pgcem_worker::bench::bench_controls(a.n, a.horizon);
    let batch = Batch { x0: &x0, samples: &controls, n_samples: a.n, horizon: a.horizon, ..default_batch() };
    if let Some(dir) = &a.export {
        pgcem_worker::bench::export_peer_input(&pm, &x0, dir).map_err(anyhow::Error::msg)?;
        pgcem_worker::bench::export_replay(pm.clone(), &batch, a.threads, prior.as_ref(), dir)
            .map_err(anyhow::Error::msg)?;
    }
    let r =
        pgcem_worker::bench::bench_rollout(pm.clone(), &batch, a.threads, a.repeats, Some(prior.as_ref()))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    let value_bench = match &a.value {
        Some(path) => {
            let (value, _) = pgcem_worker::value::load_value(path)?;
            Some(
                pgcem_worker::bench::bench_value(pm, &batch, a.threads, a.repeats, prior.as_ref(), &value)
                    .map_err(|e| anyhow::anyhow!("{e}"))?,
            )
        }
        None => None,
    };
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "rollout benchmark ({}): N={} T={} ({} physics steps each), {} threads, median of {} repeats",
            r.engine,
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
        if let (Some(p), Some(rp)) = (r.policy_physics_steps_per_s, r.ratio_with_policy_to_its_physics) {
            println!(
                "  its physics alone (replayed) {:>10.0} steps/s   with policy / its physics {:.3}",
                p, rp
            );
        }
    }
    if let Some(v) = value_bench {
        if a.json {
            println!("{}", serde_json::json!({ "value": v }));
        } else {
            println!(
                "  with the prior {:.2} ms a batch, plus the terminal value {:.2} ms: ratio {:.4} (paired median of {})",
                v.with_prior_ms, v.with_prior_and_value_ms, v.ratio, v.repeats
            );
        }
    }
    Ok(())
}

/// `pgcem bench-policy`: one batched inference of N observations against the
/// physics of one control step for N samples, both on one thread.
pub fn policy(a: &BenchPolicyArgs) -> Result<()> {
    let pm = scene("prism")?;
    let x0 = pgcem_worker::task::push::scripted::pushing_state(pm.clone());
    let (prior, kind) = bench_prior(a.policy.as_deref())?;
    let engine = pgcem_worker::rollout::RolloutEngine::new(1).map_err(|e| anyhow::anyhow!("{e}"))?;
    let controls = vec![0.1f32; a.n * pgcem_worker::task::push::ACTION_DIM];
    let batch = Batch { x0: &x0, samples: &controls, n_samples: a.n, horizon: 1, ..default_batch() };
    let mut out = Vec::new();
    let mut phys = Vec::new();
    for _ in 0..a.repeats.max(1) {
        let t0 = std::time::Instant::now();
        engine.rollout(&*pm, &batch, None, &mut out).map_err(|e| anyhow::anyhow!("{e}"))?;
        phys.push(t0.elapsed().as_secs_f64());
    }
    phys.sort_by(|x, y| x.total_cmp(y));
    let physics_s = phys[phys.len() / 2];
    let inference_s = pgcem_worker::policy_bench::time_inference(prior.as_ref(), a.n, a.repeats.max(1));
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

/// `pgcem bench-ipc`.
pub fn ipc(a: &BenchIpcArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    let transports = a
        .transports
        .iter()
        .map(|name| {
            pgcem_eval::scaling::loopback_transport(name).map_err(|e| anyhow::anyhow!("--transports: {e}"))
        })
        .collect::<Result<Vec<_>>>()?;
    for &d in &a.domains {
        for transport in &transports {
            let r = pgcem_eval::scaling::bench_ipc(pm.clone(), a.n, a.horizon, d, a.repeats, transport)?;
            print_ipc_report(a, d, &r);
        }
    }
    Ok(())
}

fn print_ipc_report(a: &BenchIpcArgs, d: usize, r: &pgcem_planner::backend::ipc::BenchReport) {
    if a.json {
        let line = serde_json::json!({"transport": r.transport, "domains": d, "n": a.n, "horizon": a.horizon,
            "repeats": r.repeats, "in_process_median_s": r.in_process_median_s, "ipc_median_s": r.ipc_median_s,
            "step_time_overhead_pct": r.step_time_overhead_pct, "transport_pct": r.ipc_overhead_pct});
        println!("{line}");
    } else {
        println!("D={d} N={} T={}: {r}", a.n, a.horizon);
    }
}
