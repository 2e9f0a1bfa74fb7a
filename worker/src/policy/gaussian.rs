//! The Gaussian MLP policy used as the prior pi_theta(x) = N(mu_pi(x), Sigma_pi(x)).
//!
//! The network (a swish [`Mlp`]) maps the normalised observation to `2 * act_dim`
//! numbers: the pre-squash mean `m(x)` and a raw log-std, mapped smoothly into
//! `[log_std_min, log_std_max]` ([`HeadConfig::log_std`]). Training samples the
//! pre-squash Gaussian `u ~ N(m, s^2)` and acts with `a = tanh(u)`, so actions lie in
//! the normalised action space [-1, 1]^act_dim.
//!
//! The prior the planner needs (Section III-A, Eq. (12)) lives in that same
//! normalised space. Its moments are those of the linearised push-forward of
//! `N(m, s^2)` through tanh ([`squashed_moments`]).

use super::features::Features;
use super::mlp::{sigmoid, Mlp, Workspace};
use super::Prior;
use crate::checksum::Fnv1a;
use std::cell::RefCell;

/// Errors when assembling a policy from its parts.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyError {
    #[error("network input size {net_in} does not match the observation normaliser's size {norm}")]
    InputMismatch { net_in: usize, norm: usize },
    #[error("features '{features}' need a {needs}-D observation, but the network's input size {net_in} leaves {obs_dim}")]
    FeatureMismatch { features: Features, needs: usize, net_in: usize, obs_dim: usize },
    #[error("network output size {net_out} must be 2 * act_dim = {expected} (mean and log-std heads)")]
    OutputMismatch { net_out: usize, expected: usize },
    #[error("invalid head configuration: {0}")]
    Head(String),
    #[error("invalid observation normaliser: {0}")]
    Normaliser(String),
}

/// How the network's outputs become a distribution over actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadConfig {
    /// Action dimension (7 for the Franka prior).
    pub act_dim: usize,
    /// Lower end of the pre-squash log standard deviation.
    pub log_std_min: f32,
    /// Upper end of the pre-squash log standard deviation.
    pub log_std_max: f32,
    /// Variance added to the squashed variance so `Sigma_pi` stays invertible where
    /// tanh saturates (`Sigma_pi^-1 <= 1 / var_floor`).
    pub var_floor: f32,
}

impl HeadConfig {
    /// Defaults for an `act_dim`-D policy: log-std in [-5, 1], variance floor 1e-3.
    pub fn new(act_dim: usize) -> Self {
        Self { act_dim, log_std_min: -5.0, log_std_max: 1.0, var_floor: 1e-3 }
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let finite =
            self.log_std_min.is_finite() && self.log_std_max.is_finite() && self.var_floor.is_finite();
        if self.act_dim == 0 {
            return Err(PolicyError::Head("act_dim must be positive".into()));
        }
        if !finite || self.log_std_min >= self.log_std_max {
            return Err(PolicyError::Head(format!(
                "need finite log_std_min < log_std_max, got {} and {}",
                self.log_std_min, self.log_std_max
            )));
        }
        if self.var_floor <= 0.0 {
            return Err(PolicyError::Head(format!("var_floor must be positive, got {}", self.var_floor)));
        }
        Ok(())
    }

    /// Log-std from the raw head output, a smooth clamp into `[log_std_min, log_std_max]`:
    /// `log_std = min + (max - min) * sigmoid(raw)` (keeps a gradient everywhere,
    /// unlike a hard clamp).
    #[inline]
    pub fn log_std(&self, raw: f32) -> f32 {
        self.log_std_min + (self.log_std_max - self.log_std_min) * sigmoid(raw)
    }

    /// `d log_std / d raw` of [`Self::log_std`].
    #[inline]
    pub fn log_std_grad(&self, raw: f32) -> f32 {
        let s = sigmoid(raw);
        (self.log_std_max - self.log_std_min) * s * (1.0 - s)
    }

