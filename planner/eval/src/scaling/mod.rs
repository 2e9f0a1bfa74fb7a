//! `pgcem bench-ipc` and `pgcem scaling`: plan-step time of a distributed backend
//! against the in-process backend, and plan-step latency / rollout throughput
//! against the domain count D, the workers per domain W, the thread count and the
//! sample count N, for the in-process, iceoryx2 and Zenoh backends.
//!
//! [`model`] projects the measured rows to H hosts x C cores (`pgcem scaling-model`).

pub mod model;
pub mod plot;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use pgcem_protocol::frame::{encode_plan, encode_result};
use pgcem_protocol::wire::{PlanHeader, ResultHeader};
use pgcem_protocol::DomainParams;
use pgcem_worker::task::push::params::DomainScales;
use pgcem_worker::task::push::ACTION_DIM;
use pgcem_worker::task::push::{PushModel, SUBSTEPS};

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::backend::ipc::bench::{compare_backends, fixed_plan_step, BenchReport};
use pgcem_planner::backend::ipc::{
    describe_run, sibling_worker_exe, IpcBackend, IpcOptions, TransportChoice, ZenohOptions,
};
use pgcem_planner::backend::{Batch, RolloutBackend};
use pgcem_planner::config::PlannerConfig;

/// A fixed, realistic batch: N raw-control samples of T steps from a pushing state.
pub struct BenchBatch {
    pub x0: Vec<f64>,
    pub samples: Vec<f32>,
    pub domains: Vec<DomainParams>,
    pub n: usize,
    pub horizon: usize,
}

impl BenchBatch {
    pub fn new(pm: Arc<PushModel>, n: usize, horizon: usize, d: usize) -> BenchBatch {
        let x0 = pgcem_worker::task::push::scripted::pushing_state(pm);
        let samples = (0..n * horizon * ACTION_DIM).map(|k| 0.3 * ((k as f32) * 0.618).sin()).collect();
        // distinct theta_d per domain, as online randomization would send
        let domains = (0..d)
            .map(|i| {
                DomainScales { mass_scale: 0.5 + 0.2 * i as f64, friction_scale: 0.6 + 0.15 * i as f64 }
                    .encode()
            })
            .collect();
        BenchBatch { x0, samples, domains, n, horizon }
    }

    pub fn batch(&self) -> Batch<'_> {
        Batch {
            step: 0,
            iteration: 0,
            x0: &self.x0,
            samples: &self.samples,
            n_samples: self.n,
            horizon: self.horizon,
            action_dim: ACTION_DIM,
            residual: false,
            domains: &self.domains,
            task_params: PlannerConfig::default().task_params::<PushModel>(),
            kl_weight: PlannerConfig::default().cost.eta,
            value_weight: 0.0,
            value_adds: false,
        }
    }
}

/// Threads per worker when D x W workers share the machine's cores.
fn threads_per_worker(workers: usize) -> usize {
    (rayon::current_num_threads() / workers.max(1)).max(1)
}

/// D x W workers for `pm`'s object (no prior), W per domain sharing its samples, each
/// on its share of the cores, over `transport`.
fn spawn_ipc(pm: &PushModel, d: usize, w: usize, transport: &TransportChoice) -> Result<IpcBackend> {
    let args = vec!["--threads".into(), threads_per_worker(d * w).to_string()];
    let mut run = describe_run(pm, None)?;
    run.shards_per_domain = w as u32;
    let options = IpcOptions { run, transport: transport.clone(), ..IpcOptions::default() };
    IpcBackend::spawn_workers(&sibling_worker_exe()?, &args, d, &options).map_err(|e| anyhow::anyhow!("{e}"))
}

/// A transport by name: `iceoryx2`, or `zenoh` listening on a free loopback TCP port.
pub fn loopback_transport(name: &str) -> Result<TransportChoice> {
    match name {
        "iceoryx2" => Ok(TransportChoice::Iceoryx2),
        "zenoh" => {
            let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
            Ok(TransportChoice::Zenoh(ZenohOptions {
                listen: vec![format!("tcp/127.0.0.1:{port}")],
                ..Default::default()
            }))
        }
        other => anyhow::bail!("unknown transport {other:?} (iceoryx2, zenoh)"),
    }
}

