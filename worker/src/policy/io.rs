//! Policy files: safetensors with one tensor per layer kernel / bias plus the
//! observation normaliser, and a JSON metadata record.
//!
//! Tensors (all little-endian F32):
//! * `policy.layer{l}.kernel`: `[n_in, n_out]` (row-major, `x @ kernel`),
//! * `policy.layer{l}.bias`: `[n_out]`,
//! * `obs_norm.mean`, `obs_norm.var`: `[obs_dim + feature count]`.
//!
//! A policy with input [`Features`] names them in the metadata's `features`
//! (absent for none); its first layer and normaliser take the observation followed
//! by the features, while `obs_dim` stays the observation's size.
//!
//! Metadata: the safetensors `__metadata__` key [`METADATA_KEY`] holds a
//! [`PolicyMetadata`] as a JSON string.
//!
//! Loading never panics: every problem (unreadable file, truncated bytes, wrong
//! shapes, missing tensors, mismatched observation size) is a [`PolicyIoError`]
//! naming the file and what is wrong. The generic [`TensorWriter`] /
//! [`TensorReader`] are reused by the trainer's checkpoints.

use super::features::Features;
use super::gaussian::{GaussianPolicy, HeadConfig, ObsNormaliser};
use super::mlp::Mlp;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Key of the JSON policy record inside the safetensors metadata.
pub const METADATA_KEY: &str = "pgcem_policy";
/// Value of [`PolicyMetadata::format`].
pub const FORMAT_NAME: &str = "pgcem-gaussian-policy";
/// Current [`PolicyMetadata::format_version`].
pub const FORMAT_VERSION: u32 = 1;
/// Observation layout of the Franka push prior (MuJoCo Playground's
/// `PandaRobotiqPushCube`, 48 numbers).
pub const PLAYGROUND_PUSH_48: &str = "playground-push-48";
/// Action size of the push prior: one normalised torque per Panda joint.
pub const PLAYGROUND_PUSH_ACT_DIM: usize = 7;
/// Observation size of [`PLAYGROUND_PUSH_48`].
pub const PLAYGROUND_PUSH_OBS_DIM: usize = 48;
/// The only hidden activation this crate implements.
pub const ACTIVATION: &str = "swish";

/// Errors reading or writing policy and checkpoint files.
#[derive(Debug, thiserror::Error)]
pub enum PolicyIoError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{path} is not a valid safetensors file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// Provenance of a trained policy.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct TrainingInfo {
    /// Name of the observation layout, e.g. [`PLAYGROUND_PUSH_48`].
    pub observation_layout: String,
    /// Source revision of the trainer (e.g. a git hash), free text.
    pub training_revision: String,
    pub seed: u64,
    pub env_steps: u64,
}

/// The JSON record stored with the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMetadata {
    pub format: String,
    pub format_version: u32,
    pub observation_layout: String,
    pub obs_dim: usize,
    /// Input features computed from the observation (by [`Features::name`]); absent: none.
    #[serde(default, skip_serializing_if = "Features::is_none")]
    pub features: Features,
    pub act_dim: usize,
    pub layer_sizes: Vec<usize>,
    pub activation: String,
    /// Human-readable description of how outputs become actions.
    pub action_scaling: String,
    pub log_std_min: f32,
    pub log_std_max: f32,
    /// Per-joint constants added to the log-std after the bounds (absent: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub log_std_shift: Vec<f32>,
    pub var_floor: f32,
    pub obs_std_min: f32,
    pub obs_clip: f32,
    pub training_revision: String,
    pub seed: u64,
    pub env_steps: u64,
}

const ACTION_SCALING_NOTE: &str = "network outputs [m, raw_log_std] (act_dim each); \
log_std = log_std_min + (log_std_max - log_std_min) * sigmoid(raw_log_std); \
actions a = tanh(u), u ~ N(m, exp(log_std)^2), lie in the normalised action space [-1, 1]^act_dim; \
prior mu_pi = tanh(m), Sigma_pi = diag(((1 - tanh(m)^2) * exp(log_std))^2 + var_floor); \
observations are normalised as clamp((x - mean) / max(sqrt(var), obs_std_min), -obs_clip, obs_clip)";

