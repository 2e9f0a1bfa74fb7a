//! PPO end to end on the 2-D point mass: learning, checkpoints / resume, determinism.

use pgcem_train::curve::read_csv;
use pgcem_train::{train, train_until, Done, PointMass, PpoConfig, StepOut, VecEnv};
use pgcem_worker::policy::{load_policy, Prior};
use rand::{Rng, SeedableRng};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

const ENVS: usize = 32;

fn small_config(total_env_steps: u64) -> PpoConfig {
    PpoConfig {
        total_env_steps,
        unroll_length: 25,
        num_minibatches: 4,
        num_epochs: 4,
        discount: 0.95,
        gae_lambda: 0.95,
        clip_eps: 0.2,
        entropy_coef: 1e-3,
        learning_rate: 1e-3,
        policy_hidden: vec![32, 32],
        value_hidden: vec![32, 32],
        init_std: 0.6,
        seed: 5,
        show_progress: false,
        observation_layout: "point-mass-6".into(),
        training_revision: "test".into(),
        ..PpoConfig::default()
    }
}

/// Mean episode return of uniformly random actions in [-1, 1]^2.
fn random_policy_return(episodes_per_env: usize) -> f64 {
    let mut env = PointMass::new(ENVS);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let (mut obs, mut fin) = (vec![0.0; ENVS * 6], vec![0.0; ENVS * 6]);
    let (mut r, mut d, mut s) = (vec![0.0; ENVS], vec![Done::Running; ENVS], vec![false; ENVS]);
    env.reset(1234, &mut obs);
    let mut acc = vec![0.0f64; ENVS];
    let mut returns = Vec::new();
    let mut actions = vec![0.0f32; ENVS * 2];
    while returns.len() < ENVS * episodes_per_env {
        actions.iter_mut().for_each(|a| *a = rng.random_range(-1.0..1.0));
        env.step(
            &actions,
            StepOut { obs: &mut obs, final_obs: &mut fin, rewards: &mut r, done: &mut d, success: &mut s },
        );
        for e in 0..ENVS {
            acc[e] += r[e] as f64;
            if d[e].is_done() {
                returns.push(acc[e]);
                acc[e] = 0.0;
            }
        }
    }
    returns.iter().sum::<f64>() / returns.len() as f64
}

#[test]
fn train_ppo_raises_point_mass_return_well_above_random() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = PointMass::new(ENVS);
    let cfg = small_config(300_000);
    let keep = std::env::var_os("PGCEM_KEEP_TRAIN_OUTPUT").map(std::path::PathBuf::from);
    let t = Instant::now();
    let out = keep.unwrap_or_else(|| dir.path().to_path_buf());
    let report = train(&mut env, &cfg, &out, false).unwrap();
    let elapsed = t.elapsed().as_secs_f64();

    let random = random_policy_return(4);
    let initial = report.first_mean_return().unwrap();
    let last = report.final_mean_return().unwrap();
    let success = report.final_success_rate().unwrap();
    eprintln!(
        "random {random:.2}, initial {initial:.2}, last {last:.2}, success {:.0}%, {elapsed:.1}s (physics {:.2}s, inference {:.2}s, update {:.2}s)",
        100.0 * success,
        report.physics_s,
        report.inference_s,
        report.update_s
    );
    assert!(random < 0.0 && initial < 0.0);
    // "Clearly above": at least 40 % less accumulated distance than either baseline.
    assert!(last > random + 0.4 * random.abs(), "final {last} vs random {random}");
    assert!(last > initial + 0.4 * initial.abs(), "final {last} vs initial {initial}");

    // Outputs: policy file, checkpoint, curve CSV (one row per iteration) and PNG.
    let (policy, meta) = load_policy(&report.policy_path).unwrap();
    assert_eq!((policy.obs_dim(), policy.act_dim()), (6, 2));
    assert_eq!(meta.observation_layout, "point-mass-6");
    assert_eq!(meta.env_steps, report.env_steps);
    assert!(report.checkpoint_dir.join("state.safetensors").exists());
    let rows = read_csv(&report.curve_csv).unwrap();
    assert_eq!(rows.len() as u64, report.iterations);
    assert!(rows.iter().all(|r| r.physics_s > 0.0 && r.update_s > 0.0));
    assert!(report.curve_png.as_ref().is_some_and(|p| p.exists()), "plot failed: {:?}", report.plot_error);
}

