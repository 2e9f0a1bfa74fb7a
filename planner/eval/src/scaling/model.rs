//! The scaling model: the plan step projected from measured rows to H hosts x C cores
//! (`pgcem scaling-model`, `docs/hosts.md`).
//!
//! One CEM iteration of a plan step is a batch: the planner sends the plan frame,
//! every worker rolls its share of the D x N rollouts out, the results come back.
//! Its time is
//!
//! ```text
//! t_iter = t0 + L * T * s / r + (l + B / beta)
//! ```
//!
//! - `r`: physics steps per second of one core (measured: in process, one thread);
//! - `t0`: the batch's fixed cost in process (measured with `r`, the intercept);
//! - `L`: rollouts on the busiest core, `max(L_thread, ceil(D N / cores))`, where
//!   `L_thread` is what one thread runs one after the other (in process the D domains
//!   come one after the other: `D ceil(N / t)`; a worker of a domain split W ways
//!   on t threads: `ceil(ceil(N / W) / t)`), and the second term is the machine's
//!   share when there are more threads than cores;
//! - `T * s`: control steps of the horizon times physics substeps (25 x 4);
//! - `l`, `beta`: the transport's latency per batch and its bandwidth, `B` the bytes it
//!   moves per batch (the plan frame to each of the D x W workers, their results back).
//!   On one host `l` and `beta` are fitted to the measured transport times of the
//!   iceoryx2 or Zenoh rows; across hosts `l` is Zenoh's measured software latency
//!   plus the link's round trip and `beta` the link's bandwidth (assumptions, stated).
//!
//! The plan step is `K t_iter` (K CEM iterations); the lock-step real-time factor is
//! the control period over the plan step; the N that fits a budget is the largest N
//! whose plan step is within it. The planner's own update (sampling, sorting) is not
//! in the batch and not in the model (well under 1 % of a plan step at N = 96).

use std::collections::BTreeMap;

use super::ScalingRow;

/// Physics substeps per control step (the push task's `SUBSTEPS`).
const SUBSTEPS: usize = pgcem_worker::task::push::SUBSTEPS;

/// A transport's cost per batch: `latency_ms + bytes / bytes_per_ms`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Link {
    pub latency_ms: f64,
    /// Bandwidth in bytes per millisecond (`f64::INFINITY`: no measurable cost per byte).
    pub bytes_per_ms: f64,
}

impl Link {
    /// A link of `gbit_per_s` whose round trip is `rtt_ms` on top of `software`'s latency.
    pub fn network(software: &Link, rtt_ms: f64, gbit_per_s: f64) -> Link {
        Link { latency_ms: software.latency_ms + rtt_ms, bytes_per_ms: gbit_per_s * 1e9 / 8.0 / 1e3 }
    }

    /// The transport term `l + B / beta` of one batch (ms).
    pub fn transfer_ms(&self, bytes: f64) -> f64 {
        self.latency_ms + bytes / self.bytes_per_ms
    }
}

/// The model's measured inputs.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Inputs {
    /// r: physics steps per second of one core.
    pub steps_per_core_s: f64,
    /// t0: the batch's fixed cost in process (ms).
    pub batch_fixed_ms: f64,
    /// The one-host transports fitted to their rows ("iceoryx2", "zenoh").
    pub links: BTreeMap<String, Link>,
    /// The rows each input was fitted to.
    pub fitted_rows: usize,
}

/// The physics time of the busiest core (ms): `L T s / r`.
pub fn compute_ms(rollouts_on_busiest_core: f64, horizon: usize, steps_per_core_s: f64) -> f64 {
    1e3 * rollouts_on_busiest_core * (horizon * SUBSTEPS) as f64 / steps_per_core_s
}

/// `L`: rollouts on the busiest core when each thread runs `per_thread` rollouts one
/// after the other and `total` rollouts share `cores` cores.
pub fn busiest_core(per_thread: usize, total: usize, cores: usize) -> f64 {
    (per_thread as f64).max(total.div_ceil(cores.max(1)) as f64)
}

/// Bytes a batch moves: the plan frame to each of the D x W workers and their results back.
pub fn bytes_moved(row: &ScalingRow) -> f64 {
    (row.domains * row.workers_per_domain * row.plan_frame_bytes + row.result_frame_bytes) as f64
}