impl PolicyMetadata {
    /// The record describing `policy` with provenance `info`.
    pub fn describe(policy: &GaussianPolicy, info: &TrainingInfo) -> Self {
        use super::Prior;
        let head = policy.head();
        Self {
            format: FORMAT_NAME.into(),
            format_version: FORMAT_VERSION,
            observation_layout: info.observation_layout.clone(),
            obs_dim: policy.obs_dim(),
            features: policy.features(),
            act_dim: head.act_dim,
            layer_sizes: policy.mlp().sizes().to_vec(),
            activation: ACTIVATION.into(),
            action_scaling: if policy.log_std_shift().is_empty() {
                ACTION_SCALING_NOTE.into()
            } else {
                format!("{ACTION_SCALING_NOTE}; log_std[j] += log_std_shift[j] after the bounds")
            },
            log_std_min: head.log_std_min,
            log_std_max: head.log_std_max,
            log_std_shift: policy.log_std_shift().to_vec(),
            var_floor: head.var_floor,
            obs_std_min: policy.normaliser().std_min(),
            obs_clip: policy.normaliser().clip(),
            training_revision: info.training_revision.clone(),
            seed: info.seed,
            env_steps: info.env_steps,
        }
    }

    pub fn training_info(&self) -> TrainingInfo {
        TrainingInfo {
            observation_layout: self.observation_layout.clone(),
            training_revision: self.training_revision.clone(),
            seed: self.seed,
            env_steps: self.env_steps,
        }
    }
}

/// Collects named tensors and writes one safetensors file.
#[derive(Debug, Default)]
pub struct TensorWriter {
    items: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
}

impl TensorWriter {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add_f32(&mut self, name: impl Into<String>, shape: &[usize], values: &[f32]) -> &mut Self {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.items.push((name.into(), Dtype::F32, shape.to_vec(), bytes));
        self
    }

    pub fn add_f64(&mut self, name: impl Into<String>, shape: &[usize], values: &[f64]) -> &mut Self {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.items.push((name.into(), Dtype::F64, shape.to_vec(), bytes));
        self
    }

    /// The file's bytes, with `metadata` as the safetensors `__metadata__`.
    pub fn to_bytes(&self, metadata: HashMap<String, String>) -> Result<Vec<u8>, String> {
        let views = self
            .items
            .iter()
            .map(|(n, d, s, b)| {
                safetensors::tensor::TensorView::new(*d, s.clone(), b).map(|v| (n.as_str(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())?;
        safetensors::serialize(views, Some(metadata)).map_err(|e| e.to_string())
    }

    /// Writes the file atomically (temporary file in the same folder, then rename).
    pub fn write(&self, path: &Path, metadata: HashMap<String, String>) -> Result<(), PolicyIoError> {
        let bytes = self
            .to_bytes(metadata)
            .map_err(|reason| PolicyIoError::Format { path: path.to_path_buf(), reason })?;
        write_atomic(path, &bytes)
    }
}

/// Writes `bytes` to `path` atomically ([`crate::atomic_write::write_atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PolicyIoError> {
    crate::atomic_write::write_atomic(path, bytes)
        .map_err(|source| PolicyIoError::Write { path: path.to_path_buf(), source })
}

/// Typed, validated access to the tensors and metadata of one safetensors buffer.
pub struct TensorReader<'a> {
    path: PathBuf,
    tensors: SafeTensors<'a>,
    metadata: HashMap<String, String>,
}

impl<'a> TensorReader<'a> {
    /// Parses `bytes`; `path` only names the source in error messages.
    pub fn parse(bytes: &'a [u8], path: &Path) -> Result<Self, PolicyIoError> {
        let format = |e: safetensors::SafeTensorError| PolicyIoError::Format {
            path: path.to_path_buf(),
            reason: format!("{e} (file of {} bytes; truncated or not a safetensors file?)", bytes.len()),
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(format)?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let tensors = SafeTensors::deserialize(bytes).map_err(format)?;
        Ok(Self { path: path.to_path_buf(), tensors, metadata })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Refuses a file whose metadata names another format or version than `want`
    /// (`hint` is appended to the message).
    pub fn check_format(
        &self,
        found: (&str, u32),
        want: (&str, u32),
        hint: &str,
    ) -> Result<(), PolicyIoError> {
        if found == want {
            return Ok(());
        }
        Err(self.invalid(format!(
            "format '{}' version {} is not {} version {}{hint}",
            found.0, found.1, want.0, want.1
        )))
    }

    /// Refuses a network whose activation is not the one [`Mlp`] computes.
    pub fn check_activation(&self, activation: &str) -> Result<(), PolicyIoError> {
        if activation == ACTIVATION {
            return Ok(());
        }
        Err(self.invalid(format!("activation '{activation}' is not supported (only '{ACTIVATION}')")))
    }

    /// An error about this file.
    pub fn invalid(&self, reason: impl Into<String>) -> PolicyIoError {
        PolicyIoError::Invalid { path: self.path.clone(), reason: reason.into() }
    }

    /// The metadata string under `key`.
    pub fn metadata(&self, key: &str) -> Result<&str, PolicyIoError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.invalid(format!("metadata has no '{key}' record")))
    }

    /// The metadata record under `key`, parsed from JSON.
    pub fn metadata_json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, PolicyIoError> {
        serde_json::from_str(self.metadata(key)?)
            .map_err(|e| self.invalid(format!("metadata record '{key}' is malformed: {e}")))
    }

    pub fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = self.tensors.names().into_iter().map(String::from).collect();
        n.sort();
        n
    }

    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&'a [u8], PolicyIoError> {
        let view = self.tensors.tensor(name).map_err(|_| self.invalid(format!("missing tensor '{name}'")))?;
        if view.dtype() != dtype {
            return Err(self.invalid(format!("tensor '{name}' has dtype {}, expected {dtype}", view.dtype())));
        }
        if view.shape() != shape {
            return Err(
                self.invalid(format!("tensor '{name}' has shape {:?}, expected {shape:?}", view.shape()))
            );
        }
        Ok(view.data())
    }

