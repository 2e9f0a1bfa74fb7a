//! [`ValueNet`]: an MLP value over the prior's observation (with the prior's features and
//! its own frozen normaliser), and its safetensors file.
//!
//! File: tensors `value.*` (the layers, as a policy file's `policy.*`) and
//! `obs_norm.mean` / `obs_norm.var`; the `__metadata__` key [`METADATA_KEY`] holds a
//! JSON [`ValueMetadata`]. The network's one output `y` is standardised:
//! `V(x) = target_mean + target_std * y(normalise(x ++ features(x)))`.

use std::cell::RefCell;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::TerminalValue;
use crate::checksum::Fnv1a;
use crate::policy::features::Features;
use crate::policy::gaussian::ObsNormaliser;
use crate::policy::io::{
    network_file_bytes, read_mlp, write_atomic, PolicyIoError, TensorReader, ACTIVATION,
};
use crate::policy::mlp::{Mlp, Workspace};

/// The safetensors metadata key of a value file.
pub const METADATA_KEY: &str = "pgcem_value";
/// The format name of a value file.
pub const FORMAT_NAME: &str = "pgcem-value";
pub const FORMAT_VERSION: u32 = 1;

/// What a value file says about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueMetadata {
    pub format: String,
    pub format_version: u32,
    pub observation_layout: String,
    pub obs_dim: usize,
    #[serde(default, skip_serializing_if = "Features::is_none")]
    pub features: Features,
    pub layer_sizes: Vec<usize>,
    pub activation: String,
    pub obs_std_min: f32,
    pub obs_clip: f32,
    pub target_mean: f32,
    pub target_std: f32,
    #[serde(flatten)]
    pub info: ValueInfo,
}

/// Provenance: what V was fitted to and how.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ValueInfo {
    /// Human-readable: the target (e.g. "discounted Eq. (19) stage cost, gamma 0.98").
    pub target: String,
    /// Discount per control step of the target.
    pub gamma: f64,
    /// Source revision and command of the fit, free text.
    pub training_revision: String,
    pub seed: u64,
    /// Training pairs.
    pub samples: u64,
}

/// The network and what it needs to read an observation.
#[derive(Clone, Debug)]
pub struct ValueNet {
    mlp: Mlp,
    normaliser: ObsNormaliser,
    features: Features,
    obs_dim: usize,
    target_mean: f32,
    target_std: f32,
    observation_layout: String,
    checksum: u64,
}

/// Refused shapes of a value network.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ValueError {
    #[error("the network takes {net_in} inputs, the normaliser covers {norm}")]
    InputMismatch { net_in: usize, norm: usize },
    #[error("the network takes {net_in} inputs, obs_dim {obs_dim} plus {extra} features are {want}")]
    FeatureMismatch { net_in: usize, obs_dim: usize, extra: usize, want: usize },
    #[error("the network has {0} outputs, a value has 1")]
    Outputs(usize),
    #[error("the target's mean must be finite and its std finite and > 0, got {mean} and {std}")]
    Target { mean: f32, std: f32 },
}

#[derive(Default)]
struct Scratch {
    expanded: Vec<f32>,
    normalised: Vec<f32>,
    ws: Workspace,
}

