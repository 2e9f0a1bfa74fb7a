//! `pgcem fit-value`: a terminal value V(x) fitted to the plant's discounted Eq. (19)
//! cost-to-go along the prior's own episodes (Monte-Carlo targets), for
//! `[cost] terminal = "value"` (`pgcem_worker::value`).
//!
//! Data: `episodes` seeded episodes of the task's start distribution, the prior's mean
//! action plus Gaussian noise of std `noise` (for coverage of the states a plan's
//! residuals reach) at every control step; at each state x_t the target is
//! G_t = sum_k gamma^k l(x_{t+k}) over the episode and `tail` steps past its end (so the
//! last kept targets are not cut short). Held-out episodes (`holdout`) measure the fit.

use std::path::Path;
use std::sync::Arc;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::Serialize;

use pgcem_worker::policy::gaussian::{GaussianPolicy, PolicyScratch};
use pgcem_worker::policy::mlp::{Mlp, Workspace};
use pgcem_worker::task::plant::{PlantTask, Sim, TargetSampling};
use pgcem_worker::value::ValueNet;

use crate::adam::Adam;
use crate::backprop::{sum_parts, Backprop};
use crate::stats::RunningStats;

/// Settings of a fit.
#[derive(Clone, Debug, Serialize)]
pub struct ValueFitConfig {
    pub episodes: usize,
    pub holdout: usize,
    /// Control steps whose targets are kept per episode.
    pub steps: usize,
    /// Steps simulated past `steps` for the targets' tails.
    pub tail: usize,
    pub gamma: f64,
    pub noise: f64,
    pub hidden: Vec<usize>,
    pub epochs: usize,
    pub minibatch: usize,
    pub lr: f32,
    pub seed: u64,
}

/// What the fit measured.
#[derive(Clone, Debug, Serialize)]
pub struct ValueFitReport {
    pub train_pairs: usize,
    pub holdout_pairs: usize,
    pub target_mean: f32,
    pub target_std: f32,
    /// Per epoch: mean squared error of the standardised targets, training set.
    pub train_mse: Vec<f64>,
    /// Mean squared error (cost units squared) and R^2 on the held-out episodes.
    pub holdout_mse: f64,
    pub holdout_r2: f64,
    /// Held-out pairs in deciles of the prediction: (mean predicted, mean realised, count).
    pub calibration: Vec<(f64, f64, usize)>,
}

/// G_t = sum_{k >= 0} gamma^k costs[t + k], by the backward recursion G_t = c_t + gamma G_{t+1}.
pub fn discounted_cost_to_go(costs: &[f64], gamma: f64) -> Vec<f64> {
    let mut g = vec![0.0; costs.len()];
    let mut next = 0.0;
    for t in (0..costs.len()).rev() {
        next = costs[t] + gamma * next;
        g[t] = next;
    }
    g
}

/// One episode: the observations x_0..x_{steps-1} and their targets G_t.
fn episode<T: PlantTask>(
    pm: &Arc<T>,
    prior: &GaussianPolicy,
    params: &T::Params,
    seed: u64,
    cfg: &ValueFitConfig,
) -> (Vec<f32>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let init = T::sample_episode(&mut rng, &TargetSampling::Standard);
    let mut sim = Sim::new(pm.clone());
    sim.reset(&init);
    let (od, ad) = (T::OBS_DIM, T::ACTION_DIM);
    let noise = Normal::new(0.0, cfg.noise.max(0.0)).expect("finite noise");
    let mut scratch = PolicyScratch::new();
    let (mut obs, mut m, mut log_std, mut a) =
        (vec![0f32; od], vec![0f32; ad], vec![0f32; ad], vec![0.0; ad]);
    let (mut obs_log, mut costs) = (Vec::with_capacity(cfg.steps * od), Vec::new());
    for t in 0..cfg.steps + cfg.tail {
        costs.push(pm.running(&sim.data, params).cost);
        sim.observe(&mut obs);
        if t < cfg.steps {
            obs_log.extend_from_slice(&obs);
        }
        prior.pre_squash_with(&obs, 1, &mut scratch, &mut m, &mut log_std);
        for k in 0..ad {
            a[k] = (m[k].tanh() as f64 + noise.sample(&mut rng)).clamp(-1.0, 1.0);
        }
        if !sim.step(&a) {
            break;
        }
    }
    let g = discounted_cost_to_go(&costs, cfg.gamma);
    let kept = (obs_log.len() / od).min(g.len());
    obs_log.truncate(kept * od);
    (obs_log, g[..kept].to_vec())
}