    /// Tensor `name` as f32 values, checked to have `shape` and only finite values.
    pub fn f32(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, PolicyIoError> {
        let v: Vec<f32> = self
            .raw(name, Dtype::F32, shape)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        self.check_finite(name, v.iter().all(|x| x.is_finite()))?;
        Ok(v)
    }

    /// Tensor `name` as f64 values, checked to have `shape` and only finite values.
    pub fn f64(&self, name: &str, shape: &[usize]) -> Result<Vec<f64>, PolicyIoError> {
        let v: Vec<f64> = self
            .raw(name, Dtype::F64, shape)?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("chunk of 8")))
            .collect();
        self.check_finite(name, v.iter().all(|x| x.is_finite()))?;
        Ok(v)
    }

    fn check_finite(&self, name: &str, ok: bool) -> Result<(), PolicyIoError> {
        if ok {
            Ok(())
        } else {
            Err(self.invalid(format!("tensor '{name}' contains NaN or infinite values")))
        }
    }
}

fn kernel_name(prefix: &str, l: usize) -> String {
    format!("{prefix}.layer{l}.kernel")
}
fn bias_name(prefix: &str, l: usize) -> String {
    format!("{prefix}.layer{l}.bias")
}

/// Adds an MLP's tensors under `prefix` (`{prefix}.layer{l}.kernel` / `.bias`).
pub fn add_mlp(w: &mut TensorWriter, prefix: &str, mlp: &Mlp) {
    for l in 0..mlp.num_layers() {
        let (n_in, n_out) = mlp.layer_dims(l);
        w.add_f32(kernel_name(prefix, l), &[n_in, n_out], mlp.kernel(l));
        w.add_f32(bias_name(prefix, l), &[n_out], mlp.bias(l));
    }
}

