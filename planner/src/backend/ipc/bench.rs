//! `pgcem bench-ipc`: plan-step time with a distributed backend (iceoryx2 or Zenoh)
//! against the in-process backend for the same work, in one run.

use std::time::Instant;

use super::IpcBackend;
use crate::backend::{BackendError, Batch, RolloutBackend};

/// Result of [`compare_backends`]; all times in seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// The distributed backend's transport ("iceoryx2", "zenoh").
    pub transport: &'static str,
    pub repeats: usize,
    /// Plan-step time of every repeat, in-process backend.
    pub in_process_s: Vec<f64>,
    /// Plan-step time of every repeat, distributed backend.
    pub ipc_s: Vec<f64>,
    pub in_process_median_s: f64,
    pub ipc_median_s: f64,
    /// 100 (ipc median - in-process median) / in-process median. Includes any
    /// difference in how the two run the rollouts (threads, processes).
    pub step_time_overhead_pct: f64,
    /// 100 (IPC wall - slowest worker compute) / IPC plan-step time, summed over
    /// the measured repeats: the transport's own share, independent of how fast
    /// each side computes.
    pub ipc_overhead_pct: f64,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "plan step (median of {}): in-process {:.3} ms, {} {:.3} ms ({:+.2} %); \
             transport overhead {:.3} % of the plan-step time",
            self.repeats,
            1e3 * self.in_process_median_s,
            self.transport,
            1e3 * self.ipc_median_s,
            self.step_time_overhead_pct,
            self.ipc_overhead_pct
        )
    }
}

/// Median of a non-empty sample (mean of the two middle values for even sizes).
/// Runs `plan_step` on both backends `repeats` times, alternating them so drift
/// (other load, CPU clocks) hits both alike, after one warm-up step each (which
/// also lets workers build their domain models).
pub fn compare_backends<F>(
    in_process: &mut dyn RolloutBackend,
    ipc: &mut IpcBackend,
    repeats: usize,
    mut plan_step: F,
) -> Result<BenchReport, BackendError>
where
    F: FnMut(&mut dyn RolloutBackend) -> Result<(), BackendError>,
{
    if repeats == 0 {
        return Err(BackendError::Other("bench-ipc needs at least one repeat".into()));
    }
    plan_step(in_process)?;
    plan_step(ipc)?;
    ipc.reset_timing();
    let mut in_process_s = Vec::with_capacity(repeats);
    let mut ipc_s = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t = Instant::now();
        plan_step(in_process)?;
        in_process_s.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        plan_step(ipc)?;
        ipc_s.push(t.elapsed().as_secs_f64());
    }
    let in_process_median_s = pgcem_worker::stats::median(&in_process_s);
    let ipc_median_s = pgcem_worker::stats::median(&ipc_s);
    let ipc_total: f64 = ipc_s.iter().sum();
    Ok(BenchReport {
        transport: ipc.name(),
        repeats,
        step_time_overhead_pct: 100.0 * (ipc_median_s - in_process_median_s) / in_process_median_s,
        ipc_overhead_pct: 100.0 * ipc.timing().overhead_fraction(ipc_total),
        in_process_s,
        ipc_s,
        in_process_median_s,
        ipc_median_s,
    })
}

/// A stand-in plan step for benchmarks without a controller: `batch` evaluated
/// `iterations` times (CEM iterations 0..K of one step).
pub fn fixed_plan_step<'a>(
    batch: Batch<'a>,
    iterations: u32,
) -> impl FnMut(&mut dyn RolloutBackend) -> Result<(), BackendError> + 'a {
    let mut step = batch.step;
    move |backend: &mut dyn RolloutBackend| {
        for iteration in 0..iterations {
            backend.evaluate(&Batch { step, iteration, ..batch })?;
        }
        step += 1;
        Ok(())
    }
}