thread_local! {
    /// One scratch per thread, as the prior's.
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

impl ValueNet {
    /// Assembles a value: `mlp` maps `obs_dim + features` normalised inputs to 1 output.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        mlp: Mlp,
        normaliser: ObsNormaliser,
        features: Features,
        obs_dim: usize,
        target_mean: f32,
        target_std: f32,
        observation_layout: &str,
    ) -> Result<Self, ValueError> {
        let want = obs_dim + features.extra_dim();
        if mlp.in_dim() != normaliser.dim() {
            return Err(ValueError::InputMismatch { net_in: mlp.in_dim(), norm: normaliser.dim() });
        }
        if mlp.in_dim() != want {
            return Err(ValueError::FeatureMismatch {
                net_in: mlp.in_dim(),
                obs_dim,
                extra: features.extra_dim(),
                want,
            });
        }
        if mlp.out_dim() != 1 {
            return Err(ValueError::Outputs(mlp.out_dim()));
        }
        if !(target_std.is_finite() && target_std > 0.0 && target_mean.is_finite()) {
            return Err(ValueError::Target { mean: target_mean, std: target_std });
        }
        let mut h = Fnv1a::default();
        h.update(FORMAT_NAME.as_bytes());
        for &s in mlp.sizes() {
            h.update(&(s as u64).to_le_bytes());
        }
        h.update_f32s(mlp.params());
        h.update_f32s(normaliser.mean());
        h.update_f32s(normaliser.var());
        h.update_f32s(&[normaliser.std_min(), normaliser.clip(), target_mean, target_std]);
        h.update(features.name().as_bytes());
        let checksum = h.finish();
        Ok(Self {
            mlp,
            normaliser,
            features,
            obs_dim,
            target_mean,
            target_std,
            observation_layout: observation_layout.to_owned(),
            checksum,
        })
    }

    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    pub fn normaliser(&self) -> &ObsNormaliser {
        &self.normaliser
    }
    pub fn features(&self) -> Features {
        self.features
    }
    pub fn target(&self) -> (f32, f32) {
        (self.target_mean, self.target_std)
    }
    pub fn observation_layout(&self) -> &str {
        &self.observation_layout
    }

    /// The network's normalised input for `batch` observations (`batch x in_dim`).
    pub fn inputs(&self, obs: &[f32], batch: usize, expanded: &mut Vec<f32>, out: &mut Vec<f32>) {
        assert_eq!(obs.len(), batch * self.obs_dim, "ValueNet: obs length != batch * obs_dim");
        let n_in = batch * self.mlp.in_dim();
        let input = if self.features == Features::None {
            obs
        } else {
            expanded.resize(n_in, 0.0);
            self.features.expand(obs, self.obs_dim, &mut expanded[..n_in]);
            &expanded[..n_in]
        };
        out.resize(n_in, 0.0);
        self.normaliser.normalise(input, &mut out[..n_in]);
    }

    fn value_batch_with(&self, obs: &[f32], batch: usize, s: &mut Scratch, out: &mut [f32]) {
        let Scratch { expanded, normalised, ws } = s;
        self.inputs(obs, batch, expanded, normalised);
        let y = self.mlp.forward(&normalised[..batch * self.mlp.in_dim()], batch, ws);
        for (o, &y) in out[..batch].iter_mut().zip(y) {
            *o = self.target_mean + self.target_std * y;
        }
    }
}

impl TerminalValue for ValueNet {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn value_batch(&self, obs: &[f32], batch: usize, out: &mut [f32]) {
        SCRATCH.with(|s| match s.try_borrow_mut() {
            Ok(mut s) => self.value_batch_with(obs, batch, &mut s, out),
            Err(_) => self.value_batch_with(obs, batch, &mut Scratch::default(), out),
        })
    }

    fn checksum(&self) -> u64 {
        self.checksum
    }
}

/// The bytes of a value file.
pub fn value_to_bytes(v: &ValueNet, info: &ValueInfo) -> Result<Vec<u8>, String> {
    let meta = ValueMetadata {
        format: FORMAT_NAME.into(),
        format_version: FORMAT_VERSION,
        observation_layout: v.observation_layout.clone(),
        obs_dim: v.obs_dim,
        features: v.features,
        layer_sizes: v.mlp.sizes().to_vec(),
        activation: ACTIVATION.into(),
        obs_std_min: v.normaliser.std_min(),
        obs_clip: v.normaliser.clip(),
        target_mean: v.target_mean,
        target_std: v.target_std,
        info: info.clone(),
    };
    network_file_bytes("value", &v.mlp, &v.normaliser, METADATA_KEY, &meta)
}

/// Saves `v` to `path` (atomically).
pub fn save_value(v: &ValueNet, info: &ValueInfo, path: &Path) -> Result<(), PolicyIoError> {
    let bytes = value_to_bytes(v, info)
        .map_err(|reason| PolicyIoError::Format { path: path.to_path_buf(), reason })?;
    write_atomic(path, &bytes)
}

