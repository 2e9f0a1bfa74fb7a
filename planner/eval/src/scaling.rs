//! `pgcem bench-ipc` and `pgcem scaling`: plan-step time of the iceoryx2 backend
//! against the in-process backend, and plan-step latency / rollout throughput
//! against the domain count D and the sample count N.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use plotters::prelude::*;
use serde::Serialize;

use pgcem_protocol::DomainParams;
use pgcem_worker::task::push::params::DomainScales;
use pgcem_worker::task::push::ACTION_DIM;
use pgcem_worker::task::push::{PushModel, SUBSTEPS};

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::backend::ipc::bench::{compare_backends, fixed_plan_step, BenchReport};
use pgcem_planner::backend::ipc::{
    describe_run, sibling_worker_exe, IpcBackend, IpcOptions, TransportChoice,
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
        }
    }
}

/// Threads per worker when D workers share the machine.
fn threads_per_worker(d: usize) -> usize {
    (rayon::current_num_threads() / d).max(1)
}

/// D workers for `pm`'s object (no prior), each on its share of the cores, over
/// `transport`.
fn spawn_ipc(pm: &PushModel, d: usize, transport: &TransportChoice) -> Result<IpcBackend> {
    let args = vec!["--threads".into(), threads_per_worker(d).to_string()];
    let options =
        IpcOptions { run: describe_run(pm, None)?, transport: transport.clone(), ..IpcOptions::default() };
    IpcBackend::spawn_workers(&sibling_worker_exe()?, &args, d, &options).map_err(|e| anyhow::anyhow!("{e}"))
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
    let mut ipc = spawn_ipc(&pm, d, transport)?;
    let mut local = InProcessBackend::new(pm, None, 0).map_err(|e| anyhow::anyhow!("{e}"))?;
    compare_backends(&mut local, &mut ipc, repeats, fixed_plan_step(work.batch(), 1))
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// One row of the scaling study.
#[derive(Clone, Debug, Serialize)]
pub struct ScalingRow {
    pub backend: String,
    pub domains: usize,
    pub n_samples: usize,
    pub horizon: usize,
    pub repeats: usize,
    pub plan_ms_median: f64,
    pub plan_ms_p90: f64,
    /// Physics steps per second over all domains: D * N * T * 4 / plan time.
    pub steps_per_s: f64,
    /// Rollouts (sample-domain pairs) per second.
    pub rollouts_per_s: f64,
}

fn time_steps(backend: &mut dyn RolloutBackend, work: &BenchBatch, repeats: usize) -> Result<Vec<f64>> {
    let mut step = fixed_plan_step(work.batch(), 1);
    step(backend).map_err(|e| anyhow::anyhow!("{e}"))?; // warm-up
    let mut t = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t0 = Instant::now();
        step(backend).map_err(|e| anyhow::anyhow!("{e}"))?;
        t.push(t0.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(t)
}

fn row(backend: &str, d: usize, work: &BenchBatch, times: &[f64]) -> ScalingRow {
    let med = times[times.len() / 2];
    let p90 = times[((times.len() - 1) as f64 * 0.9).round() as usize];
    let rollouts = (d * work.n) as f64;
    ScalingRow {
        backend: backend.into(),
        domains: d,
        n_samples: work.n,
        horizon: work.horizon,
        repeats: times.len(),
        plan_ms_median: med * 1e3,
        plan_ms_p90: p90 * 1e3,
        steps_per_s: rollouts * (work.horizon * SUBSTEPS) as f64 / med,
        rollouts_per_s: rollouts / med,
    }
}

/// Measures every (D, N) pair with the iceoryx2 backend (D worker processes) and
/// the in-process backend; writes `scaling.csv` and `scaling.png` into `out`.
pub fn scaling_study(
    pm: Arc<PushModel>,
    domains: &[usize],
    samples: &[usize],
    horizon: usize,
    repeats: usize,
    out: &Path,
) -> Result<Vec<ScalingRow>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut rows = Vec::new();
    let bar = indicatif::ProgressBar::new((domains.len() * samples.len() * 2) as u64);
    for &d in domains {
        let mut ipc = spawn_ipc(&pm, d, &TransportChoice::Iceoryx2)?;
        let mut local = InProcessBackend::new(pm.clone(), None, 0).map_err(|e| anyhow::anyhow!("{e}"))?;
        for &n in samples {
            let work = BenchBatch::new(pm.clone(), n, horizon, d);
            rows.push(row("iceoryx2", d, &work, &time_steps(&mut ipc, &work, repeats)?));
            bar.inc(1);
            rows.push(row("in-process", d, &work, &time_steps(&mut local, &work, repeats)?));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    write_csv(&rows, &out.join("scaling.csv"))?;
    plot(&rows, &out.join("scaling.png"))?;
    Ok(rows)
}

fn write_csv(rows: &[ScalingRow], path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    for r in rows {
        w.serialize(r)?;
    }
    w.flush().with_context(|| format!("writing {}", path.display()))
}

fn plot(rows: &[ScalingRow], path: &Path) -> Result<()> {
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(500);
    let dmax = rows.iter().map(|r| r.domains).max().unwrap_or(1) as f64;
    let tmax = rows.iter().map(|r| r.plan_ms_median).fold(1.0, f64::max) * 1.15;
    let smax = rows.iter().map(|r| r.steps_per_s).fold(1.0, f64::max) * 1.15;
    let mut series: Vec<(String, Vec<&ScalingRow>)> = Vec::new();
    for r in rows {
        let key = format!("{} N={}", r.backend, r.n_samples);
        match series.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => series.push((key, vec![r])),
        }
    }
    for (area, title, ymax, ylabel, pick) in [
        (
            &left,
            "plan-step latency vs D",
            tmax,
            "plan step (ms, median)",
            (|r: &ScalingRow| r.plan_ms_median) as fn(&ScalingRow) -> f64,
        ),
        (&right, "rollout throughput vs D", smax, "physics steps / s", |r: &ScalingRow| r.steps_per_s),
    ] {
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5..dmax + 0.5, 0.0..ymax)?;
        chart.configure_mesh().x_desc("domains D").y_desc(ylabel).draw()?;
        for (i, (key, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|r| (r.domains as f64, pick(r))),
                    color.stroke_width(2),
                ))?
                .label(key.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
            chart.draw_series(
                pts.iter().map(|r| Circle::new((r.domains as f64, pick(r)), 3, color.filled())),
            )?;
        }
        chart
            .configure_series_labels()
            .label_font(crate::plots::legend_font())
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