/// One run of `bench-ipc`: the same batch through both backends, alternating.
pub fn bench_ipc(
    pm: Arc<PushModel>,
    n: usize,
    horizon: usize,
    d: usize,
    repeats: usize,
    transport: &TransportChoice,
) -> Result<BenchReport> {
    let work = BenchBatch::new(pm.clone(), n, horizon, d);
    // In-process rolls the D domains one after the other on all cores; the IPC
    // workers run them side by side on cores / D threads each: the same core count.
    let mut ipc = spawn_ipc(&pm, d, 1, transport)?;
    let mut local = InProcessBackend::new(pm, None, 0).map_err(|e| anyhow::anyhow!("{e}"))?;
    compare_backends(&mut local, &mut ipc, repeats, fixed_plan_step(work.batch(), 1))
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// One row of the scaling study: one backend layout at one (D, N).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScalingRow {
    /// `in-process`, `iceoryx2` or `zenoh` (loopback TCP).
    pub backend: String,
    pub domains: usize,
    /// W: worker processes per domain, sharing its samples (1 in process).
    pub workers_per_domain: usize,
    /// Rollout threads of each process (the in-process backend's pool, or each worker's).
    pub threads: usize,
    /// Cores of the machine the row was measured on.
    pub cores: usize,
    pub n_samples: usize,
    pub horizon: usize,
    pub repeats: usize,
    pub plan_ms_median: f64,
    pub plan_ms_p90: f64,
    /// Median over the repeats of (backend wall time - slowest worker's compute time):
    /// the transport and its wake-ups. Empty in process.
    pub transport_ms_median: Option<f64>,
    /// Bytes of one plan frame (what each worker receives; over iceoryx2 it is shared, not copied).
    pub plan_frame_bytes: usize,
    /// Bytes of all D x W result frames of one batch.
    pub result_frame_bytes: usize,
    /// Physics steps per second over all domains: D * N * T * 4 / plan time.
    pub steps_per_s: f64,
    /// Rollouts (sample-domain pairs) per second.
    pub rollouts_per_s: f64,
}

/// What `pgcem scaling` measures: every layout at every (D, N).
#[derive(Clone, Debug)]
pub struct StudyPlan {
    pub domains: Vec<usize>,
    pub samples: Vec<usize>,
    /// `in-process`, `iceoryx2`, `zenoh`.
    pub backends: Vec<String>,
    /// W values of the distributed backends.
    pub workers_per_domain: Vec<usize>,
    /// Thread counts of the in-process backend.
    pub in_process_threads: Vec<usize>,
    pub horizon: usize,
    pub repeats: usize,
}

/// One backend layout of the study.
#[derive(Clone, Debug)]
enum Layout {
    InProcess { threads: usize },
    Distributed { transport: String, workers_per_domain: usize },
}

impl StudyPlan {
    fn layouts(&self) -> Result<Vec<Layout>> {
        let mut out = Vec::new();
        for b in &self.backends {
            match b.as_str() {
                "in-process" => {
                    out.extend(self.in_process_threads.iter().map(|&threads| Layout::InProcess { threads }))
                }
                "iceoryx2" | "zenoh" => out.extend(
                    self.workers_per_domain
                        .iter()
                        .map(|&w| Layout::Distributed { transport: b.clone(), workers_per_domain: w }),
                ),
                other => anyhow::bail!("--backends: unknown backend {other:?} (in-process, iceoryx2, zenoh)"),
            }
        }
        let zero = |v: &[usize]| v.contains(&0);
        if zero(&self.domains)
            || zero(&self.samples)
            || zero(&self.workers_per_domain)
            || zero(&self.in_process_threads)
        {
            anyhow::bail!("--domains, --samples, --workers and --threads take positive counts");
        }
        if self.repeats == 0 {
            anyhow::bail!("--repeats must be at least 1");
        }
        Ok(out)
    }
}

/// Bytes of one plan frame and of the D x W result frames of a batch of `work` with W shards.
fn frame_bytes(work: &BenchBatch, d: usize, w: usize) -> (usize, usize) {
    let mut buf = Vec::new();
    encode_plan(&PlanHeader::default(), &work.samples, &mut buf);
    let plan = buf.len();
    let mut results = 0;
    for k in 0..w {
        let shard = work.n / w + usize::from(k < work.n % w);
        buf.clear();
        encode_result(&ResultHeader::default(), &vec![0.0; shard], &vec![0.0; shard], &mut buf);
        results += buf.len();
    }
    (plan, d * results)
}

/// Plan-step times (s, sorted) and, for a distributed backend, transport times (s).
type StepTimes = (Vec<f64>, Vec<f64>);

/// The plan-step times (s) and, for a distributed backend, the transport times (s) of
/// `repeats` steps after one warm-up step.
fn time_steps<B: RolloutBackend>(
    backend: &mut B,
    transport_of_last: impl Fn(&B) -> Option<f64>,
    work: &BenchBatch,
    repeats: usize,
) -> Result<StepTimes> {
    let mut step = fixed_plan_step(work.batch(), 1);
    step(&mut *backend).map_err(|e| anyhow::anyhow!("{e}"))?; // warm-up
    let (mut plan, mut transport) = (Vec::with_capacity(repeats), Vec::new());
    for _ in 0..repeats {
        let t0 = Instant::now();
        step(&mut *backend).map_err(|e| anyhow::anyhow!("{e}"))?;
        plan.push(t0.elapsed().as_secs_f64());
        transport.extend(transport_of_last(backend));
    }
    plan.sort_by(f64::total_cmp);
    Ok((plan, transport))
}

