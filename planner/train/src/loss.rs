//! The PPO loss and its gradient with respect to the policy and value networks.
//!
//! Distribution: the policy network outputs the pre-squash Gaussian `N(m, s^2)`
//! (`s` from [`HeadConfig::log_std`]) and actions are `a = tanh(u)`, `u ~ N(m, s^2)`.
//! The rollout stores the pre-squash sample `u`. The tanh-normal log-density is
//! `log N(u; m, s) - sum_i log(1 - tanh(u_i)^2)`; the correction term depends only on
//! `u`, not on the parameters, so it cancels in the probability ratio and is never
//! computed. The entropy bonus uses the entropy of the pre-squash Gaussian
//! (`sum_i log s_i + 0.5 log(2 pi e)`), a simpler consistent choice than Brax's
//! sampled estimate of the squashed entropy (both push `s` up).
//!
//! Loss of a minibatch of `B` samples (Schulman et al. 2017, Eq. (9) with a
//! `c1 = value_coef`, `c2 = entropy_coef`, written as a loss to minimise):
//! `L = (1/B) sum_r [ -S_r - c2 H_r + c1 0.5 (V(x_r) - R_r)^2 ]`,
//! `S_r` the clipped surrogate ([`clipped_surrogate`]). With `anchor_coef = c3 > 0`
//! the term `c3 0.5 |m(x_r) - m0_r|^2` keeps the pre-squash mean near an anchor
//! policy's `m0` (a behaviour-cloning regulariser for fine-tuning a warm start).
//!
//! The gradient of a minibatch is computed on fixed chunks of rows in parallel and the
//! chunk gradients are summed in chunk order, so the result does not depend on the
//! number of threads.

use pgcem_worker::policy::gaussian::HeadConfig;
use pgcem_worker::policy::mlp::{Mlp, Workspace};

use crate::backprop::Backprop;
use rayon::prelude::*;

/// `0.5 * ln(2 pi)`.
const HALF_LN_2PI: f32 = 0.918_938_5;

/// Coefficients of the PPO loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossCoefs {
    pub clip_eps: f32,
    pub entropy_coef: f32,
    pub value_coef: f32,
    /// Weight of the anchor term (0: off).
    pub anchor_coef: f32,
}

/// `log N(u; m, diag(exp(log_std)^2)) = sum_i [-0.5 ((u_i - m_i)/s_i)^2 - log s_i - 0.5 ln 2 pi]`.
pub fn gaussian_log_prob(u: &[f32], m: &[f32], log_std: &[f32]) -> f32 {
    let mut lp = 0.0;
    for i in 0..u.len() {
        let z = (u[i] - m[i]) * (-log_std[i]).exp();
        lp += -0.5 * z * z - log_std[i] - HALF_LN_2PI;
    }
    lp
}

/// Entropy of `N(m, diag(exp(log_std)^2))`: `sum_i log s_i + 0.5 (1 + ln 2 pi)`.
pub fn gaussian_entropy(log_std: &[f32]) -> f32 {
    log_std.iter().map(|&ls| ls + 0.5 + HALF_LN_2PI).sum()
}

/// PPO's clipped surrogate (Schulman et al. 2017, Eq. (7)) for one sample:
/// `S = min(r A, clip(r, 1 - eps, 1 + eps) A)`. Returns `(S, dS/dr, clipped)`;
/// where the clipped branch is active the derivative is 0.
pub fn clipped_surrogate(ratio: f32, adv: f32, clip_eps: f32) -> (f32, f32, bool) {
    let unclipped = ratio * adv;
    let clipped = ratio.clamp(1.0 - clip_eps, 1.0 + clip_eps) * adv;
    if unclipped <= clipped {
        (unclipped, adv, false)
    } else {
        (clipped, 0.0, true)
    }
}

/// Sums of the loss terms over a minibatch (each already divided by its size).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossStats {
    /// `-(1/B) sum S_r`.
    pub policy_loss: f32,
    /// `(1/B) sum 0.5 (V - R)^2`.
    pub value_loss: f32,
    /// `(1/B) sum H_r`.
    pub entropy: f32,
    /// `(1/B) sum (r - 1 - ln r)`, a non-negative estimate of KL(old || new).
    pub approx_kl: f32,
    /// Fraction of rows whose clipped branch was active.
    pub clip_frac: f32,
    /// `(1/B) sum 0.5 |m - m0|^2` (0 without an anchor).
    pub anchor_loss: f32,
}

