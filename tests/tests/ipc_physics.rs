//! The real `pgcem-worker` binary against the in-process backend: same batch,
//! same per-sample J and C, bit for bit. The worker binary comes from
//! [`pgcem_e2e::release_bin`] (built on first use, or found in `$PGCEM_BIN_DIR`).

use std::path::PathBuf;
use std::sync::Arc;

use pgcem_planner::backend::in_process::InProcessBackend;
use pgcem_planner::backend::ipc::{compare_backends, describe_run, fixed_plan_step, IpcBackend, IpcOptions};
use pgcem_planner::backend::{Batch, BatchResult, RolloutBackend};
use pgcem_planner::config::WorkerLossPolicy;
use pgcem_protocol::DomainParams;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::gaussian::{GaussianPolicy, HeadConfig, ObsNormaliser};
use pgcem_worker::policy::io::{save_policy, TrainingInfo, PLAYGROUND_PUSH_48, PLAYGROUND_PUSH_OBS_DIM};
use pgcem_worker::policy::mlp::Mlp;
use pgcem_worker::policy::Prior;
use pgcem_worker::task::push::params::DomainScales;
use pgcem_worker::task::push::sampling::EpisodeInit;
use pgcem_worker::task::push::sim::PushSim;
use pgcem_worker::task::push::PushModel;
use pgcem_worker::task::push::ACTION_DIM;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn worker_exe() -> PathBuf {
    pgcem_e2e::release_bin("pgcem-worker")
}

/// A small random prior with the push task's observation layout.
fn random_policy(seed: u64) -> GaussianPolicy {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let obs = PLAYGROUND_PUSH_OBS_DIM;
    let mlp = Mlp::init(&[obs, 16, 16, 2 * ACTION_DIM], 1.0, &mut rng).unwrap();
    let norm = ObsNormaliser::new(vec![0.0; obs], vec![1.0; obs], 1e-3, 10.0).unwrap();
    GaussianPolicy::new(mlp, norm, HeadConfig::new(ACTION_DIM)).unwrap()
}

fn start_state(pm: &Arc<PushModel>) -> Vec<f64> {
    let mut sim = PushSim::new(pm.clone());
    sim.reset(&EpisodeInit { object: [0.58, -0.02, 0.3], target: [0.60, 0.02, 0.6] });
    sim.state()
}

fn random_samples(seed: u64, n: usize, horizon: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * horizon * ACTION_DIM).map(|_| rng.random_range(-0.4f32..0.4)).collect()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_identical(a: &BatchResult, b: &BatchResult, what: &str) {
    assert!(a.lost.is_empty() && b.lost.is_empty(), "{what}: lost domains");
    assert_eq!(a.domains.len(), b.domains.len(), "{what}");
    for (x, y) in a.domains.iter().zip(&b.domains) {
        assert_eq!(x.domain, y.domain);
        assert_eq!(bits(&x.costs), bits(&y.costs), "{what}: J of domain {}", x.domain);
        assert_eq!(bits(&x.violations), bits(&y.violations), "{what}: C of domain {}", x.domain);
        assert_eq!(x.diverged, y.diverged, "{what}: diverged count of domain {}", x.domain);
    }
}