/// Reads an MLP with layer sizes `sizes` stored under `prefix` by [`add_mlp`];
/// refuses files with a missing, misshapen or extra `{prefix}.layer*` tensor.
pub fn read_mlp(r: &TensorReader<'_>, prefix: &str, sizes: &[usize]) -> Result<Mlp, PolicyIoError> {
    let mut params = Vec::new();
    let layers = sizes.len().saturating_sub(1);
    for l in 0..layers {
        params.extend(r.f32(&kernel_name(prefix, l), &[sizes[l], sizes[l + 1]])?);
        params.extend(r.f32(&bias_name(prefix, l), &[sizes[l + 1]])?);
    }
    let expected: Vec<String> =
        (0..layers).flat_map(|l| [kernel_name(prefix, l), bias_name(prefix, l)]).collect();
    let layer_prefix = format!("{prefix}.layer");
    if let Some(extra) = r.names().into_iter().find(|n| n.starts_with(&layer_prefix) && !expected.contains(n))
    {
        return Err(r.invalid(format!(
            "unexpected tensor '{extra}': the metadata's layer sizes {sizes:?} have {layers} layers"
        )));
    }
    Mlp::from_params(sizes, params).map_err(|e| r.invalid(e.to_string()))
}

/// The bytes of a network file (a policy's or a value's): the MLP's tensors under `prefix`,
/// the observation normaliser's, and `meta` as JSON under `metadata_key`.
pub fn network_file_bytes(
    prefix: &str,
    mlp: &Mlp,
    normaliser: &ObsNormaliser,
    metadata_key: &str,
    meta: &impl Serialize,
) -> Result<Vec<u8>, String> {
    let mut w = TensorWriter::new();
    add_mlp(&mut w, prefix, mlp);
    let d = normaliser.dim();
    w.add_f32("obs_norm.mean", &[d], normaliser.mean());
    w.add_f32("obs_norm.var", &[d], normaliser.var());
    let json = serde_json::to_string(meta).map_err(|e| e.to_string())?;
    w.to_bytes(HashMap::from([(metadata_key.to_string(), json)]))
}

/// The bytes of a policy file for `policy` with provenance `info`.
pub fn policy_to_bytes(policy: &GaussianPolicy, info: &TrainingInfo) -> Result<Vec<u8>, String> {
    let meta = PolicyMetadata::describe(policy, info);
    network_file_bytes("policy", policy.mlp(), policy.normaliser(), METADATA_KEY, &meta)
}

/// Saves `policy` to `path` (atomically).
pub fn save_policy(policy: &GaussianPolicy, info: &TrainingInfo, path: &Path) -> Result<(), PolicyIoError> {
    let bytes = policy_to_bytes(policy, info)
        .map_err(|reason| PolicyIoError::Format { path: path.to_path_buf(), reason })?;
    write_atomic(path, &bytes)
}

/// Parses a policy file's bytes (`path` names it in errors), validating the
/// metadata against the tensors.
pub fn policy_from_bytes(
    bytes: &[u8],
    path: &Path,
) -> Result<(GaussianPolicy, PolicyMetadata), PolicyIoError> {
    let r = TensorReader::parse(bytes, path)?;
    let meta: PolicyMetadata = r.metadata_json(METADATA_KEY)?;
    r.check_format((&meta.format, meta.format_version), (FORMAT_NAME, FORMAT_VERSION), "")?;
    r.check_activation(&meta.activation)?;
    let features = meta.features;
    let sizes = &meta.layer_sizes;
    if sizes.len() < 2 {
        return Err(r.invalid(format!("layer sizes {sizes:?} need at least an input and an output")));
    }
    let n_in = meta.obs_dim + features.extra_dim();
    if sizes[0] != n_in {
        let with = if features.is_none() {
            String::new()
        } else {
            format!(" plus {} features", features.extra_dim())
        };
        return Err(r.invalid(format!(
            "first layer size {} does not match obs_dim {}{with}",
            sizes[0], meta.obs_dim
        )));
    }
    if sizes[sizes.len() - 1] != 2 * meta.act_dim {
        return Err(r.invalid(format!(
            "last layer size {} is not 2 * act_dim = {}",
            sizes[sizes.len() - 1],
            2 * meta.act_dim
        )));
    }
    let mlp = read_mlp(&r, "policy", sizes)?;
    let mean = r.f32("obs_norm.mean", &[n_in])?;
    let var = r.f32("obs_norm.var", &[n_in])?;
    let norm = ObsNormaliser::new(mean, var, meta.obs_std_min, meta.obs_clip)
        .map_err(|e| r.invalid(e.to_string()))?;
    let head = HeadConfig {
        act_dim: meta.act_dim,
        log_std_min: meta.log_std_min,
        log_std_max: meta.log_std_max,
        var_floor: meta.var_floor,
    };
    let mut policy =
        GaussianPolicy::with_features(mlp, norm, head, features).map_err(|e| r.invalid(e.to_string()))?;
    if !meta.log_std_shift.is_empty() {
        policy =
            policy.with_log_std_shift(meta.log_std_shift.clone()).map_err(|e| r.invalid(e.to_string()))?;
    }
    Ok((policy, meta))
}