    /// The raw output that gives `log_std` (inverse of [`Self::log_std`]), used to
    /// initialise the head's bias to a chosen initial standard deviation. `log_std` is
    /// clamped strictly inside the range.
    pub fn raw_for_log_std(&self, log_std: f32) -> f32 {
        let span = self.log_std_max - self.log_std_min;
        let p = ((log_std - self.log_std_min) / span).clamp(1e-4, 1.0 - 1e-4);
        (p / (1.0 - p)).ln()
    }
}

/// The prior's moments in the normalised action space from the pre-squash Gaussian
/// `N(m, s^2)` (one action dimension; `s = exp(log_std)`):
///
/// `mu_pi = tanh(m)`, `Sigma_pi = ((1 - tanh(m)^2) * s)^2 + var_floor`.
///
/// This is the linearised (delta-method) push-forward of `N(m, s^2)` through
/// `a = tanh(u)`: `tanh(u) ~= tanh(m) + (1 - tanh(m)^2)(u - m)`, so the squashed
/// action has mean `tanh(m)` and standard deviation `(1 - tanh(m)^2) s`. The floor
/// keeps `Sigma_pi` invertible where tanh saturates. Returns `(mu_pi, Sigma_pi^-1)`,
/// the quantities Eq. (12)'s penalty `eta du^T Sigma_pi^-1 du` needs.
#[inline]
pub fn squashed_moments(m: f32, log_std: f32, var_floor: f32) -> (f32, f32) {
    let mu = m.tanh();
    let sd = (1.0 - mu * mu) * log_std.exp();
    (mu, 1.0 / (sd * sd + var_floor))
}

/// Frozen observation normalisation: `clamp((x - mean) / max(sqrt(var), std_min), -clip, clip)`.
/// Training keeps running statistics and stores them here with the weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsNormaliser {
    mean: Vec<f32>,
    var: Vec<f32>,
    inv_std: Vec<f32>,
    std_min: f32,
    clip: f32,
}

/// Default floor of the per-dimension standard deviation.
pub const OBS_STD_MIN: f32 = 1e-3;
/// Default clip of normalised observations.
pub const OBS_CLIP: f32 = 10.0;

impl ObsNormaliser {
    /// The identity normaliser (mean 0, variance 1) of a `dim`-D observation.
    pub fn identity(dim: usize) -> Self {
        Self::new(vec![0.0; dim], vec![1.0; dim], OBS_STD_MIN, OBS_CLIP)
            .expect("identity normaliser is valid")
    }

    pub fn new(mean: Vec<f32>, var: Vec<f32>, std_min: f32, clip: f32) -> Result<Self, PolicyError> {
        if mean.len() != var.len() {
            return Err(PolicyError::Normaliser(format!(
                "mean has {} entries but var has {}",
                mean.len(),
                var.len()
            )));
        }
        if let Some(i) = mean.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::Normaliser(format!("mean[{i}] is not finite")));
        }
        if let Some(i) = var.iter().position(|v| !v.is_finite() || *v < 0.0) {
            return Err(PolicyError::Normaliser(format!(
                "var[{i}] = {} is not a finite non-negative number",
                var[i]
            )));
        }
        if !(std_min > 0.0 && std_min.is_finite() && clip > 0.0 && clip.is_finite()) {
            return Err(PolicyError::Normaliser(format!(
                "std_min {std_min} and clip {clip} must be positive"
            )));
        }
        let inv_std = var.iter().map(|&v| 1.0 / v.sqrt().max(std_min)).collect();
        Ok(Self { mean, var, inv_std, std_min, clip })
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }
    pub fn var(&self) -> &[f32] {
        &self.var
    }
    pub fn std_min(&self) -> f32 {
        self.std_min
    }
    pub fn clip(&self) -> f32 {
        self.clip
    }

    /// Normalises `x` (`batch x dim`) into `out`, element by element.
    pub fn normalise(&self, x: &[f32], out: &mut [f32]) {
        assert_eq!(x.len(), out.len(), "ObsNormaliser::normalise: length mismatch");
        let d = self.dim();
        for (xr, or) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            for i in 0..d {
                or[i] = ((xr[i] - self.mean[i]) * self.inv_std[i]).clamp(-self.clip, self.clip);
            }
        }
    }
}

