//! Statistics behind the evaluation tables and figures.
//!
//! - Quantiles use linear interpolation between order statistics
//!   (Hyndman & Fan type 7, the default of R's `quantile` and NumPy's
//!   `percentile`): for sorted x_0..x_{n-1} and probability p, h = (n - 1) p and
//!   Q(p) = x_floor(h) + (h - floor(h)) (x_floor(h)+1 - x_floor(h)).
//! - Tables report "median (Q1-Q3)", the interquartile range as its two ends.
//! - Success rates come with the Wilson score 95% interval.
//! - Time to success, two ways. Over all episodes, never-reached ones censored
//!   at the episode end ([`TimeToSuccess::censored`]): with one common episode
//!   length the Kaplan-Meier median is the median of all episodes with
//!   never-reached ones set to +inf, and so are the quartiles; a quantile that
//!   falls on a censored episode is `None` (printed "end+"). This is how the
//!   paper's Table II reads (CEM 4.45 s, Q3 = the 10 s episode end).
//!   Over the episodes that reached the success test at some time
//!   (`time_to_success_s` set, whether or not they still held it at the end;
//!   [`TimeToSuccess::reached_stats`]), with their number beside it.
//! - NaN values are left out of every statistic (and so out of `n`).

use serde::{Deserialize, Serialize};

use pgcem_planner::summary::EpisodeSummary;

/// z of a two-sided 95% normal interval (the 0.975 quantile of N(0, 1)).
pub const Z_95: f64 = 1.959_963_984_540_054;

pub use pgcem_worker::stats::quantile_sorted;

/// Median and quartiles of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MedianIqr {
    pub median: f64,
    /// First quartile (25%).
    pub q1: f64,
    /// Third quartile (75%).
    pub q3: f64,
    /// Values used (NaN excluded).
    pub n: usize,
}

/// Median and quartiles (type 7) of `values` without NaNs; `None` if none is left.
pub fn median_iqr(values: &[f64]) -> Option<MedianIqr> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    sorted.sort_by(f64::total_cmp);
    Some(MedianIqr {
        median: quantile_sorted(&sorted, 0.5)?,
        q1: quantile_sorted(&sorted, 0.25)?,
        q3: quantile_sorted(&sorted, 0.75)?,
        n: sorted.len(),
    })
}

/// Wilson score interval for `successes` out of `n` trials at normal quantile `z`:
/// centre (p + z^2/2n) / (1 + z^2/n), half-width z / (1 + z^2/n) sqrt(p(1-p)/n + z^2/4n^2),
/// clamped to [0, 1]. `None` for n = 0 or successes > n.
pub fn wilson_interval(successes: usize, n: usize, z: f64) -> Option<(f64, f64)> {
    if n == 0 || successes > n {
        return None;
    }
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let z2 = z * z;
    let denom = 1.0 + z2 / n_f;
    let centre = (p + z2 / (2.0 * n_f)) / denom;
    let half = z / denom * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt();
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// A success rate with its Wilson 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuccessRate {
    pub successes: usize,
    pub n: usize,
    /// successes / n, in [0, 1].
    pub rate: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

/// Success rate of `successes` out of `n`, `None` for n = 0 or successes > n.
pub fn success_rate(successes: usize, n: usize) -> Option<SuccessRate> {
    let (ci_low, ci_high) = wilson_interval(successes, n, Z_95)?;
    Some(SuccessRate { successes, n, rate: successes as f64 / n as f64, ci_low, ci_high })
}

/// Time-to-success statistics (see the module docs for the two definitions).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeToSuccess {
    /// Episodes that reached the success test at some time.
    pub reached: usize,
    /// All episodes.
    pub n: usize,
    /// Median (IQR) over the episodes that reached it.
    pub reached_stats: Option<MedianIqr>,
    /// Median with never-reached episodes censored at the episode end (`None`: half or
    /// more never reached); `censored.median`, kept for the readers of older metrics files.
    pub censored_median: Option<f64>,
    /// Median and quartiles over all episodes, never-reached ones censored at the
    /// episode end; `None` when there are no episodes.
    pub censored: Option<CensoredQuartiles>,
}