impl LossStats {
    /// The loss being minimised.
    pub fn total(&self, c: &LossCoefs) -> f32 {
        self.policy_loss + c.value_coef * self.value_loss - c.entropy_coef * self.entropy
            + c.anchor_coef * self.anchor_loss
    }
    /// Adds `o` term by term.
    pub fn add(&mut self, o: &LossStats) {
        self.policy_loss += o.policy_loss;
        self.value_loss += o.value_loss;
        self.entropy += o.entropy;
        self.approx_kl += o.approx_kl;
        self.clip_frac += o.clip_frac;
        self.anchor_loss += o.anchor_loss;
    }
}

/// One row's policy part: loss terms (weighted by `w = 1/B`) and `dL/d out_row`
/// written into `grad_row` (`2 * act_dim`: mean head, then raw log-std head).
///
/// With `z = (u - m)/s` and `p = dS/dr * r` (`r = exp(logp - logp_old)`):
/// `dL/dm = -w p z / s`, `dL/dlog s = -w p (z^2 - 1) - w c2`, chained through
/// [`HeadConfig::log_std_grad`] for the raw head; with an anchor mean `m0`,
/// `dL/dm += w c3 (m - m0)`.
#[allow(clippy::too_many_arguments)]
pub fn policy_row(
    head: &HeadConfig,
    out_row: &[f32],
    u: &[f32],
    logp_old: f32,
    adv: f32,
    anchor: Option<&[f32]>,
    coefs: &LossCoefs,
    w: f32,
    grad_row: &mut [f32],
) -> LossStats {
    let a = head.act_dim;
    let (m, raw) = out_row.split_at(a);
    let mut logp = 0.0;
    let mut entropy = 0.0;
    // First pass: log-prob and entropy (log-std recomputed per element, no buffers).
    for i in 0..a {
        let ls = head.log_std(raw[i]);
        let z = (u[i] - m[i]) * (-ls).exp();
        logp += -0.5 * z * z - ls - HALF_LN_2PI;
        entropy += ls + 0.5 + HALF_LN_2PI;
    }
    let log_ratio = logp - logp_old;
    let ratio = log_ratio.exp();
    let (surrogate, ds_dr, clipped) = clipped_surrogate(ratio, adv, coefs.clip_eps);
    let p = ds_dr * ratio; // dS/dlogp
    for i in 0..a {
        let ls = head.log_std(raw[i]);
        let inv_s = (-ls).exp();
        let z = (u[i] - m[i]) * inv_s;
        grad_row[i] = -w * p * z * inv_s;
        let dl_dls = -w * p * (z * z - 1.0) - w * coefs.entropy_coef;
        grad_row[a + i] = dl_dls * head.log_std_grad(raw[i]);
    }
    let mut anchor_loss = 0.0;
    if let Some(m0) = anchor {
        for i in 0..a {
            let e = m[i] - m0[i];
            anchor_loss += 0.5 * e * e;
            grad_row[i] += w * coefs.anchor_coef * e;
        }
    }
    LossStats {
        anchor_loss: w * anchor_loss,
        policy_loss: -w * surrogate,
        value_loss: 0.0,
        entropy: w * entropy,
        approx_kl: w * (ratio - 1.0 - log_ratio),
        clip_frac: if clipped { w } else { 0.0 },
    }
}

/// The networks being trained.
#[derive(Clone, Copy)]
pub struct Nets<'a> {
    pub policy: &'a Mlp,
    pub value: &'a Mlp,
    pub head: &'a HeadConfig,
}

/// Training samples (row-major, indexed by sample): normalised observations
/// (`n x obs_dim`), pre-squash actions (`n x act_dim`), behaviour log-probs,
/// advantages and value targets (`n`), and the anchor policy's pre-squash means
/// (`n x act_dim`, or empty without an anchor).
#[derive(Clone, Copy)]
pub struct Samples<'a> {
    pub obs: &'a [f32],
    pub u: &'a [f32],
    pub logp: &'a [f32],
    pub adv: &'a [f32],
    pub ret: &'a [f32],
    pub anchor: &'a [f32],
}

