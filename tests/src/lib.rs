//! Helpers of the end-to-end tests: a fake computation with a closed form, so the
//! transport can be checked without physics, and batch builders.
//!
//! The binaries `pgcem-fake-worker` (the real worker loop with [`fake_compute`])
//! and `pgcem-fake-planner` (a stand-in for `pgcem episode --backend iceoryx2`
//! that drives fake batches) let the supervisor and the transport be tested
//! end to end in seconds.
//!
//! [`release_bin`] locates the real release binaries (`pgcem`, `pgcem-worker`) for
//! the end-to-end tests, building them first.
//!
//! Full-episode tests (`tests/episode.rs`, `tests/faults.rs`, `tests/replay.rs`) run the real
//! binaries through the supervisor and check exit status, outputs and `/dev/shm` afterwards.

pub mod harness;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use pgcem_protocol::{Batch, DomainParams, DomainResult, TaskParams};
use pgcem_worker::domain_rollouts::ComputeError;
use pgcem_worker::task::push::params::{CostParams, DomainScales, Workspace};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Where the release binaries are: `$PGCEM_BIN_DIR`, else `<repo>/target/release`.
pub fn release_dir() -> PathBuf {
    std::env::var_os("PGCEM_BIN_DIR").map(PathBuf::from).unwrap_or_else(|| repo_root().join("target/release"))
}

/// The release binary `name` of this workspace (in [`release_dir`]).
///
/// Without `$PGCEM_BIN_DIR`, the first call in a test process runs
/// `cargo build --release --workspace --bins` (a no-op when they are up to date), so
/// a test never runs a missing or stale binary. If that build fails, or
/// `$PGCEM_BIN_DIR` lacks the binary, the test fails with one line saying what to run.
pub fn release_bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    if std::env::var_os("PGCEM_BIN_DIR").is_none() {
        let built = BUILT.get_or_init(|| {
            let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
            // The binaries must run the engine these tests were built against.
            let mut args = vec!["build", "--release", "--workspace", "--bins"];
            if pgcem_worker::mujoco::engine_version().starts_with("MuJoCo 4") {
                args.extend(["--features", "pgcem-worker/mujoco4"]);
            }
            let status = Command::new(cargo)
                .current_dir(repo_root())
                .args(&args)
                .status()
                .map_err(|e| e.to_string())?;
            if status.success() {
                Ok(())
            } else {
                Err(format!("exit status {status}"))
            }
        });
        if let Err(e) = built {
            panic!(
                "building the release binaries failed ({e}): run `cargo build --release --workspace --bins`"
            );
        }
    }
    let p = release_dir().join(name);
    assert!(p.is_file(), "{} missing: run `cargo build --release --workspace --bins`", p.display());
    p
}

/// State length the fake worker and planner agree on.
pub const FAKE_STATE_LEN: usize = 3;
/// Action length of the fake batches (the push task's).
pub const FAKE_ACTION_DIM: usize = 7;

/// The fake computation: for sample i,
/// J_i = mass_scale * (x0[0] + sum of sample i's controls), C_i = friction_scale * i,
/// with theta_d = (mass_scale, friction_scale) as in the push task.
/// Sleeps `delay` first to stand in for rollouts.
pub fn fake_compute(
    batch: &Batch<'_>,
    domain: usize,
    out: &mut DomainResult,
    delay: Duration,
) -> Result<(), ComputeError> {
    std::thread::sleep(delay);
    let per_sample = batch.horizon * batch.action_dim;
    let [mass_scale, friction_scale] = batch.domains[domain].values() else {
        return Err(ComputeError::Protocol(format!(
            "{:?} is not (mass_scale, friction_scale)",
            batch.domains[domain]
        )));
    };
    out.domain = domain;
    out.costs.clear();
    out.violations.clear();
    for (i, controls) in batch.samples.chunks(per_sample.max(1)).take(batch.n_samples).enumerate() {
        let sum: f64 = controls.iter().map(|&u| f64::from(u)).sum();
        out.costs.push(mass_scale * (batch.x0[0] + sum));
        out.violations.push(friction_scale * i as f64);
    }
    out.diverged = 0;
    Ok(())
}

/// The push task's cost weights for tests (the fake computation ignores them).
pub fn test_cost() -> CostParams {
    CostParams {
        w_pos: 10.0,
        w_grip: 5.0,
        w_ori: 1.0,
        terminal_weight: 1.0,
        approach_offset: 0.1,
        workspace: Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 },
    }
}

/// The KL weight eta of the tests' batches.
pub const TEST_KL_WEIGHT: f64 = 0.01;

/// [`test_cost`] as it travels.
pub fn test_task_params() -> TaskParams {
    test_cost().encode()
}

/// Domain d of a test run: mass scale 1 + d, friction scale 0.5 (d + 1).
pub fn test_domains(count: usize) -> Vec<DomainParams> {
    (0..count)
        .map(|d| DomainScales { mass_scale: 1.0 + d as f64, friction_scale: 0.5 * (d as f64 + 1.0) }.encode())
        .collect()
}

/// Owned inputs of one batch.
pub struct BatchData {
    pub x0: Vec<f64>,
    pub samples: Vec<f32>,
    pub n_samples: usize,
    pub horizon: usize,
    pub domains: Vec<DomainParams>,
}

impl BatchData {
    /// A fake batch: x0 = [x0_first, 0, 0], every control of sample i equal to `value(i)`.
    pub fn constant(
        x0_first: f64,
        n_samples: usize,
        horizon: usize,
        domains: usize,
        value: impl Fn(usize) -> f32,
    ) -> Self {
        let mut x0 = vec![0.0; FAKE_STATE_LEN];
        x0[0] = x0_first;
        let samples =
            (0..n_samples).flat_map(|i| std::iter::repeat_n(value(i), horizon * FAKE_ACTION_DIM)).collect();
        Self { x0, samples, n_samples, horizon, domains: test_domains(domains) }
    }

    pub fn batch(&self, step: u64, iteration: u32, residual: bool) -> Batch<'_> {
        Batch {
            step,
            iteration,
            x0: &self.x0,
            samples: &self.samples,
            n_samples: self.n_samples,
            horizon: self.horizon,
            action_dim: FAKE_ACTION_DIM,
            residual,
            domains: &self.domains,
            task_params: test_task_params(),
            kl_weight: TEST_KL_WEIGHT,
            value_weight: 0.0,
            value_adds: false,
        }
    }
}