/// Loads any policy file written by [`save_policy`].
pub fn load_policy(path: &Path) -> Result<(GaussianPolicy, PolicyMetadata), PolicyIoError> {
    let bytes =
        std::fs::read(path).map_err(|source| PolicyIoError::Read { path: path.to_path_buf(), source })?;
    policy_from_bytes(&bytes, path)
}

/// Checks that a loaded policy is usable as the Franka push prior: observation layout
/// [`PLAYGROUND_PUSH_48`], `obs_dim == expected_obs_dim` and `act_dim == ACTION_DIM` (7).
pub fn check_prior_shape(
    meta: &PolicyMetadata,
    path: &Path,
    expected_obs_dim: usize,
) -> Result<(), PolicyIoError> {
    let invalid = |reason: String| PolicyIoError::Invalid { path: path.to_path_buf(), reason };
    if meta.observation_layout != PLAYGROUND_PUSH_48 {
        return Err(invalid(format!(
            "observation layout '{}' is not '{PLAYGROUND_PUSH_48}'",
            meta.observation_layout
        )));
    }
    if meta.obs_dim != expected_obs_dim {
        return Err(invalid(format!("obs_dim is {}, expected {expected_obs_dim}", meta.obs_dim)));
    }
    if meta.act_dim != PLAYGROUND_PUSH_ACT_DIM {
        return Err(invalid(format!("act_dim is {}, expected {PLAYGROUND_PUSH_ACT_DIM}", meta.act_dim)));
    }
    Ok(())
}