fn row(layout: &Layout, d: usize, work: &BenchBatch, times: &[f64], transport: &[f64]) -> ScalingRow {
    let cores = rayon::current_num_threads();
    let (backend, w, threads) = match layout {
        Layout::InProcess { threads } => ("in-process".to_string(), 1, *threads),
        Layout::Distributed { transport, workers_per_domain: w } => {
            (transport.clone(), *w, threads_per_worker(d * w))
        }
    };
    let (plan_frame_bytes, result_frame_bytes) = frame_bytes(work, d, w);
    let med = times[times.len() / 2];
    let p90 = times[((times.len() - 1) as f64 * 0.9).round() as usize];
    let rollouts = (d * work.n) as f64;
    ScalingRow {
        backend,
        domains: d,
        workers_per_domain: w,
        threads,
        cores,
        n_samples: work.n,
        horizon: work.horizon,
        repeats: times.len(),
        plan_ms_median: med * 1e3,
        plan_ms_p90: p90 * 1e3,
        transport_ms_median: (!transport.is_empty()).then(|| 1e3 * pgcem_worker::stats::median(transport)),
        plan_frame_bytes,
        result_frame_bytes,
        steps_per_s: rollouts * (work.horizon * SUBSTEPS) as f64 / med,
        rollouts_per_s: rollouts / med,
    }
}

/// Measures every layout of `plan` at every (D, N); writes `scaling.csv` and
/// `scaling.png` into `out`.
pub fn scaling_study(pm: Arc<PushModel>, plan: &StudyPlan, out: &Path) -> Result<Vec<ScalingRow>> {
    let layouts = plan.layouts()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut rows = Vec::new();
    let bar = indicatif::ProgressBar::new((plan.domains.len() * plan.samples.len() * layouts.len()) as u64);
    for &d in &plan.domains {
        for layout in &layouts {
            let mut measure = |backend: &mut dyn FnMut(&BenchBatch) -> Result<StepTimes>| -> Result<()> {
                for &n in &plan.samples {
                    bar.set_message(format!("D={d} N={n} {layout:?}"));
                    let work = BenchBatch::new(pm.clone(), n, plan.horizon, d);
                    let (times, transport) = backend(&work)?;
                    rows.push(row(layout, d, &work, &times, &transport));
                    bar.inc(1);
                }
                Ok(())
            };
            match layout {
                Layout::InProcess { threads } => {
                    let mut local = InProcessBackend::new(pm.clone(), None, *threads)
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    measure(&mut |work| time_steps(&mut local, |_| None, work, plan.repeats))?
                }
                Layout::Distributed { transport, workers_per_domain } => {
                    let mut ipc = spawn_ipc(&pm, d, *workers_per_domain, &loopback_transport(transport)?)?;
                    let last = |b: &IpcBackend| Some(b.timing().last_wall_s - b.timing().last_max_compute_s);
                    measure(&mut |work| time_steps(&mut ipc, last, work, plan.repeats))?
                }
            }
        }
    }
    bar.finish_and_clear();
    write_csv(&rows, &out.join("scaling.csv"))?;
    plot::plot(&rows, &out.join("scaling.png"))?;
    Ok(rows)
}

fn write_csv(rows: &[ScalingRow], path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    for r in rows {
        w.serialize(r)?;
    }
    w.flush().with_context(|| format!("writing {}", path.display()))
}

/// The rows of a `scaling.csv`.
pub fn read_csv(path: &Path) -> Result<Vec<ScalingRow>> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    r.deserialize()
        .enumerate()
        .map(|(i, row)| row.with_context(|| format!("{}: row {}", path.display(), i + 2)))
        .collect()
}

/// The protocol's frame sizes, found by encoding a plan and a result at two sizes each.
pub fn frame_sizes() -> model::FrameSizes {
    let plan = |values: usize| {
        let mut buf = Vec::new();
        encode_plan(&PlanHeader::default(), &vec![0.0; values], &mut buf);
        buf.len() as f64
    };
    let result = |samples: usize| {
        let mut buf = Vec::new();
        encode_result(&ResultHeader::default(), &vec![0.0; samples], &vec![0.0; samples], &mut buf);
        buf.len() as f64
    };
    let (p1, p2, r1, r2) = (plan(1000), plan(2000), result(1000), result(2000));
    model::FrameSizes {
        plan_fixed: 2.0 * p1 - p2,
        per_residual: (p2 - p1) / 1000.0,
        result_fixed: 2.0 * r1 - r2,
        per_result: (r2 - r1) / 1000.0,
        action_dim: ACTION_DIM,
    }
}