#[test]
fn iceoryx2_and_in_process_backends_give_identical_costs() {
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).expect("prism scene"));
    let policy = random_policy(5);
    let dir = tempfile::tempdir().unwrap();
    let policy_path = dir.path().join("prior.safetensors");
    let info = TrainingInfo { observation_layout: PLAYGROUND_PUSH_48.into(), ..TrainingInfo::default() };
    save_policy(&policy, &info, &policy_path).unwrap();

    let x0 = start_state(&pm);
    let (n, horizon) = (12, 8);
    let samples = random_samples(11, n, horizon);
    let domains =
        [DomainScales::NOMINAL.encode(), DomainScales { mass_scale: 1.4, friction_scale: 0.7 }.encode()];

    let prior: Arc<dyn Prior> = Arc::new(policy.clone());
    let mut in_process = InProcessBackend::new(pm.clone(), Some(prior), 2).unwrap();
    // The workers load the object and the prior the planner names. With W = 3 workers
    // per domain (sample sharding, 12 samples: 4 per shard) the stitched results must be
    // the unsharded ones, bit for bit.
    let worker_args: Vec<String> = vec!["--threads".into(), "1".into()];
    for shards in [1u32, 3] {
        let mut run = describe_run(&*pm, Some((&policy, &policy_path))).unwrap();
        run.shards_per_domain = shards;
        let options = IpcOptions {
            deadline_s: 60.0,
            on_worker_loss: WorkerLossPolicy::Stop,
            run,
            ..IpcOptions::default()
        };
        let mut ipc =
            IpcBackend::spawn_workers(&worker_exe(), &worker_args, domains.len(), &options).unwrap();
        assert_eq!(ipc.worker_pids().len(), domains.len() * shards as usize);
        for (step, residual) in [(0, false), (1, true)] {
            let batch = Batch {
                step,
                iteration: 0,
                x0: &x0,
                samples: &samples,
                n_samples: n,
                horizon,
                action_dim: ACTION_DIM,
                residual,
                domains: &domains,
                task_params: pgcem_e2e::test_task_params(),
                kl_weight: pgcem_e2e::TEST_KL_WEIGHT,
                value_weight: 0.0,
                value_adds: false,
            };
            let a = in_process.evaluate(&batch).unwrap();
            let b = ipc.evaluate(&batch).unwrap();
            let what = format!(
                "{} batch, {shards} workers per domain",
                if residual { "residual" } else { "control" }
            );
            assert_identical(&a, &b, &what);
            // a meaningful comparison: finite costs that differ between samples and domains
            let j = &b.domains[0].costs;
            assert!(j.iter().all(|c| c.is_finite()), "{what}: {j:?}");
            assert!(j.iter().any(|&c| c != j[0]), "{what}: all samples cost the same");
            assert_ne!(bits(&b.domains[0].costs), bits(&b.domains[1].costs), "{what}: domains do not differ");
            assert_ne!(b.domains[0].worker_pid, b.domains[1].worker_pid);
        }
    }
}

/// Plan-step time, iceoryx2 vs in-process, N = 96, T = 25, K = 1, D = 1 and 2.
/// Timing on a shared machine: run explicitly with
/// `cargo test --release -p pgcem-e2e --test ipc_physics -- --ignored --nocapture`.
#[test]
#[ignore]
fn bench_ipc_overhead() {
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).expect("prism scene"));
    let x0 = start_state(&pm);
    let (n, horizon) = (96, 25);
    let samples = random_samples(3, n, horizon);
    let threads: usize = std::env::var("PGCEM_BENCH_THREADS").ok().and_then(|t| t.parse().ok()).unwrap_or(1);
    for d in [1usize, 2] {
        let domains: Vec<DomainParams> = (0..d)
            .map(|k| DomainScales { mass_scale: 1.0 + 0.2 * k as f64, friction_scale: 1.0 }.encode())
            .collect();
        let batch = Batch {
            step: 0,
            iteration: 0,
            x0: &x0,
            samples: &samples,
            n_samples: n,
            horizon,
            action_dim: ACTION_DIM,
            residual: false,
            domains: &domains,
            task_params: pgcem_e2e::test_task_params(),
            kl_weight: pgcem_e2e::TEST_KL_WEIGHT,
            value_weight: 0.0,
            value_adds: false,
        };
        let mut in_process = InProcessBackend::new(pm.clone(), None, threads).unwrap();
        let args: Vec<String> = vec!["--threads".into(), threads.to_string()];
        let options = IpcOptions { run: describe_run(&*pm, None).unwrap(), ..IpcOptions::default() };
        let mut ipc = IpcBackend::spawn_workers(&worker_exe(), &args, d, &options).unwrap();
        let report = compare_backends(&mut in_process, &mut ipc, 15, fixed_plan_step(batch, 1)).unwrap();
        println!("D = {d}, N = {n}, T = {horizon}, threads/domain = {threads}: {report}");
    }
}