/// Quartiles of a time with censored values: `None` where the quantile falls on a
/// censored value (beyond the episode end).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CensoredQuartiles {
    pub median: Option<f64>,
    pub q1: Option<f64>,
    pub q3: Option<f64>,
}

/// Time-to-success statistics of one cell; `None` entries never reached success.
pub fn time_to_success(times: &[Option<f64>]) -> TimeToSuccess {
    let reached: Vec<f64> = times.iter().flatten().copied().filter(|t| !t.is_nan()).collect();
    let mut censored: Vec<f64> =
        times.iter().map(|t| t.filter(|t| !t.is_nan()).unwrap_or(f64::INFINITY)).collect();
    censored.sort_by(f64::total_cmp);
    let at = |p: f64| quantile_sorted(&censored, p).filter(|m| m.is_finite());
    let quartiles =
        (!censored.is_empty()).then(|| CensoredQuartiles { median: at(0.5), q1: at(0.25), q3: at(0.75) });
    TimeToSuccess {
        reached: reached.len(),
        n: times.len(),
        reached_stats: median_iqr(&reached),
        censored_median: at(0.5),
        censored: quartiles,
    }
}

pub use pgcem_planner::summary::violation_pct;

/// Per-time-index mean and one-standard-deviation band of several traces.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Band {
    pub mean: Vec<f64>,
    /// Sample standard deviation (divisor n - 1; 0 for a single trace).
    pub std: Vec<f64>,
}

/// Mean and sample standard deviation at each index over `traces`. Traces
/// shorter than the longest hold their last value (an episode that ended early
/// leaves the object where it is); empty traces are ignored.
pub fn mean_std_band(traces: &[&[f64]]) -> Band {
    let traces: Vec<&[f64]> = traces.iter().copied().filter(|t| !t.is_empty()).collect();
    let len = traces.iter().map(|t| t.len()).max().unwrap_or(0);
    let mut band = Band { mean: Vec::with_capacity(len), std: Vec::with_capacity(len) };
    let count = traces.len() as f64;
    for i in 0..len {
        let at = |t: &&[f64]| t[i.min(t.len() - 1)];
        let mean = traces.iter().map(at).sum::<f64>() / count;
        let var = if traces.len() > 1 {
            traces.iter().map(|t| (at(t) - mean).powi(2)).sum::<f64>() / (count - 1.0)
        } else {
            0.0
        };
        band.mean.push(mean);
        band.std.push(var.sqrt());
    }
    band
}

/// The table entries of one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellMetrics {
    /// Episodes aggregated.
    pub n: usize,
    pub final_pos_err_m: Option<MedianIqr>,
    pub final_ori_err_deg: Option<MedianIqr>,
    pub total_cost: Option<MedianIqr>,
    pub time_to_success_s: TimeToSuccess,
    pub success: Option<SuccessRate>,
    /// Median (IQR) over episodes of the percentage of steps with c(x) > 0 (Eq. (20)).
    pub violation_pct: Option<MedianIqr>,
    pub plan_ms_median: Option<MedianIqr>,
    pub ipc_overhead_pct: Option<MedianIqr>,
}

impl CellMetrics {
    /// Aggregates the episodes of one cell.
    pub fn from_episodes(episodes: &[&EpisodeSummary]) -> Self {
        let column =
            |f: fn(&EpisodeSummary) -> f64| median_iqr(&episodes.iter().map(|e| f(e)).collect::<Vec<_>>());
        let times: Vec<Option<f64>> = episodes.iter().map(|e| e.time_to_success_s).collect();
        let successes = episodes.iter().filter(|e| e.success).count();
        CellMetrics {
            n: episodes.len(),
            final_pos_err_m: column(|e| e.final_pos_err_m),
            final_ori_err_deg: column(|e| e.final_ori_err_deg),
            total_cost: column(|e| e.total_cost),
            time_to_success_s: time_to_success(&times),
            success: success_rate(successes, episodes.len()),
            violation_pct: column(|e| e.violation_pct),
            plan_ms_median: column(|e| e.plan_ms_median),
            ipc_overhead_pct: column(|e| e.ipc_overhead_pct),
        }
    }
}