/// Mean squared error of `mlp` on normalised inputs `x` against `y` and its gradient.
fn mse_and_grad(mlp: &Mlp, x: &[f32], y: &[f32]) -> (f64, Vec<f32>) {
    const CHUNK: usize = 64;
    let scale = 1.0 / y.len().max(1) as f32;
    let parts: Vec<(f64, Vec<f32>)> = x
        .par_chunks(CHUNK * mlp.in_dim())
        .zip(y.par_chunks(CHUNK))
        .map_init(
            || (Workspace::new(), Backprop::new()),
            |(ws, bp), (xc, yc)| {
                let out = mlp.forward(xc, yc.len(), ws);
                let mut g_out = vec![0.0f32; yc.len()];
                let mut total = 0.0;
                for (r, (&o, &t)) in out.iter().zip(yc).enumerate() {
                    let e = o - t;
                    total += (e as f64) * (e as f64);
                    g_out[r] = 2.0 * e * scale;
                }
                let mut grad = vec![0.0f32; mlp.num_params()];
                bp.backward(mlp, ws, yc.len(), &g_out, &mut grad);
                (total, grad)
            },
        )
        .collect();
    let (total, grad) = sum_parts(parts, mlp.num_params());
    (total * scale as f64, grad)
}

/// The network inputs (features appended, normalised by `norm`) of raw observations.
fn inputs(v: &ValueNet, obs: &[f32], od: usize) -> Vec<f32> {
    let (mut expanded, mut out) = (Vec::new(), Vec::new());
    v.inputs(obs, obs.len() / od, &mut expanded, &mut out);
    out
}

