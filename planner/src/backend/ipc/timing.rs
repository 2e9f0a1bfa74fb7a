//! Where the time of a distributed batch goes, for the IPC-overhead report.

/// Accumulated over the batches of a backend.
///
/// The IPC overhead of a batch is its wall time in the backend (publish to last
/// result) minus the compute time of its slowest domain; the episode reports
/// `overhead_s() / (total plan-step time)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IpcTiming {
    /// Batches evaluated.
    pub batches: u64,
    /// Sum over batches of the backend wall time (s).
    pub wall_s: f64,
    /// Sum over batches of the slowest domain's compute time (s).
    pub max_compute_s: f64,
    /// The last batch's wall time (s).
    pub last_wall_s: f64,
    /// The last batch's slowest compute time (s).
    pub last_max_compute_s: f64,
}

impl IpcTiming {
    pub(crate) fn record(&mut self, wall_s: f64, max_compute_s: f64) {
        self.batches += 1;
        self.wall_s += wall_s;
        self.max_compute_s += max_compute_s;
        self.last_wall_s = wall_s;
        self.last_max_compute_s = max_compute_s;
    }

    /// Seconds spent outside the rollouts: transport, wake-ups, waiting on stragglers' start.
    pub fn overhead_s(&self) -> f64 {
        (self.wall_s - self.max_compute_s).max(0.0)
    }

    /// IPC overhead as a fraction of `plan_step_s`, the total plan-step time over
    /// the same batches: (backend wall time - max worker compute time) / plan-step time.
    pub fn overhead_fraction(&self, plan_step_s: f64) -> f64 {
        if plan_step_s > 0.0 {
            self.overhead_s() / plan_step_s
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overhead_is_wall_minus_slowest_compute_over_plan_time() {
        let mut t = IpcTiming::default();
        t.record(0.110, 0.100);
        t.record(0.205, 0.200);
        assert_eq!(t.batches, 2);
        assert!((t.overhead_s() - 0.015).abs() < 1e-12);
        // 15 ms of overhead over 1.5 s of planning: 1 %
        assert!((t.overhead_fraction(1.5) - 0.01).abs() < 1e-12);
        assert_eq!(t.last_wall_s, 0.205);
        assert_eq!(t.overhead_fraction(0.0), 0.0);
    }
}