/// Scratch for [`GaussianPolicy`] inference: observations with their features,
/// normalised observations, plus the MLP's.
#[derive(Debug, Default)]
pub struct PolicyScratch {
    expanded: Vec<f32>,
    normalised: Vec<f32>,
    mlp: Workspace,
}

impl PolicyScratch {
    pub fn new() -> Self {
        Self::default()
    }
}

thread_local! {
    /// One scratch per thread, so `eval_batch` can be called from many rayon threads
    /// at once without locks and (after the largest batch) without allocating.
    static SCRATCH: RefCell<PolicyScratch> = RefCell::new(PolicyScratch::new());
}

/// A tanh-squashed Gaussian MLP policy with its frozen observation normaliser
/// and the fixed [`Features`] it appends to each observation before normalising.
#[derive(Debug, Clone)]
pub struct GaussianPolicy {
    mlp: Mlp,
    normaliser: ObsNormaliser,
    head: HeadConfig,
    features: Features,
    /// Per-joint constants added to the head's log-std (empty: none), so a file can move
    /// each joint's Sigma_pi by its own factor without retraining ([`Self::with_log_std_shift`]).
    log_std_shift: Vec<f32>,
    checksum: u64,
}

impl GaussianPolicy {
    /// Assembles a policy without features; the network must map `normaliser.dim()`
    /// inputs to `2 * head.act_dim` outputs (mean head first, then the raw log-std head).
    pub fn new(mlp: Mlp, normaliser: ObsNormaliser, head: HeadConfig) -> Result<Self, PolicyError> {
        Self::with_features(mlp, normaliser, head, Features::None)
    }

    /// As [`Self::new`], the network's input being the observation followed by
    /// `features` (the normaliser covers both).
    pub fn with_features(
        mlp: Mlp,
        normaliser: ObsNormaliser,
        head: HeadConfig,
        features: Features,
    ) -> Result<Self, PolicyError> {
        head.validate()?;
        if mlp.in_dim() != normaliser.dim() {
            return Err(PolicyError::InputMismatch { net_in: mlp.in_dim(), norm: normaliser.dim() });
        }
        if let Some(needs) = features.obs_dim() {
            if mlp.in_dim() != needs + features.extra_dim() {
                let obs_dim = mlp.in_dim().saturating_sub(features.extra_dim());
                return Err(PolicyError::FeatureMismatch { features, needs, net_in: mlp.in_dim(), obs_dim });
            }
        }
        if mlp.out_dim() != 2 * head.act_dim {
            return Err(PolicyError::OutputMismatch { net_out: mlp.out_dim(), expected: 2 * head.act_dim });
        }
        let mut checksum = weights_checksum(&mlp, &normaliser, &head);
        if !features.is_none() {
            let mut h = Fnv1a::resume(checksum);
            h.update(features.name().as_bytes());
            checksum = h.finish();
        }
        Ok(Self { mlp, normaliser, head, features, log_std_shift: Vec::new(), checksum })
    }

    /// The same policy with `shift[j]` added to joint j's log-std in every state: its
    /// pre-squash std times `exp(shift[j])`, the mean untouched. One value per action
    /// dimension, all finite; an all-zero shift is none (the checksum stays the
    /// unshifted one), any other changes the checksum.
    pub fn with_log_std_shift(mut self, shift: Vec<f32>) -> Result<Self, PolicyError> {
        if shift.len() != self.head.act_dim || shift.iter().any(|c| !c.is_finite()) {
            return Err(PolicyError::Head(format!(
                "log_std_shift needs {} finite values (one per action dimension), got {shift:?}",
                self.head.act_dim
            )));
        }
        if shift.iter().all(|&c| c == 0.0) {
            return Ok(self);
        }
        let mut h = Fnv1a::resume(self.checksum);
        h.update(b"log_std_shift");
        h.update_f32s(&shift);
        self.checksum = h.finish();
        self.log_std_shift = shift;
        Ok(self)
    }

