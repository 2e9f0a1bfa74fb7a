//! The shipped priors (assets/policy/<name>.safetensors) reproduce their recorded
//! outputs on fixed observations (golden files assets/policy/<name>.reference.json).
//!
//! After shipping new weights, re-record with
//! `PGCEM_RECORD_POLICY=1 cargo test --release -p pgcem-worker --test shipped_policy`.

use std::sync::Arc;

use pgcem_worker::assets::{assets_dir, default_policy_path, ObjectSpec};
use pgcem_worker::policy::{load_prior, Prior};
use pgcem_worker::task::observation::OBS_DIM;
use pgcem_worker::task::sampling::{sample_episode, TargetSampling};
use pgcem_worker::task::sim::PushSim;
use pgcem_worker::task::PushModel;
use rand::SeedableRng;

#[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
struct Reference {
    checksum: u64,
    obs: Vec<Vec<f32>>,
    mean: Vec<Vec<f32>>,
    inv_var: Vec<Vec<f32>>,
}

/// Observations of the first states of a few seeded episodes (and a few steps in).
fn fixed_observations() -> Vec<Vec<f32>> {
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    let mut sim = PushSim::new(pm);
    let mut out = Vec::new();
    for seed in 0..4u64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        sim.reset(&sample_episode(&mut rng, &TargetSampling::Standard));
        for step in 0..3 {
            let mut o = [0f32; OBS_DIM];
            sim.observe(&mut o);
            out.push(o.to_vec());
            let a = [0.3 * (step as f64 + 1.0), -0.2, 0.1, 0.0, 0.2, -0.1, 0.05];
            sim.step(&a);
        }
    }
    out
}

/// The engine the golden files were recorded on: their observations come from its physics.
const REFERENCE_ENGINE: &str = "MuJoCo 2.2.2 (euler-bias)";

/// Every policy file shipped in `assets/policy/`: the default prior, the first prior
/// that the committed experiments pin (see `configs/suites/*.toml`) and the second,
/// which `results/policy/eval-v2*` and `pgcem-v2` used.
const SHIPPED: [&str; 3] = ["push_prism", "push_prism_bc1", "push_prism_bc2"];

#[test]
fn the_shipped_policy_is_the_default_prior() {
    assert_eq!(
        default_policy_path(),
        assets_dir().join("policy").join(format!("{}.safetensors", SHIPPED[0]))
    );
}

#[test]
fn the_shipped_policies_reproduce_their_recorded_outputs() {
    let obs = fixed_observations();
    // On another engine (MuJoCo 4, see docs/mujoco4.md) the simulated observations differ
    // in the last bits: the policy is then checked on the recorded observations.
    let reference_engine = pgcem_worker::engine() == REFERENCE_ENGINE;
    let record = std::env::var_os("PGCEM_RECORD_POLICY").is_some();
    assert!(!record || reference_engine, "record the references on {REFERENCE_ENGINE}");
    for name in SHIPPED {
        let path = assets_dir().join("policy").join(format!("{name}.safetensors"));
        let policy = load_prior(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        let reference = assets_dir().join("policy").join(format!("{name}.reference.json"));
        let recorded: Option<Reference> =
            (!record).then(|| serde_json::from_str(&std::fs::read_to_string(&reference).unwrap()).unwrap());
        let inputs = match &recorded {
            Some(want) if !reference_engine => want.obs.clone(),
            _ => obs.clone(),
        };
        let n = inputs.len();
        let flat: Vec<f32> = inputs.concat();
        let mut mean = vec![0f32; n * 7];
        let mut inv_var = vec![0f32; n * 7];
        policy.eval_batch(&flat, n, &mut mean, &mut inv_var);
        let got = Reference {
            checksum: policy.checksum(),
            obs: inputs,
            mean: mean.chunks(7).map(|c| c.to_vec()).collect(),
            inv_var: inv_var.chunks(7).map(|c| c.to_vec()).collect(),
        };
        if record {
            std::fs::write(&reference, serde_json::to_string_pretty(&got).unwrap()).unwrap();
        }
        let want = recorded
            .unwrap_or_else(|| serde_json::from_str(&std::fs::read_to_string(&reference).unwrap()).unwrap());
        assert_eq!(obs.len(), want.obs.len(), "the fixed observations changed");
        assert!(obs.iter().all(|o| o.len() == OBS_DIM), "the observation layout changed");
        assert_eq!(
            got.checksum, want.checksum,
            "{name}: the shipped weights changed: re-record the reference"
        );
        assert_eq!(got.obs, want.obs, "the observation layout changed");
        assert_eq!(got.mean, want.mean, "{name}");
        assert_eq!(got.inv_var, want.inv_var, "{name}");
        // The prior acts: its means are not all zero and lie in [-1, 1].
        assert!(got.mean.iter().flatten().any(|m| m.abs() > 1e-3), "{name}");
        assert!(got.mean.iter().flatten().all(|m| m.abs() <= 1.0), "{name}");
    }
}