/// `L` of a measured row's layout on its machine.
fn row_busiest_core(row: &ScalingRow) -> f64 {
    let (d, n, t) = (row.domains, row.n_samples, row.threads.max(1));
    let per_thread = if row.backend == "in-process" {
        d * n.div_ceil(t)
    } else {
        n.div_ceil(row.workers_per_domain.max(1)).div_ceil(t)
    };
    busiest_core(per_thread, d * n, row.cores)
}

/// The model's plan step (ms, one iteration) for a row measured on this machine.
pub fn predict_row_ms(inputs: &Inputs, row: &ScalingRow) -> f64 {
    let compute = compute_ms(row_busiest_core(row), row.horizon, inputs.steps_per_core_s);
    let transport = match inputs.links.get(&row.backend) {
        Some(link) => link.transfer_ms(bytes_moved(row)),
        None => 0.0,
    };
    inputs.batch_fixed_ms + compute + transport
}

/// Weighted least-squares line `y = a + b x` through `(x, y, weight)`; `None` for fewer
/// than two distinct x.
pub fn fit_line(points: &[(f64, f64, f64)]) -> Option<(f64, f64)> {
    let sw: f64 = points.iter().map(|p| p.2).sum();
    if points.len() < 2 || sw <= 0.0 {
        return None;
    }
    let mx = points.iter().map(|p| p.2 * p.0).sum::<f64>() / sw;
    let my = points.iter().map(|p| p.2 * p.1).sum::<f64>() / sw;
    let sxx: f64 = points.iter().map(|p| p.2 * (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| p.2 * (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    Some((my - b * mx, b))
}

/// Fits the inputs. `r` and `t0`: to the in-process one-thread rows, plan step against
/// physics steps, weighted by 1 / plan step^2 (relative errors, so the longest rows do
/// not set the intercept). Each transport's `l` and `beta`: to the transport times of its
/// rows with no more workers than cores (D W <= cores: each worker on its own core, so
/// the time is the transport's, not the scheduler's) against the bytes they moved; a
/// slope at or below zero reads as no cost per byte, the intercept then is the median.
pub fn fit(rows: &[ScalingRow]) -> Result<Inputs, String> {
    let single: Vec<(f64, f64, f64)> = rows
        .iter()
        .filter(|r| r.backend == "in-process" && r.threads == 1)
        .map(|r| {
            (
                (r.domains * r.n_samples * r.horizon * SUBSTEPS) as f64,
                r.plan_ms_median,
                r.plan_ms_median.powi(-2),
            )
        })
        .collect();
    let (t0, ms_per_step) = fit_line(&single).ok_or_else(|| {
        "the model needs in-process rows with 1 thread at two or more work sizes \
         (pgcem scaling --backends in-process --threads 1 --domains 1,2,...)"
            .to_string()
    })?;
    if ms_per_step <= 0.0 {
        return Err(format!(
            "the in-process 1-thread rows do not grow with the work (slope {ms_per_step} ms/step)"
        ));
    }
    let mut links = BTreeMap::new();
    for transport in ["iceoryx2", "zenoh"] {
        let points: Vec<(f64, f64, f64)> = rows
            .iter()
            .filter(|r| r.backend == transport && r.domains * r.workers_per_domain <= r.cores)
            .filter_map(|r| r.transport_ms_median.map(|t| (bytes_moved(r), t, 1.0)))
            .collect();
        if points.is_empty() {
            continue;
        }
        let link = match fit_line(&points) {
            Some((a, b)) if b > 0.0 => Link { latency_ms: a.max(0.0), bytes_per_ms: 1.0 / b },
            _ => Link {
                latency_ms: pgcem_worker::stats::median(&points.iter().map(|p| p.1).collect::<Vec<_>>()),
                bytes_per_ms: f64::INFINITY,
            },
        };
        links.insert(transport.to_string(), link);
    }
    Ok(Inputs {
        steps_per_core_s: 1e3 / ms_per_step,
        batch_fixed_ms: t0.max(0.0),
        links,
        fitted_rows: single.len(),
    })
}

/// A projected setup: H hosts of C cores, D domains of N samples, T steps, K iterations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setup {
    pub hosts: usize,
    pub cores_per_host: usize,
    pub domains: usize,
    pub samples: usize,
    pub horizon: usize,
    pub iterations: usize,
}

/// Plan-frame and result-frame bytes of one batch, from a measured row's frame layout
/// scaled to `samples` x `horizon` (4 bytes per residual, 16 per result).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameSizes {
    /// Plan frame bytes that do not grow with N x T (headers).
    pub plan_fixed: f64,
    /// Bytes per residual value (f32).
    pub per_residual: f64,
    /// Result frame bytes that do not grow with N (headers).
    pub result_fixed: f64,
    /// Bytes per sample's result (cost and violation, f64 each).
    pub per_result: f64,
    pub action_dim: usize,
}

impl FrameSizes {
    pub fn plan(&self, samples: usize, horizon: usize) -> f64 {
        self.plan_fixed + self.per_residual * (samples * horizon * self.action_dim) as f64
    }
    pub fn result(&self, samples: usize) -> f64 {
        self.result_fixed + self.per_result * samples as f64
    }
}

/// The projected plan step (ms) of `setup`: each domain's samples split over one
/// worker per host (W = H) of C / D threads (at least 1), the planner on host 1; on one
/// host the transport is `local` (iceoryx2), across hosts `network`, which carries the
/// plan frames to the D workers of each other host and their results back.
pub fn project_ms(inputs: &Inputs, setup: &Setup, frames: &FrameSizes, local: &Link, network: &Link) -> f64 {
    let Setup { hosts, cores_per_host, domains: d, samples: n, horizon, iterations } = *setup;
    let (h, c) = (hosts.max(1), cores_per_host.max(1));
    let threads = (c / d.max(1)).max(1);
    let per_thread = n.div_ceil(h).div_ceil(threads);
    let busiest = busiest_core(per_thread, (d * n).div_ceil(h), c);
    let compute = compute_ms(busiest, horizon, inputs.steps_per_core_s);
    let shard = n.div_ceil(h);
    let transport = if h == 1 {
        local.transfer_ms(d as f64 * (frames.plan(n, horizon) + frames.result(n)))
    } else {
        let remote = (h - 1) as f64;
        network.transfer_ms(remote * d as f64 * (frames.plan(n, horizon) + frames.result(shard)))
    };
    iterations.max(1) as f64 * (inputs.batch_fixed_ms + compute + transport)
}

/// The largest N (up to `max_n`) whose projected plan step is within `budget_ms`;
/// `None` when not even N = 1 is. The plan step does not decrease with N.
pub fn samples_within(budget_ms: f64, max_n: usize, plan_ms: impl Fn(usize) -> f64) -> Option<usize> {
    if plan_ms(1) > budget_ms {
        return None;
    }
    let (mut lo, mut hi) = (1, max_n.max(1));
    if plan_ms(hi) <= budget_ms {
        return Some(hi);
    }
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if plan_ms(mid) <= budget_ms {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(
        backend: &str,
        d: usize,
        w: usize,
        threads: usize,
        n: usize,
        plan_ms: f64,
        transport: Option<f64>,
    ) -> ScalingRow {
        ScalingRow {
            backend: backend.into(),
            domains: d,
            workers_per_domain: w,
            threads,
            cores: 2,
            n_samples: n,
            horizon: 25,
            repeats: 7,
            plan_ms_median: plan_ms,
            plan_ms_p90: plan_ms,
            transport_ms_median: transport,
            plan_frame_bytes: 1000 + 700 * n,
            result_frame_bytes: d * w * (100 + 16 * n / w),
            steps_per_s: 0.0,
            rollouts_per_s: 0.0,
        }
    }

    #[test]
    fn the_fit_recovers_a_known_core_speed_and_link() {
        // r = 40 000 steps/s (0.025 ms a step), t0 = 2 ms: D N T s = 9600 steps at N = 96, D = 1
        let rows = vec![
            row("in-process", 1, 1, 1, 96, 2.0 + 9600.0 * 0.025, None),
            row("in-process", 2, 1, 1, 96, 2.0 + 19200.0 * 0.025, None),
            row("in-process", 1, 1, 2, 96, 999.0, None), // 2 threads: not fitted
            // zenoh: 0.3 ms + 1 byte per 1000 bytes/ms
            row("zenoh", 1, 1, 2, 96, 0.0, Some(0.3 + (68200.0 + 1636.0) / 1000.0)),
            row("zenoh", 1, 1, 2, 12, 0.0, Some(0.3 + (9400.0 + 292.0) / 1000.0)),
            // iceoryx2: no cost per byte, the median
            row("iceoryx2", 1, 1, 2, 96, 0.0, Some(0.2)),
            row("iceoryx2", 1, 1, 2, 12, 0.0, Some(0.2)),
        ];
        let m = fit(&rows).unwrap();
        assert_eq!(m.fitted_rows, 2);
        assert!((m.steps_per_core_s - 40_000.0).abs() < 1e-6, "{}", m.steps_per_core_s);
        assert!((m.batch_fixed_ms - 2.0).abs() < 1e-9);
        let z = m.links["zenoh"];
        assert!((z.latency_ms - 0.3).abs() < 1e-9 && (z.bytes_per_ms - 1000.0).abs() < 1e-6, "{z:?}");
        assert_eq!(m.links["iceoryx2"], Link { latency_ms: 0.2, bytes_per_ms: f64::INFINITY });
    }

    #[test]
    fn a_row_is_predicted_by_hand() {
        let inputs = Inputs {
            steps_per_core_s: 40_000.0,
            batch_fixed_ms: 2.0,
            links: BTreeMap::from([("zenoh".into(), Link { latency_ms: 0.5, bytes_per_ms: 1000.0 })]),
            fitted_rows: 2,
        };
        // in process, 2 threads, D = 2, N = 96: 2 x 48 rollouts a thread, 100 steps each at 0.025 ms
        let r = row("in-process", 2, 1, 2, 96, 0.0, None);
        assert!((predict_row_ms(&inputs, &r) - (2.0 + 96.0 * 100.0 * 0.025)).abs() < 1e-9);
        // zenoh, D = 2, W = 2, one thread each (4 workers on 2 cores): ceil(192 / 2) = 96
        // rollouts on the busiest core; bytes: 4 plan frames of 1000 + 700 * 96 and the results
        let z = ScalingRow { threads: 1, ..row("zenoh", 2, 2, 1, 96, 0.0, Some(0.0)) };
        let bytes = 4.0 * 68_200.0 + 4.0 * (100.0 + 16.0 * 48.0);
        let want = 2.0 + 96.0 * 100.0 * 0.025 + 0.5 + bytes / 1000.0;
        assert!((predict_row_ms(&inputs, &z) - want).abs() < 1e-9);
        // a worker of 2 threads alone with W = 2: ceil(ceil(96 / 2) / 2) = 24 a thread, but
        // 2 domains x 96 on 2 cores: 96 on the busiest core
        assert_eq!(busiest_core(24, 192, 2), 96.0);
        assert_eq!(busiest_core(50, 192, 64), 50.0);
    }

    #[test]
    fn a_projection_is_computed_by_hand() {
        let inputs = Inputs {
            steps_per_core_s: 40_000.0,
            batch_fixed_ms: 1.0,
            links: BTreeMap::new(),
            fitted_rows: 2,
        };
        let frames = FrameSizes {
            plan_fixed: 3600.0,
            per_residual: 4.0,
            result_fixed: 50.0,
            per_result: 16.0,
            action_dim: 7,
        };
        let local = Link { latency_ms: 0.1, bytes_per_ms: f64::INFINITY };
        let net = Link::network(&Link { latency_ms: 0.3, bytes_per_ms: 1e9 }, 0.2, 1.0);
        assert_eq!(net.latency_ms, 0.5);
        assert_eq!(net.bytes_per_ms, 125_000.0);
        // one host of 8 cores, D = 1, N = 96: 8 threads, 12 rollouts each: 12 x 100 x 0.025 = 30 ms
        let one = Setup { hosts: 1, cores_per_host: 8, domains: 1, samples: 96, horizon: 25, iterations: 1 };
        assert!((project_ms(&inputs, &one, &frames, &local, &net) - (1.0 + 30.0 + 0.1)).abs() < 1e-9);
        // 4 hosts of 8, K = 2: 24 samples a host, 3 a thread: 7.5 ms; 3 remote hosts get a
        // plan (3600 + 4 x 96 x 25 x 7 = 70 800 bytes) and send 24 results (50 + 384)
        let four = Setup { hosts: 4, iterations: 2, ..one };
        let bytes = 3.0 * (70_800.0 + 434.0);
        let want = 2.0 * (1.0 + 7.5 + 0.5 + bytes / 125_000.0);
        assert!((project_ms(&inputs, &four, &frames, &local, &net) - want).abs() < 1e-9);
    }

    #[test]
    fn the_n_within_a_budget_is_the_last_that_fits() {
        // 1 ms per 10 samples, started: N = 199 -> 20 ms, 200 -> 21 ms
        let plan = |n: usize| 1.0 + (n / 10) as f64;
        assert_eq!(samples_within(20.0, 10_000, plan), Some(199));
        assert_eq!(samples_within(0.5, 10_000, plan), None);
        assert_eq!(samples_within(1e9, 500, plan), Some(500));
    }
}