/// Fits V for task `T` to the episodes of `prior`; returns it with the report.
pub fn fit_value<T: PlantTask>(
    pm: &Arc<T>,
    prior: &GaussianPolicy,
    params: &T::Params,
    cfg: &ValueFitConfig,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(ValueNet, ValueFitReport), String> {
    if cfg.holdout >= cfg.episodes {
        return Err(format!("--holdout {} must be below --episodes {}", cfg.holdout, cfg.episodes));
    }
    if !(cfg.gamma > 0.0 && cfg.gamma < 1.0) {
        return Err(format!("--gamma must be in (0, 1), got {}", cfg.gamma));
    }
    let od = T::OBS_DIM;
    let seeds: Vec<u64> =
        (0..cfg.episodes as u64).map(|i| cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i).collect();
    progress(&format!("simulating {} episodes of {} + {} steps", cfg.episodes, cfg.steps, cfg.tail));
    let eps: Vec<(Vec<f32>, Vec<f64>)> =
        seeds.par_iter().map(|&s| episode(pm, prior, params, s, cfg)).collect();
    let (train, held) = eps.split_at(cfg.episodes - cfg.holdout);
    let cat = |set: &[(Vec<f32>, Vec<f64>)]| -> (Vec<f32>, Vec<f64>) {
        (
            set.iter().flat_map(|e| e.0.iter().copied()).collect(),
            set.iter().flat_map(|e| e.1.iter().copied()).collect(),
        )
    };
    let ((obs_tr, g_tr), (obs_ho, g_ho)) = (cat(train), cat(held));
    let features = prior.features();
    let n_in = od + features.extra_dim();
    let mut expanded = vec![0f32; obs_tr.len() / od * n_in];
    features.expand(&obs_tr, od, &mut expanded);
    let mut stats = RunningStats::new(n_in);
    stats.update(&expanded);
    let mean = g_tr.iter().sum::<f64>() / g_tr.len().max(1) as f64;
    let std =
        (g_tr.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / g_tr.len().max(1) as f64).sqrt().max(1e-6);
    let mut sizes = vec![n_in];
    sizes.extend(&cfg.hidden);
    sizes.push(1);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mlp = Mlp::init(&sizes, 0.01, &mut rng).map_err(|e| e.to_string())?;
    let layout = T::OBS_LAYOUT;
    let build = |mlp: Mlp| {
        ValueNet::new(mlp, stats.normaliser(), features, od, mean as f32, std as f32, layout)
            .map_err(|e| e.to_string())
    };
    let mut value = build(mlp)?;
    let x = inputs(&value, &obs_tr, od);
    let y: Vec<f32> = g_tr.iter().map(|g| ((g - mean) / std) as f32).collect();
    let mut mlp = value.mlp().clone();
    let mut adam = Adam::new(mlp.num_params(), cfg.lr);
    let mut order: Vec<usize> = (0..y.len()).collect();
    let mut train_mse = Vec::new();
    let (mut xb, mut yb) = (Vec::new(), Vec::new());
    for epoch in 0..cfg.epochs {
        order.shuffle(&mut rng);
        let mut total = 0.0;
        for idx in order.chunks(cfg.minibatch.max(1)) {
            xb.clear();
            yb.clear();
            for &i in idx {
                xb.extend_from_slice(&x[i * n_in..(i + 1) * n_in]);
                yb.push(y[i]);
            }
            let (l, grad) = mse_and_grad(&mlp, &xb, &yb);
            adam.step(mlp.params_mut(), &grad);
            total += l * idx.len() as f64;
        }
        train_mse.push(total / y.len().max(1) as f64);
        progress(&format!(
            "epoch {}/{}: training MSE {:.4} (standardised)",
            epoch + 1,
            cfg.epochs,
            train_mse[epoch]
        ));
    }
    value = build(mlp)?;
    // held out: predicted against realised
    let mut pred = vec![0f32; g_ho.len()];
    use pgcem_worker::value::TerminalValue;
    value.value_batch(&obs_ho, g_ho.len(), &mut pred);
    let mho = g_ho.iter().sum::<f64>() / g_ho.len().max(1) as f64;
    let sse: f64 = pred.iter().zip(&g_ho).map(|(&p, g)| (p as f64 - g).powi(2)).sum();
    let sst: f64 = g_ho.iter().map(|g| (g - mho).powi(2)).sum();
    let mut idx: Vec<usize> = (0..g_ho.len()).collect();
    idx.sort_by(|&a, &b| pred[a].total_cmp(&pred[b]));
    let calibration = idx
        .chunks(idx.len().div_ceil(10).max(1))
        .map(|c| {
            let p = c.iter().map(|&i| pred[i] as f64).sum::<f64>() / c.len() as f64;
            let r = c.iter().map(|&i| g_ho[i]).sum::<f64>() / c.len() as f64;
            (p, r, c.len())
        })
        .collect();
    let report = ValueFitReport {
        train_pairs: y.len(),
        holdout_pairs: g_ho.len(),
        target_mean: mean as f32,
        target_std: std as f32,
        train_mse,
        holdout_mse: sse / g_ho.len().max(1) as f64,
        holdout_r2: 1.0 - sse / sst.max(f64::MIN_POSITIVE),
        calibration,
    };
    Ok((value, report))
}

/// Writes `report.json` and `calibration.csv` into `dir`.
pub fn write_report(report: &ValueFitReport, cfg: &ValueFitConfig, dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let json = serde_json::json!({"config": cfg, "report": report});
    std::fs::write(dir.join("report.json"), serde_json::to_string_pretty(&json)?)?;
    let mut csv = String::from("decile,mean_predicted,mean_realised,pairs\n");
    for (i, (p, r, n)) in report.calibration.iter().enumerate() {
        csv.push_str(&format!("{},{p},{r},{n}\n", i + 1));
    }
    std::fs::write(dir.join("calibration.csv"), csv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cost_to_go_is_the_discounted_sum_by_hand() {
        // G_2 = 4; G_1 = 2 + 0.5 * 4 = 4; G_0 = 1 + 0.5 * 4 = 3
        assert_eq!(discounted_cost_to_go(&[1.0, 2.0, 4.0], 0.5), vec![3.0, 4.0, 4.0]);
        assert!(discounted_cost_to_go(&[], 0.9).is_empty());
    }

    #[test]
    fn a_fit_of_a_known_line_gets_it() {
        // y = 2 x0 - x1 on 256 random inputs: a linear network learns it
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f32> = (0..512).map(|_| rand::Rng::random_range(&mut rng, -1.0f32..1.0)).collect();
        let y: Vec<f32> = x.chunks(2).map(|r| 2.0 * r[0] - r[1]).collect();
        let mut mlp = Mlp::init(&[2, 1], 0.1, &mut rng).unwrap();
        let mut adam = Adam::new(mlp.num_params(), 0.05);
        let first = mse_and_grad(&mlp, &x, &y).0;
        for _ in 0..400 {
            let (_, g) = mse_and_grad(&mlp, &x, &y);
            adam.step(mlp.params_mut(), &g);
        }
        let last = mse_and_grad(&mlp, &x, &y).0;
        assert!(last < 1e-4 && last < first / 100.0, "{first} -> {last}");
    }
}
