//! Everything PPO needs to resume: a checkpoint folder with
//! * `policy.safetensors`: the policy in the standard policy file format (usable as
//!   a prior on its own), normaliser from the running statistics;
//! * `state.safetensors`: value network, Adam moments of both networks, the running
//!   observation statistics (f64) and a JSON record (iteration counters, cumulative
//!   timings, Adam step counts, RNG seed/stream/word position, the config).

use super::adam::Adam;
use super::ppo_config::PpoConfig;
use super::stats::RunningStats;
use anyhow::{bail, Context, Result};
use pgcem_worker::policy::features::Features;
use pgcem_worker::policy::gaussian::{GaussianPolicy, HeadConfig};
use pgcem_worker::policy::io::{self, read_mlp, TensorReader, TensorWriter, TrainingInfo};
use pgcem_worker::policy::mlp::Mlp;
use pgcem_worker::policy::Prior;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// Metadata key of the trainer record in `state.safetensors`.
pub const STATE_KEY: &str = "pgcem_trainer";
const STATE_FORMAT: &str = "pgcem-ppo-checkpoint";
pub const POLICY_FILE: &str = "policy.safetensors";
pub const STATE_FILE: &str = "state.safetensors";

/// Counters carried across resumes.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Progress {
    pub iteration: u64,
    pub env_steps: u64,
    pub wall_s: f64,
    pub physics_s: f64,
    pub inference_s: f64,
    pub update_s: f64,
}

/// The complete mutable state of a PPO run.
#[derive(Debug, Clone)]
pub struct TrainerState {
    pub policy: Mlp,
    pub value: Mlp,
    pub head: HeadConfig,
    /// The policy's input features (its network and the statistics see the
    /// observation followed by them).
    pub features: Features,
    pub stats: RunningStats,
    pub policy_adam: Adam,
    pub value_adam: Adam,
    pub rng: ChaCha8Rng,
    pub progress: Progress,
}

#[derive(Debug, Serialize, Deserialize)]
struct StateRecord {
    format: String,
    progress: Progress,
    policy_adam_t: u64,
    value_adam_t: u64,
    rng_seed_hex: String,
    rng_stream: u64,
    /// u128 as a decimal string (JSON numbers are not wide enough).
    rng_word_pos: String,
    stats_count: f64,
    policy_checksum: u64,
    value_sizes: Vec<usize>,
    config: PpoConfig,
}

impl TrainerState {
    /// The policy as a [`GaussianPolicy`] with the current running normaliser.
    pub fn gaussian_policy(&self) -> Result<GaussianPolicy> {
        GaussianPolicy::with_features(self.policy.clone(), self.stats.normaliser(), self.head, self.features)
            .context("assembling the policy")
    }

    /// Writes `dir/policy.safetensors` and `dir/state.safetensors`.
    pub fn save(&self, dir: &Path, cfg: &PpoConfig, info: &TrainingInfo) -> Result<()> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating checkpoint folder {}", dir.display()))?;
        let policy = self.gaussian_policy()?;
        io::save_policy(&policy, info, &dir.join(POLICY_FILE))?;
        let seed: String = self.rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
        let record = StateRecord {
            format: STATE_FORMAT.into(),
            progress: self.progress,
            policy_adam_t: self.policy_adam.t,
            value_adam_t: self.value_adam.t,
            rng_seed_hex: seed,
            rng_stream: self.rng.get_stream(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            stats_count: self.stats.count,
            policy_checksum: policy.checksum(),
            value_sizes: self.value.sizes().to_vec(),
            config: cfg.clone(),
        };
        let mut w = TensorWriter::new();
        io::add_mlp(&mut w, "value", &self.value);
        let (np, nv) = (self.policy.num_params(), self.value.num_params());
        w.add_f32("adam.policy.m", &[np], &self.policy_adam.m);
        w.add_f32("adam.policy.v", &[np], &self.policy_adam.v);
        w.add_f32("adam.value.m", &[nv], &self.value_adam.m);
        w.add_f32("adam.value.v", &[nv], &self.value_adam.v);
        let d = self.stats.dim();
        w.add_f64("obs_stats.mean", &[d], &self.stats.mean);
        w.add_f64("obs_stats.m2", &[d], &self.stats.m2);
        let json = serde_json::to_string(&record).context("encoding the trainer record")?;
        w.write(&dir.join(STATE_FILE), HashMap::from([(STATE_KEY.to_string(), json)]))?;
        Ok(())
    }