    /// The per-joint log-std shift (empty: none).
    pub fn log_std_shift(&self) -> &[f32] {
        &self.log_std_shift
    }

    pub fn features(&self) -> Features {
        self.features
    }

    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    pub fn normaliser(&self) -> &ObsNormaliser {
        &self.normaliser
    }
    pub fn head(&self) -> &HeadConfig {
        &self.head
    }
    pub fn act_dim(&self) -> usize {
        self.head.act_dim
    }

    /// The pre-squash Gaussian for a batch: writes `m(x)` and `log_std(x)`
    /// (`batch x act_dim` each). Row-independent and allocation-free once `scratch`
    /// has seen the batch size.
    pub fn pre_squash_with(
        &self,
        obs: &[f32],
        batch: usize,
        scratch: &mut PolicyScratch,
        m: &mut [f32],
        log_std: &mut [f32],
    ) {
        let a = self.head.act_dim;
        assert_eq!(obs.len(), batch * self.obs_dim(), "GaussianPolicy: obs length != batch * obs_dim");
        assert!(m.len() >= batch * a && log_std.len() >= batch * a, "GaussianPolicy: output too short");
        let PolicyScratch { expanded, normalised, mlp: ws } = scratch;
        let n_in = batch * self.mlp.in_dim();
        let input = if self.features == Features::None {
            obs
        } else {
            if expanded.len() < n_in {
                expanded.resize(n_in, 0.0);
            }
            self.features.expand(obs, self.obs_dim(), &mut expanded[..n_in]);
            &expanded[..n_in]
        };
        if normalised.len() < n_in {
            normalised.resize(n_in, 0.0);
        }
        let x = &mut normalised[..n_in];
        self.normaliser.normalise(input, x);
        let out = self.mlp.forward(x, batch, ws);
        for r in 0..batch {
            split_head(
                &self.head,
                &out[r * 2 * a..(r + 1) * 2 * a],
                &mut m[r * a..(r + 1) * a],
                &mut log_std[r * a..(r + 1) * a],
            );
            if !self.log_std_shift.is_empty() {
                for (ls, c) in log_std[r * a..(r + 1) * a].iter_mut().zip(&self.log_std_shift) {
                    *ls += c;
                }
            }
        }
    }

    /// [`Prior::eval_batch`] with explicit scratch (the trait method uses a thread-local one).
    pub fn eval_batch_with(
        &self,
        obs: &[f32],
        batch: usize,
        scratch: &mut PolicyScratch,
        mean: &mut [f32],
        inv_var: &mut [f32],
    ) {
        // m goes straight into `mean` and log-std into `inv_var`, then both are
        // transformed in place: no temporary buffers.
        self.pre_squash_with(obs, batch, scratch, mean, inv_var);
        let n = batch * self.head.act_dim;
        for (mu, iv) in mean[..n].iter_mut().zip(inv_var[..n].iter_mut()) {
            (*mu, *iv) = squashed_moments(*mu, *iv, self.head.var_floor);
        }
    }
}

/// Splits one row of network output into the pre-squash mean and the log-std
/// (through [`HeadConfig::log_std`]).
#[inline]
pub fn split_head(head: &HeadConfig, out_row: &[f32], m: &mut [f32], log_std: &mut [f32]) {
    let a = head.act_dim;
    m.copy_from_slice(&out_row[..a]);
    for (ls, &raw) in log_std.iter_mut().zip(&out_row[a..2 * a]) {
        *ls = head.log_std(raw);
    }
}

impl Prior for GaussianPolicy {
    fn obs_dim(&self) -> usize {
        self.normaliser.dim() - self.features.extra_dim()
    }