/// Loads a value file written by [`save_value`], checking its metadata against its tensors.
pub fn load_value(path: &Path) -> Result<(ValueNet, ValueMetadata), PolicyIoError> {
    let bytes =
        std::fs::read(path).map_err(|source| PolicyIoError::Read { path: path.to_path_buf(), source })?;
    let r = TensorReader::parse(&bytes, path)?;
    let meta: ValueMetadata = r.metadata_json(METADATA_KEY)?;
    r.check_format(
        (&meta.format, meta.format_version),
        (FORMAT_NAME, FORMAT_VERSION),
        " (is it a policy file?)",
    )?;
    r.check_activation(&meta.activation)?;
    if meta.layer_sizes.len() < 2 {
        return Err(r.invalid(format!("layer sizes {:?} need an input and an output", meta.layer_sizes)));
    }
    let mlp = read_mlp(&r, "value", &meta.layer_sizes)?;
    let n_in = meta.layer_sizes[0];
    let norm = ObsNormaliser::new(
        r.f32("obs_norm.mean", &[n_in])?,
        r.f32("obs_norm.var", &[n_in])?,
        meta.obs_std_min,
        meta.obs_clip,
    )
    .map_err(|e| r.invalid(e.to_string()))?;
    let v = ValueNet::new(
        mlp,
        norm,
        meta.features,
        meta.obs_dim,
        meta.target_mean,
        meta.target_std,
        &meta.observation_layout,
    )
    .map_err(|e| r.invalid(e.to_string()))?;
    Ok((v, meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear value (no hidden layer) of 3 inputs: y = 0.5 x0 - 2 x1 + 0 x2 + 1.
    fn linear() -> ValueNet {
        let mlp = Mlp::from_params(&[3, 1], vec![0.5, -2.0, 0.0, 1.0]).unwrap();
        ValueNet::new(mlp, ObsNormaliser::identity(3), Features::None, 3, 10.0, 4.0, "test-3").unwrap()
    }

    #[test]
    fn a_linear_value_is_computed_by_hand_row_by_row() {
        let v = linear();
        let obs = [1.0, 0.25, 7.0, -2.0, 0.0, 0.0];
        let mut out = [0.0f32; 2];
        v.value_batch(&obs, 2, &mut out);
        // row 0: y = 0.5 - 0.5 + 1 = 1 -> 10 + 4 = 14; row 1: y = -1 + 1 = 0 -> 10
        assert_eq!(out, [14.0, 10.0]);
        // a row alone gives the same value as in the batch
        let mut one = [0.0f32; 1];
        v.value_batch(&obs[3..], 1, &mut one);
        assert_eq!(one[0], out[1]);
    }

    #[test]
    fn a_value_file_comes_back_with_its_checksum_and_wrong_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.safetensors");
        let info = ValueInfo { target: "test".into(), gamma: 0.98, ..ValueInfo::default() };
        save_value(&linear(), &info, &path).unwrap();
        let (back, meta) = load_value(&path).unwrap();
        assert_eq!(back.checksum(), linear().checksum());
        assert_eq!((meta.info.gamma, meta.obs_dim, meta.target_std), (0.98, 3, 4.0));
        // another weight, another checksum
        let mut mlp = linear().mlp().clone();
        mlp.params_mut()[1] = -2.5;
        let other =
            ValueNet::new(mlp, ObsNormaliser::identity(3), Features::None, 3, 10.0, 4.0, "t").unwrap();
        assert_ne!(other.checksum(), back.checksum());
        // a policy file is not a value file
        let e = load_value(&crate::assets::default_policy_path()).unwrap_err().to_string();
        assert!(e.contains("pgcem_value") || e.contains("is it a policy file"), "{e}");
        // two outputs are not a value
        let two = Mlp::from_params(&[3, 2], vec![0.0; 8]).unwrap();
        assert_eq!(
            ValueNet::new(two, ObsNormaliser::identity(3), Features::None, 3, 0.0, 1.0, "t").unwrap_err(),
            ValueError::Outputs(2)
        );
    }
}