    /// Loads a checkpoint written by [`Self::save`] and checks it matches `cfg`'s
    /// network shapes and the environment's dimensions. Learning-rate and other
    /// hyperparameters come from `cfg` (they may change between resumes).
    pub fn load(dir: &Path, cfg: &PpoConfig, obs_dim: usize, act_dim: usize) -> Result<Self> {
        let policy_path = dir.join(POLICY_FILE);
        let state_path = dir.join(STATE_FILE);
        if !state_path.exists() || !policy_path.exists() {
            bail!(
                "no checkpoint to resume from in {} (expected {POLICY_FILE} and {STATE_FILE})",
                dir.display()
            );
        }
        let (policy, _) = io::load_policy(&policy_path)?;
        let bytes =
            std::fs::read(&state_path).with_context(|| format!("reading {}", state_path.display()))?;
        let r = TensorReader::parse(&bytes, &state_path)?;
        let rec: StateRecord = r.metadata_json(STATE_KEY)?;
        if rec.format != STATE_FORMAT {
            bail!("{}: format '{}' is not '{STATE_FORMAT}'", state_path.display(), rec.format);
        }
        if rec.policy_checksum != policy.checksum() {
            bail!(
                "{} and {} come from different checkpoints (policy checksum {:016x} != {:016x})",
                policy_path.display(),
                state_path.display(),
                policy.checksum(),
                rec.policy_checksum
            );
        }
        let features = cfg.features;
        if policy.features() != features {
            bail!(
                "checkpoint policy computes input features '{}', this run is configured for '{features}'",
                policy.features()
            );
        }
        let want_policy = layer_sizes(obs_dim, &cfg.policy_hidden, 2 * act_dim);
        if policy.mlp().sizes() != want_policy.as_slice() {
            bail!(
                "checkpoint policy has layer sizes {:?}, this run needs {want_policy:?} (obs_dim {obs_dim}, act_dim {act_dim}, policy_hidden {:?})",
                policy.mlp().sizes(),
                cfg.policy_hidden
            );
        }
        let want_value = layer_sizes(obs_dim, &cfg.value_hidden, 1);
        if rec.value_sizes != want_value {
            bail!(
                "checkpoint value net has layer sizes {:?}, this run needs {want_value:?}",
                rec.value_sizes
            );
        }
        let value = read_mlp(&r, "value", &rec.value_sizes)?;
        let (np, nv) = (policy.mlp().num_params(), value.num_params());
        let mut policy_adam = Adam::new(np, cfg.learning_rate);
        policy_adam.m = r.f32("adam.policy.m", &[np])?;
        policy_adam.v = r.f32("adam.policy.v", &[np])?;
        policy_adam.t = rec.policy_adam_t;
        let mut value_adam = Adam::new(nv, cfg.learning_rate);
        value_adam.m = r.f32("adam.value.m", &[nv])?;
        value_adam.v = r.f32("adam.value.v", &[nv])?;
        value_adam.t = rec.value_adam_t;
        let stats = RunningStats {
            count: rec.stats_count,
            mean: r.f64("obs_stats.mean", &[obs_dim])?,
            m2: r.f64("obs_stats.m2", &[obs_dim])?,
        };
        let rng = restore_rng(&rec).with_context(|| format!("{}: bad RNG record", state_path.display()))?;
        Ok(Self {
            policy: policy.mlp().clone(),
            value,
            head: *policy.head(),
            features,
            stats,
            policy_adam,
            value_adam,
            rng,
            progress: rec.progress,
        })
    }
}

fn restore_rng(rec: &StateRecord) -> Result<ChaCha8Rng> {
    let hex = &rec.rng_seed_hex;
    if hex.len() != 64 {
        bail!("seed must be 64 hex digits, got {}", hex.len());
    }
    let mut seed = [0u8; 32];
    for (i, b) in seed.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).context("seed is not hex")?;
    }
    let mut rng = ChaCha8Rng::from_seed(seed);
    rng.set_stream(rec.rng_stream);
    rng.set_word_pos(rec.rng_word_pos.parse::<u128>().context("word position is not a number")?);
    Ok(rng)
}

/// `[input, hidden..., output]`.
pub fn layer_sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut s = vec![input];
    s.extend_from_slice(hidden);
    s.push(output);
    s
}