#[test]
fn train_resumes_from_checkpoint_and_is_deterministic() {
    let per_iter = (ENVS * 25) as u64;
    let dir_a = tempfile::tempdir().unwrap();
    let dir_b = tempfile::tempdir().unwrap();
    let run = |dir: &std::path::Path, steps: u64, resume: bool| {
        let mut env = PointMass::new(ENVS);
        train(&mut env, &small_config(steps), dir, resume)
    };
    let a = run(dir_a.path(), 3 * per_iter, false).unwrap();
    let b = run(dir_b.path(), 3 * per_iter, false).unwrap();
    let pa = load_policy(&a.policy_path).unwrap().0;
    let pb = load_policy(&b.policy_path).unwrap().0;
    assert_eq!(pa.checksum(), pb.checksum(), "same seed, same policy");
    assert_eq!(a.iterations, 3);

    // Resume to 5 iterations: counters continue and the curve has rows 1..=5.
    let c = run(dir_a.path(), 5 * per_iter, true).unwrap();
    assert_eq!(c.resumed_from, Some(3));
    assert_eq!((c.iterations, c.env_steps), (5, 5 * per_iter));
    let its: Vec<u64> = read_csv(&c.curve_csv).unwrap().iter().map(|r| r.iteration).collect();
    assert_eq!(its, vec![1, 2, 3, 4, 5]);
    let pc = load_policy(&c.policy_path).unwrap().0;
    assert_ne!(pc.checksum(), pa.checksum(), "training continued");
    assert!(c.wall_s >= a.wall_s);

    // A checkpoint with other network sizes is refused with a clear error.
    let mut env = PointMass::new(ENVS);
    let mut bad = small_config(6 * per_iter);
    bad.policy_hidden = vec![16];
    let e = format!("{:#}", train(&mut env, &bad, dir_a.path(), true).unwrap_err());
    assert!(e.contains("checkpoint policy has layer sizes [6, 32, 32, 4], this run needs [6, 16, 4]"), "{e}");
    // A fresh run does not overwrite an existing one.
    let e = format!("{:#}", train(&mut env, &small_config(per_iter), dir_a.path(), false).unwrap_err());
    assert!(e.contains("already holds a training checkpoint"), "{e}");
    // Nothing to resume from.
    let empty = tempfile::tempdir().unwrap();
    let e = format!("{:#}", train(&mut env, &small_config(per_iter), empty.path(), true).unwrap_err());
    assert!(e.contains("no checkpoint to resume from"), "{e}");
}

/// The point mass, raising `stop` (as the CLI's Ctrl-C/SIGTERM handler does) at step `at`.
struct StopAt<'a> {
    env: PointMass,
    steps: usize,
    at: usize,
    stop: &'a AtomicBool,
}

impl VecEnv for StopAt<'_> {
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }
    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.env.reset(seed, obs)
    }
    fn step(&mut self, actions: &[f32], out: StepOut<'_>) {
        self.steps += 1;
        if self.steps == self.at {
            self.stop.store(true, Ordering::Relaxed);
        }
        self.env.step(actions, out)
    }
}

#[test]
fn a_stop_request_ends_the_run_after_the_iteration_with_a_checkpoint() {
    let per_iter = (ENVS * 25) as u64;
    let dir = tempfile::tempdir().unwrap();
    let stop = AtomicBool::new(false);
    // Raised in the middle of iteration 2 (unroll length 25): that iteration finishes.
    let mut env = StopAt { env: PointMass::new(ENVS), steps: 0, at: 30, stop: &stop };
    let r = train_until(&mut env, &small_config(10 * per_iter), dir.path(), false, &stop).unwrap();
    assert!(r.stopped);
    assert_eq!((r.iterations, r.env_steps), (2, 2 * per_iter));
    let (_, meta) = load_policy(&r.policy_path).unwrap();
    assert_eq!(meta.env_steps, 2 * per_iter);
    assert_eq!(read_csv(&r.curve_csv).unwrap().len(), 2);
    // Nothing was lost: resuming continues from iteration 2.
    let mut env = PointMass::new(ENVS);
    let c = train(&mut env, &small_config(3 * per_iter), dir.path(), true).unwrap();
    assert_eq!((c.resumed_from, c.iterations, c.stopped), (Some(2), 3, false));
}