    fn action_dim(&self) -> usize {
        self.head.act_dim
    }

    /// Writes `batch x act_dim` values into `mean` and `inv_var` (act_dim = 7 for the
    /// Franka prior). See [`squashed_moments`] for the definition of the moments.
    fn eval_batch(&self, obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]) {
        SCRATCH.with(|s| match s.try_borrow_mut() {
            Ok(mut scratch) => self.eval_batch_with(obs, batch, &mut scratch, mean, inv_var),
            // Re-entrant call on this thread (not expected): use a fresh scratch.
            Err(_) => self.eval_batch_with(obs, batch, &mut PolicyScratch::new(), mean, inv_var),
        })
    }

    fn checksum(&self) -> u64 {
        self.checksum
    }

    /// `exp(log_std(x))` of the pre-squash Gaussian.
    fn pre_squash_std(&self, obs: &[f32], batch: usize, std: &mut [f32]) -> bool {
        let mut m = vec![0.0f32; batch * self.head.act_dim];
        SCRATCH.with(|s| match s.try_borrow_mut() {
            Ok(mut scratch) => self.pre_squash_with(obs, batch, &mut scratch, &mut m, std),
            Err(_) => self.pre_squash_with(obs, batch, &mut PolicyScratch::new(), &mut m, std),
        });
        std[..batch * self.head.act_dim].iter_mut().for_each(|v| *v = v.exp());
        true
    }
}

