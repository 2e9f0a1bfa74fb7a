//! The prior's layer against hand-written cases: which head configurations are
//! refused, what a prior that is not a squashed Gaussian reports, the network's
//! initialisation, forward pass and workspace, and the policy file.

use pgcem_worker::policy::gaussian::{GaussianPolicy, HeadConfig, ObsNormaliser, PolicyError};
use pgcem_worker::policy::mlp::{Mlp, Workspace};
use pgcem_worker::policy::Prior;
use rand::SeedableRng;

fn refused(head: HeadConfig) -> bool {
    matches!(head.validate(), Err(PolicyError::Head(_)))
}

#[test]
fn a_head_needs_actions_finite_ordered_log_std_bounds_and_a_positive_variance_floor() {
    let ok = HeadConfig::new(7);
    assert_eq!(ok.validate(), Ok(()));
    assert!(refused(HeadConfig { act_dim: 0, ..ok }));
    // each bound non-finite on its own, the others fine
    for v in [f32::NAN, f32::INFINITY] {
        assert!(refused(HeadConfig { log_std_min: v, ..ok }), "log_std_min = {v}");
        assert!(refused(HeadConfig { log_std_max: v, ..ok }), "log_std_max = {v}");
        assert!(refused(HeadConfig { var_floor: v, ..ok }), "var_floor = {v}");
    }
    // finite but not ordered
    assert!(refused(HeadConfig { log_std_min: 1.0, log_std_max: 1.0, ..ok }));
    assert!(refused(HeadConfig { log_std_min: 2.0, log_std_max: 1.0, ..ok }));
    // the floor must be positive
    assert!(refused(HeadConfig { var_floor: 0.0, ..ok }));
    assert!(refused(HeadConfig { var_floor: -1e-3, ..ok }));
    assert_eq!(HeadConfig { var_floor: 1e-9, log_std_min: -1.0, log_std_max: -0.5, ..ok }.validate(), Ok(()));
}

/// A prior that only gives a mean and a precision.
struct Plain;

impl Prior for Plain {
    fn obs_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn eval_batch(&self, _obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]) {
        mean[..batch].fill(0.0);
        inv_var[..batch].fill(1.0);
    }
    fn checksum(&self) -> u64 {
        0
    }
}

#[test]
fn a_prior_that_is_not_a_squashed_gaussian_has_no_pre_squash_std() {
    let mut std = [7.0f32; 3];
    assert!(!Plain.pre_squash_std(&[0.0; 6], 3, &mut std));
    assert_eq!(std, [7.0; 3], "nothing written");
}

#[test]
fn the_raw_head_output_for_a_log_std_inverts_the_smooth_clamp_and_stays_finite_at_the_ends() {
    let head = HeadConfig::new(7); // log-std in [-5, 1]
    for v in [-4.0f32, -1.5, 0.0, 0.5] {
        let back = head.log_std(head.raw_for_log_std(v));
        assert!((back - v).abs() < 1e-4, "log_std {v} -> raw -> {back}");
    }
    // at and beyond the ends the fraction is clamped to [1e-4, 1 - 1e-4]: raw = +-ln(9999)
    let edge = (9999f32).ln();
    for (v, want) in [(1.0, edge), (3.0, edge), (-5.0, -edge), (-9.0, -edge)] {
        let raw = head.raw_for_log_std(v);
        assert!(raw.is_finite() && (raw - want).abs() < 1e-3, "log_std {v}: raw {raw}, want {want}");
    }
}

#[test]
fn a_policy_reports_the_action_size_of_its_head() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for act in [2, 3] {
        let mlp = Mlp::init(&[4, 8, 2 * act], 1.0, &mut rng).unwrap();
        let p = GaussianPolicy::new(mlp, ObsNormaliser::identity(4), HeadConfig::new(act)).unwrap();
        assert_eq!((p.act_dim(), p.obs_dim()), (act, 4));
    }
}

