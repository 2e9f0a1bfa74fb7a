//! The shipped priors (assets/policy/<name>.safetensors) reproduce their recorded
//! outputs on fixed observations (golden files assets/policy/<name>.reference.json).
//!
//! After shipping new weights, re-record with
//! `PGCEM_RECORD_POLICY=1 cargo test --release -p pgcem-worker --test shipped_policy`.

use std::sync::Arc;

use pgcem_worker::assets::{assets_dir, default_policy_path, ObjectSpec};
use pgcem_worker::policy::{load_prior, Prior};
use pgcem_worker::task::push::observation::OBS_DIM;
use pgcem_worker::task::push::sampling::{sample_episode, TargetSampling};
use pgcem_worker::task::push::sim::PushSim;
use pgcem_worker::task::push::PushModel;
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

/// Every policy file shipped in `assets/policy/`: the default prior (the behaviour clone
/// of the scripted expert with a learned log-std head, its bounds shifted by +2.414;
/// docs/prior.md), the first prior that the committed experiments pin (see
/// `configs/suites/*.toml`), the second, which `results/policy/eval-v2*` and `pgcem-v2`
/// used, and the third, the behaviour clone that was the default before the PPO prior
/// (`results/policy/eval-v3*`, `pgcem-v3`, the Sigma ablation's constant source).
const SHIPPED: [&str; 4] = ["push_prism", "push_prism_bc1", "push_prism_bc2", "push_prism_bc3"];

#[test]
fn the_shipped_policy_is_the_default_prior() {
    assert_eq!(
        default_policy_path(),
        assets_dir().join("policy").join(format!("{}.safetensors", SHIPPED[0]))
    );
}

#[test]
fn every_shipped_policy_reads_the_push_observation_and_gives_the_arms_seven_actions() {
    for name in SHIPPED {
        let p = load_prior(&assets_dir().join("policy").join(format!("{name}.safetensors"))).unwrap();
        // through the trait, as the rollout's shape check reads them
        let prior: &dyn Prior = &p;
        assert_eq!((prior.obs_dim(), prior.action_dim()), (OBS_DIM, 7), "{name}");
    }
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
        // The recorded outputs are those of an independent f64 evaluation of the file.
        let reference_f64 = F64Policy::load(&path);
        for (r, o) in want.obs.iter().enumerate() {
            let (mu, iv) = reference_f64.eval(o);
            for k in 0..7 {
                let (m, v) = (f64::from(want.mean[r][k]), f64::from(want.inv_var[r][k]));
                assert!((m - mu[k]).abs() < 1e-4, "{name} row {r} dim {k}: recorded mean {m}, f64 {}", mu[k]);
                assert!(
                    (v - iv[k]).abs() < 1e-3 * iv[k],
                    "{name} row {r} dim {k}: recorded 1/var {v}, f64 {}",
                    iv[k]
                );
            }
        }
        // The prior acts: its means are not all zero and lie in [-1, 1].
        assert!(got.mean.iter().flatten().any(|m| m.abs() > 1e-3), "{name}");
        assert!(got.mean.iter().flatten().all(|m| m.abs() <= 1.0), "{name}");
    }
}

/// A policy file read with the `safetensors` crate directly (not `load_prior`) and
/// evaluated in f64 from the documented format: features, normaliser, swish MLP
/// (kernel `[n_in, n_out]`, row-major), head and tanh-squashed moments.
struct F64Policy {
    /// How many of the documented push-relative features the file appends (0, 13 or 14).
    features: usize,
    /// (kernel, bias) per layer, with the layer's (n_in, n_out).
    layers: Vec<(Vec<f64>, Vec<f64>, usize, usize)>,
    norm_mean: Vec<f64>,
    norm_var: Vec<f64>,
    meta: serde_json::Value,
}

