//! `pgcem scaling`: plan-step latency and rollout throughput against D, W, threads and
//! N for each backend; `pgcem scaling-model`: the model fitted to those rows, checked
//! against them and projected to H hosts x C cores.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use pgcem_eval::scaling::model::{self, Link, Setup};
use pgcem_eval::scaling::{read_csv, ScalingRow, StudyPlan};

use crate::common::scene;

#[derive(Args, Debug)]
pub struct ScalingArgs {
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub domains: Vec<usize>,
    /// Sample counts N (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "96")]
    pub samples: Vec<usize>,
    /// Backends to measure (comma-separated: in-process, iceoryx2, zenoh; Zenoh on loopback TCP).
    #[arg(long, value_delimiter = ',', default_value = "in-process,iceoryx2,zenoh")]
    pub backends: Vec<String>,
    /// Worker processes per domain W of the iceoryx2 and Zenoh backends (comma-separated);
    /// each of the D x W workers gets max(1, cores / (D W)) threads.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub workers: Vec<usize>,
    /// Thread counts of the in-process backend (comma-separated; 0 = all cores).
    #[arg(long, value_delimiter = ',', default_value = "1,0")]
    pub threads: Vec<usize>,
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    #[arg(long, default_value_t = 7)]
    pub repeats: usize,
    #[arg(long, default_value = "prism")]
    pub object: String,
    #[arg(long, default_value = "results/scaling")]
    pub out: PathBuf,
}

/// `pgcem scaling`.
pub fn run(a: &ScalingArgs) -> Result<()> {
    let pm = scene(&a.object)?;
    let cores = rayon::current_num_threads();
    let plan = StudyPlan {
        domains: a.domains.clone(),
        samples: a.samples.clone(),
        backends: a.backends.clone(),
        workers_per_domain: a.workers.clone(),
        in_process_threads: a.threads.iter().map(|&t| if t == 0 { cores } else { t }).collect(),
        horizon: a.horizon,
        repeats: a.repeats,
    };
    let rows = pgcem_eval::scaling::scaling_study(pm, &plan, &a.out)?;
    println!(
        "{:<11} {:>3} {:>2} {:>3} {:>5} {:>12} {:>12} {:>13} {:>10}",
        "backend", "D", "W", "thr", "N", "plan ms p50", "plan ms p90", "transport ms", "steps/s"
    );
    for r in &rows {
        let transport = r.transport_ms_median.map_or("-".into(), |t| format!("{t:.3}"));
        println!(
            "{:<11} {:>3} {:>2} {:>3} {:>5} {:>12.1} {:>12.1} {:>13} {:>10.0}",
            r.backend,
            r.domains,
            r.workers_per_domain,
            r.threads,
            r.n_samples,
            r.plan_ms_median,
            r.plan_ms_p90,
            transport,
            r.steps_per_s
        );
    }
    println!("wrote {} and {}", a.out.join("scaling.csv").display(), a.out.join("scaling.png").display());
    Ok(())
}