/// Per-minibatch advantage normalisation `(A - mean) * inv_std`.
#[derive(Debug, Clone, Copy)]
pub struct AdvNorm {
    pub mean: f32,
    pub inv_std: f32,
}

impl AdvNorm {
    pub const IDENTITY: AdvNorm = AdvNorm { mean: 0.0, inv_std: 1.0 };

    /// Mean and `1 / (std + 1e-8)` of the advantages of `rows`.
    pub fn of(adv: &[f32], rows: &[usize]) -> AdvNorm {
        let n = rows.len().max(1) as f64;
        let mean = rows.iter().map(|&r| adv[r] as f64).sum::<f64>() / n;
        let var = rows.iter().map(|&r| (adv[r] as f64 - mean).powi(2)).sum::<f64>() / n;
        AdvNorm { mean: mean as f32, inv_std: (1.0 / (var.sqrt() + 1e-8)) as f32 }
    }
}

/// Scratch of one chunk of a minibatch: inputs, workspaces and gradients.
#[derive(Debug, Default)]
pub struct ChunkScratch {
    obs: Vec<f32>,
    policy_ws: Workspace,
    value_ws: Workspace,
    backprop: Backprop,
    policy_gout: Vec<f32>,
    value_gout: Vec<f32>,
    policy_grad: Vec<f32>,
    value_grad: Vec<f32>,
    stats: LossStats,
}

/// Gradient of the minibatch loss over `rows` of `samples`: writes `dL/dtheta` of
/// the policy and value networks into `policy_grad` / `value_grad` (overwritten) and
/// returns the loss terms. Rows are split into chunks of `chunk` rows, one
/// [`ChunkScratch`] each (`scratch` is grown as needed), processed in parallel and
/// summed in order.
#[allow(clippy::too_many_arguments)]
pub fn minibatch_grad(
    nets: Nets<'_>,
    samples: Samples<'_>,
    rows: &[usize],
    adv_norm: AdvNorm,
    coefs: &LossCoefs,
    chunk: usize,
    scratch: &mut Vec<ChunkScratch>,
    policy_grad: &mut [f32],
    value_grad: &mut [f32],
) -> LossStats {
    let chunk = chunk.max(1);
    let n_chunks = rows.len().div_ceil(chunk);
    if scratch.len() < n_chunks {
        scratch.resize_with(n_chunks, ChunkScratch::default);
    }
    let w = 1.0 / rows.len().max(1) as f32;
    let obs_dim = nets.policy.in_dim();
    let a = nets.head.act_dim;
    scratch[..n_chunks].par_iter_mut().zip(rows.par_chunks(chunk)).for_each(|(s, rows)| {
        let b = rows.len();
        resize(&mut s.obs, b * obs_dim);
        resize(&mut s.policy_gout, b * 2 * a);
        resize(&mut s.value_gout, b);
        resize(&mut s.policy_grad, nets.policy.num_params());
        resize(&mut s.value_grad, nets.value.num_params());
        s.policy_grad.fill(0.0);
        s.value_grad.fill(0.0);
        for (k, &r) in rows.iter().enumerate() {
            s.obs[k * obs_dim..(k + 1) * obs_dim]
                .copy_from_slice(&samples.obs[r * obs_dim..(r + 1) * obs_dim]);
        }
        let mut stats = LossStats::default();
        let out = nets.policy.forward(&s.obs, b, &mut s.policy_ws);
        for (k, &r) in rows.iter().enumerate() {
            let adv = (samples.adv[r] - adv_norm.mean) * adv_norm.inv_std;
            let row_stats = policy_row(
                nets.head,
                &out[k * 2 * a..(k + 1) * 2 * a],
                &samples.u[r * a..(r + 1) * a],
                samples.logp[r],
                adv,
                (!samples.anchor.is_empty()).then(|| &samples.anchor[r * a..(r + 1) * a]),
                coefs,
                w,
                &mut s.policy_gout[k * 2 * a..(k + 1) * 2 * a],
            );
            stats.add(&row_stats);
        }
        s.backprop.backward(nets.policy, &s.policy_ws, b, &s.policy_gout, &mut s.policy_grad);
        let v = nets.value.forward(&s.obs, b, &mut s.value_ws);
        for (k, &r) in rows.iter().enumerate() {
            let err = v[k] - samples.ret[r];
            stats.value_loss += w * 0.5 * err * err;
            s.value_gout[k] = coefs.value_coef * w * err;
        }
        s.backprop.backward(nets.value, &s.value_ws, b, &s.value_gout, &mut s.value_grad);
        s.stats = stats;
    });
    policy_grad.fill(0.0);
    value_grad.fill(0.0);
    let mut total = LossStats::default();
    for s in &scratch[..n_chunks] {
        for (g, &c) in policy_grad.iter_mut().zip(&s.policy_grad) {
            *g += c;
        }
        for (g, &c) in value_grad.iter_mut().zip(&s.value_grad) {
            *g += c;
        }
        total.add(&s.stats);
    }
    total
}