#[test]
fn tensors_written_to_a_file_read_back_bit_for_bit_and_non_finite_ones_are_refused() {
    use pgcem_worker::policy::io::{TensorReader, TensorWriter};
    use std::collections::HashMap;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.safetensors");
    let (a, b) = ([1.5f32, -2.25, 3.0e-8, 7.0], [0.1f64, -1.0e300, 2.5]);
    let mut w = TensorWriter::new();
    w.add_f32("a", &[2, 2], &a).add_f64("b", &[3], &b);
    w.write(&path, HashMap::from([("k".to_string(), "v".to_string())])).unwrap();
    let bytes = std::fs::read(&path).expect("the file was written");
    let r = TensorReader::parse(&bytes, &path).unwrap();
    assert_eq!(r.names(), ["a", "b"]);
    assert_eq!(r.metadata("k").unwrap(), "v");
    assert_eq!(r.f32("a", &[2, 2]).unwrap(), a);
    assert_eq!(r.f64("b", &[3]).unwrap(), b);
    // the wrong dtype or shape, and a NaN, are errors naming the tensor
    assert!(r.f32("b", &[3]).unwrap_err().to_string().contains("'b'"));
    assert!(r.f64("b", &[1, 3]).unwrap_err().to_string().contains("'b'"));
    let mut w = TensorWriter::new();
    w.add_f64("c", &[2], &[1.0, f64::NAN]);
    let bytes = w.to_bytes(HashMap::new()).unwrap();
    let err = TensorReader::parse(&bytes, &path).unwrap().f64("c", &[2]).unwrap_err();
    assert!(err.to_string().contains("NaN or infinite"), "{err}");
}

#[test]
fn exp_clamps_its_input_to_the_normal_range() {
    use pgcem_worker::policy::mlp::exp_f32;
    assert_eq!(exp_f32(-100.0), exp_f32(-87.0));
    assert_eq!(exp_f32(f32::NEG_INFINITY), exp_f32(-87.0));
    assert_eq!(exp_f32(100.0), exp_f32(88.0));
    assert!(exp_f32(-87.0) > 0.0 && exp_f32(88.0).is_finite());
    assert!(exp_f32(-86.5) > exp_f32(-87.0) && exp_f32(87.5) < exp_f32(88.0));
}

/// `bytes` of a policy file with its metadata record changed by `edit`: the safetensors
/// header (an 8-byte length, then JSON, padded with spaces to 8 bytes) is written anew; the
/// tensor data after it is kept (its offsets are relative to it).
fn with_metadata(bytes: &[u8], edit: &dyn Fn(&mut pgcem_worker::policy::io::PolicyMetadata)) -> Vec<u8> {
    use pgcem_worker::policy::io::{PolicyMetadata, METADATA_KEY};
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let mut meta: PolicyMetadata =
        serde_json::from_str(header["__metadata__"][METADATA_KEY].as_str().unwrap()).unwrap();
    edit(&mut meta);
    header["__metadata__"][METADATA_KEY] = serde_json::Value::String(serde_json::to_string(&meta).unwrap());
    let mut text = serde_json::to_vec(&header).unwrap();
    text.resize(text.len().div_ceil(8) * 8, b' ');
    [&(text.len() as u64).to_le_bytes()[..], &text, &bytes[8 + n..]].concat()
}

#[test]
fn a_policy_file_needs_the_format_its_version_and_at_least_two_layer_sizes() {
    use pgcem_worker::policy::io::{policy_from_bytes, policy_to_bytes, TrainingInfo, FORMAT_VERSION};
    let path = std::path::Path::new("p.safetensors");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    // one linear layer, no hidden one: sizes [4, 6] is a valid network
    let linear = Mlp::init(&[4, 6], 1.0, &mut rng).unwrap();
    let policy = GaussianPolicy::new(linear, ObsNormaliser::identity(4), HeadConfig::new(3)).unwrap();
    let file = policy_to_bytes(&policy, &TrainingInfo::default()).unwrap();
    let (back, _) = policy_from_bytes(&with_metadata(&file, &|_| {}), path).unwrap();
    assert_eq!(back.mlp().sizes(), [4, 6]);
    let refusal = |edit: &dyn Fn(&mut pgcem_worker::policy::io::PolicyMetadata)| {
        policy_from_bytes(&with_metadata(&file, edit), path).expect_err("refused").to_string()
    };
    let e = refusal(&|m| m.format_version = FORMAT_VERSION + 1);
    assert!(e.contains(&format!("version {}", FORMAT_VERSION + 1)), "{e}");
    let e = refusal(&|m| m.format = "other".into());
    assert!(e.contains("format 'other'"), "{e}");
    let e = refusal(&|m| m.layer_sizes = vec![4]);
    assert!(e.contains("need at least an input and an output"), "{e}");
}