/// A warm start with `value_warmup_iterations = 2`: after 2 iterations the policy is
/// the warm-start file's (only the log-std head rewritten by `warm_start_std`), after
/// 3 it has moved; while frozen the update's probability ratios are exactly 1 (the
/// update normalises observations as the rollout did); a `warm_start_std` without a
/// warm start is refused.
#[test]
fn value_warmup_freezes_the_warm_started_policy() {
    let per_iter = (ENVS * 25) as u64;
    let first = tempfile::tempdir().unwrap();
    let mut env = PointMass::new(ENVS);
    let init = train(&mut env, &small_config(per_iter), first.path(), false).unwrap().policy_path;
    let (init_policy, _) = load_policy(&init).unwrap();
    let warm = |steps: u64| {
        let dir = tempfile::tempdir().unwrap();
        let cfg = PpoConfig {
            init_policy: Some(init.clone()),
            warm_start_std: Some(0.2),
            value_warmup_iterations: 2,
            ..small_config(steps)
        };
        let mut env = PointMass::new(ENVS);
        let r = train(&mut env, &cfg, dir.path(), false).unwrap();
        // a frozen policy: the update sees exactly the rollout's action probabilities
        for row in r.curve.iter().filter(|row| row.iteration <= 2) {
            assert!(row.approx_kl == 0.0 && row.clip_frac == 0.0, "iteration {}: {row:?}", row.iteration);
        }
        load_policy(&r.policy_path).unwrap().0
    };
    // parameters other than the log-std biases (the running observation statistics
    // go on updating, so outputs are not compared)
    let split = |p: &pgcem_worker::policy::gaussian::GaussianPolicy| {
        let mlp = p.mlp();
        let b = mlp.bias_range(mlp.num_layers() - 1);
        let log_std_bias = b.start + p.act_dim()..b.end;
        let params = mlp.params();
        let rest: Vec<f32> =
            params.iter().enumerate().filter(|(i, _)| !log_std_bias.contains(i)).map(|(_, v)| *v).collect();
        (rest, params[log_std_bias].to_vec())
    };
    let (rest0, std0) = split(&init_policy);
    let (rest1, std1) = split(&warm(2 * per_iter));
    assert_eq!(rest0, rest1, "the policy moved during the value warm-up");
    assert!(std1.iter().zip(&std0).all(|(a, b)| a != b), "warm_start_std did not reach the log-std head");
    let (rest2, _) = split(&warm(3 * per_iter));
    assert_ne!(rest2, rest0, "the policy never trained after the warm-up");

    let bad = PpoConfig { warm_start_std: Some(0.2), ..small_config(per_iter) };
    let e = format!(
        "{:#}",
        train(&mut PointMass::new(ENVS), &bad, tempfile::tempdir().unwrap().path(), false).unwrap_err()
    );
    assert!(e.contains("warm_start_std Some(0.2) needs a warm start"), "{e}");
}

/// The anchor term keeps a fine-tuned policy's mean near the warm start's: after
/// the same 4 iterations, the mean moved clearly less with `anchor_coef = 50` than
/// without it; and an anchor without a warm start is refused.
#[test]
fn the_anchor_keeps_a_fine_tuned_mean_near_the_warm_start() {
    use pgcem_worker::policy::gaussian::{GaussianPolicy, PolicyScratch};
    let per_iter = (ENVS * 25) as u64;
    let first = tempfile::tempdir().unwrap();
    let init =
        train(&mut PointMass::new(ENVS), &small_config(per_iter), first.path(), false).unwrap().policy_path;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let obs: Vec<f32> = (0..64 * 6).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let means = |p: &GaussianPolicy| {
        let (mut m, mut ls) = (vec![0.0f32; 64 * 2], vec![0.0f32; 64 * 2]);
        p.pre_squash_with(&obs, 64, &mut PolicyScratch::new(), &mut m, &mut ls);
        m
    };
    let m0 = means(&load_policy(&init).unwrap().0);
    let moved = |anchor_coef: f32| {
        let dir = tempfile::tempdir().unwrap();
        let cfg = PpoConfig {
            init_policy: Some(init.clone()),
            anchor_coef,
            learning_rate: 3e-3,
            ..small_config(4 * per_iter)
        };
        let r = train(&mut PointMass::new(ENVS), &cfg, dir.path(), false).unwrap();
        let m = means(&load_policy(&r.policy_path).unwrap().0);
        (m.iter().zip(&m0).map(|(a, b)| (a - b).powi(2)).sum::<f32>() / m.len() as f32).sqrt()
    };
    let (free, anchored) = (moved(0.0), moved(50.0));
    eprintln!("rms change of the mean: free {free}, anchored {anchored}");
    assert!(free > 1e-3, "the free fine-tune did not move ({free})");
    assert!(anchored < 0.5 * free, "anchored rms change {anchored} vs free {free}");

    let bad = PpoConfig { anchor_coef: 1.0, ..small_config(per_iter) };
    let e = format!(
        "{:#}",
        train(&mut PointMass::new(ENVS), &bad, tempfile::tempdir().unwrap().path(), false).unwrap_err()
    );
    assert!(e.contains("anchor_coef 1 must be >= 0, and > 0 only with a warm start"), "{e}");
}