/// FNV-1a of everything that determines the policy's outputs: the layer sizes, all
/// weight and bias bytes (little-endian f32, in parameter order), the normaliser's
/// mean and variance and the head constants.
pub fn weights_checksum(mlp: &Mlp, normaliser: &ObsNormaliser, head: &HeadConfig) -> u64 {
    let mut h = Fnv1a::default();
    for &s in mlp.sizes() {
        h.update(&(s as u64).to_le_bytes());
    }
    h.update_f32s(mlp.params());
    h.update_f32s(normaliser.mean());
    h.update_f32s(normaliser.var());
    h.update_f32s(&[normaliser.std_min(), normaliser.clip()]);
    h.update(&(head.act_dim as u64).to_le_bytes());
    h.update_f32s(&[head.log_std_min, head.log_std_max, head.var_floor]);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_policy(seed: u64, obs_dim: usize, act_dim: usize) -> GaussianPolicy {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut mlp = Mlp::init(&[obs_dim, 64, 64, 64, 64, 2 * act_dim], 1.0, &mut rng).unwrap();
        for p in mlp.params_mut() {
            *p += rng.random_range(-0.05f32..0.05);
        }
        let mean = (0..obs_dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let var = (0..obs_dim).map(|_| rng.random_range(0.1f32..4.0)).collect();
        let norm = ObsNormaliser::new(mean, var, OBS_STD_MIN, OBS_CLIP).unwrap();
        GaussianPolicy::new(mlp, norm, HeadConfig::new(act_dim)).unwrap()
    }

    #[test]
    fn squashed_moments_match_hand_values() {
        // m = 0: mu = 0, sd = s = e^-1 -> inv_var = 1 / (e^-2 + floor).
        let (mu, iv) = squashed_moments(0.0, -1.0, 1e-3);
        assert_eq!(mu, 0.0);
        assert!((iv - 1.0 / ((-2.0f32).exp() + 1e-3)).abs() < 1e-3);
        // m = atanh(0.5): mu = 0.5, sd = 0.75 * s, s = 0.2.
        let (mu, iv) = squashed_moments(0.5f32.atanh(), 0.2f32.ln(), 1e-3);
        assert!((mu - 0.5).abs() < 1e-6);
        let var = (0.75f32 * 0.2).powi(2) + 1e-3;
        assert!((iv - 1.0 / var).abs() / (1.0 / var) < 1e-5);
        // Saturated: the floor bounds the precision.
        let (mu, iv) = squashed_moments(20.0, 0.0, 1e-3);
        assert_eq!(mu, 1.0);
        assert!((iv - 1000.0).abs() < 1e-2);
    }

    #[test]
    fn log_std_head_stays_in_range_and_inverts() {
        let h = HeadConfig::new(7);
        assert_eq!(h.log_std(0.0), -2.0); // midpoint of [-5, 1]
        assert!(h.log_std(-100.0) >= -5.0 && h.log_std(100.0) <= 1.0);
        let raw = h.raw_for_log_std(0.6f32.ln());
        assert!((h.log_std(raw) - 0.6f32.ln()).abs() < 1e-5);
        let fd = (h.log_std(0.3 + 1e-3) - h.log_std(0.3 - 1e-3)) / 2e-3;
        assert!((h.log_std_grad(0.3) - fd).abs() < 1e-3);
    }

    #[test]
    fn normaliser_matches_hand_values() {
        let n = ObsNormaliser::new(vec![1.0, 0.0, 5.0], vec![4.0, 0.0, 1.0], 1e-3, 10.0).unwrap();
        let mut out = [0.0; 3];
        n.normalise(&[3.0, 1e-3 * 0.5, 5.0 + 100.0], &mut out);
        assert_eq!(out, [1.0, 0.5, 10.0]); // (3-1)/2, 0.0005/0.001, clipped
        assert!(ObsNormaliser::new(vec![0.0], vec![-1.0], 1e-3, 10.0).is_err());
        assert!(ObsNormaliser::new(vec![0.0, 1.0], vec![1.0], 1e-3, 10.0).is_err());
    }

    #[test]
    fn eval_batch_writes_squashed_moments_of_the_network_output() {
        let p = random_policy(3, 48, 7);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let obs: Vec<f32> = (0..48).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let (mut m, mut ls) = (vec![0.0; 7], vec![0.0; 7]);
        p.pre_squash_with(&obs, 1, &mut PolicyScratch::new(), &mut m, &mut ls);
        let (mut mean, mut iv) = (vec![0.0; 7], vec![0.0; 7]);
        p.eval_batch(&obs, 1, &mut mean, &mut iv);
        for i in 0..7 {
            let mu = m[i].tanh();
            let var = ((1.0 - mu * mu) * ls[i].exp()).powi(2) + 1e-3;
            assert!((mean[i] - mu).abs() < 1e-6 && mean[i].abs() <= 1.0);
            assert!((iv[i] - 1.0 / var).abs() <= 1e-4 * (1.0 / var));
            assert!((-5.0..=1.0).contains(&ls[i]));
        }
        // The pre-squash spread for the log is exp(log_std).
        let mut sd = vec![0.0; 7];
        assert!(p.pre_squash_std(&obs, 1, &mut sd));
        assert_eq!(sd, ls.iter().map(|l| l.exp()).collect::<Vec<_>>());
    }

    #[test]
    fn row_independence_bit_for_bit_across_batch_sizes_and_threads() {
        use rayon::prelude::*;
        let p = random_policy(11, 48, 7);
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let batch = 96;
        let obs: Vec<f32> = (0..batch * 48).map(|_| rng.random_range(-3.0f32..3.0)).collect();
        let (mut mean, mut iv) = (vec![0.0; batch * 7], vec![0.0; batch * 7]);
        p.eval_batch(&obs, batch, &mut mean, &mut iv);
        // Each row alone.
        for r in 0..batch {
            let (mut m1, mut v1) = ([0.0; 7], [0.0; 7]);
            p.eval_batch(&obs[r * 48..(r + 1) * 48], 1, &mut m1, &mut v1);
            for i in 0..7 {
                assert_eq!(m1[i].to_bits(), mean[r * 7 + i].to_bits(), "row {r} mean");
                assert_eq!(v1[i].to_bits(), iv[r * 7 + i].to_bits(), "row {r} inv_var");
            }
        }
        // Uneven chunks on rayon threads.
        let chunked: Vec<(Vec<f32>, Vec<f32>)> = obs
            .par_chunks(48 * 13)
            .map(|c| {
                let b = c.len() / 48;
                let (mut m, mut v) = (vec![0.0; b * 7], vec![0.0; b * 7]);
                p.eval_batch(c, b, &mut m, &mut v);
                (m, v)
            })
            .collect();
        let m_all: Vec<u32> = chunked.iter().flat_map(|(m, _)| m.iter().map(|x| x.to_bits())).collect();
        let v_all: Vec<u32> = chunked.iter().flat_map(|(_, v)| v.iter().map(|x| x.to_bits())).collect();
        assert_eq!(m_all, mean.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
        assert_eq!(v_all, iv.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
    }

    #[test]
    fn checksum_changes_with_any_weight() {
        let p = random_policy(5, 6, 2);
        let mut params = p.mlp().params().to_vec();
        params[17] = f32::from_bits(params[17].to_bits() ^ 1);
        let mlp2 = Mlp::from_params(p.mlp().sizes(), params).unwrap();
        let p2 = GaussianPolicy::new(mlp2, p.normaliser().clone(), *p.head()).unwrap();
        assert_ne!(p.checksum(), p2.checksum());
        assert_eq!(
            p.checksum(),
            GaussianPolicy::new(p.mlp().clone(), p.normaliser().clone(), *p.head()).unwrap().checksum()
        );
    }

    #[test]
    fn features_are_computed_before_the_normaliser() {
        use crate::policy::features::PUSH_RELATIVE_DIM;
        let f = Features::PushRelative;
        let n_in = 48 + PUSH_RELATIVE_DIM;
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mlp = Mlp::init(&[n_in, 16, 14], 1.0, &mut rng).unwrap();
        let norm = ObsNormaliser::new(vec![0.1; n_in], vec![2.0; n_in], OBS_STD_MIN, OBS_CLIP).unwrap();
        let p = GaussianPolicy::with_features(mlp.clone(), norm.clone(), HeadConfig::new(7), f).unwrap();
        assert_eq!(p.obs_dim(), 48);
        // the same network fed the expanded observation by hand
        let plain = GaussianPolicy::new(mlp.clone(), norm.clone(), HeadConfig::new(7)).unwrap();
        let obs: Vec<f32> = (0..2 * 48).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let mut expanded = vec![0.0; 2 * n_in];
        f.expand(&obs, 48, &mut expanded);
        let (mut m1, mut v1, mut m2, mut v2) = (vec![0.0; 14], vec![0.0; 14], vec![0.0; 14], vec![0.0; 14]);
        p.eval_batch(&obs, 2, &mut m1, &mut v1);
        plain.eval_batch(&expanded, 2, &mut m2, &mut v2);
        assert_eq!((m1, v1), (m2, v2));
        // a network whose input leaves no 48-D observation is refused
        let small = Mlp::init(&[40 + PUSH_RELATIVE_DIM, 8, 14], 1.0, &mut rng).unwrap();
        let e = GaussianPolicy::with_features(small, ObsNormaliser::identity(54), HeadConfig::new(7), f)
            .unwrap_err();
        assert_eq!(e, PolicyError::FeatureMismatch { features: f, needs: 48, net_in: 54, obs_dim: 40 });
    }

    #[test]
    fn new_rejects_mismatched_parts() {
        let mlp = Mlp::zeros(&[6, 8, 4]).unwrap();
        assert_eq!(
            GaussianPolicy::new(mlp.clone(), ObsNormaliser::identity(5), HeadConfig::new(2)).unwrap_err(),
            PolicyError::InputMismatch { net_in: 6, norm: 5 }
        );
        assert_eq!(
            GaussianPolicy::new(mlp, ObsNormaliser::identity(6), HeadConfig::new(3)).unwrap_err(),
            PolicyError::OutputMismatch { net_out: 4, expected: 6 }
        );
    }
}