/// Loads the Franka push prior: [`load_policy`] plus [`check_prior_shape`] with obs_dim 48.
pub fn load_prior(path: &Path) -> Result<GaussianPolicy, PolicyIoError> {
    let (policy, meta) = load_policy(path)?;
    check_prior_shape(&meta, path, PLAYGROUND_PUSH_OBS_DIM)?;
    Ok(policy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Prior;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn policy(obs_dim: usize, act_dim: usize) -> GaussianPolicy {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mlp = Mlp::init(&[obs_dim, 16, 16, 2 * act_dim], 1.0, &mut rng).unwrap();
        let mean = (0..obs_dim).map(|i| 0.1 * i as f32).collect();
        let var = (0..obs_dim).map(|i| 1.0 + 0.05 * i as f32).collect();
        let norm = ObsNormaliser::new(mean, var, 1e-3, 10.0).unwrap();
        GaussianPolicy::new(mlp, norm, HeadConfig::new(act_dim)).unwrap()
    }

    fn info() -> TrainingInfo {
        TrainingInfo {
            observation_layout: PLAYGROUND_PUSH_48.into(),
            training_revision: "test".into(),
            seed: 9,
            env_steps: 1234,
        }
    }

    fn err_text(bytes: &[u8]) -> String {
        match policy_from_bytes(bytes, Path::new("bad.safetensors")) {
            Ok(_) => panic!("malformed file was accepted"),
            Err(e) => e.to_string(),
        }
    }

    /// Re-encodes a valid file's tensors with `edit` applied (name -> replacement).
    fn rewrite(
        bytes: &[u8],
        edit: impl Fn(&str, Vec<usize>, Vec<f32>) -> Option<(Vec<usize>, Vec<f32>)>,
        meta: Option<String>,
    ) -> Vec<u8> {
        let r = TensorReader::parse(bytes, Path::new("x")).unwrap();
        let mut w = TensorWriter::new();
        for name in r.names() {
            let view = r.tensors.tensor(&name).unwrap();
            let shape = view.shape().to_vec();
            let vals = r.f32(&name, &shape).unwrap();
            if let Some((s, v)) = edit(&name, shape, vals) {
                w.add_f32(name, &s, &v);
            }
        }
        let m = meta.unwrap_or_else(|| r.metadata(METADATA_KEY).unwrap().to_string());
        w.to_bytes(HashMap::from([(METADATA_KEY.to_string(), m)])).unwrap()
    }

    #[test]
    fn round_trip_reproduces_outputs_exactly() {
        let p = policy(48, 7);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("prior.safetensors");
        save_policy(&p, &info(), &path).unwrap();
        let q = load_prior(&path).unwrap();
        let (_, meta) = load_policy(&path).unwrap();
        assert_eq!(meta.training_info(), info());
        assert_eq!(meta.layer_sizes, vec![48, 16, 16, 14]);
        assert_eq!(q.checksum(), p.checksum());
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let obs: Vec<f32> = (0..5 * 48).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let (mut m1, mut v1, mut m2, mut v2) = (vec![0.0; 35], vec![0.0; 35], vec![0.0; 35], vec![0.0; 35]);
        p.eval_batch(&obs, 5, &mut m1, &mut v1);
        q.eval_batch(&obs, 5, &mut m2, &mut v2);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&m1), bits(&m2));
        assert_eq!(bits(&v1), bits(&v2));
    }

    #[test]
    fn a_policy_with_features_round_trips_and_loads_as_the_prior() {
        let f = Features::PushRelative;
        let n_in = 48 + f.extra_dim();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let mlp = Mlp::init(&[n_in, 16, 14], 1.0, &mut rng).unwrap();
        let p =
            GaussianPolicy::with_features(mlp, ObsNormaliser::identity(n_in), HeadConfig::new(7), f).unwrap();
        assert_eq!(p.obs_dim(), 48);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("feat.safetensors");
        save_policy(&p, &info(), &path).unwrap();
        let q = load_prior(&path).unwrap();
        assert_eq!((q.features(), q.checksum()), (f, p.checksum()));
        let plain = GaussianPolicy::new(p.mlp().clone(), p.normaliser().clone(), *p.head()).unwrap();
        assert_ne!(plain.checksum(), p.checksum(), "the features are part of the checksum");
        let obs: Vec<f32> = (0..3 * 48).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let (mut m1, mut v1, mut m2, mut v2) = (vec![0.0; 21], vec![0.0; 21], vec![0.0; 21], vec![0.0; 21]);
        p.eval_batch(&obs, 3, &mut m1, &mut v1);
        q.eval_batch(&obs, 3, &mut m2, &mut v2);
        assert_eq!((m1, v1), (m2, v2));
        // unknown feature names and a first layer without room for the features are refused
        let bytes = policy_to_bytes(&p, &info()).unwrap();
        let mut meta = serde_json::to_value(PolicyMetadata::describe(&p, &info())).unwrap();
        meta["features"] = "push-relative-99".into();
        let bad = rewrite(&bytes, |_, s, v| Some((s, v)), Some(meta.to_string()));
        assert!(err_text(&bad).contains("unknown policy features 'push-relative-99'"), "{}", err_text(&bad));
        let plain_bytes = policy_to_bytes(&policy(48, 7), &info()).unwrap();
        let mut meta = PolicyMetadata::describe(&policy(48, 7), &info());
        meta.features = f;
        let bad = rewrite(&plain_bytes, |_, s, v| Some((s, v)), Some(serde_json::to_string(&meta).unwrap()));
        assert_eq!(
            err_text(&bad),
            "bad.safetensors: first layer size 48 does not match obs_dim 48 plus 14 features"
        );
        // files without features keep their metadata unchanged (no `features` key)
        assert!(!serde_json::to_string(&PolicyMetadata::describe(&policy(48, 7), &info()))
            .unwrap()
            .contains("features"));
    }

    #[test]
    fn a_per_joint_log_std_shift_scales_each_joints_std_and_round_trips() {
        let p = policy(48, 3);
        let shift = vec![0.5f32, 0.0, -1.25];
        let q = p.clone().with_log_std_shift(shift.clone()).unwrap();
        assert_ne!(q.checksum(), p.checksum(), "the shift is part of the checksum");
        let zero = p.clone().with_log_std_shift(vec![0.0; 3]).unwrap();
        assert_eq!((zero.checksum(), zero.log_std_shift().is_empty()), (p.checksum(), true));
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let obs: Vec<f32> = (0..4 * 48).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let (mut s0, mut s1) = (vec![0.0f32; 12], vec![0.0f32; 12]);
        assert!(p.pre_squash_std(&obs, 4, &mut s0) && q.pre_squash_std(&obs, 4, &mut s1));
        for (i, (a, b)) in s0.iter().zip(&s1).enumerate() {
            let want = a * shift[i % 3].exp();
            assert!((b - want).abs() <= 1e-5 * want, "joint {}: {b} != {a} * e^{}", i % 3, shift[i % 3]);
        }
        let (mut m0, mut v0, mut m1, mut v1) = (vec![0.0; 12], vec![0.0; 12], vec![0.0; 12], vec![0.0; 12]);
        p.eval_batch(&obs, 4, &mut m0, &mut v0);
        q.eval_batch(&obs, 4, &mut m1, &mut v1);
        assert_eq!(m0, m1, "the mean is untouched");
        for i in (1..12).step_by(3) {
            assert_eq!(v0[i].to_bits(), v1[i].to_bits(), "an unshifted joint keeps its Sigma_pi^-1");
        }
        assert!(
            v1[0] < v0[0] && v1[2] > v0[2],
            "a positive shift weakens the KL weight, a negative one strengthens it"
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shifted.safetensors");
        save_policy(&q, &info(), &path).unwrap();
        let (r, meta) = load_policy(&path).unwrap();
        assert_eq!((meta.log_std_shift.clone(), r.checksum()), (shift, q.checksum()));
        let (mut m2, mut v2) = (vec![0.0; 12], vec![0.0; 12]);
        r.eval_batch(&obs, 4, &mut m2, &mut v2);
        assert_eq!((m2, v2), (m1, v1));
        assert!(!serde_json::to_string(&PolicyMetadata::describe(&p, &info()))
            .unwrap()
            .contains("log_std_shift"));
        let mut meta = PolicyMetadata::describe(&p, &info());
        meta.log_std_shift = vec![0.1; 2];
        let bytes = policy_to_bytes(&p, &info()).unwrap();
        let bad = rewrite(&bytes, |_, s, v| Some((s, v)), Some(serde_json::to_string(&meta).unwrap()));
        assert!(err_text(&bad).contains("log_std_shift needs 3 finite values"), "{}", err_text(&bad));
        assert!(p.with_log_std_shift(vec![f32::NAN, 0.0, 0.0]).is_err());
    }

    #[test]
    fn truncated_and_garbage_bytes_are_refused() {
        let bytes = policy_to_bytes(&policy(48, 7), &info()).unwrap();
        let e = err_text(&bytes[..bytes.len() - 10]);
        assert!(e.starts_with("bad.safetensors is not a valid safetensors file"), "{e}");
        assert!(e.contains("truncated"), "{e}");
        let e = err_text(&bytes[..5]);
        assert!(e.contains("header too small"), "{e}");
        let e = err_text(b"this is not a policy file at all");
        assert!(e.contains("bad.safetensors is not a valid safetensors file"), "{e}");
    }

    #[test]
    fn missing_tensor_is_refused() {
        let bytes = policy_to_bytes(&policy(48, 7), &info()).unwrap();
        let cut = rewrite(&bytes, |n, s, v| (n != "policy.layer1.bias").then_some((s, v)), None);
        assert_eq!(err_text(&cut), "bad.safetensors: missing tensor 'policy.layer1.bias'");
        let cut = rewrite(&bytes, |n, s, v| (n != "obs_norm.var").then_some((s, v)), None);
        assert_eq!(err_text(&cut), "bad.safetensors: missing tensor 'obs_norm.var'");
    }

    #[test]
    fn wrong_shape_is_refused() {
        let bytes = policy_to_bytes(&policy(48, 7), &info()).unwrap();
        let bad = rewrite(
            &bytes,
            |n, s, v| Some(if n == "policy.layer0.kernel" { (vec![16, 48], v) } else { (s, v) }),
            None,
        );
        assert_eq!(
            err_text(&bad),
            "bad.safetensors: tensor 'policy.layer0.kernel' has shape [16, 48], expected [48, 16]"
        );
        let extra = rewrite(&bytes, |_, s, v| Some((s, v)), None);
        let mut w = TensorWriter::new();
        let r = TensorReader::parse(&extra, Path::new("x")).unwrap();
        for name in r.names() {
            let shape = r.tensors.tensor(&name).unwrap().shape().to_vec();
            w.add_f32(name.clone(), &shape, &r.f32(&name, &shape).unwrap());
        }
        w.add_f32("policy.layer3.bias", &[14], &[0.0; 14]);
        let m = r.metadata(METADATA_KEY).unwrap().to_string();
        let extra = w.to_bytes(HashMap::from([(METADATA_KEY.to_string(), m)])).unwrap();
        let e = err_text(&extra);
        assert!(e.contains("unexpected tensor 'policy.layer3.bias'"), "{e}");
    }

    #[test]
    fn wrong_obs_dim_is_refused() {
        // A consistent file with 40-D observations loads as a policy but not as the prior.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p40.safetensors");
        save_policy(&policy(40, 7), &info(), &path).unwrap();
        let e = load_prior(&path).unwrap_err().to_string();
        assert_eq!(e, format!("{}: obs_dim is 40, expected 48", path.display()));
        // A metadata obs_dim that disagrees with the tensors.
        let bytes = policy_to_bytes(&policy(48, 7), &info()).unwrap();
        let mut meta = PolicyMetadata::describe(&policy(48, 7), &info());
        meta.obs_dim = 47;
        let bad = rewrite(&bytes, |_, s, v| Some((s, v)), Some(serde_json::to_string(&meta).unwrap()));
        assert_eq!(err_text(&bad), "bad.safetensors: first layer size 48 does not match obs_dim 47");
        // Wrong action dimension for the prior.
        save_policy(&policy(48, 2), &info(), &path).unwrap();
        assert_eq!(
            load_prior(&path).unwrap_err().to_string(),
            format!("{}: act_dim is 2, expected 7", path.display())
        );
    }

    #[test]
    fn bad_metadata_and_values_are_refused() {
        let bytes = policy_to_bytes(&policy(48, 7), &info()).unwrap();
        let bad = rewrite(&bytes, |_, s, v| Some((s, v)), Some("{not json".into()));
        assert!(err_text(&bad).starts_with("bad.safetensors: metadata record 'pgcem_policy' is malformed"));
        let r = TensorReader::parse(&bytes, Path::new("x")).unwrap();
        let mut w = TensorWriter::new();
        w.add_f32("policy.layer0.bias", &[16], &r.f32("policy.layer0.bias", &[16]).unwrap());
        let no_meta = w.to_bytes(HashMap::new()).unwrap();
        assert_eq!(err_text(&no_meta), "bad.safetensors: metadata has no 'pgcem_policy' record");
        let nan = rewrite(
            &bytes,
            |n, s, mut v| {
                if n == "obs_norm.mean" {
                    v[3] = f32::NAN;
                }
                Some((s, v))
            },
            None,
        );
        assert_eq!(err_text(&nan), "bad.safetensors: tensor 'obs_norm.mean' contains NaN or infinite values");
        let mut meta = PolicyMetadata::describe(&policy(48, 7), &info());
        meta.observation_layout = "something-else".into();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("other.safetensors");
        std::fs::write(
            &path,
            rewrite(&bytes, |_, s, v| Some((s, v)), Some(serde_json::to_string(&meta).unwrap())),
        )
        .unwrap();
        assert!(load_prior(&path)
            .unwrap_err()
            .to_string()
            .contains("observation layout 'something-else' is not 'playground-push-48'"));
        let missing = dir.path().join("nope.safetensors");
        let e = load_prior(&missing).unwrap_err().to_string();
        assert!(e.starts_with(&format!("cannot read {}", missing.display())), "{e}");
    }
}
