//! PPO with a policy that computes input features: a warm start from the shipped
//! prior (which has them) trains on the push env, and the result is again a prior
//! with those features; mismatched feature settings are refused with clear errors.

use std::sync::Arc;

use pgcem_train::push_env::default_approach_offset as push_approach_offset;
use pgcem_train::push_env::{PushRewardConfig, PushVecEnv};
use pgcem_train::{train, PointMass, PpoConfig};
use pgcem_worker::assets::{default_policy_path, ObjectSpec};
use pgcem_worker::policy::features::Features;
use pgcem_worker::policy::gaussian::PolicyScratch;
use pgcem_worker::policy::{load_prior, Prior};
use pgcem_worker::task::push::observation::OBS_DIM;
use pgcem_worker::task::push::PushModel;
use rand::{Rng, SeedableRng};

const ENVS: usize = 4;
const UNROLL: usize = 8;

fn push_env() -> PushVecEnv {
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    PushVecEnv::new(pm, ENVS, PushRewardConfig::default(), push_approach_offset())
}

/// Two iterations warm-started from the shipped prior with the policy frozen
/// (value warm-up), so the result must be the prior up to the drift of the
/// normaliser's statistics.
fn warm_config(features: Features) -> PpoConfig {
    PpoConfig {
        total_env_steps: (2 * ENVS * UNROLL) as u64,
        unroll_length: UNROLL,
        num_minibatches: 2,
        num_epochs: 1,
        policy_hidden: vec![128; 4],
        value_hidden: vec![32, 32],
        init_policy: Some(default_policy_path()),
        value_warmup_iterations: 2,
        features,
        show_progress: false,
        training_revision: "test".into(),
        ..PpoConfig::default()
    }
}

#[test]
fn a_warm_start_with_features_trains_and_stays_a_prior_with_those_features() {
    let shipped = load_prior(&default_policy_path()).unwrap();
    let features = shipped.features();
    assert_ne!(features, Features::None, "the shipped prior is expected to use features");
    let dir = tempfile::tempdir().unwrap();
    let r = train(&mut push_env(), &warm_config(features), dir.path(), false).unwrap();
    // frozen policy: the update saw exactly the rollout's probabilities, so it fed the
    // network the same feature-carrying, normalised inputs as the rollout did
    assert_eq!(r.curve.len(), 2);
    for row in &r.curve {
        assert!(row.approx_kl == 0.0 && row.clip_frac == 0.0, "iteration {}: {row:?}", row.iteration);
    }
    let tuned = load_prior(&r.policy_path).unwrap();
    assert_eq!(tuned.features(), features);
    assert_eq!(tuned.obs_dim(), OBS_DIM);
    assert_eq!(tuned.mlp().params(), shipped.mlp().params());
    // same outputs on 48-D observations, up to the normaliser's drift (64 new samples
    // against the warm start's weight of 1e5)
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut obs: Vec<f32> = Vec::new();
    for _ in 0..8 {
        let mut o: Vec<f32> = (0..OBS_DIM).map(|_| rng.random_range(-0.3f32..0.3)).collect();
        // upright object and target, so the yaws the features read are meaningful
        for at in [3, 39] {
            let y: f32 = rng.random_range(-1.0..1.0);
            o[at..at + 6].copy_from_slice(&[y.sin(), y.cos(), 0.0, 0.0, 0.0, 1.0]);
        }
        obs.extend(o);
    }
    let mean = |p: &pgcem_worker::policy::GaussianPolicy| {
        let (mut m, mut ls) = (vec![0.0f32; 8 * 7], vec![0.0f32; 8 * 7]);
        p.pre_squash_with(&obs, 8, &mut PolicyScratch::new(), &mut m, &mut ls);
        m
    };
    let worst = mean(&tuned).iter().zip(mean(&shipped)).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    eprintln!("largest change of the pre-squash mean: {worst}");
    assert!(worst < 0.05, "outputs moved by {worst}");

    // resuming that checkpoint without the features is refused
    let e =
        format!("{:#}", train(&mut push_env(), &warm_config(Features::None), dir.path(), true).unwrap_err());
    assert!(
        e.contains(&format!(
            "checkpoint policy computes input features '{features}', this run is configured for 'none'"
        )),
        "{e}"
    );
}

/// The error of a fresh run of `cfg` on `env`.
fn refusal<E: pgcem_train::VecEnv>(mut env: E, cfg: &PpoConfig) -> String {
    let dir = tempfile::tempdir().unwrap();
    format!("{:#}", train(&mut env, cfg, dir.path(), false).expect_err("the run was expected to be refused"))
}

#[test]
fn mismatched_feature_settings_are_refused() {
    // a warm start with features (the shipped prior's) into a run without them
    let features = load_prior(&default_policy_path()).unwrap().features();
    let e = refusal(push_env(), &warm_config(Features::None));
    assert!(
        e.contains(&format!("computes input features '{features}', this run is configured for 'none'")),
        "{e}"
    );
    assert!(e.contains(&format!("features = \"{features}\"")), "{e}");
    // an unknown feature set in a config file
    let e = toml::from_str::<PpoConfig>("features = \"push-relative-7\"").unwrap_err().to_string();
    assert!(e.contains("unknown policy features 'push-relative-7'"), "{e}");
    let cfg: PpoConfig = toml::from_str("features = \"push-relative-14\"").unwrap();
    assert_eq!(cfg.features, Features::PushRelative);
    // features that need the push observation, on the point mass
    let cfg = PpoConfig { features: Features::PushRelative, show_progress: false, ..PpoConfig::default() };
    let e = refusal(PointMass::new(32), &cfg);
    assert!(
        e.contains("policy features 'push-relative-14' need a 48-D observation, the environment gives 6"),
        "{e}"
    );
}