impl F64Policy {
    fn load(path: &std::path::Path) -> F64Policy {
        let bytes = std::fs::read(path).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let meta_text = &header.metadata().as_ref().unwrap()["pgcem_policy"];
        let meta: serde_json::Value = serde_json::from_str(meta_text).unwrap();
        assert_eq!(meta["activation"], "swish");
        let tensor = |name: &str| -> Vec<f64> {
            let t = st.tensor(name).unwrap();
            assert_eq!(t.dtype(), safetensors::Dtype::F32);
            t.data()
                .chunks_exact(4)
                .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
                .collect()
        };
        let sizes: Vec<usize> =
            meta["layer_sizes"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(l, w)| {
                let kernel = tensor(&format!("policy.layer{l}.kernel"));
                let bias = tensor(&format!("policy.layer{l}.bias"));
                assert_eq!((kernel.len(), bias.len()), (w[0] * w[1], w[1]));
                (kernel, bias, w[0], w[1])
            })
            .collect();
        let features = match meta.get("features").and_then(|f| f.as_str()) {
            None | Some("none") => 0,
            Some("push-relative-14") => 14,
            // the same without the last one (the scripted expert's steering term)
            Some("push-relative-13") => 13,
            Some(other) => panic!("features {other}"),
        };
        F64Policy {
            features,
            layers,
            norm_mean: tensor("obs_norm.mean"),
            norm_var: tensor("obs_norm.var"),
            meta,
        }
    }

    fn num(&self, key: &str) -> f64 {
        self.meta[key].as_f64().unwrap_or_else(|| panic!("metadata {key}"))
    }

    /// (mu_pi, diagonal of Sigma_pi^-1) of one observation.
    fn eval(&self, obs: &[f32]) -> (Vec<f64>, Vec<f64>) {
        let mut x: Vec<f64> = obs.iter().map(|&v| f64::from(v)).collect();
        let extra = push_relative_f64(&x);
        x.extend(&extra[..self.features]);
        let (std_min, clip) = (self.num("obs_std_min"), self.num("obs_clip"));
        for (i, v) in x.iter_mut().enumerate() {
            *v = ((*v - self.norm_mean[i]) / self.norm_var[i].sqrt().max(std_min)).clamp(-clip, clip);
        }
        for (l, (kernel, bias, n_in, n_out)) in self.layers.iter().enumerate() {
            let mut z = bias.clone();
            for (j, zj) in z.iter_mut().enumerate() {
                *zj += (0..*n_in).map(|k| x[k] * kernel[k * n_out + j]).sum::<f64>();
            }
            x = if l + 1 < self.layers.len() {
                z.iter().map(|&v| v / (1.0 + (-v).exp())).collect()
            } else {
                z
            };
        }
        let (lo, hi, floor) = (self.num("log_std_min"), self.num("log_std_max"), self.num("var_floor"));
        let a = x.len() / 2;
        let mu: Vec<f64> = x[..a].iter().map(|m| m.tanh()).collect();
        let inv_var = (0..a)
            .map(|k| {
                let log_std = lo + (hi - lo) / (1.0 + (-x[a + k]).exp());
                let sd = (1.0 - mu[k] * mu[k]) * log_std.exp();
                1.0 / (sd * sd + floor)
            })
            .collect();
        (mu, inv_var)
    }
}

/// The 14 `push-relative-14` features, written out from their table in
/// `policy/features.rs` and the 48-D observation layout: yaws from the second rows
/// of the rotation matrices ([sin, cos, 0]), vectors turned into the object frame.
fn push_relative_f64(o: &[f64]) -> Vec<f64> {
    use std::f64::consts::PI;
    let yaw_t = o[3].atan2(o[4]);
    let yaw_o = o[39].atan2(o[40]);
    let e = (yaw_t - yaw_o + PI).rem_euclid(2.0 * PI) - PI;
    let (s, c) = yaw_o.sin_cos();
    let frame = |x: f64, y: f64| [c * x + s * y, -s * x + c * y];
    let (tx, ty) = (o[0] - o[45], o[1] - o[46]);
    let r = (tx * tx + ty * ty).sqrt();
    let (dx, dy) = (tx / r.max(0.01), ty / r.max(0.01));
    let (gx, gy, gz) = (o[30] - o[45], o[31] - o[46], o[32] - o[47]);
    let (t, d, g) = (frame(tx, ty), frame(dx, dy), frame(gx, gy));
    vec![
        e,
        e.sin(),
        e.cos(),
        t[0],
        t[1],
        r,
        d[0],
        d[1],
        g[0],
        g[1],
        gz,
        gx * dx + gy * dy,
        -gx * dy + gy * dx,
        (e / r.max(0.05)).clamp(-20.0, 20.0),
    ]
}