#[derive(Args, Debug)]
pub struct ScalingModelArgs {
    /// The measured rows (`pgcem scaling`'s output).
    #[arg(long, default_value = "results/scaling/scaling.csv")]
    pub csv: PathBuf,
    /// Host counts H of the projection (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub hosts: Vec<usize>,
    /// Cores per host C of the projection (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "2,8,16,64")]
    pub cores: Vec<usize>,
    /// Domain counts D of the projection (one table each).
    #[arg(long, value_delimiter = ',', default_value = "1,4")]
    pub domains: Vec<usize>,
    /// N of the projected plan step (Table I: 96).
    #[arg(long, default_value_t = 96)]
    pub samples: usize,
    /// Control steps of the horizon T (Table I: 0.5 s at 50 Hz).
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    /// CEM iterations K per plan step (Table I: 1).
    #[arg(long, default_value_t = 1)]
    pub iterations: usize,
    /// The control period (ms): the real-time factor's numerator and the budget N must fit.
    #[arg(long, default_value_t = 20.0)]
    pub period_ms: f64,
    /// Assumed bandwidth of the link between hosts (Gbit/s).
    #[arg(long, default_value_t = 1.0)]
    pub link_gbit: f64,
    /// Assumed round trip of the link between hosts (ms), added to Zenoh's measured latency.
    #[arg(long, default_value_t = 0.2)]
    pub link_rtt_ms: f64,
    /// Where to write the Markdown report (also printed).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also redraw the study's figure from the CSV into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// `pgcem scaling-model`.
pub fn model(a: &ScalingModelArgs) -> Result<()> {
    let rows = read_csv(&a.csv)?;
    let inputs = model::fit(&rows).map_err(|e| anyhow::anyhow!("{}: {e}", a.csv.display()))?;
    let local =
        *inputs.links.get("iceoryx2").context("the model needs iceoryx2 rows (the one-host transport)")?;
    let zenoh =
        *inputs.links.get("zenoh").context("the model needs zenoh rows (the transport between hosts)")?;
    if a.link_gbit <= 0.0 || a.link_rtt_ms < 0.0 {
        anyhow::bail!("--link-gbit must be > 0 and --link-rtt-ms >= 0");
    }
    let network = Link::network(&zenoh, a.link_rtt_ms, a.link_gbit);
    let frames = pgcem_eval::scaling::frame_sizes();
    let mut md = String::new();
    inputs_section(&mut md, &inputs, &rows, a)?;
    check_section(&mut md, &inputs, &rows)?;
    for &d in &a.domains {
        projection_section(&mut md, &inputs, &frames, &local, &network, d, a)?;
    }
    print!("{md}");
    if let Some(out) = &a.out {
        std::fs::write(out, &md).with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    if let Some(png) = &a.plot {
        pgcem_eval::scaling::plot::plot(&rows, png)?;
        eprintln!("wrote {}", png.display());
    }
    Ok(())
}

fn link_text(l: &Link) -> String {
    if l.bytes_per_ms.is_finite() {
        format!("l = {:.3} ms, beta = {:.0} MB/s", l.latency_ms, l.bytes_per_ms / 1e3)
    } else {
        format!("l = {:.3} ms, no measurable cost per byte", l.latency_ms)
    }
}

fn inputs_section(
    md: &mut String,
    inputs: &model::Inputs,
    rows: &[ScalingRow],
    a: &ScalingModelArgs,
) -> Result<()> {
    let cores: Vec<usize> = rows.iter().map(|r| r.cores).collect();
    writeln!(md, "## Model inputs (fitted to {})\n", a.csv.display())?;
    writeln!(
        md,
        "- measured: r = {:.0} physics steps/s per core and t0 = {:.2} ms, fitted to the {} in-process \
         one-thread rows;",
        inputs.steps_per_core_s, inputs.batch_fixed_ms, inputs.fitted_rows
    )?;
    for (name, link) in &inputs.links {
        writeln!(
            md,
            "- measured: {name} on one host: {} (fitted to its rows' transport times);",
            link_text(link)
        )?;
    }
    writeln!(
        md,
        "- assumed: a link between hosts of {} Gbit/s with a {} ms round trip on top of Zenoh's measured latency;",
        a.link_gbit, a.link_rtt_ms
    )?;
    writeln!(
        md,
        "- measured on a machine of {} cores; projected: N = {}, T = {}, K = {}, period {} ms.\n",
        cores.iter().max().unwrap_or(&0),
        a.samples,
        a.horizon,
        a.iterations,
        a.period_ms
    )?;
    Ok(())
}

fn check_section(md: &mut String, inputs: &model::Inputs, rows: &[ScalingRow]) -> Result<()> {
    writeln!(md, "## The model against the measured rows\n")?;
    writeln!(md, "| backend | D | W | threads | N | measured ms (p50) | model ms | model / measured |")?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    let mut groups: Vec<(&str, Vec<f64>)> = vec![
        ("in process, 2 or more threads", Vec::new()),
        ("iceoryx2 and Zenoh, D W <= cores (a core per worker)", Vec::new()),
        ("iceoryx2 and Zenoh, D W > cores (workers share cores)", Vec::new()),
    ];
    for r in rows {
        let predicted = model::predict_row_ms(inputs, r);
        let ratio = predicted / r.plan_ms_median;
        let fitted = r.backend == "in-process" && r.threads == 1;
        let group = match (r.backend.as_str(), r.domains * r.workers_per_domain <= r.cores) {
            ("in-process", _) => 0,
            (_, true) => 1,
            (_, false) => 2,
        };
        if !fitted {
            groups[group].1.push(ratio);
        }
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.3}{} |",
            r.backend,
            r.domains,
            r.workers_per_domain,
            r.threads,
            r.n_samples,
            r.plan_ms_median,
            predicted,
            ratio,
            if fitted { " (fitted)" } else { "" }
        )?;
    }
    writeln!(
        md,
        "
Model / measured on the rows not fitted:
"
    )?;
    for (name, ratios) in groups.iter().filter(|g| !g.1.is_empty()) {
        let sorted = pgcem_worker::stats::sorted(ratios);
        writeln!(
            md,
            "- {name}: {} rows, median {:.3}, range {:.3}-{:.3};",
            ratios.len(),
            pgcem_worker::stats::median(ratios),
            sorted[0],
            sorted[sorted.len() - 1]
        )?;
    }
    writeln!(md)?;
    Ok(())
}

fn projection_section(
    md: &mut String,
    inputs: &model::Inputs,
    frames: &model::FrameSizes,
    local: &Link,
    network: &Link,
    d: usize,
    a: &ScalingModelArgs,
) -> Result<()> {
    writeln!(
        md,
        "## Projected: D = {d}, N = {}, T = {}, K = {} (plan step / real-time factor / the N that fits {} ms)\n",
        a.samples, a.horizon, a.iterations, a.period_ms
    )?;
    write!(md, "| hosts H |")?;
    for c in &a.cores {
        write!(md, " C = {c} |")?;
    }
    writeln!(md)?;
    writeln!(md, "|---|{}", "---|".repeat(a.cores.len()))?;
    for &h in &a.hosts {
        write!(md, "| {h} |")?;
        for &c in &a.cores {
            let setup = |n: usize| Setup {
                hosts: h,
                cores_per_host: c,
                domains: d,
                samples: n,
                horizon: a.horizon,
                iterations: a.iterations,
            };
            let plan = |n: usize| model::project_ms(inputs, &setup(n), frames, local, network);
            let step = plan(a.samples);
            let fits =
                model::samples_within(a.period_ms, 1 << 20, plan).map_or("none".into(), |n| n.to_string());
            write!(md, " {step:.1} ms / {:.2} / {fits} |", a.period_ms / step)?;
        }
        writeln!(md)?;
    }
    writeln!(md)?;
    Ok(())
}