#[test]
fn lecun_uniform_initialisation_fills_each_kernel_within_its_bound_and_zeroes_the_biases() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let sizes = [48, 64, 32, 6];
    let scale = 0.01;
    let mlp = Mlp::init(&sizes, scale, &mut rng).unwrap();
    for l in 0..3 {
        let bound = (3.0 / sizes[l] as f32).sqrt() * if l == 2 { scale } else { 1.0 };
        let k = mlp.kernel(l);
        assert_eq!(k.len(), sizes[l] * sizes[l + 1]);
        let (lo, hi) = k.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &w| (lo.min(w), hi.max(w)));
        // within [-bound, bound] and spread over it (at least 192 uniform draws per layer)
        assert!(lo >= -bound && hi <= bound, "layer {l}: [{lo}, {hi}] outside +-{bound}");
        assert!(lo < -0.9 * bound && hi > 0.9 * bound, "layer {l}: [{lo}, {hi}] does not fill +-{bound}");
        assert!(mlp.bias(l).iter().all(|&b| b == 0.0), "layer {l}: biases not zero");
    }
}

#[test]
fn networks_are_equal_when_their_sizes_and_parameters_are() {
    let a = Mlp::from_params(&[2, 1], vec![0.5, -1.0, 0.25]).unwrap();
    assert_eq!(a, a.clone());
    assert_eq!(a, Mlp::from_params(&[2, 1], vec![0.5, -1.0, 0.25]).unwrap());
    assert_ne!(a, Mlp::from_params(&[2, 1], vec![0.5, -1.0, 0.5]).unwrap());
    // the same 4 zero parameters under other sizes
    assert_eq!(Mlp::param_count(&[1, 2]).unwrap(), Mlp::param_count(&[2, 1]).unwrap() + 1);
    assert_ne!(Mlp::zeros(&[3, 1]).unwrap(), Mlp::zeros(&[1, 2]).unwrap());
    assert_eq!(
        (Mlp::zeros(&[3, 1]).unwrap().num_params(), Mlp::zeros(&[1, 2]).unwrap().num_params()),
        (4, 4)
    );
}

#[test]
fn a_forward_pass_keeps_each_hidden_layers_sigmoids_for_the_backward_pass() {
    // 1 input, hidden layers of 2 and 1 units, 1 output; every parameter by hand, each
    // layer's kernel then its bias: W0 = [0.5, -2], b0 = [0.25, 1], W1 = [1, 0.5],
    // b1 = -0.5, and an output layer (W2 = 1, b2 = 0) whose value is not checked.
    let params = vec![0.5, -2.0, 0.25, 1.0, 1.0, 0.5, -0.5, 1.0, 0.0];
    let mlp = Mlp::from_params(&[1, 2, 1, 1], params).unwrap();
    let x = [1.5f32, -1.0];
    let mut ws = Workspace::new();
    mlp.forward(&x, 2, &mut ws);
    let sigmoid = |v: f64| 1.0 / (1.0 + (-v).exp());
    let swish = |v: f64| v * sigmoid(v);
    for (r, &xr) in x.iter().enumerate() {
        let v0 = [0.5 * xr as f64 + 0.25, -2.0 * xr as f64 + 1.0];
        let v1 = swish(v0[0]) + 0.5 * swish(v0[1]) - 0.5;
        let s0 = &ws.hidden_sigmoid(0)[2 * r..2 * r + 2];
        for k in 0..2 {
            assert!((s0[k] as f64 - sigmoid(v0[k])).abs() < 1e-6, "row {r} unit {k}: {}", s0[k]);
        }
        assert!((ws.hidden_sigmoid(1)[r] as f64 - sigmoid(v1)).abs() < 1e-6, "row {r}");
        assert!((ws.layer_input(1)[2 * r] as f64 - swish(v0[0])).abs() < 1e-6);
    }
}

#[test]
fn one_workspace_serves_networks_of_growing_depth_and_width() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut shared = Workspace::new();
    for sizes in [vec![3, 4, 2], vec![3, 8, 8, 2], vec![3, 4, 4, 4, 2], vec![3, 2]] {
        let mlp = Mlp::init(&sizes, 1.0, &mut rng).unwrap();
        for batch in [1usize, 5] {
            let x: Vec<f32> = (0..3 * batch).map(|i| (i as f32 * 0.37).sin()).collect();
            let fresh = mlp.forward(&x, batch, &mut Workspace::new()).to_vec();
            assert_eq!(mlp.forward(&x, batch, &mut shared), &fresh[..], "{sizes:?}, batch {batch}");
        }
    }
}