fn resize(v: &mut Vec<f32>, n: usize) {
    if v.len() != n {
        v.resize(n, 0.0);
    }
}

/// Scales both gradients so their joint L2 norm is at most `max_norm`; returns the
/// norm before clipping.
pub fn clip_global_norm(grads: &mut [&mut [f32]], max_norm: f32) -> f32 {
    let sq: f64 = grads.iter().flat_map(|g| g.iter()).map(|&x| (x as f64) * (x as f64)).sum();
    let norm = sq.sqrt() as f32;
    if norm > max_norm && norm > 0.0 {
        let scale = max_norm / norm;
        for g in grads.iter_mut() {
            for x in g.iter_mut() {
                *x *= scale;
            }
        }
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gaussian_terms_match_hand_values() {
        // 1-D: u = 1, m = 0, s = 2: -0.5 * 0.25 - ln 2 - 0.5 ln 2pi.
        let lp = gaussian_log_prob(&[1.0], &[0.0], &[2.0f32.ln()]);
        assert!((lp - (-0.125 - 2.0f32.ln() - 0.918_938_5)).abs() < 1e-6);
        // Entropy of N(0, 1) = 0.5 ln(2 pi e) = 1.4189385.
        assert!((gaussian_entropy(&[0.0, 0.0]) - 2.0 * 1.418_938_5).abs() < 1e-5);
    }

    #[test]
    fn clipped_surrogate_matches_hand_values() {
        assert_eq!(clipped_surrogate(1.1, 2.0, 0.2), (2.2, 2.0, false));
        // r = 1.5, A > 0: clipped at 1.2 -> 2.4, no gradient.
        let (s, d, c) = clipped_surrogate(1.5, 2.0, 0.2);
        assert!((s - 2.4).abs() < 1e-6 && d == 0.0 && c);
        // r = 1.5, A < 0: the unclipped (more pessimistic) term is kept.
        assert_eq!(clipped_surrogate(1.5, -1.0, 0.2), (-1.5, -1.0, false));
        // r = 0.5, A < 0: clipped at 0.8.
        let (s, d, c) = clipped_surrogate(0.5, -1.0, 0.2);
        assert!((s + 0.8).abs() < 1e-6 && d == 0.0 && c);
    }

    #[test]
    fn global_norm_clipping_scales_jointly() {
        let (mut a, mut b) = (vec![3.0f32], vec![4.0f32, 0.0]);
        let n = clip_global_norm(&mut [&mut a, &mut b], 1.0);
        assert!((n - 5.0).abs() < 1e-6);
        assert!((a[0] - 0.6).abs() < 1e-6 && (b[0] - 0.8).abs() < 1e-6);
        let mut c = vec![0.1f32];
        assert!((clip_global_norm(&mut [&mut c], 1.0) - 0.1).abs() < 1e-7);
        assert_eq!(c[0], 0.1);
    }

    #[test]
    fn advantage_normalisation_matches_hand_values() {
        // Rows 0..8 hold 2 4 4 4 5 5 7 9: mean 5, population std 2 (row 8, 100, is left out).
        let adv = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0, 100.0];
        let n = AdvNorm::of(&adv, &[7, 0, 1, 2, 3, 4, 5, 6]);
        assert_eq!(n.mean, 5.0);
        assert!((n.inv_std - 0.5).abs() < 1e-7, "{n:?}");
        // Only the rows named count: one row has std 0, so 1 / (0 + 1e-8).
        let one = AdvNorm::of(&adv, &[8]);
        assert_eq!(one.mean, 100.0);
        assert!((one.inv_std - 1e8).abs() < 1.0, "{one:?}");
    }

    /// Independent f64 MLP forward (swish hidden, linear out, kernel `[in][out]`).
    fn mlp_f64(mlp: &Mlp, p: &[f64], x: &[f64]) -> Vec<f64> {
        let mut a = x.to_vec();
        for l in 0..mlp.num_layers() {
            let (ni, no) = mlp.layer_dims(l);
            let (kr, br) = (mlp.kernel_range(l), mlp.bias_range(l));
            let z: Vec<f64> = (0..no)
                .map(|j| p[br.start + j] + (0..ni).map(|k| a[k] * p[kr.start + k * no + j]).sum::<f64>())
                .collect();
            a = if l + 1 == mlp.num_layers() {
                z
            } else {
                z.iter().map(|v| v / (1.0 + (-v).exp())).collect()
            };
        }
        a
    }

    struct Case {
        policy: Mlp,
        value: Mlp,
        head: HeadConfig,
        obs: Vec<f32>,
        u: Vec<f32>,
        logp: Vec<f32>,
        adv: Vec<f32>,
        ret: Vec<f32>,
        anchor: Vec<f32>,
        n: usize,
    }

    /// The PPO loss in f64 straight from its definition (independent of `policy_row`
    /// and of [`AdvNorm::of`]: the advantages of all `c.n` rows are normalised here).
    fn loss_f64(c: &Case, pp: &[f64], vp: &[f64], coefs: &LossCoefs) -> f64 {
        let (a, d) = (c.head.act_dim, c.policy.in_dim());
        let (lo, hi) = (c.head.log_std_min as f64, c.head.log_std_max as f64);
        let adv_all: Vec<f64> = c.adv.iter().map(|&v| v as f64).collect();
        let adv_mean = adv_all.iter().sum::<f64>() / c.n as f64;
        let adv_std = (adv_all.iter().map(|v| (v - adv_mean).powi(2)).sum::<f64>() / c.n as f64).sqrt();
        let mut total = 0.0;
        for r in 0..c.n {
            let x: Vec<f64> = c.obs[r * d..(r + 1) * d].iter().map(|&v| v as f64).collect();
            let out = mlp_f64(&c.policy, pp, &x);
            let (mut logp, mut ent) = (0.0, 0.0);
            for i in 0..a {
                let ls = lo + (hi - lo) / (1.0 + (-out[a + i]).exp());
                let z = (c.u[r * a + i] as f64 - out[i]) / ls.exp();
                logp += -0.5 * z * z - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
                ent += ls + 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
            }
            let ratio = (logp - c.logp[r] as f64).exp();
            let adv = (c.adv[r] as f64 - adv_mean) / (adv_std + 1e-8);
            let eps = coefs.clip_eps as f64;
            let s = (ratio * adv).min(ratio.clamp(1.0 - eps, 1.0 + eps) * adv);
            let v = mlp_f64(&c.value, vp, &x)[0];
            let vl = 0.5 * (v - c.ret[r] as f64).powi(2);
            let al: f64 = (0..a).map(|i| 0.5 * (out[i] - c.anchor[r * a + i] as f64).powi(2)).sum();
            total += -s - coefs.entropy_coef as f64 * ent
                + coefs.value_coef as f64 * vl
                + coefs.anchor_coef as f64 * al;
        }
        total / c.n as f64
    }

    fn case(seed: u64) -> Case {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (d, a, n) = (4, 2, 9);
        let mut policy = Mlp::init(&[d, 6, 5, 2 * a], 1.0, &mut rng).unwrap();
        let mut value = Mlp::init(&[d, 7, 1], 1.0, &mut rng).unwrap();
        for p in policy.params_mut().iter_mut().chain(value.params_mut()) {
            *p += rng.random_range(-0.1f32..0.1);
        }
        let head = HeadConfig { act_dim: a, log_std_min: -3.0, log_std_max: 0.5, var_floor: 1e-3 };
        let obs: Vec<f32> = (0..n * d).map(|_| rng.random_range(-1.5f32..1.5)).collect();
        let u: Vec<f32> = (0..n * a).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let adv: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let ret: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let anchor: Vec<f32> = (0..n * a).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        // Behaviour log-probs: current log-prob shifted so ratios spread over
        // [0.6, 1.6] (some rows clipped with eps = 0.2), away from the kinks.
        let mut c = Case { policy, value, head, obs, u, logp: vec![0.0; n], adv, ret, anchor, n };
        let pp: Vec<f64> = c.policy.params().iter().map(|&v| v as f64).collect();
        let shifts = [0.0f64, 0.1, -0.1, 0.4, -0.4, 0.15, -0.5, 0.3, 0.05];
        for (r, &shift) in shifts.iter().enumerate() {
            let x: Vec<f64> = c.obs[r * d..(r + 1) * d].iter().map(|&v| v as f64).collect();
            let out = mlp_f64(&c.policy, &pp, &x);
            let mut lp = 0.0;
            for i in 0..a {
                let ls = -3.0 + 3.5 / (1.0 + (-out[a + i]).exp());
                let z = (c.u[r * a + i] as f64 - out[i]) / f64::exp(ls);
                lp += -0.5 * z * z - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
            }
            c.logp[r] = (lp - shift) as f32; // ratio = exp(shift)
        }
        c
    }

    #[test]
    fn ppo_loss_gradient_matches_finite_differences() {
        let c = case(42);
        let coefs = LossCoefs { clip_eps: 0.2, entropy_coef: 0.05, value_coef: 0.5, anchor_coef: 0.7 };
        let rows: Vec<usize> = (0..c.n).rev().collect();
        let norm = AdvNorm::of(&c.adv, &rows);
        let samples =
            Samples { obs: &c.obs, u: &c.u, logp: &c.logp, adv: &c.adv, ret: &c.ret, anchor: &c.anchor };
        let nets = Nets { policy: &c.policy, value: &c.value, head: &c.head };
        let (mut gp, mut gv) = (vec![0.0; c.policy.num_params()], vec![0.0; c.value.num_params()]);
        let mut scratch = Vec::new();
        // Chunks of 4 rows: the chunked sum must equal the whole-batch gradient.
        let stats = minibatch_grad(nets, samples, &rows, norm, &coefs, 4, &mut scratch, &mut gp, &mut gv);
        assert!(
            stats.clip_frac > 0.0 && stats.clip_frac < 1.0,
            "test data should mix clipped and unclipped rows"
        );

        let pp: Vec<f64> = c.policy.params().iter().map(|&v| v as f64).collect();
        let vp: Vec<f64> = c.value.params().iter().map(|&v| v as f64).collect();
        let l0 = loss_f64(&c, &pp, &vp, &coefs);
        assert!(
            (stats.total(&coefs) as f64 - l0).abs() < 1e-4 * l0.abs().max(1.0),
            "{} vs {l0}",
            stats.total(&coefs)
        );

        let h = 1e-6;
        let rel = |fd: f64, g: f32| (fd - g as f64).abs() / (fd.abs() + (g as f64).abs()).max(1e-3);
        let mut worst: f64 = 0.0;
        for i in 0..pp.len() {
            let (mut p1, mut p2) = (pp.clone(), pp.clone());
            p1[i] += h;
            p2[i] -= h;
            let fd = (loss_f64(&c, &p1, &vp, &coefs) - loss_f64(&c, &p2, &vp, &coefs)) / (2.0 * h);
            worst = worst.max(rel(fd, gp[i]));
        }
        assert!(worst < 2e-3, "policy gradient: worst relative error {worst}");
        let mut worst: f64 = 0.0;
        for i in 0..vp.len() {
            let (mut v1, mut v2) = (vp.clone(), vp.clone());
            v1[i] += h;
            v2[i] -= h;
            let fd = (loss_f64(&c, &pp, &v1, &coefs) - loss_f64(&c, &pp, &v2, &coefs)) / (2.0 * h);
            worst = worst.max(rel(fd, gv[i]));
        }
        assert!(worst < 2e-3, "value gradient: worst relative error {worst}");

        // With a fixed chunk size the gradient is bit-identical whatever the thread count.
        let (mut gp2, mut gv2) = (vec![0.0; gp.len()], vec![0.0; gv.len()]);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        pool.install(|| {
            minibatch_grad(nets, samples, &rows, norm, &coefs, 4, &mut Vec::new(), &mut gp2, &mut gv2)
        });
        assert_eq!(gp, gp2);
        assert_eq!(gv, gv2);
    }
}
